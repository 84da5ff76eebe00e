"""The transported-set bound: sound for every theta in Theta, never looser than eq. 17 (iclsafe/estimator/transported.py derives it)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from iclsafe.estimator import TransportedSet, transported_bound
from iclsafe.filter import icl_bound
from iclsafe.parameters import Box


def _segments(rng: np.random.Generator, p: int, n_segments: int) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """Random piecewise-constant contractions A = V diag(e) V^T, each held for some steps."""
    out = []
    for _ in range(n_segments):
        V, _ = np.linalg.qr(rng.normal(size=(p, p)))
        decay = np.exp(-rng.uniform(0.0, 0.2, p) * rng.uniform(0.0, 1.0, p) ** 3)
        out.append((V, decay, int(rng.integers(1, 40))))
    return out


def _transport(theta_hat_0: np.ndarray, segments: list[tuple[np.ndarray, np.ndarray, int]]) -> tuple[TransportedSet, np.ndarray, float]:
    """The set the estimator would hold after these segments, the explicit product Phi, and prod ||A||."""
    p = theta_hat_0.size
    phi_s = np.eye(p)
    ts = TransportedSet.identity(theta_hat_0)
    product = np.eye(p)
    contraction = 1.0
    for V, decay, steps in segments:
        ts = TransportedSet(V, decay, steps, V.T @ phi_s, theta_hat_0, 0.0)
        A = (V * decay) @ V.T
        for _ in range(steps):
            product = A @ product
        contraction *= float(decay.max()) ** steps
        phi_s = ts.matrix()
    return ts, product, contraction


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), p=st.integers(1, 5), n_segments=st.integers(1, 6))
def test_transported_bound_is_sound_and_never_looser_than_eq17(seed: int, p: int, n_segments: int) -> None:
    rng = np.random.default_rng(seed)
    lower = rng.uniform(-3.0, 1.0, p)
    box = Box(lower, lower + rng.uniform(0.1, 4.0, p))
    theta = rng.uniform(box.lower, box.upper)
    theta_hat_0 = rng.uniform(box.lower, box.upper)
    ts, product, contraction = _transport(theta_hat_0, _segments(rng, p, n_segments))
    np.testing.assert_allclose(ts.matrix(), product, atol=1e-12)
    # the estimate an exact ICL run would have: theta - theta_hat_k = Phi_k (theta - theta_hat_0)
    theta_hat = theta - product @ (theta - theta_hat_0)
    theta_ub = box.diameter * contraction  # eq. 10 with vartheta_bar = diameter
    phi = rng.normal(size=(7, p)) * rng.uniform(0.1, 10.0)
    bound = transported_bound(phi, box, theta_hat, theta_ub, ts)
    paper = icl_bound(phi, box, theta_hat, theta_ub)
    assert np.all(phi @ theta <= bound + 1e-9 * (1 + np.abs(phi @ theta)))
    assert np.all(bound <= paper + 1e-12 * (1 + np.abs(paper)))
    # the transported part alone is never looser than ||phi|| theta_UB either (the proof in the docstring)
    excursion = ts.excursion(phi, box)
    assert np.all(excursion <= np.linalg.norm(phi, axis=1) * theta_ub * (1 + 1e-12) + 1e-12)
    # every member of Theta is inside: a random theta' in Theta gives a point of the set
    other = rng.uniform(box.lower, box.upper)
    assert np.all(phi @ (product @ (other - theta_hat_0)) <= excursion + 1e-9)


def test_the_transported_bound_is_much_tighter_along_learned_directions() -> None:
    """One direction learned (decay 1e-6), the other not: rows along it get the truth, eq. 17 stays at ||phi|| theta_UB."""
    box = Box([0.0, 0.0], [2.0, 2.0])
    theta, theta_hat_0 = np.array([1.2, 0.7]), box.center
    V = np.eye(2)
    ts = TransportedSet(V, np.array([1e-6, 1.0]), 1, np.eye(2), theta_hat_0, 0.0)
    Phi = ts.matrix()
    theta_hat = theta - Phi @ (theta - theta_hat_0)
    theta_ub = box.diameter  # the slow direction has not decayed at all
    phi = np.array([[1.0, 0.0]])
    bound = transported_bound(phi, box, theta_hat, theta_ub, ts)
    assert float(bound[0] - phi[0] @ theta) < 1e-5
    assert float(icl_bound(phi, box, theta_hat, theta_ub)[0] - phi[0] @ theta) > 0.5
    np.testing.assert_allclose(ts.deviation(box), [1e-6, 1.0], rtol=1e-9)


def test_the_decay_after_n_steps_is_the_c_librarys_power_on_both_paths() -> None:
    """``e^n`` (``decayed``) is what the compiled step and Python's both use: the C library's ``pow`` from three steps
    on, ``x * x`` for two (NumPy's own ``**`` may take a vectorised ``pow`` whose last bit differs, and then a chunked
    run parted from the same run step by step). Checked against ``math.pow`` entry by entry, compiled and as Python."""
    import math

    from iclsafe.estimator.transported import decayed

    rng = np.random.default_rng(3)
    decay = np.exp(-rng.uniform(0.0, 0.3, 64))
    for steps in (0, 1, 2, 3, 7, 50, 997):
        expected = np.array([1.0 if steps == 0 else d if steps == 1 else d * d if steps == 2 else math.pow(d, float(steps)) for d in decay])
        for kernel in (decayed, decayed.py_func):
            assert np.array_equal(kernel(decay, steps), expected), steps
    ts = TransportedSet(np.eye(64), decay, 9, np.eye(64), np.zeros(64), 0.0)
    assert np.array_equal(np.diag(ts.matrix()), [math.pow(d, 9.0) for d in decay])
