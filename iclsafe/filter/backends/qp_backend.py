"""The QP back-end interface: set up once with the fixed cost, then solved with new data each step."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import NDArray


class QPBackend(ABC):
    r"""Solves :math:`\min_x \tfrac12 x^T P x + q^T x \;\text{s.t.}\; G x \le b,\; lb \le x \le ub` of fixed size.

    The safety QP keeps ``P`` fixed for a whole run (``I`` for eq. 20, ``diag(I, w I)`` for
    the relaxed QP), and that is part of the type: :meth:`setup` takes ``P`` once, and every
    :meth:`solve` brings only what changes between steps: ``q``, the scaled rows ``G, b`` and
    the input box ``lb, ub`` (the relaxed QP narrows it for inputs without limits). A back end may
    keep a factorisation or a warm start between calls.

    Implementations register a name with :func:`~iclsafe.filter.register_backend`; the
    :class:`~iclsafe.filter.SafetyFilter` takes a name or an instance.
    """

    name: str
    P: NDArray[np.float64] | None = None  # the cost matrix from setup

    def setup(self, P: NDArray[np.float64]) -> None:
        """Take the fixed cost matrix ``P``, shape ``(n, n)``; called again only when ``n`` changes."""
        self.P = np.asarray(P, dtype=float)

    @abstractmethod
    def solve(
        self,
        q: NDArray[np.float64],
        G: NDArray[np.float64],
        b: NDArray[np.float64],
        lb: NDArray[np.float64],
        ub: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64] | None, str]:
        """``(x, status)`` for this step's data, shapes ``(n,)``, ``(d, n)``, ``(d,)``, ``(n,)``, ``(n,)``;
        ``x`` is ``None`` when no solution was found (``status`` says why)."""

    def spawn(self) -> QPBackend:
        """A new, unset back end of the same kind and settings (for another filter beside this one)."""
        return type(self)()

    def for_relaxed(self) -> QPBackend:
        """A new back end for the filter's slack-relaxed QP (``P = diag(I, w I)``, slacks that may be as large as the
        rows' misses): :meth:`spawn` unless a back end says otherwise."""
        return self.spawn()
