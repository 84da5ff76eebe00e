"""The parameters the rows may assume in one step (``SafetyFilter.context``), compiled and NumPy.

For icl the context must hold every member of ``Theta`` within ``theta_UB`` of ``theta_hat``:
``|theta_j - ref_j| <= deviation_j``, ``||theta - ref|| <= deviation_norm`` and ``theta >= theta_lower``,
checked on sampled members; before the first data it is the robust context, wherever the
estimate starts.
"""

from __future__ import annotations

import numpy as np
import pytest

from iclsafe.filter import FilterTuning, Mode, SafetyFilter
from iclsafe.parameters import Ball, Box, ParameterSet

SETS: dict[str, ParameterSet] = {
    "box": Box([0.5, 0.0, 0.0], [3.0, 2.0, 0.4]),
    "ball": Ball(1.5, center=[2.0, 1.0, 0.5]),
}


def _filters(theta: ParameterSet, mode: Mode) -> list[SafetyFilter]:
    return [SafetyFilter(theta, -np.ones(2), np.ones(2), mode=mode, tuning=FilterTuning(compiled=compiled)) for compiled in (True, False)]


def _members(theta: ParameterSet, rng: np.random.Generator, n: int) -> np.ndarray:
    lo, hi = theta.bounding_box()
    samples = rng.uniform(lo, hi, size=(20 * n, lo.size))
    inside = np.array([np.allclose(theta.project(s), s, atol=1e-12) for s in samples])
    return samples[inside][:n]


@pytest.mark.parametrize("name", list(SETS))
def test_icl_context_holds_every_allowed_parameter(name: str) -> None:
    theta = SETS[name]
    rng = np.random.default_rng(1)
    members = _members(theta, rng, 400)
    lo, hi = theta.bounding_box()
    checked = 0
    for _ in range(60):
        theta_hat = rng.uniform(lo - 0.5, hi + 0.5)  # also outside Theta
        theta_ub = float(rng.choice([1e-3, 0.05, 0.3, 1.0, 10.0]))
        allowed = members[np.linalg.norm(members - theta_hat, axis=1) <= theta_ub]
        for filt in _filters(theta, Mode.ICL):
            ctx = filt.context(theta_hat, theta_ub)
            for member in allowed:
                assert np.all(np.abs(member - ctx.theta_ref) <= ctx.deviation + 1e-12)
                assert np.linalg.norm(member - ctx.theta_ref) <= ctx.deviation_norm + 1e-12
                assert np.all(member >= ctx.theta_lower - 1e-12)
                checked += 1
    assert checked > 1000


@pytest.mark.parametrize("name", list(SETS))
def test_icl_before_its_first_data_is_the_robust_context(name: str) -> None:
    """theta_UB at the diameter (no data yet), the estimate at a corner of the bounding box or outside."""
    theta = SETS[name]
    lo, hi = theta.bounding_box()
    (robust, _) = _filters(theta, Mode.ROBUST)
    expected = robust.context(np.zeros(lo.size), 0.0)
    for theta_hat in (lo, hi, np.where([True, False, True], lo, hi), hi + 3.0):
        for filt in _filters(theta, Mode.ICL):
            ctx = filt.context(theta_hat, float(theta.diameter))
            np.testing.assert_allclose(ctx.theta_ref, expected.theta_ref, rtol=0, atol=1e-12)
            np.testing.assert_allclose(ctx.deviation, expected.deviation, rtol=0, atol=1e-12)
            np.testing.assert_allclose(ctx.theta_lower, expected.theta_lower, rtol=0, atol=1e-12)
            assert ctx.deviation_norm <= expected.deviation_norm + 1e-12


def test_icl_with_a_small_certificate_inside_theta_is_centred_on_the_estimate() -> None:
    theta = SETS["box"]
    theta_hat = np.array([1.7, 1.1, 0.2])
    for filt in _filters(theta, Mode.ICL):
        ctx = filt.context(theta_hat, 0.01)
        np.testing.assert_allclose(ctx.theta_ref, theta_hat, rtol=0, atol=1e-15)
        np.testing.assert_allclose(ctx.deviation, 0.01, rtol=0, atol=1e-15)
        assert ctx.deviation_norm == pytest.approx(0.01, abs=1e-15)


def test_the_farthest_distance_is_the_farthest_member() -> None:
    """``farthest_distance(theta)`` against the members themselves, for points inside and outside the set: a box's
    2^p vertices (the farthest member of a box is a vertex), a ball's member opposite ``theta`` through its centre (which
    attains it) and 4000 sampled members of its sphere (none farther)."""
    rng = np.random.default_rng(3)
    box, ball = SETS["box"], SETS["ball"]
    corners = np.array([[box.upper[j] if (mask >> j) & 1 else box.lower[j] for j in range(3)] for mask in range(8)])
    directions = rng.normal(size=(4000, 3))
    sphere = ball.center + ball.radius * directions / np.linalg.norm(directions, axis=1, keepdims=True)
    for theta in [*rng.uniform(-1.0, 4.0, size=(50, 3)), box.center, ball.center]:
        assert box.farthest_distance(theta) == pytest.approx(np.linalg.norm(corners - theta, axis=1).max(), rel=1e-14)
        far = ball.farthest_distance(theta)
        offset = theta - ball.center
        opposite = ball.center - ball.radius * (offset / np.linalg.norm(offset) if np.linalg.norm(offset) > 0 else np.eye(3)[0])
        assert ball.contains(opposite) and np.linalg.norm(opposite - theta) == pytest.approx(far, rel=1e-14)
        assert np.linalg.norm(sphere - theta, axis=1).max() <= far * (1 + 1e-14)
