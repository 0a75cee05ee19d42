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
    """The default: the mixed method at the default resolution, with its error estimate."""
    from workbench import optimize
    return optimize(hybrid, nedc)


PAPER = dict(method="exact", soc_levels=1000, error_estimate=False)  # the paper's method at the paper's grid


@pytest.fixture(scope="session")
def nedc_paper(hybrid, nedc):
    """The paper's exact-level method at the paper's grid (1000 levels over SoC 0.55-0.65, 0.5 s)."""
    from workbench import optimize
    return optimize(hybrid, nedc, **PAPER)


def every_method(**resolution):
    """The registry's methods (workbench.solvers.registry: the built-in ones and any registered
    through the ``workbench.solvers`` entry points) as pytest parameters ``(method, settings)``:
    ``resolution`` gives the settings a test uses for a method to keep it fast (a dict per name);
    every other method runs at its defaults. No test lists the methods itself."""
    from workbench.solvers.registry import methods

    return [pytest.param(m, dict(resolution.get(m, {})), id=m) for m in methods()]


def method_names():
    """The registry's method names, for tests that take no settings per method."""
    from workbench.solvers.registry import methods

    return methods()


def constant_cycle(speeds_mps, step_s=0.5, grade=0.0, name="test"):
    t = step_s * np.arange(len(speeds_mps))
    return DriveCycle(t, np.asarray(speeds_mps, float), np.full(len(t), grade), name=name)
