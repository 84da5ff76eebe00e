"""One exception tree for everything iclsafe raises on purpose.

Catch :class:`IclSafeError` to handle any of them; the demos do, print the message
and exit non-zero without a traceback.

.. code-block:: text

    IclSafeError
    ├── ConfigurationError   (also a ValueError)  a parameter value is out of range
    ├── ModelError                                 an MJCF model cannot be used
    ├── UnsafeInitialStateError                    the run would start outside the safe set
    └── NoSolutionFound                            the safety QP has no solution
"""

from __future__ import annotations

from typing import Any


class IclSafeError(Exception):
    """Base class of every error iclsafe raises deliberately."""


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


def require(condition: bool, message: str) -> None:
    """Raise :class:`ConfigurationError` with ``message`` unless ``condition`` holds."""
    if not condition:
        raise ConfigurationError(message)
