"""The row contract between the dynamics forms (which build the rows) and the safety filter (which uses them).

:class:`ConstraintRows` is one step's rows at one input, :class:`BoundContext` what the rows may assume about the
unknown parameters, :class:`StepRows` a step's rows as a function of the input and :class:`RowBuilder` the ABC a form
implements. :mod:`iclsafe.rows.compiled` is the same contract for compiled code. Nothing here imports a form or the
filter: both import this.
"""

from .compiled import RowArrays, prepare_rows, register_compiled_rows, rows_at, rows_usable
from .contract import BoundContext, ConstraintRows, RowBuilder, StepRows, rows_from_arrays

__all__ = [
    "BoundContext",
    "ConstraintRows",
    "RowArrays",
    "RowBuilder",
    "StepRows",
    "prepare_rows",
    "register_compiled_rows",
    "rows_at",
    "rows_from_arrays",
    "rows_usable",
]
