import numpy as np
import pytest

import underact as ua
from underact.plants import PAPER1_PERTURBATION
from underact.simulation.lanes import lane_support

# Every engine path this process runs: 1 (scalar) and each lane width; UNDERACT_LANES narrows
# it (1: the scalar path only; 4: the AVX2 path also on an AVX-512 CPU). A test of a claim
# that holds on one path takes one of these explicitly (``lanes=``), never the automatic
# choice, whose width depends on the CPU; such tests are marked ``engine_path`` and .ci/run
# runs them again under each path the CPU has.
ENGINE_PATHS = [pytest.param(w, id="scalar" if w == 1 else f"lanes{w}")
                for w in (1, *lane_support().widths)]


@pytest.fixture(scope="session")
def qube_entry():
    return ua.plant_entry("qube-servo-2")


@pytest.fixture(scope="session")
def qube():
    return ua.plant_params("qube-servo-2")


@pytest.fixture(scope="session")
def qube_true(qube):
    return qube.perturbed(**PAPER1_PERTURBATION)


@pytest.fixture(scope="session")
def tuned(qube, qube_entry):
    return ua.FiniteTimeController(ua.preset_design("tuned", qube_entry), qube)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def run1(*args, **kwargs):
    """One run of :func:`underact.simulate` as a SimulationResult."""
    table = ua.simulate(*args, **kwargs)
    assert len(table) == 1
    return table.run(0)


def pytest_xdist_auto_num_workers(config):
    """``-n auto``: one worker per core this process may use, at most 8 (each worker compiles
    the kernels its test files need and holds them: up to 1.5 GB resident, measured)."""
    import os

    return max(1, min(8, len(os.sched_getaffinity(0))))
