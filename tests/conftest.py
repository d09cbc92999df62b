import numpy as np
import pytest

from adaptarm.models import two_link_imi

CH4_GAINS = dict(kr=[0.55, 0.6], mu=1.5, kn=0.5, gamma_phi=0.55, rho=0.35)
CH4_BOUNDS = dict(delta_min=-0.77, delta_max=-0.5)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20231213)


@pytest.fixture
def arm():
    return two_link_imi()

