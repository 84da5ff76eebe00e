"""Integral concurrent learning: the estimator of eq. 7 and its certificate (eq. 10)."""

from .icl import ICLEstimator, phi1, steps_in

__all__ = ["ICLEstimator", "phi1", "steps_in"]
