import numpy as np
import pytest

from workbench import DriveCycle, Vehicle


@pytest.fixture(scope="session")
def hybrid():
    return Vehicle.load("hybrid_wagon_cng")


@pytest.fixture(scope="session")
def conventional():
    return Vehicle.load("conventional_wagon_gasoline")


@pytest.fixture(scope="session")
def nedc():
    return DriveCycle.load("NEDC")


@pytest.fixture(scope="session")
def nedc_result(hybrid, nedc):
    from workbench import optimize
    return optimize(hybrid, nedc)


def constant_cycle(speeds_mps, step_s=0.5, grade=0.0, name="test"):
    t = step_s * np.arange(len(speeds_mps))
    return DriveCycle(t, np.asarray(speeds_mps, float), np.full(len(t), grade), name=name)
