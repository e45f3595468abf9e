"""The whole path as a user runs it: `vssea emulate` in a second process on a free loopback port,
the runner in this process (or in a third one) over real UDP sockets.

What is asserted: end states and accounting, never timing numbers (the machine has 2 shared
cores). Every tick of a run is in the log: ``rows == executed + missed``; every executed tick is
fresh or stale and ``stale == host read misses``; every command the host sent reached the
device's (faulty) link and is there either taken, lost, rejected or dropped.

The comparisons with the pure simulation (``fig11_stiff_slow``: the link follows 2 pi (1 - cos)
at 0.1 Hz on the stiff spring) are about the runner and the link, not about the machine. When the
VM takes a CPU away for whole periods (the runner then skips deadlines; the device holds the
last command), the link moves by what the held commands did: up to 0.07 rad was seen, which is
the machine's doing and is in the log tick by tick. After such a stall the link PID pulls the
link back onto the reference, so the check is made where the run is *settled*: at every fresh
tick at least :data:`RECOVERY_S` (0.2 s) after the last stall (from the start until the first
one, too). A stall is a skipped deadline (the host stalled), :data:`STALL_STALE` (3) stale
readings in a row, or a reading more than 3 device periods after the last one taken
(``sample_tick``: the device stalled and then ran its late periods back to back on held
commands, or the link lost 3 frames in a row); a lost frame or two are held periods, compared.
Measured on this machine (over 30 runs of 2 s, 5 s and 10 s, no fault and each injected fault,
up to 5 % skipped deadlines under a parallel build): settled ticks stayed within 4.9e-3 rad of
the simulation with both loops under SCHED_FIFO (median 0; the link encoder's resolution is
1.6e-4 rad) and within 1.2e-2 rad under the normal policy, so :data:`TOL_SETTLED` is 2e-2 rad,
which a wrong calibration, sign or a dead controller exceeds by far (the swing is 2 pi). A run
with fewer than :data:`MIN_SETTLED` of its ticks settled is tried again (up to three runs, each
checked for its end state and accounting); if none settles, the comparison is skipped, saying
what each run missed. ``vssea emulate --experiment`` holds its world clock (plant, load profile)
until the runner's first enabling command, so a time-dependent load (fig10's step) lines up tick
for tick too.

Both loops run under SCHED_FIFO where the OS allows it (:data:`EMULATOR_PRIORITY`,
:data:`RUNNER_PRIORITY`), as on a bench: under the normal policy the OS itself delayed them by
whole periods (2-6 % missed deadlines in 2 s runs on an idle machine, 0-1 % under SCHED_FIFO)."""

import json
import re
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from test_emulator import EmulatorProcess

import vssea
from vssea import device as D
from vssea import protocol as P

TOL_SETTLED = 2e-2
RECOVERY_S = 0.2
STALL_STALE = 3
MIN_SETTLED = 0.1
SPRING = "sdm"
EXPERIMENT = "fig11_stiff_slow"
#: SCHED_FIFO priorities of the emulator's device loop and the host's runner (the runner below
#: the device, as a device's firmware would preempt a host). Without the privilege both run at
#: normal priority and say so (``summary["realtime"]``).
EMULATOR_PRIORITY = 50
RUNNER_PRIORITY = 40


# The safety limits are the defaults (they cover the paper's experiments, and speeds after
# skipped deadlines are estimated over the gap), except for what a loaded 2-core machine needs:
# either process is descheduled for 5 ms now and then by itself, which would trip the default
# 5 ms device watchdog and make 5 stale readings in a row (link_lost at the default
# max_missed_reads). So the device watchdog is 50 ms and the host allows as many stale readings
# (50 at 1 kHz), and 10 overran or skipped ticks in a row (the scheduler's, not the loop's) are
# not the `overruns` fault.
LIMITS = {"max_missed_reads": 50}


def _emulator(*args, watchdog_ms=50.0):
    return EmulatorProcess(
        "--spring",
        SPRING,
        "--experiment",
        EXPERIMENT,
        "--watchdog-ms",
        str(watchdog_ms),
        "--rt-priority",
        str(EMULATOR_PRIORITY),
        *args,
    )


def _device(address, **kw):
    kw.setdefault("limits", LIMITS)
    kw.setdefault("max_consecutive_overruns", 0)
    kw.setdefault("realtime_priority", RUNNER_PRIORITY)
    return D.connect(address, **kw)


def _settled(r: D.DeviceResult, dt: float = 1e-3) -> np.ndarray:
    """Fresh ticks at least :data:`RECOVERY_S` after the last stall: a skipped deadline (the host
    stalled), :data:`STALL_STALE` stale readings in a row, or a reading more than :data:`STALL_STALE`
    device periods after the last one taken (the device stalled and then ran its late periods
    back to back on held commands, or the link lost that many frames in a row); see the module
    docs."""
    k = np.arange(r.rows)
    taken = np.where(r["fresh"] == 1, r["sample_tick"], np.nan)
    last_taken = np.fmax.accumulate(np.r_[np.nan, taken[:-1]])  # the sample index before each tick
    step = np.nan_to_num(taken - last_taken, nan=0.0)
    stall = (r["missed"] == 1) | (np.nan_to_num(r["stale_in_row"]) >= STALL_STALE) | (step > STALL_STALE)
    last = np.maximum.accumulate(np.where(stall, k, -(10**9)))
    return (r["fresh"] == 1) & (k - last >= round(RECOVERY_S / dt))


def _until_one_settles(run, check, dt: float = 1e-3, tries=3):
    """Call ``run() -> (result, emulator exit line)`` up to ``tries`` times, ``check`` each (end
    state, accounting: asserted on every run), and return the first with at least
    :data:`MIN_SETTLED` of its ticks settled (:func:`_settled`), or skip the comparison saying
    what each run missed."""
    tried = []
    for _ in range(tries):
        r, last = run()
        check(r, last)
        settled = _settled(r, dt)
        tried.append((r.summary["missed"], r.summary["stale_reads"], round(float(settled.mean()), 3), r.summary["realtime"]))
        if settled.mean() >= MIN_SETTLED:
            return r, last, settled
    pytest.skip(f"no run had {MIN_SETTLED:.0%} of its ticks settled (missed, stale, settled, scheduling per run: {tried})")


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
    assert s["rows"] == s["executed"] + s["missed"] == r.rows
    assert int((r["missed"] == 1).sum()) == s["missed"]
    executed = r["missed"] == 0
    assert int((r["fresh"][executed] == 0).sum()) == s["stale_reads"] == r.link["missed"]
    # Commands: one per fresh executed tick, plus the announce and the safe stop at the end. A
    # safety fault also stops on its own tick: instead of a fresh tick's command, or in addition
    # on a stale tick (link_lost). Sends that fail (the emulator gone) are send errors.
    stale_fault = s["stop"] == "fault" and r["fresh"][-1] == 0
    assert r.link["sent"] + r.link["send_errors"] == s["executed"] - s["stale_reads"] + 2 + stale_fault, (r.link, s)


def _stop(emu):
    code, out, err = emu.stop()
    assert code == 0, err
    return out.strip().splitlines()[-1]


def test_ten_second_experiment_matches_the_simulation():
    s = vssea.Simulator(spring=SPRING).experiment(EXPERIMENT, duration=10.0)

    def run():
        with _emulator() as emu:
            r = _device(emu.address).experiment(EXPERIMENT, duration=10.0)
            return r, _stop(emu)

    def check(r, last):
        assert r.completed, r.summary["stop_reason"]
        _accounting(r)
        assert r.summary["realtime"] in ("fifo", "refused"), r.summary["realtime_reason"]
        assert "watchdog not tripped" in last and _counters(last, "stats")["bad_crc"] == 0

    r, last, settled = _until_one_settles(run, check)
    err = np.max(np.abs(r["meas_q_l"][settled] - s["meas_q_l"][settled]))
    assert err <= TOL_SETTLED, (err, r.summary, last)


def test_a_time_dependent_load_lines_up_with_the_simulation_tick_for_tick():
    """fig10_stiff: the link held at pi/2, a 10 Nm load step at 2.5 s. ``vssea emulate
    --experiment`` holds its world clock until the runner's first enabling command, so the load
    step comes at run tick 2500, as in the simulation (without the hold it comes as many periods
    early as the emulator ran before the run: seconds). The dip (0.015 rad in the simulation)
    starts within 3 ticks of the simulation's, and the link stays within TOL_SETTLED of it where the run is settled."""
    name = "fig10_stiff"

    def run():
        with EmulatorProcess(
            "--spring", SPRING, "--experiment", name, "--watchdog-ms", "50", "--rt-priority", str(EMULATOR_PRIORITY)
        ) as emu:
            time.sleep(0.5)  # the emulator runs (held) before the host comes, as from a shell
            r = _device(emu.address).experiment(name)
            return r, _stop(emu)

    def check(r, last):
        assert r.completed, r.summary["stop_reason"]
        _accounting(r)
        held = int(re.search(r"world clock held (\d+) periods", last).group(1))
        assert held >= 500, last

    r, last, settled = _until_one_settles(run, check)
    s = vssea.Simulator(spring=SPRING).experiment(name)
    fresh = r["fresh"] == 1
    t = s.t

    def dip(q, ok):
        k = np.flatnonzero(ok & (t > 2.0) & (np.abs(q - np.pi / 2) > 5e-3))
        return int(k[0]) if k.size else None

    k_sim, k_udp = dip(s["meas_q_l"], np.ones_like(fresh)), dip(r["meas_q_l"], fresh)
    assert k_sim is not None and k_udp is not None and abs(k_udp - k_sim) <= 3, (k_udp, k_sim, r.summary)
    window = settled & (t > 2.4)
    err = np.max(np.abs(r["meas_q_l"][window] - s["meas_q_l"][window]))
    assert err <= TOL_SETTLED, (err, r.summary, last)


def test_a_device_with_a_2_ms_period_runs_at_dt_2_ms(tmp_path):
    """``vssea emulate --spec`` runs its device at the spec's ``dt`` (here 2 ms), and a run at
    ``dt`` = 2 ms tells the host's UDP link that period (``UdpHardware::set_period``), from which
    it takes the device's phase: the run completes, every tick is accounted for (500 rows for
    1 s) and the link follows the simulation at the same ``dt``. (This end state does not tell the
    call from its absence: the phase estimate from 50 frames assumed 1 ms apart lands, on a quiet
    machine, on a whole number of 2 ms periods anyway; what differs is where in the period the
    host's deadlines fall, a timing number.)"""
    sim = vssea.Simulator(spring=SPRING)
    spec = D.experiment_spec(sim, EXPERIMENT, duration=1.0, dt=2e-3)
    path = tmp_path / "world.json"
    path.write_text(json.dumps(spec))

    def run():
        with EmulatorProcess(
            "--spring", SPRING, "--spec", str(path), "--watchdog-ms", "50", "--rt-priority", str(EMULATOR_PRIORITY)
        ) as emu:
            r = _device(emu.address).run_spec(spec)
            return r, _stop(emu)

    def check(r, last):
        assert r.completed, (r.summary["stop_reason"], last)
        _accounting(r)
        assert r.rows == 500 and "watchdog not tripped" in last, last

    r, last, settled = _until_one_settles(run, check, dt=2e-3)
    s = sim.run_spec(spec)
    assert np.max(np.abs(r["meas_q_l"][settled] - s["meas_q_l"][settled])) <= TOL_SETTLED


# (emulator options, what must have been injected, the counters that must show it)
FAULTS = {
    "loss_10_percent": (["--loss", "0.1"], "lost", ("stale",)),
    "delay_2_ms": (["--delay-ms", "2"], "delayed", ()),
    "reorder": (["--reorder", "0.1"], "reordered", ("host_dropped", "device_dropped")),
    "duplicate": (["--duplicate", "0.1"], "duplicated", ("host_dropped", "device_dropped")),
    "corrupt_crc": (["--corrupt", "0.1"], "corrupted", ("host_bad_crc", "device_bad_crc")),
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_injected_fault_ends_in_its_documented_state(fault):
    args, injected, shows = FAULTS[fault]

    def run():
        with _emulator(*args) as emu:
            r = _device(emu.address).experiment(EXPERIMENT, duration=2.0)
            return r, _stop(emu)

    def check(r, last):
        sensors, commands = _counters(last, "sensors"), _counters(last, "commands")
        device = _counters(last, "stats")
        assert sensors[injected] > 0 and commands[injected] > 0, last
        _accounting(r)
        # Every command the host sent entered the device's faulty link; each is taken, lost,
        # rejected or dropped as not newer (one reordered frame may still be held back at the end).
        assert commands["frames"] == r.link["sent"]
        accounted = device["received"] + device["bad_crc"] + device["rejected"] + device["dropped"]
        offered = commands["frames"] - commands["lost"] + commands["duplicated"]
        assert offered - (1 if injected == "reordered" else 0) <= accounted <= offered, (accounted, offered, last)
        seen = {
            "stale": r.summary["stale_reads"],
            "host_dropped": r.link["dropped"],
            "device_dropped": device["dropped"],
            "host_bad_crc": r.link["bad_crc"],
            "device_bad_crc": device["bad_crc"],
        }
        assert all(seen[k] > 0 for k in shows), seen
        # The documented end: the run completes (lost, damaged, stale and out-of-order frames are
        # replaced by the next ones), unless the losses happen to line up into
        # limits.max_missed_reads stale readings in a row, which is link_lost and a safe stop.
        if not r.completed:
            assert r.summary["fault"] == "link_lost", r.summary
            assert np.nanmax(r["stale_in_row"]) >= LIMITS["max_missed_reads"], r.summary

    r, last, settled = _until_one_settles(run, check)
    if r.completed:
        # What the faults leave of the experiment: the link follows the simulation (lost,
        # damaged and out-of-order frames are single held periods, compared too).
        s = vssea.Simulator(spring=SPRING).experiment(EXPERIMENT, duration=2.0)
        err = np.max(np.abs(r["meas_q_l"][settled] - s["meas_q_l"][settled]))
        assert err <= TOL_SETTLED, (err, r.summary, last)


def test_emulator_killed_mid_run_is_link_lost_and_a_safe_stop():
    with _emulator() as emu:
        dev = _device(emu.address)
        killer = threading.Timer(0.8, emu.proc.kill)
        killer.start()
        try:
            r = dev.experiment(EXPERIMENT, duration=10.0)
        finally:
            killer.cancel()
    assert r.summary["stop"] == "fault" and r.summary["fault"] == "link_lost", r.summary
    _accounting(r)
    assert 500 < r.rows < 10000
    ev = [f for f in r.faults if f.kind == "safety"]
    assert [f.name for f in ev] == ["link_lost"] and ev[0].tick == r.rows - 1
    # The fault tick sent zero current with the drivers disabled.
    assert r["enabled"][-1] == 0 and r["i_m1_cmd"][-1] == 0 and r["i_m2_cmd"][-1] == 0
    assert np.nanmax(r["stale_in_row"]) >= LIMITS["max_missed_reads"]


def test_runner_killed_mid_run_trips_the_emulator_watchdog():
    # 20 ms, not the default 5: the runner must survive until it is killed on a loaded 2-core
    # machine, where a 5 ms stall of either process trips the watchdog by itself.
    watchdog_ms = 20.0
    with _emulator(watchdog_ms=watchdog_ms) as emu:
        runner = subprocess.Popen(
            [sys.executable, "-m", "vssea.cli", "run", "fig13", "--variant", "slow", "--device", emu.address, "--out", "/tmp"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:  # wait until the run has started
                line = runner.stdout.readline()
                if not line or re.match(r"\s+t\s+\d", line):
                    break
            time.sleep(0.3)
            assert runner.poll() is None, runner.stderr.read()
            runner.kill()
        finally:
            if runner.poll() is None:
                runner.kill()
            runner.communicate(timeout=30)  # reap it and close the pipes
        time.sleep(0.1)  # well past the 5 ms timeout
        # A new host (a status query) is a new session: answered, and the trip stays latched.
        with P.Link(emu.address) as link:
            frame = link.query(timeout=2.0)
        status = frame.status_names if frame is not None else "no answer"
        last = _stop(emu)
    assert "watchdog_tripped" in status and "enabled" not in status, status
    m = re.search(r"last enabling command in period (\d+), currents zeroed in period (\d+)", last)
    assert m, last
    assert "applied currents [0.0, 0.0] A" in last
    # Within the timeout, in device periods (a stalled emulator trips sooner, never later).
    assert int(m.group(2)) - int(m.group(1)) <= watchdog_ms + 1, last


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
    starts at 1 again) and the device starts a new session for it."""
    offset = (123_456, -98_765, 4_242_424)
    args = ("--spring", SPRING, "--watchdog-ms", "50", "--encoder-offset", ",".join(map(str, offset)))
    lines = []
    with EmulatorProcess(*args) as emu:
        dev = _device(emu.address)
        cal, rep = dev.calibrate(out=lines.append)[:2]
        r = dev.experiment("fig13_fast", duration=0.5)
        last = _stop(emu)
    assert cal["zero_counts"][:2] == list(offset[:2]) and abs(cal["zero_counts"][2] - offset[2]) <= 2, cal
    assert rep["stop"] == "max" and rep["backed_off"], rep
    assert [ln.split(":")[0] for ln in lines if ln.startswith("step")] == [f"step {i}/4" for i in range(1, 5)]
    assert dev.calibration == cal and "applied currents [0.0, 0.0] A" in last, last
    assert r.completed, r.summary
    cfg = vssea.ActuatorConfig.paper_prototype()
    # The rollers end the calibration at the soft end stop, where the run starts.
    k = int(np.flatnonzero((r["missed"] == 0) & (r["fresh"] == 1))[0])  # the first reading taken
    assert abs(r["meas_q_l"][k]) < 1e-3 and abs(r["meas_x_r"][k] - cfg["rollers.max"]) < 1e-3, k


def test_calibration_without_a_device_says_so():
    dev = _device("127.0.0.1:9")  # nothing listens there
    with pytest.raises(vssea.CalibrationError, match="no sensor frame from the device within 2 s") as e:
        dev.calibrate(out=lambda s: None)
    assert e.value.name == "backend"
