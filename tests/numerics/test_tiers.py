"""The tiers as one table (numerics.kernels.TIERS): the sizes and the columns every consumer
reads are those the compiled right-hand sides fill."""

import numpy as np
import pytest

from lfa_sim.numerics import kernels
from lfa_sim.physics import rate_state
from lfa_sim.physics.parameters import Parameters, kernel_vector

STATE = {"x1": -1e-5, "x2": 1e-7, "z": 1e-7, "zd": 0.0, "theta1": 1.0, "theta2": 10.0}


@pytest.mark.parametrize("tier", kernels.TIERS, ids=lambda t: f"{t.name}{'-rs' if t.rate_state else ''}")
def test_each_tier_fills_its_state_and_the_two_quadratures(tier):
    if tier.rate_state:
        p = kernel_vector(Parameters(law="aging"), 5e-3, 1e-6, rate_state.CODES["aging"])
    else:
        p = kernel_vector(Parameters(law="arctan"), 7.2e-3, 28e-6, 1)
    n = tier.size + 2  # the state and the work and dissipation quadratures
    y = np.array([STATE[c] for c in tier.columns] + [0.0, 0.0])
    out = np.full(n + 1, np.nan)  # one slot more than the tier has: it must stay untouched
    kernels.rhs(tier.code, kernels.MODE_AUTO, 0.0, y, p, out[:n])
    assert np.all(np.isfinite(out[:n])) and np.isnan(out[n])
    assert kernels.SIZE[tier.code] == tier.size
    assert kernels.column(tier.code, tier.columns[-1]) == tier.size - 1


def test_the_dicts_of_names_come_from_the_table():
    assert kernels.TIER_CODES == {"full": 0, "reduced": 1, "quasistatic": 2, "sprung": 3}
    assert set(kernels.RATE_STATE_TIERS.values()) == {t.code for t in kernels.TIERS if t.rate_state}
    with pytest.raises(KeyError, match="has no column 'z'"):
        kernels.column(kernels.RS_SPRUNG, "z")
