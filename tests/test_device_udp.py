"""The whole path as a user runs it: `vssea emulate --clock stepped` in a second process on a free
loopback port, the run manager in this process (or in a third one) over real UDP sockets, both on
the stepped link clock: a period ends only when both sides have done their part, so every outcome
here is exact and the same under any load of the machine.

What is asserted, exactly: a run through the sockets equals the same run on the in-process
simulated actuator at the wire's precision, bit for bit, every channel (a time-dependent load and
a 2 ms period included); each injected link fault ends in its documented state with its exact
counts, and the same seed gives the same run; a device that dies is link loss at the tick its
last reading plus ``limits.max_missed_reads`` says; a host killed mid-run trips the device's
watchdog exactly its timeout in periods after its last command; calibration against the emulator
and the run after it. The real-time (wall-clock) versions are in the opt-in tier
(``-m wallclock``)."""

import re
import subprocess
import sys
import time

import numpy as np
import pytest
from test_emulator import EmulatorProcess

import vssea
from vssea import device as D

SPRING = "sdm"
EXPERIMENT = "fig11_stiff_slow"
#: How long a silent peer is waited for before it counts as gone, s: a liveness bound, never a
#: result (a test whose peer stays alive never reaches it).
PEER_TIMEOUT = 20.0


def _emulator(*args, peer_timeout=PEER_TIMEOUT):
    return EmulatorProcess("--spring", SPRING, "--clock", "stepped", "--peer-timeout", str(peer_timeout), *args)


def _device(address, **kw):
    kw.setdefault("clock", "stepped")
    kw.setdefault("peer_timeout", PEER_TIMEOUT)
    return D.connect(address, spring=SPRING, **kw)


def _in_process(**kw):
    """The same runs on the simulated actuator in process, at the wire's precision."""
    return D.Device("sim", spring=SPRING, clock="stepped", wire_precision=True, **kw)


def _same(a: D.DeviceResult, b: D.DeviceResult):
    assert a.rows == b.rows
    for name, _, _ in D.RUN_CHANNELS:
        x, y = a[name], b[name]
        bits = np.ascontiguousarray(x).view(np.uint64) == np.ascontiguousarray(y).view(np.uint64)
        assert bits.all(), (name, int(np.argmin(bits)), x[np.argmin(bits)], y[np.argmin(bits)])


def _stop(emu):
    code, out, err = emu.stop()
    assert code == 0, err
    return out.strip().splitlines()[-1]


def _counters(line: str, label: str) -> dict:
    """``label`` counters from the emulator's exit line (``stats`` or ``injected into commands``)."""
    if label == "stats":
        part = line.split("periods; ", 1)[1].split(";", 1)[0]
    else:
        m = re.search(rf"injected into {label}: ([^;]*)", line)
        part = m.group(1) if m else ""
    return {k: int(v) for k, v in re.findall(r"(\w+) (\d+)", part)}


def _accounting(r: D.DeviceResult):
    s = r.summary
    assert s["rows"] == s["executed"] + s["missed"] == r.rows and s["missed"] == s["overruns"] == 0
    assert int((r["fresh"] == 0).sum()) == s["stale_reads"] == r.link["missed"]
    assert s["virtual_time"] and s["clock"] == "stepped"


@pytest.mark.parametrize(
    ("name", "dt"),
    [(EXPERIMENT, 1e-3), ("fig10_stiff", 1e-3), (EXPERIMENT, 2e-3)],
    ids=["fig11_stiff_slow_10s", "fig10_stiff_load_step", "dt_2ms"],
)
def test_a_run_through_the_sockets_is_the_in_process_run_bit_for_bit(name, dt, tmp_path):
    """A 10 s link trajectory; the link held against a load step at 2.5 s (the world's clock
    starts with the host's first period, so the step lines up tick for tick); a device whose
    period is 2 ms (``vssea emulate --spec``, its world at that ``dt``)."""
    sim = vssea.Simulator(spring=SPRING)
    overrides = {"duration": 10.0} if name == EXPERIMENT and dt == 1e-3 else {}
    if dt != 1e-3:
        overrides.update(duration=1.0, dt=dt)
    spec = D.experiment_spec(sim, name, **overrides)
    path = tmp_path / "world.json"
    path.write_text(__import__("json").dumps(spec))
    with _emulator("--spec", str(path)) as emu:
        r = _device(emu.address, _period=None).run_spec(spec)
        last = _stop(emu)
    assert r.completed and r.summary["stop_confirmed"] is True, r.summary["stop_reason"]
    _accounting(r)
    assert r.summary["stale_reads"] == 0
    _same(r, _in_process().run_spec(spec))
    stats = _counters(last, "stats")
    # Every data frame the host sent was taken (its release goes with the clock's frames).
    assert stats["received"] == r.link["sent"] - 1 and stats["bad_crc"] == stats["dropped"] == 0, last
    assert "watchdog not tripped" in last


# (emulator options, what must have been injected, how the host and the device show it)
FAULTS = {
    "loss_10_percent": ["--loss", "0.1"],
    "reorder": ["--reorder", "0.1"],
    "duplicate": ["--duplicate", "0.1"],
    "corrupt_crc": ["--corrupt", "0.1"],
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_injected_fault_ends_in_its_documented_state_exactly(fault):
    def run():
        with _emulator(*FAULTS[fault], "--faults-on", "both") as emu:
            r = _device(emu.address, limits={"max_missed_reads": 20}).experiment(EXPERIMENT, duration=2.0)
            return r, _stop(emu)

    r, last = run()
    assert r.completed, r.summary["stop_reason"]
    _accounting(r)
    sensors, commands, device = _counters(last, "sensors"), _counters(last, "commands"), _counters(last, "stats")
    stale = r.summary["stale_reads"]
    if fault == "loss_10_percent":
        assert sensors["lost"] > 100 and commands["lost"] > 100, last
        assert stale == sensors["lost"], "every sample lost on the way is one stale reading"
    elif fault == "reorder":
        # Each held-back sample is stale on its tick and dropped when it comes behind the next;
        # the periods of the safe stop after the run may hold one back too (counted there, not
        # as a stale tick of the run), and the last one may still be held when the session ends.
        assert stale <= r.link["dropped"] <= sensors["reordered"] <= stale + 2, (stale, last, r.link)
        assert commands["reordered"] - 1 <= device["dropped"] <= commands["reordered"], last
    elif fault == "duplicate":
        assert stale == 0 and r.link["dropped"] == sensors["duplicated"] > 100, (last, r.link)
        assert device["dropped"] == commands["duplicated"], last
    else:
        assert stale == sensors["corrupted"] == r.link["bad_crc"] > 100, (last, r.link)
        assert device["bad_crc"] == commands["corrupted"], last
    # The same seeds, the same run, bit for bit.
    again, last2 = run()
    _same(r, again)
    assert _counters(last2, "sensors") == sensors and _counters(last2, "commands") == commands


def test_a_dead_emulator_is_link_loss_at_an_exact_tick_and_a_safe_stop():
    """The device dies after 500 periods (``--seconds 0.5``): the host waits 0.5 s for it, counts
    it gone, and its readings from tick 500 on are stale: link_lost at tick 500 + 5 - 1."""
    with _emulator("--seconds", "0.5") as emu:
        dev = _device(emu.address, peer_timeout=0.5, raise_on_fault=False)
        r = dev.experiment(EXPERIMENT, duration=10.0)
        emu.proc.wait(timeout=30)
    s = r.summary
    assert s["stop"] == "fault" and s["fault"] == "link_lost", s
    _accounting(r)
    assert s["stop_tick"] == 504 and r.rows == 505 and r["fresh"][499] == 1
    assert s["stop_confirmed"] is False, "nobody confirmed the safe stop"
    ev = [f for f in r.faults if f.kind == "safety"]
    assert [(f.name, f.tick) for f in ev] == [("link_lost", 504)]
    assert r["enabled"][-1] == 0 and r["i_m1_cmd"][-1] == 0 and r["i_m2_cmd"][-1] == 0


def test_a_faulted_run_raises_with_its_partial_result_saved(tmp_path):
    with _emulator("--seconds", "0.5") as emu:
        dev = _device(emu.address, peer_timeout=0.5, log_dir=tmp_path)
        with pytest.raises(D.RunFaulted, match="link lost") as e:
            dev.experiment(EXPERIMENT, duration=10.0)
    assert e.value.result.rows == 505
    assert vssea.Run.load(e.value.path).rows == 505


def test_runner_killed_mid_run_trips_the_emulator_watchdog_at_its_timeout():
    """A runner process killed mid-run sends nothing more; the device waits 0.5 s for it, counts it
    gone and runs on at wall pace; its 5 ms watchdog then zeroes the currents exactly 5 periods
    after the last command (the command taken at the start of period p, the timeout passing in the
    window of period p + 5)."""
    with _emulator(peer_timeout=0.5) as emu:
        runner = subprocess.Popen(
            [
                sys.executable, "-m", "vssea.cli", "run", "fig13", "--variant", "slow", "--device", emu.address,
                "--clock", "stepped", "--out", "/tmp/vssea-killed-runner",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        try:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:  # wait until the run has started
                line = runner.stdout.readline()
                if not line or re.match(r"\s+t\s+\d", line):
                    break
            assert runner.poll() is None, runner.stderr.read()
            runner.kill()
        finally:
            if runner.poll() is None:
                runner.kill()
            runner.communicate(timeout=30)  # reap it and close the pipes
        # The device's timeout (0.5 s) and its watchdog's 5 periods at wall pace.
        time.sleep(1.5)
        last = _stop(emu)
    m = re.search(r"last enabling command in period (\d+), currents zeroed in period (\d+) \((\d+) us later", last)
    assert m, last
    assert int(m.group(2)) - int(m.group(1)) == 5 and int(m.group(3)) == 5500, last
    assert "applied currents [0.0, 0.0] A" in last and _counters(last, "stats")["peer_timeouts"] == 1, last


def test_run_device_cli_bad_address_is_one_line():
    r = subprocess.run(
        [sys.executable, "-m", "vssea.cli", "run", "fig13", "--device", "127.0.0.1:notaport", "--out", "/tmp"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "port 'notaport' is not a number" in r.stderr and "Traceback" not in r.stderr


def test_calibration_homes_against_vssea_emulate_and_the_next_run_uses_it():
    """The core's guided calibration over UDP against ``vssea emulate`` whose encoders count from
    power-up offsets (its world at rest, rollers at the soft end stop); then a run on the *same*
    emulator reads the calibrated angles: the run is a new host (a fresh socket whose sequence
    starts at 1 again), a new session; the calibration is the in-process one, exactly."""
    offset = (123_456, -98_765, 4_242_424)
    lines = []
    with _emulator("--encoder-offset", ",".join(map(str, offset))) as emu:
        dev = _device(emu.address)
        cal, rep = dev.calibrate(out=lines.append)[:2]
        r = dev.experiment("fig13_fast", duration=0.5)
        last = _stop(emu)
    assert cal["zero_counts"][:2] == list(offset[:2]) and abs(cal["zero_counts"][2] - offset[2]) <= 2, cal
    here = D.Device("sim", spring=SPRING, clock="stepped", wire_precision=True).calibrate(encoder_offset=offset, out=None)
    assert (cal, rep) == (here.calibration, here.report)
    assert [ln.split(":")[0] for ln in lines if ln.startswith("step")] == [f"step {i}/4" for i in range(1, 5)]
    assert dev.calibration == cal and "applied currents [0.0, 0.0] A" in last and "sessions 2" in last, last
    assert r.completed, r.summary
    x_max = vssea.ActuatorConfig.paper_prototype()["rollers.max"]
    # The rollers end the calibration at the soft end stop, where the run starts.
    assert abs(r["meas_q_l"][0]) < 1e-3 and abs(r["meas_x_r"][0] - x_max) < 1e-3


def test_calibration_without_a_device_says_so():
    dev = D.connect("127.0.0.1:9", spring=SPRING, clock="stepped", peer_timeout=0.5)  # nothing listens there
    with pytest.raises(vssea.CalibrationError, match="no answer from the device within the peer timeout") as e:
        dev.calibrate(out=lambda s: None)
    assert e.value.name == "backend"


@pytest.mark.wallclock
def test_wall_clock_run_against_the_emulator_accounts_for_every_tick():
    """The bench's way: both on the wall clock. Asserted: every tick is a row, executed or missed,
    and the stop reason is one the limits define; the timing is reported, never judged."""
    with EmulatorProcess("--spring", SPRING, "--watchdog-ms", "50", "--experiment", EXPERIMENT) as emu:
        dev = D.connect(
            emu.address, spring=SPRING, limits={"max_missed_reads": 50}, max_consecutive_overruns=0, raise_on_fault=False
        )
        r = dev.experiment(EXPERIMENT, duration=2.0)
        last = _stop(emu)
    s = r.summary
    assert s["rows"] == s["executed"] + s["missed"] == r.rows
    assert s["stop"] in ("completed", "fault"), s
    print(r.timing["text"], last)
