"""The closed loop, its per-step trace and the run summary."""

from .loop import ClosedLoop, TraceSink
from .summary import RunSummary, write_json
from .trace import Trace

__all__ = ["ClosedLoop", "RunSummary", "Trace", "TraceSink", "write_json"]
