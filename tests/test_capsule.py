"""The keep-out capsule (iclsafe/barriers/capsule.py): its formulas against independent ones, its bounds against
sampled derivatives, and a closed loop on a 3-D point mass whose reference runs through a capsule-shaped pillar."""

from __future__ import annotations

import numpy as np
import pytest

from iclsafe import ConfigurationError
from iclsafe.barriers import BarrierSet, HalfPlane, KeepOutCapsule, Linear, SitePosition
from iclsafe.control import ComputedTorque, EllipticSpiral, Reference, ReferenceSample
from iclsafe.mjcf import load_model
from iclsafe.parameters import Box
from iclsafe.scenarios import EstimatorSettings, ModelSpec, mujoco_scenario

from models import POINT_MASS_3D

A, B, R = np.array([0.2, -0.1, 0.0]), np.array([0.9, 0.4, 0.3]), 0.25


def segment_distance(y: np.ndarray) -> float:
    """The distance from ``y`` to the segment, by the minimum over 200001 points of it (independent of the kernel)."""
    t = np.linspace(0.0, 1.0, 200001)[:, None]
    return float(np.min(np.linalg.norm(A + t * (B - A) - y, axis=1)))


def test_value_gradient_and_hessian_match_independent_formulas() -> None:
    capsule = KeepOutCapsule(A, B, R)
    rng = np.random.default_rng(0)
    regions = {"beside": 0, "beyond": 0}
    for _ in range(60):
        y = rng.uniform(-0.8, 1.8, size=3)
        assert float(capsule.value(y)) == pytest.approx(R - segment_distance(y), abs=1e-5)
        t = float(np.dot(y - A, B - A) / np.dot(B - A, B - A))
        regions["beside" if 0.0 < t < 1.0 else "beyond"] += 1
        step = 1e-6
        numeric = np.array([(capsule.value(y + step * e) - capsule.value(y - step * e)) / (2 * step) for e in np.eye(3)])
        np.testing.assert_allclose(capsule.gradient(y), numeric, atol=1e-7)
        if min(abs(t), abs(t - 1.0)) > 1e-3:  # (away from the planes through the ends, where the Hessian jumps)
            hessian = np.array([(capsule.gradient(y + step * e) - capsule.gradient(y - step * e)) / (2 * step) for e in np.eye(3)])
            np.testing.assert_allclose(capsule.hessian(y), hessian, atol=1e-5)
    assert regions["beside"] > 10 and regions["beyond"] > 10
    # a = b is a ball
    ball = KeepOutCapsule(A, A, R)
    assert float(ball.value(A + np.array([0.3, 0.4, 0.0]))) == pytest.approx(R - 0.5, abs=1e-15)


def test_derivative_bounds_hold_over_their_ball() -> None:
    """||grad h|| <= G1 and the gradient's change over the ball <= G2 times the distance (a Lipschitz bound, which is
    what the rows use); G3 is infinite exactly when the ball reaches a plane through an end."""
    capsule = KeepOutCapsule(A, B, R)
    rng = np.random.default_rng(1)
    for _ in range(40):
        y = rng.uniform(-0.8, 1.8, size=3)
        radius = 0.2 * float(rng.uniform())
        g1, g2, g3 = capsule.derivative_bounds(y, radius)
        points = y + radius * rng.uniform(-1, 1, size=(40, 3)) / np.sqrt(3)
        grads = np.array([capsule.gradient(p) for p in points])
        assert np.all(np.linalg.norm(grads, axis=1) <= g1 + 1e-12)
        for i in range(0, 40, 2):
            change = np.linalg.norm(grads[i] - grads[i + 1])
            assert change <= g2 * np.linalg.norm(points[i] - points[i + 1]) + 1e-9
        along = float(np.dot(y - A, B - A) / np.linalg.norm(B - A))
        reaches_end_plane = abs(along) <= radius or abs(along - np.linalg.norm(B - A)) <= radius
        assert np.isinf(g3) == (reaches_end_plane or segment_distance(y) - radius <= 0.0)


def test_bad_capsules_are_refused_with_the_value() -> None:
    with pytest.raises(ConfigurationError, match="radius must be positive and finite, got -1"):
        KeepOutCapsule([0, 0], [1, 0], -1.0)
    with pytest.raises(ConfigurationError, match="must be finite vectors of one length"):
        KeepOutCapsule([0, 0], [1, 0, 0], 1.0)



PILLAR = KeepOutCapsule([-0.42, 0.42, -0.15], [-0.42, 0.42, 0.15], 0.12, name="pillar")


class Circle(Reference):
    """A circle of radius 0.6 in x-y at z = 0.1: it runs through the pillar."""

    dim = 3

    def __init__(self) -> None:
        self.planar = EllipticSpiral(radii=(0.6, 0.6), omega=1.0, growth=1.0, max_scale=1.0)

    def __call__(self, t: float) -> ReferenceSample:
        p = self.planar(t)
        return ReferenceSample(np.append(p.position, 0.1), np.append(p.velocity, 0.0), np.append(p.acceleration, 0.0))


@pytest.mark.parametrize("mode", ["icl", "oracle"])
def test_a_point_mass_kept_out_of_a_pillar_on_every_step(mode: str) -> None:
    barriers = BarrierSet([HalfPlane([0.0, 0.0, -1.0], 0.2, name="floor"), PILLAR], SitePosition("tip", "xyz"),
                          gamma=Linear(6.0), lift_gain=6.0)
    scenario = mujoco_scenario(
        "pillar_mass", ModelSpec(load_model(POINT_MASS_3D, is_xml=True), ["x", "y", "z"], initial_q=[0.0, 0.0, 0.0]), [barriers],
        ComputedTorque(Circle(), kp=16.0, kd=8.0), Box([0.4, 0.0, 0.0, 0.0], [1.5, 1.5, 1.5, 1.5]),
        mode=mode, estimator=EstimatorSettings(window=0.1, sample_period=0.01, gain=2.0),
    )
    builder = scenario.loop.row_builder
    assert builder.compiled and builder._fused is not None  # the capsule's rows go through the compiled dispatch
    reference = np.array([Circle()(t).position for t in np.arange(0.0, 4.0, 0.01)])
    assert max(float(PILLAR.value(p)) for p in reference) > 0.05  # the reference runs through the pillar
    run = scenario.run(4.0, keep_trace=True)
    summary, trace = run.summary, run.trace
    assert summary.status == "completed", summary.stop_reason
    assert summary.barrier_violation_steps == 0 and summary.infeasible_steps == 0
    pillar = list(builder.names).index("pillar")
    h = trace.h[: trace.steps, pillar]
    assert float(h.max()) <= 0.0 and float(h.max()) > -0.02  # kept out, and it came close: the row bound the motion
