import json
import pathlib
import signal
import threading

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


class CtrlC:
    """Ctrl-C pressed from inside a run, without racing the scheduler: ``press()`` (called by a
    driver on the run's worker thread) raises SIGINT and then waits until the main thread has
    handled it (Python runs signal handlers only there), so the run provably goes on until the
    interrupt is seen, on a quiet or a loaded machine alike. The handler raises KeyboardInterrupt,
    as Python's default one does."""

    def __init__(self):
        self.handled = threading.Event()

    def handler(self, signum, frame):
        self.handled.set()
        raise KeyboardInterrupt

    def press(self):
        signal.raise_signal(signal.SIGINT)
        # A guard against a hang (the handler never ran), not a verdict on scheduling.
        if not self.handled.wait(600.0):
            raise AssertionError("the main thread never handled the Ctrl-C")


@pytest.fixture
def ctrl_c():
    c = CtrlC()
    previous = signal.signal(signal.SIGINT, c.handler)
    yield c
    signal.signal(signal.SIGINT, previous)
