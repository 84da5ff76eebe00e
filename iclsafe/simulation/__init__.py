"""The closed loop, its per-step trace, the running aggregates and the run summary."""

from .changes import TruthChange
from .loop import ClosedLoop, LoopOutcome, StopRequest, TraceSink, handle_signals
from .session import LoopSession, Tick
from .summary import EstimatorEnd, RunAggregates, RunEnding, RunSummary, check_output_path, write_json
from .trace import Trace

__all__ = [
    "ClosedLoop",
    "EstimatorEnd",
    "LoopOutcome",
    "LoopSession",
    "RunAggregates",
    "RunEnding",
    "RunSummary",
    "StopRequest",
    "Tick",
    "Trace",
    "TraceSink",
    "TruthChange",
    "check_output_path",
    "handle_signals",
    "write_json",
]
