import numpy as np
import pytest

from lfa_sim.physics.parameters import Parameters


@pytest.fixture
def table1():
    return Parameters()


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
