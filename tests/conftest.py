import json
import pathlib

import pytest
from hypothesis import HealthCheck, settings

import vssea

# Hypothesis' timing checks (the per-example deadline, "input generation is slow") measure how
# busy the machine is, not the code: off for every test, so a loaded machine cannot fail one.
settings.register_profile("vssea", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("vssea")

ROOT = pathlib.Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def reference():
    """The independent 30-digit elastica reference (tests/reference/make_elastica_reference.py)."""
    return json.loads((ROOT / "tests" / "reference" / "elastica_reference.json").read_text())


@pytest.fixture(scope="session")
def config():
    return vssea.ActuatorConfig.paper_prototype()


@pytest.fixture(scope="session")
def vsam(config):
    return vssea.Vsam(config)


@pytest.fixture(scope="session")
def torque_map(config):
    return vssea.TorqueMap.build(config)
