"""The run manager from Python, in process: the same experiment description as the Simulator,
the simulated and Python-driver backends, telemetry, and every way a run can end (completed,
safety fault, driver exception, callback exception, Ctrl-C), each with a safe stop and the log
kept.

Every run here is on the stepped clock (virtual time): compared with the simulation bit for bit,
and exact under any load. Where a test needs the other thread to act while the run goes on (a
telemetry block, Ctrl-C), a gated driver waits at a tick until it has, instead of racing a
timer. The wall-clock runs are in the opt-in tier (``-m wallclock``)."""

import threading

import numpy as np
import pytest

import vssea
from vssea import device as D

SPRING = "sdm"  # no map to build: these tests are about the loop, not the spring
SHARED = ("meas_q_g", "meas_q_l", "meas_q_m2", "est_w_l", "ref", "error", "tau_m", "tau_m2", "i_m1_cmd", "i_m2_cmd")


@pytest.fixture(scope="module")
def sim():
    return vssea.Simulator(spring=SPRING)


def _same(run, simres, rows=None):
    n = run.rows if rows is None else rows
    for ch in SHARED:
        np.testing.assert_array_equal(run[ch][:n], simres[ch][:n], err_msg=ch)


@pytest.mark.parametrize("name", ["fig12_soft", "fig13_fast", "fig14_stiff"])
def test_sim_backend_free_run_is_the_simulation(sim, name):
    dev = D.Device("sim", spring=SPRING, clock="stepped")
    r = dev.experiment(name)
    s = sim.experiment(name)
    assert r.completed and r.rows == s.ticks == r.summary["executed"]
    _same(r, s)
    assert r.faults == tuple(f for f in r.faults if f.kind == "control")


@pytest.mark.parametrize("spring", ["sdm", "map"])
def test_every_paper_experiment_runs_on_the_sim_backend_with_the_default_limits(spring):
    """The runner's default safety limits (``vssea_core::realtime::safety::SafetyLimits::from_config``) must
    not stop the paper's own experiments where the simulation runs them: the simulated motor 1
    reaches 10.3x its nominal speed and the link 18 rad/s in fig11_*_fast (the plant model has no
    voltage limit), which the defaults cover (16x nominal)."""
    sim = vssea.Simulator(spring=spring)
    dev = D.Device("sim", sim.config, sim.map if spring == "map" else None, spring, clock="stepped")
    for name in vssea.EXPERIMENTS:
        r = dev.experiment(name)
        assert r.completed, (name, r.summary["stop_reason"])
        assert r.rows == sim.experiment(name).ticks, name
        assert [f for f in r.faults if f.kind == "safety"] == [], name


def test_python_driver_free_run_is_the_simulation(sim):
    drv = D.simulated_driver(sim, experiment="fig12_soft_tracking")
    assert isinstance(drv, D.Driver)
    r = D.Device(drv, spring=SPRING, clock="stepped").experiment("fig12_soft_tracking")
    s = sim.experiment("fig12_soft_tracking")
    assert r.completed and r.backend == "driver:SimulatedActuator"
    _same(r, s)
    # read -> update -> write once per tick, then the safe stop's zero-current write.
    assert drv.ticks == r.rows + 1


def test_experiment_scripts_run_unchanged():
    """The same script against a Simulator and a Device: run, run_spec and experiment."""

    def script(backend):
        a = backend.run("gear_position", 0.5, reference=0.2, stiffness=985.0)
        b = backend.experiment("fig13_fast", duration=1.5)
        c = backend.run_spec(backend.spec("link_position", 0.3, reference=0.1, stiffness=300.0))
        return a, b, c

    for d, s in zip(script(D.Device("sim", spring=SPRING, clock="stepped")), script(vssea.Simulator(spring=SPRING)), strict=True):
        assert d.completed
        _same(d, s)


@pytest.mark.wallclock
def test_real_time_accounting(sim):
    dev = D.Device("sim", spring=SPRING)  # real time, 1 ms deadlines
    r = dev.run("gear_position", 1.0, reference=0.1, stiffness=985.0)
    s = r.summary
    assert r.rows == s["capacity"] == 1000 and s["rows"] == s["executed"] + s["missed"]
    assert s["stop"] in ("completed", "fault")  # a fault only if the machine stalled > 10 ticks
    if s["stop"] == "fault":
        assert s["fault"] == "overruns"
    missed = r["missed"] == 1
    assert int(missed.sum()) == s["missed"] and np.all(np.isnan(r["meas_q_l"][missed]))
    assert np.all(np.isfinite(r["period"][~missed][1:]))
    assert set(r.timing) >= {"period", "lateness", "compute", "read_io", "write_io", "text"}


class Recorder:
    """A driver at rest that records every write; ``fail`` names a call to raise in at tick ``at``."""

    def __init__(self, fail=None, at=5, status=None, counts=(0, 0, 90000)):
        self.fail, self.at, self.status, self.counts = fail, at, status, counts
        self.reads, self.writes = 0, []

    def read(self, counts, currents):
        self.reads += 1
        if self.fail == "read" and self.reads > self.at:
            raise RuntimeError("encoder cable unplugged")
        counts[:] = self.counts
        currents[:] = 0.0
        return self.status

    def write(self, currents, enable):
        if self.fail == "write" and len(self.writes) >= self.at:
            raise OSError("driver bus timeout")
        self.writes.append((currents.copy(), bool(enable)))


def _hold(dev, seconds=0.2):
    """A stiffness-mode hold at the position the Recorder reports (rollers mid travel, link at 0)."""
    return dev.run("gear_position", seconds, reference=0.0, stiffness=100.0)


def _faulted(dev, seconds=0.2):
    """The partial result of a hold that ends on a fault (raised as RunFaulted, log saved)."""
    with pytest.raises(D.RunFaulted) as e:
        _hold(dev, seconds)
    assert e.value.path is not None and vssea.Run.load(e.value.path).rows == e.value.result.rows
    return e.value.result


class Gated(Recorder):
    """A Recorder whose read of tick ``at`` waits (at most 60 s: a dead test, not a timing) until
    ``gate`` is set: what the other thread must do while the run goes on (deliver a telemetry
    block, notice Ctrl-C) then provably happens during the run, under any load."""

    def __init__(self, at=100, **kw):
        super().__init__(**kw)
        self.gate, self.gate_at, self.waited = threading.Event(), at, False

    def read(self, counts, currents):
        if self.reads == self.gate_at:
            self.waited = self.gate.wait(60.0)
        return super().read(counts, currents)


@pytest.mark.parametrize("call", ["read", "write"])
def test_driver_exception_is_a_named_fault_and_a_safe_stop(call, tmp_path):
    drv = Recorder(fail=call, at=5)
    r = _faulted(D.Device(drv, spring=SPRING, clock="stepped", log_dir=tmp_path))
    assert r.summary["stop"] == "backend" and not r.completed
    (ev,) = [f for f in r.faults if f.kind == "backend"]
    assert ev.name == "driver_error" and f"driver's {call}() raised" in ev.reason
    assert isinstance(r.error, RuntimeError if call == "read" else OSError)
    assert r.rows == r.summary["executed"] == 6  # five good ticks, the sixth failed
    # The safe stop's zero-current, disabled write came after the failure (write failing: tried).
    if call == "read":
        last, enable = drv.writes[-1]
        assert not enable and np.all(last == 0.0)


def test_bad_driver_status_is_a_named_fault():
    r = _hold(D.Device(Recorder(status="ok"), spring=SPRING, clock="stepped", raise_on_fault=False))
    assert r.summary["stop"] == "backend"
    assert "expected the device status bits" in str(r.error) and r.faults[-1].name == "driver_error"


def test_not_finite_reading_is_a_safety_fault():
    class NanCurrent(Recorder):
        def read(self, counts, currents):
            super().read(counts, currents)
            if self.reads > 3:
                currents[0] = np.nan

    drv = NanCurrent()
    r = _hold(D.Device(drv, spring=SPRING, clock="stepped", raise_on_fault=False))
    assert r.summary["fault"] == "not_finite" and r.rows == 4
    assert r.faults[-1].kind == "safety" and r.faults[-1].reason == "meas_i_m1 is NaN: not a finite number"
    last, enable = drv.writes[-1]
    assert not enable and np.all(last == 0.0)


def test_watchdog_status_from_the_device_stops_the_run(tmp_path):
    tripped = dict(vssea.protocol.DEVICE_STATUS_BITS)["watchdog_tripped"]
    with pytest.raises(D.RunFaulted, match="watchdog") as e:
        _hold(D.Device(Recorder(status=tripped), spring=SPRING, clock="stepped", log_dir=tmp_path))
    r = e.value.result
    assert r.summary["fault"] == "watchdog_tripped" and r.rows == 1
    # Each faulted run keeps its own log: a second one does not overwrite the first.
    with pytest.raises(D.RunFaulted) as e2:
        _hold(D.Device(Recorder(status=tripped), spring=SPRING, clock="stepped", log_dir=tmp_path))
    assert e2.value.path != e.value.path and len(list(tmp_path.glob("*.json"))) == 2


def test_bad_backend_and_fields_are_named():
    with pytest.raises(TypeError, match="backend must be"):
        D.Device(object())
    with pytest.raises(vssea.ScenarioError, match="limits.max_speed: unknown field"):
        _hold(D.Device(Recorder(), limits={"max_speed": 1.0}, clock="stepped"))
    with pytest.raises(vssea.ScenarioError, match="limits.max_deflection = -1"):
        _hold(D.Device(Recorder(), limits={"max_deflection": -1.0}, clock="stepped"))
    with pytest.raises(vssea.ScenarioError, match=r"calibration.current_scale\[0\] = 0 is outside"):
        _hold(D.Device(Recorder(), calibration={"current_scale": [0.0, 1.0]}, clock="stepped"))
    for p, shown in ((0, "0"), (100, "100"), (10**20, "100000000000000000000"), (2.5, "2.5")):
        with pytest.raises(vssea.ScenarioError, match=rf"run.realtime_priority = {shown} is outside the allowed range \[1, 99\]"):
            _hold(D.Device(Recorder(), realtime_priority=p, clock="stepped"))


@pytest.mark.wallclock
def test_realtime_priority_is_applied_or_refused_and_reported():
    # SCHED_FIFO for the loop's thread where the OS allows it (root, CAP_SYS_NICE), otherwise a
    # named refusal and a run at normal priority; either way the run completes and says how (on
    # the wall clock: virtual time needs no scheduling policy; no overrun fault, so a loaded
    # machine cannot stop it).
    r = _hold(D.Device(Recorder(), realtime_priority=10, max_consecutive_overruns=0))
    assert r.completed and r.summary["realtime"] in ("fifo", "refused"), r.summary
    if r.summary["realtime"] == "fifo":
        assert r.summary["realtime_reason"] == "SCHED_FIFO priority 10"
    else:
        assert "refused" in r.summary["realtime_reason"]
    r = _hold(D.Device(Recorder(), realtime_priority=10, clock="stepped"))
    assert r.summary["realtime"] == "not_requested", "virtual time needs no scheduling policy"


def test_telemetry_delivers_every_row_once_in_order():
    blocks = []
    drv = Gated(at=100)

    def telemetry(block):
        blocks.append(block)
        drv.gate.set()

    dev = D.Device(drv, spring=SPRING, clock="stepped", telemetry=telemetry, telemetry_interval=0.01)
    r = _hold(dev, 0.3)
    assert drv.waited, "a block arrived while the run was held at tick 100"
    assert blocks[0].ticks[-1] < 100, "delivered while the run went on, not only at the end"
    ticks = np.concatenate([b.ticks for b in blocks])
    np.testing.assert_array_equal(ticks, np.arange(r.rows))
    np.testing.assert_array_equal(np.concatenate([b["meas_q_g"] for b in blocks]), r["meas_q_g"])


def test_stream_iterates_blocks_and_stops_safely_on_break():
    dev = D.Device("sim", spring=SPRING, clock="stepped", telemetry_interval=0.01)
    s = dev.stream(dev.spec("gear_position", 0.3, reference=0.1, stiffness=985.0))
    n = sum(len(b) for b in s)
    assert s.result.completed and n == s.result.rows == 300
    # The driver holds tick 100 until the loop below has its first block, then the loop breaks.
    drv = Gated(at=100)
    dev = D.Device(drv, spring=SPRING, clock="stepped", telemetry_interval=0.01)
    s2 = dev.stream(dev.spec("gear_position", 5.0, reference=0.0, stiffness=100.0))
    for _ in s2:
        s2._stop.set()  # what leaving the loop does, before the driver lets tick 100 finish
        drv.gate.set()
        break
    # The run could not pass tick 100 before the loop had a block, and the stop came first: it
    # stops at the next tick's check (tick 101 at the latest).
    assert s2.result.summary["stop"] == "stop_flag" and 0 < s2.result.rows <= 101, s2.result.summary
    assert not drv.writes[-1][1], "the safe stop disabled the drivers"


class CtrlC(Recorder):
    """A Recorder that presses Ctrl-C at tick ``at`` through ``ctrl_c`` (the conftest fixture:
    the read returns only once the main thread has handled it): the stop is provably mid-run."""

    def __init__(self, ctrl_c, at=100, **kw):
        super().__init__(**kw)
        self.ctrl_c, self.press_at = ctrl_c, at

    def read(self, counts, currents):
        if self.reads == self.press_at:
            self.ctrl_c.press()
        return super().read(counts, currents)


def test_callback_exception_aborts_with_the_log_saved(tmp_path):
    # The read of tick 100 waits until the callback has failed: it provably acts mid-run.
    drv = Gated(at=100)

    def boom(block):
        drv.gate.set()
        raise ValueError("plot window closed")

    dev = D.Device(drv, spring=SPRING, clock="stepped", telemetry=boom, telemetry_interval=0.01, log_dir=tmp_path)
    with pytest.raises(D.RunAborted, match="plot window closed") as e:
        _hold(dev, 5.0)
    res = e.value.result
    assert drv.waited and res.summary["stop"] in ("observer", "stop_flag") and res.rows < 5000
    assert isinstance(e.value.__cause__, ValueError)
    assert not drv.writes[-1][1], "the last write disabled the drivers"
    back = vssea.Run.load(e.value.path)
    assert back.rows == res.rows and back.source == "device:driver:Gated"
    assert back.params["device"]["fault_log"][-1]["name"] == "exception"


def test_ctrl_c_interrupts_with_zero_current_and_the_log_saved(tmp_path, ctrl_c):
    drv = CtrlC(ctrl_c, at=100)
    dev = D.Device(drv, spring=SPRING, clock="stepped", log_dir=tmp_path)
    with pytest.raises(D.RunInterrupted) as e:
        _hold(dev, 100.0)
    res = e.value.result
    assert isinstance(e.value, KeyboardInterrupt)
    assert res.summary["stop"] == "stop_flag" and 100 < res.rows < 100_000
    assert res.rows == res.summary["executed"] + res.summary["missed"]
    currents, enable = drv.writes[-1]
    assert not enable and np.all(currents == 0.0)
    assert res.faults[-1].name == "interrupted"
    assert vssea.Run.load(e.value.path).rows == res.rows
