import numpy as np
import pytest

import underact as ua
from underact.plants import PAPER1_PERTURBATION


@pytest.fixture(scope="session")
def qube():
    return ua.plant_params("qube-servo-2")


@pytest.fixture(scope="session")
def qube_true(qube):
    return qube.perturbed(**PAPER1_PERTURBATION)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
