"""One exception tree for everything iclsafe raises on purpose.

Catch :class:`IclSafeError` to handle any of them; the demos do, print the message
and exit non-zero without a traceback.

.. code-block:: text

    IclSafeError
    ├── ConfigurationError   (also a ValueError)  a parameter value is out of range
    ├── ModelError                                 an MJCF model cannot be used
    ├── UnsafeInitialStateError                    the run would start outside the safe set
    ├── NoSolutionFound                            the safety QP has no solution
    ├── FaultError                                 a non-finite value the loop cannot continue from
    └── StorageError                               an output could not be written (a full disk, ...)

    UnlimitedInputWarning (a UserWarning)          an actuator without a ctrlrange: the filter has no box for it

An error that stops a run after it started (``Scenario.run``) carries what the run
produced up to then in its ``result`` attribute (a ``RunResult`` whose summary has
``status == "stopped"``); the recording is finalised before the error propagates.
"""

from __future__ import annotations

from typing import Any


class IclSafeError(Exception):
    """Base class of every error iclsafe raises deliberately.

    Attributes:
        result: For an error that stopped a run part-way, the ``RunResult`` up to the
            last completed step (summary ``status == "stopped"``); ``None`` otherwise.
    """

    result: Any = None


class ConfigurationError(IclSafeError, ValueError):
    """A parameter has a value the method cannot use.

    The message names the parameter, the value received and what would be valid.
    """


class ModelError(IclSafeError):
    """An MJCF model cannot be loaded, or has a feature the method cannot serve.

    The message says what is unsupported and why (for example: the feature would
    break the Euler-Lagrange form the estimator relies on).
    """


class UnsafeInitialStateError(IclSafeError):
    """The initial state is outside the safe set (some ``h_i > 0`` or ``psi_i > 0``).

    Forward invariance only holds for solutions that start inside the set.
    """


class NoSolutionFound(IclSafeError):
    """The safety QP has no solution and the filter was asked to raise.

    Attributes:
        problem: The :class:`~iclsafe.filter.SafetyProblem` that failed.
        result: What the solver returned (its status and iterate), or ``None``.
    """

    def __init__(self, problem: Any, result: Any, message: str | None = None) -> None:
        self.problem = problem
        self.result = result
        super().__init__(message or f"the safety QP has no solution (solver status: {result})")


class FaultError(IclSafeError):
    """A non-finite number where the loop cannot go on, e.g. the measured state or the input to apply.

    Raised mid-run, it stops the run with status ``"stopped"``; the message names the
    value, the step and the time. (Faults the loop can absorb, such as a non-finite data
    increment the estimator skips, are counted instead: ``RunSummary.fault_steps``.)
    """


class StorageError(IclSafeError):
    """An output could not be written (no space left, a read-only or vanished disk).

    The message names the file and the cause and says what was kept (e.g. the campaign
    rows already on disk) and how to continue. Raised instead of the ``OSError``.
    """


def require(condition: bool, message: str) -> None:
    """Raise :class:`ConfigurationError` with ``message`` unless ``condition`` holds."""
    if not condition:
        raise ConfigurationError(message)


class UnlimitedInputWarning(UserWarning):
    """A MuJoCo actuator has no ``ctrlrange`` (nor a force limit that folds into one), so the safety filter has no
    input box for it: where a step is infeasible its input may go up to the filter's ``relax_radius`` times
    ``1 + ||u_nom||_inf`` from the nominal. Given once per actuator and model file, when the model is read."""
