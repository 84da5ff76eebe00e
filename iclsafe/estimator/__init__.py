"""Integral concurrent learning: the estimator of eq. 7, its certificate (eq. 10) and the transported set."""

from .icl import ICLEstimator, UpdateEvent, phi1, steps_in
from .transported import TransportedSet, transported_bound

__all__ = ["ICLEstimator", "TransportedSet", "UpdateEvent", "phi1", "steps_in", "transported_bound"]
