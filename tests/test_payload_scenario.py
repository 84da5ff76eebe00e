"""The payload scenario (iclsafe/scenarios/payload.py) on the 7-joint arm: with known parameters (oracle) the rows of
the rigid-body form keep every barrier, and a payload changed mid-run is written into the plant whole."""

from __future__ import annotations

import numpy as np
import pytest

from iclsafe import ConfigurationError
from iclsafe.scenarios import PayloadConfig, payload, payload_parameters
from iclsafe.simulation import TruthChange


def test_oracle_keeps_every_barrier_with_a_payload_that_changes() -> None:
    config = PayloadConfig()
    scenario = payload(mode="oracle", config=config)
    names = scenario.loop.dynamics.theta_names
    before = scenario.theta_true
    heavier = before.copy()
    heavier[:10] += payload_parameters(2.5, (0.0, 0.03, 0.15), (0.001, 0.001, 0.0005)) - payload_parameters(config.mass, config.com, config.moments)
    changes = [TruthChange(0.5, name, float(value)) for name, value in zip(names, heavier) if value != 0.0]
    result = scenario.run(1.0, changes=changes)
    summary = result.summary
    assert summary.steps == 500
    assert summary.barrier_violation_steps == 0 and summary.infeasible_steps == 0 and summary.bound_violation_steps == 0
    assert summary.max_barrier < 0.0
    np.testing.assert_allclose(summary.theta_true_final, heavier, rtol=1e-12, atol=1e-15)
    assert summary.theta_true_final[0] - before[0] == pytest.approx(1.0)


def test_a_payload_outside_its_ranges_is_refused() -> None:
    with pytest.raises(ConfigurationError, match=r"payload mass 4.0 kg is outside payload_mass_range \(0.0, 3.0\)"):
        payload(config=PayloadConfig(mass=4.0))
    with pytest.raises(ConfigurationError, match="payload centre of mass .* is outside the box"):
        payload(config=PayloadConfig(com=(0.2, 0.0, 0.1)))
