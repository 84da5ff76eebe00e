"""The 7-joint arm scenario on ``models/panda.xml`` as its maker ships it: position servos with force limits, collidable
geoms, implicitfast (the file's header lists the two changes: primitives for meshes, implicitfast for implicit).

Every mode runs 30 s (15000 steps), chunked (the loop accepts compiled chunks for it): no step with h > 0, none
infeasible, no contact or joint limit (a run that met one would have stopped), no certificate violated or restarted,
and on every step MuJoCo applied the servos' force unclipped (recomputed from the trace, ``gain ctrl + b0 + b1 q +
b2 v``, strictly inside each forcerange), so the rows and the ICL data held for the step MuJoCo took. And icl comes
as close to its barriers as the oracle (the issue's line: L_icl / L_oracle <= 1.25; measured 0.99999).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from iclsafe import mjcf
from iclsafe.scenarios import PANDA_MODEL, RunResult, panda

MODES = ("robust", "icl", "oracle")
DURATION = 30.0


@pytest.fixture(scope="module")
def runs() -> dict[str, RunResult]:
    out = {}
    for mode in MODES:
        scenario = panda(mode=mode)
        out[mode] = scenario.run(DURATION, keep_trace=True)
        assert scenario.loop.chunk_refusal == "", scenario.loop.chunk_refusal  # (the whole run in compiled chunks)
    return out


def test_the_model_is_the_makers_servos_and_contacts() -> None:
    model = mjcf.load_model(PANDA_MODEL)
    assert int(model.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    assert not model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT) and mjcf.possible_contacts(model)
    assert mjcf.has_servos(model) and model.actuator_forcelimited.all()
    np.testing.assert_array_equal(model.actuator_forcerange[:, 1], [87.0] * 4 + [12.0] * 3)
    np.testing.assert_array_equal(model.actuator_gainprm[:, 0], [4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0])


@pytest.mark.parametrize("mode", MODES)
def test_every_mode_keeps_every_barrier_feasibly_without_contact(runs: dict[str, RunResult], mode: str) -> None:
    s = runs[mode].summary
    assert s.status == "completed" and s.steps == round(DURATION / 0.002), s.stop_reason
    assert s.barrier_violation_steps == 0 and s.max_barrier < 0.0 and s.infeasible_steps == 0
    assert s.bound_violation_steps == 0 and s.certificate_resets == []


@pytest.mark.parametrize("mode", MODES)
def test_mujoco_never_clipped_a_servos_force(runs: dict[str, RunResult], mode: str) -> None:
    """On every step the applied target's force is strictly inside its forcerange (at a limit MuJoCo also drops the
    servo's implicit velocity gain: tests/test_servos.py)."""
    model = mjcf.load_model(PANDA_MODEL)
    trace = runs[mode].trace
    n = trace.steps
    q, v, u = trace.q[:n], trace.v[:n], trace.u[:n]
    assert (model.actuator_trnid[:, 0] == np.arange(7)).all() and (model.actuator_gear[:, 0] == 1.0).all()  # (joint i, gear 1)
    gain, bias = model.actuator_gainprm[:, 0], model.actuator_biasprm[:, :3]
    force = gain * u + bias[:, 0] + bias[:, 1] * q + bias[:, 2] * v
    lower, upper = model.actuator_forcerange[:, 0], model.actuator_forcerange[:, 1]
    room = np.minimum(force - lower, upper - force)
    print(f"{mode}: least room to a force limit {room.min():.3e} N m, on {int((room < 1.0).any(axis=1).sum())} steps below 1 N m")
    assert room.min() > 0.0
    assert (room < 1.0).any()  # (the limits are met: the check is not vacuous)


def test_icl_approaches_the_oracle(runs: dict[str, RunResult]) -> None:
    L = {mode: runs[mode].summary.late_peak() for mode in MODES}
    assert L["robust"] / L["icl"] >= 2.0, L
    assert L["icl"] / L["oracle"] <= 1.25, L
    assert runs["icl"].summary.theta_error_final <= 1e-6 * runs["icl"].summary.theta_error_initial
