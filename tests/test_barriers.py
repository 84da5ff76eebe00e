"""Barrier candidates: gradients and Hessians against finite differences; class-K functions."""

from __future__ import annotations

import numpy as np
import pytest

from iclsafe import ConfigurationError
from iclsafe.barriers import Cubic, FunctionBarrier, HalfPlane, KeepOutDisk, Linear, Parabola


def _ellipse_value(y):  # type: ignore[no-untyped-def]
    y = np.asarray(y)
    return (y[..., 0] / 0.8) ** 2 + (y[..., 1] / 0.5) ** 2 + 0.3 * np.sin(y[..., 0]) * y[..., 1] - 1.0


def _ellipse_gradient(y):  # type: ignore[no-untyped-def]
    return np.array([2 * y[0] / 0.64 + 0.3 * np.cos(y[0]) * y[1], 2 * y[1] / 0.25 + 0.3 * np.sin(y[0])])


def _ellipse_hessian(y):  # type: ignore[no-untyped-def]
    return np.array([[2 / 0.64 - 0.3 * np.sin(y[0]) * y[1], 0.3 * np.cos(y[0])], [0.3 * np.cos(y[0]), 2 / 0.25]])


BARRIERS = {
    "half_plane": HalfPlane([1.0, 2.0], 0.3),
    "half_plane_3d": HalfPlane([0.0, 0.0, -1.0], 0.1),
    "parabola": Parabola(5.0),
    "disk": KeepOutDisk([0.2, -0.1], 0.4),
    "ball_3d": KeepOutDisk([0.2, -0.1, 0.5], 0.4),
    "function": FunctionBarrier(_ellipse_value, _ellipse_gradient, dim=2, hessian=_ellipse_hessian),
    "function_fd_hessian": FunctionBarrier(_ellipse_value, _ellipse_gradient, dim=2),
}


@pytest.mark.parametrize("name", list(BARRIERS))
def test_gradient_and_hessian_match_finite_differences(name: str) -> None:
    barrier = BARRIERS[name]
    rng = np.random.default_rng(7)
    eps = 1e-6
    for _ in range(20):
        y = rng.uniform(-2, 2, barrier.dim)
        g, H = barrier.gradient(y), barrier.hessian(y)
        I = np.eye(barrier.dim)
        g_fd = np.array([(barrier.value(y + eps * e) - barrier.value(y - eps * e)) / (2 * eps) for e in I])
        H_fd = np.array([(barrier.gradient(y + eps * e) - barrier.gradient(y - eps * e)) / (2 * eps) for e in I]).T
        np.testing.assert_allclose(g, g_fd, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(H, H_fd, rtol=1e-5, atol=1e-5)
        value, g2, H2 = barrier.evaluate(y)
        assert value == pytest.approx(float(barrier.value(y)), abs=1e-14)
        np.testing.assert_allclose(g2, g, atol=1e-14)
        np.testing.assert_allclose(H2, H, atol=1e-6)


def test_value_broadcasts_over_points() -> None:
    pts = np.random.default_rng(0).uniform(-1, 1, (5, 7, 2))
    for name in ("half_plane", "parabola", "disk", "function"):
        b = BARRIERS[name]
        values = b.value(pts)
        assert values.shape == (5, 7)
        assert values[2, 3] == pytest.approx(float(b.value(pts[2, 3])))


def test_paper_half_plane_coefficients_keep_the_zero_set() -> None:
    """eq. 26 row 1, x1 + x2 - c <= 0, as a unit-normal half-plane: same sign everywhere, distance scaling."""
    c = 5.0
    b = HalfPlane.from_coefficients([1.0, 1.0], -c)
    for y in np.random.default_rng(1).uniform(-10, 10, (50, 2)):
        raw = y[0] + y[1] - c
        assert float(b.value(y)) == pytest.approx(raw / np.sqrt(2.0))


def test_keep_out_disk_is_signed_distance() -> None:
    disk = KeepOutDisk([1.0, 1.0], 0.5)
    assert float(disk.value(np.array([1.0, 1.0]))) == pytest.approx(0.5)
    assert float(disk.value(np.array([2.5, 1.0]))) == pytest.approx(-1.0)


def test_class_k_functions() -> None:
    s = np.linspace(-2, 2, 41)
    for gamma in (Linear(3.0), Cubic(0.5)):
        values = gamma(s)
        assert gamma(np.array([0.0]))[0] == 0.0
        assert np.all(np.diff(values) >= 0) and np.all(np.diff(values)[np.abs(s[1:]) > 0.2] > 0)
        assert np.all(values[s > 0] > 0) and np.all(values[s < 0] < 0)
    assert Cubic(0.5)(np.array([2.0]))[0] == pytest.approx(4.0)
    with pytest.raises(ConfigurationError, match="Linear gain must be positive"):
        Linear(0.0)
    with pytest.raises(ConfigurationError, match="Cubic gain must be positive"):
        Cubic(-1.0)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: HalfPlane([0.0, 0.0], 1.0), "non-zero"),
        (lambda: Parabola(0.0), "positive"),
        (lambda: KeepOutDisk([0.0, 0.0], -1.0), "radius must be positive"),
        (lambda: FunctionBarrier(1.0, _ellipse_gradient, dim=2), "must be callables"),  # type: ignore[arg-type]
    ],
)
def test_bad_barrier_parameters(make, message: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigurationError, match=message):
        make()


def test_planar_barriers_draw_themselves_as_segments_and_circles() -> None:
    """surfaces(): a wall's segment lies on h = 0 inside the box, a disk gives its circle, others draw none;
    the recorder extrudes exactly those (a box per wall, a cylinder per disk)."""
    import rerun as rr

    from iclsafe.barriers import BarrierSet, HalfPlane, KeepOutDisk, Linear, Parabola, SitePosition
    from iclsafe.barriers.surface import Circle, Segment
    from iclsafe.recording import Drawing, barrier_surfaces

    lower, upper = np.array([-2.0, -2.0]), np.array([2.0, 2.0])
    wall = HalfPlane.from_coefficients([1.0, 1.0], -1.0, name="wall")
    (segment,) = wall.surfaces(lower, upper)
    assert isinstance(segment, Segment)
    for end in (segment.start, segment.end):
        assert abs(float(wall.value(end))) < 1e-9 and np.all(end >= lower - 1e-12) and np.all(end <= upper + 1e-12)
    assert np.linalg.norm(segment.end - segment.start) > 1.0
    disk = KeepOutDisk([0.5, -0.25], 0.3, name="disk")
    (circle,) = disk.surfaces(lower, upper)
    assert isinstance(circle, Circle) and np.array_equal(circle.center, [0.5, -0.25]) and circle.radius == 0.3
    assert Parabola(1.0, name="p").surfaces(lower, upper) == []
    bset = BarrierSet([wall, disk, Parabola(1.0, name="p")], SitePosition("s", "xy"), gamma=Linear(1.0), lift_gain=1.0)
    drawn = barrier_surfaces(bset, Drawing(lower=lower, upper=upper), depth=0.1)
    assert set(drawn) == {"wall", "disk"}
    assert isinstance(drawn["wall"], rr.Boxes3D) and isinstance(drawn["disk"], rr.Cylinders3D)


def test_a_linear_function_barrier_has_the_half_planes_exact_derivative_bounds() -> None:
    """``linear=True`` without ``derivative_bounds``: the gradient is constant, so (|grad|, 0, 0), as the built-in half-plane."""
    a = np.array([3.0, -4.0])
    plane = HalfPlane.from_coefficients(a, -1.0)  # (a^T y - 1) / |a|
    function = FunctionBarrier(lambda y: float(a @ y - 1.0) / 5.0, lambda y: a / 5.0, dim=2, linear=True)
    rng = np.random.default_rng(0)
    for _ in range(5):
        y, radius = rng.normal(size=2), float(rng.uniform(0.0, 3.0))
        assert function.derivative_bounds(y, radius) == pytest.approx(plane.derivative_bounds(y, radius), abs=1e-12)
        assert function.value(y) == pytest.approx(plane.value(y), abs=1e-12)
        assert function.derivative_bounds(y, radius) == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)
    assert function.certified


def test_the_row_kernels_dispatch_on_every_registered_compiled_barrier() -> None:
    """The generated dispatch (iclsafe.barriers.dispatch) knows every registered kind and calls that barrier's own
    kernels: value, gradient and derivative bounds equal the barrier's methods at random points."""
    from iclsafe.barriers import CompiledBarrier, HalfPlane, KeepOutDisk, Parabola
    from iclsafe.barriers import dispatch

    package = sorted(kind for kind, cls in CompiledBarrier.registry.items() if cls.__module__.startswith("iclsafe."))
    assert dispatch.KINDS == tuple(package) and len(package) >= 3
    barriers = [HalfPlane([1.0, -2.0, 0.5], 0.3), Parabola(0.7), KeepOutDisk([0.1, 0.2, 0.3], 0.4)]
    assert {b.kind for b in barriers} <= set(dispatch.KINDS)
    rng = np.random.default_rng(3)
    for b in barriers:
        for _ in range(5):
            y = rng.normal(size=b.dim)
            g = np.zeros(b.dim)
            dispatch.barrier_gradient(b.kind, b.params, y, b.dim, g)
            assert dispatch.barrier_value(b.kind, b.params, y, b.dim) == float(b.value(y))
            np.testing.assert_array_equal(g, b.gradient(y))
            assert tuple(dispatch.derivative_bounds(b.kind, b.params, y, b.dim, 0.05)) == b.derivative_bounds(y, 0.05)


def test_a_compiled_barrier_with_a_kind_in_use_is_refused_with_the_kinds_in_use() -> None:
    from iclsafe.barriers import CompiledBarrier, KeepOutDisk
    from iclsafe.barriers.disk import disk_bounds, disk_gradient, disk_hessian, disk_value

    before = dict(CompiledBarrier.registry)
    with pytest.raises(ConfigurationError, match=rf"kind {KeepOutDisk.kind} is KeepOutDisk's; the kinds in use are \[0, 1, 2"):
        class Clash(CompiledBarrier):  # noqa: F841 - defining it is the test
            kind = KeepOutDisk.kind
            value_kernel = staticmethod(disk_value)
            gradient_kernel = staticmethod(disk_gradient)
            hessian_kernel = staticmethod(disk_hessian)
            bounds_kernel = staticmethod(disk_bounds)
    with pytest.raises(ConfigurationError, match="sets kind 99 but has no value_kernel, gradient_kernel, hessian_kernel, bounds_kernel"):
        class Incomplete(CompiledBarrier):  # noqa: F841
            kind = 99
    assert CompiledBarrier.registry == before


def test_a_compiled_barrier_of_the_users_own_runs_through_its_methods_with_the_same_rows() -> None:
    """A CompiledBarrier defined outside the package is registered but not in the package's dispatch (its cached
    kernels must not depend on what a program defines): the rows call its Python methods (a per-row callback), and
    they equal the rows of the built-in barrier with the same kernels and parameters."""
    from iclsafe.barriers import BarrierSet, CompiledBarrier, SitePosition
    from iclsafe.barriers import dispatch
    from iclsafe.barriers.disk import disk_bounds, disk_gradient, disk_hessian, disk_value
    from iclsafe.scenarios import point_mass

    class MyDisk(CompiledBarrier):
        kind = 77
        value_kernel = staticmethod(disk_value)
        gradient_kernel = staticmethod(disk_gradient)
        hessian_kernel = staticmethod(disk_hessian)
        bounds_kernel = staticmethod(disk_bounds)

        def __init__(self, center: list[float], radius: float) -> None:
            self.name, self.dim, self.params = "mine", 2, np.array([*center, radius])

    try:
        assert 77 not in dispatch.KINDS
        scenario = point_mass(mode="icl")
        dyn = scenario.loop.dynamics
        rows = {}
        for barrier in (MyDisk([0.3, -0.2], 0.15), KeepOutDisk([0.3, -0.2], 0.15, name="mine")):
            builder = dyn.bind([BarrierSet([barrier], SitePosition("center", "xy"))])
            assert builder._fused is not None
            assert [b for _, b in builder._plans[0].table.callbacks] == ([barrier] if isinstance(barrier, MyDisk) else [])
            step = builder.prepare(scenario.loop.safety_filter.context(np.array([1.0, 0.5, 0.5]), 0.3))
            rows[type(barrier).__name__] = step.at(np.array([0.4, -0.3]))
        mine, built_in = rows["MyDisk"], rows["KeepOutDisk"]
        for field in ("a", "phi", "c", "h", "psi_next", "remainder"):
            np.testing.assert_array_equal(getattr(mine, field), getattr(built_in, field))
    finally:
        CompiledBarrier.registry.pop(77, None)


def test_a_site_on_slides_keeps_its_jacobian_and_it_is_mujocos_at_every_configuration() -> None:
    """A point carried by slide joints only is affine in q: SitePosition computes its Jacobian once per model and
    returns that (Jdot = 0). It must be mj_jacSite's, bit for bit, at any configuration, and a model with
    different axes must get its own."""
    import mujoco

    from iclsafe.barriers import SitePosition

    def slides(axis_y: str) -> mujoco.MjModel:
        return mujoco.MjModel.from_xml_string(f"""<mujoco><worldbody><body><joint name="x" type="slide" axis="1 0 0"/><geom size="0.1" mass="1"/>
          <body><joint name="y" type="slide" axis="{axis_y}"/><geom size="0.1" mass="1"/><site name="p" pos="0.2 0.1 0"/>
          </body></body></worldbody></mujoco>""")

    coordinates = SitePosition("p", "xy")
    rng = np.random.default_rng(3)
    for axis_y in ("0 1 0", "0.6 0.8 0"):
        model = slides(axis_y)
        coordinates.bind(model)
        assert coordinates.affine
        data = mujoco.MjData(model)
        for _ in range(20):
            data.qpos[:] = rng.uniform(-5.0, 5.0, size=model.nq)
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            y, J, Jdot = coordinates.evaluate(model, data)
            jac = np.zeros((3, model.nv))
            mujoco.mj_jacSite(model, data, jac, None, 0)
            assert np.array_equal(J, jac[:2]) and np.array_equal(y, data.site_xpos[0, :2]) and not Jdot.any()
