"""The core's guided calibration (``vssea_core::control::calibrate``) from Python, in process: ``Device.calibrate()``
on the simulated actuator (``"sim"``) and on Python drivers, in virtual time (free run).

What is proved: the procedure finds the zero offsets of encoders that count from an arbitrary
power-up position (gear and link exactly, motor 2 within the stop's compliance), homes the
rollers against either end stop (backing off when it starts at one), prints its four steps,
hands the complete calibration to the following runs; and every failure the core defines that
can be provoked from Python raises :class:`vssea.CalibrationError` with the core's name and its
plain-words reason (no motion, reversed encoder, missing stop, moving link, device never
enabled, watchdog latched, device fault, timeout, driver exception, a dead device's missing
readings), and bad settings name the field."""

import math

import numpy as np
import pytest

import vssea
from vssea import device as D

SPRING = "sdm"
OFFSET = (123_456, -98_765, 4_242_424)
BITS = dict(vssea.protocol.DEVICE_STATUS_BITS)


@pytest.fixture(scope="module")
def sim():
    return vssea.Simulator(spring=SPRING)


def _dev(backend="sim", **kw):
    kw.setdefault("spring", SPRING)
    kw.setdefault("clock", "stepped")
    return D.Device(backend, **kw)


def _world(sim, **kw):
    return D.world_spec(sim, spec=sim.spec("off", 0.0, motor2_mode="off", **kw))


def test_homes_the_simulated_actuator_and_finds_the_power_up_offsets(sim):
    dev = _dev()
    lines = []
    cal, rep = dev.calibrate(encoder_offset=OFFSET, out=lines.append)[:2]
    assert set(cal) == {"rad_per_count", "gear_ratio", "zero_counts", "current_scale"}
    # At rest at 0 rad: the gear and link zeros are the offsets, count for count.
    assert cal["zero_counts"][:2] == list(OFFSET[:2]) == rep["zero_counts"][:2]
    # Motor 2: x_r = eta (c - zero) rad_per_count reads the stop's position; the stop is stiff
    # (1e8 N/m), so the zero is the offset within a count or two.
    assert abs(cal["zero_counts"][2] - OFFSET[2]) <= 2, cal
    cfg = dev.config
    assert rep["stop"] == "max" and rep["stop_position"] == cfg["rollers.max"]
    # The default world starts at the soft end stop: the procedure backs off, then seeks again.
    assert rep["backed_off"] and 0 < rep["travel"] < 5e-3
    assert rep["ticks"] > 0 and math.isclose(rep["duration"], rep["ticks"] * 1e-3)
    assert [ln.split(":")[0] for ln in lines if ln.startswith("step")] == [f"step {i}/4" for i in range(1, 5)]
    assert "backed off" in lines[3] and "failed" not in "".join(lines)
    assert dev.calibration == cal, "the following runs use it"


def test_homes_toward_the_stiff_end_across_the_whole_travel(sim):
    cfg = sim.config
    mid = 0.5 * (cfg["rollers.min"] + cfg["rollers.max"])
    dev = _dev(homing={"toward": "min", "current": 1.0})
    cal, rep = dev.calibrate(world=_world(sim, initial={"roller": mid}), encoder_offset=OFFSET, out=None)[:2]
    assert rep["stop"] == "min" and not rep["backed_off"]
    # From mid travel to the stiff end stop.
    assert abs(rep["travel"] - (mid - cfg["rollers.min"])) < 1e-3, rep
    eta = cfg.eta
    x_at_stop = eta * (rep["stop_counts"] - cal["zero_counts"][2]) * cal["rad_per_count"][2]
    assert abs(x_at_stop - cfg["rollers.min"]) <= eta * cal["rad_per_count"][2], (x_at_stop, cfg["rollers.min"])


def test_homes_through_a_python_driver(sim):
    drv = D.simulated_driver(sim)
    cal, rep = _dev(drv).calibrate(out=None)[:2]
    assert cal["zero_counts"][:2] == [0, 0] and abs(cal["zero_counts"][2]) <= 2 and rep["backed_off"]
    # One write per tick but the last (whose reading finished it), then the safe stop's.
    assert drv.ticks == rep["ticks"]


class Driver:
    """The simulated actuator behind a driver with one thing wrong."""

    def __init__(self, sim, status=None, dead_motor2=False, link_speed=0.0, fail_at=None, world=None):
        self.inner = D.simulated_driver(sim, spec=world)
        self.status, self.dead, self.link_speed, self.fail_at = status, dead_motor2, link_speed, fail_at
        self.k = 0
        self.writes = []

    def read(self, counts, currents):
        self.k += 1
        if self.fail_at is not None and self.k > self.fail_at:
            raise OSError("encoder bus timeout")
        self.inner.read(counts, currents)
        counts[1] += round(self.link_speed * self.k)  # the link turning, counts per tick
        return self.status

    def write(self, currents, enable):
        self.writes.append((currents.copy(), bool(enable)))
        if self.dead:
            currents = np.zeros(2)
        self.inner.write(currents, enable)


def _fails(dev, name, *phrases, **kw):
    with pytest.raises(vssea.CalibrationError) as e:
        dev.calibrate(out=None, **kw)
    assert e.value.name == name, (e.value.name, str(e.value))
    for p in phrases:
        assert p in str(e.value), str(e.value)
    return e.value


def test_each_failure_says_why(sim):
    _fails(
        _dev(Driver(sim, dead_motor2=True)),
        "no_motion",
        "motor-2 encoder did not move in either direction",
        "is the driver enabled?",
    )
    rpc = vssea._core.default_calibration(sim.config)["rad_per_count"]
    rpc[2] = -rpc[2]
    _fails(_dev(Driver(sim), calibration={"rad_per_count": rpc}), "wrong_direction", "reversed", "calibration.rad_per_count[2]")
    no_stop = _world(sim, initial={"roller": 0.05}, plant={"roller_stop_stiffness": 0.0, "roller_stop_damping": 0.0})
    _fails(_dev(), "travel_too_long", "without reaching the end stop", "is the stop missing", world=no_stop)
    _fails(_dev(Driver(sim, link_speed=5.0)), "not_at_rest", "the link is moving", "no load on it")
    _fails(_dev(Driver(sim, status=0)), "not_enabled", "does not report its drivers enabled")
    _fails(_dev(Driver(sim, status=BITS["enabled"] | BITS["watchdog_tripped"])), "watchdog_tripped", "send a watchdog reset")
    _fails(_dev(Driver(sim, status=BITS["enabled"] | BITS["estop"])), "device_fault", "e-stop fault")
    _fails(_dev(homing={"timeout": 0.2}), "timeout", "did not finish within 0.2 s", "while driving the rollers")
    e = _fails(_dev(Driver(sim, fail_at=50)), "backend", "calibration aborted")
    assert isinstance(e.__cause__, OSError) and "encoder bus timeout" in str(e.__cause__)


def test_a_dead_device_is_no_readings():
    """The device dies mid-calibration (after 1500 periods; homing takes ~2300): the host waits
    0.5 s for it, then its readings are stale -> link lost, at an exact tick (UDP, the in-process
    emulator, both on the stepped clock)."""
    sim = vssea.Simulator(spring=SPRING)
    with D.Emulator(simulator=sim, seconds=1.5, clock="stepped") as emu:
        dev = D.connect(emu.address, spring=SPRING, clock="stepped", peer_timeout=0.5, homing={"toward": "min", "current": 0.2})
        _fails(dev, "no_readings", "at tick 1504", "no fresh reading for 5 consecutive ticks", "are the encoders powered")


def test_bad_settings_name_the_field():
    with pytest.raises(vssea.ScenarioError, match=r"homing.current = 50 is outside"):
        _dev().calibrate(homing={"current": 50.0}, out=None)
    with pytest.raises(vssea.ScenarioError, match="homing.speed: unknown field"):
        _dev().calibrate(homing={"speed": 1.0}, out=None)
    with pytest.raises(vssea.ScenarioError, match='homing.toward: "up" is not accepted: unknown variant'):
        _dev().calibrate(homing={"toward": "up"}, out=None)
    with pytest.raises(vssea.ScenarioError, match="only for the 'sim' backend"):
        _dev(Driver(vssea.Simulator(spring=SPRING))).calibrate(encoder_offset=OFFSET, out=None)
    assert D.default_homing()["current"] == 0.5


def test_the_homing_settings_are_the_core_s_merge():
    """What calibrate() prints and what the core runs are one merge: the core's, over its defaults."""
    base = D.default_homing()
    h = vssea._core.homing_settings({"toward": "min", "current": 0.2})
    assert h == {**base, "toward": "min", "current": 0.2}
    assert vssea._core.homing_settings(None) == base
    with pytest.raises(vssea.ScenarioError, match=r"homing.current = 50 is outside"):
        vssea._core.homing_settings({"current": 50.0})
    with pytest.raises(vssea.ScenarioError, match="homing.speed: unknown field"):
        vssea._core.homing_settings({"speed": 1.0})


class CtrlC(Driver):
    """Presses Ctrl-C at tick 300 (homing is under way) through ``ctrl_c`` (the conftest fixture:
    the read returns only once the main thread has handled it): the stop is provably
    mid-procedure."""

    def __init__(self, sim, ctrl_c):
        super().__init__(sim)
        self.ctrl_c = ctrl_c

    def read(self, counts, currents):
        if self.k == 300:
            self.ctrl_c.press()
        return super().read(counts, currents)


def test_ctrl_c_stops_the_calibration_safely(ctrl_c):
    drv = CtrlC(vssea.Simulator(spring=SPRING), ctrl_c)
    dev = _dev(drv, homing={"toward": "min", "current": 0.2})  # seconds of travel
    with pytest.raises(KeyboardInterrupt):
        dev.calibrate(out=None)
    currents, enable = drv.writes[-1]
    assert not enable and np.all(currents == 0.0), "the safe stop's zero-current, disabled write came last"
    assert any(c[1] != 0 for c, _ in drv.writes), "it was homing when interrupted"
    assert dev.calibration == {}, "nothing changed"
