"""`vssea emulate` as a user runs it: a second process on a free loopback port, talked to with the
pure-Python protocol client. The watchdog and the session are checked on the stepped link clock
(virtual time: the device runs a period when the client asks for it), so the trip comes at an
exact period under any load; the options and the counters on the wall clock assert no timing."""

import signal
import subprocess
import sys

import pytest

from vssea import protocol as P

WATCHDOG_MS = 5.0


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "vssea.cli", *args], capture_output=True, text=True, timeout=60, **kw)


class EmulatorProcess:
    """`vssea emulate` in a subprocess; ``address`` is read from its first line."""

    def __init__(self, *args):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "vssea.cli", "emulate", "--addr", "127.0.0.1:0", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        line = self.proc.stdout.readline()
        if not line.startswith("vssea emulator on "):
            self.proc.kill()
            raise AssertionError(f"no address line: {line!r} {self.proc.stderr.read()}")
        self.address = line.removeprefix("vssea emulator on ").split()[0]

    def stop(self, sig=signal.SIGTERM, timeout=30):
        self.proc.send_signal(sig)
        out, err = self.proc.communicate(timeout=timeout)
        return self.proc.returncode, out, err

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.communicate()  # reap it and close the pipes


def test_help_and_bad_arguments_are_one_line():
    r = cli("emulate", "--help")
    assert r.returncode == 0 and "--watchdog-ms" in r.stdout and "--addr" in r.stdout
    for args, reason in (
        (["--addr", "127.0.0.1:notaport", "--seconds", "0.1"], "127.0.0.1:notaport"),
        (["--addr", "127.0.0.1:0", "--watchdog-ms", "0", "--seconds", "0.1"], "watchdog_ms = 0"),
        (["--addr", "127.0.0.1:0", "--spring", "linear:-3"], "linear:K"),
        (["--addr", "127.0.0.1:0", "--experiment", "fig99"], 'unknown experiment "fig99"'),
        (["--addr", "127.0.0.1:0", "--seconds", "-1"], "emulator.seconds = -1"),
        (["--addr", "127.0.0.1:0", "--rt-priority", "0"], "emulator.realtime_priority = 0 is outside the allowed range [1, 99]"),
    ):
        r = cli("emulate", *args)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert reason in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
        assert r.stderr.strip().count("\n") == 0 or "usage" in r.stderr


def test_seconds_ends_by_itself_with_counters():
    r = cli("emulate", "--addr", "127.0.0.1:0", "--seconds", "0.3", "--spring", "sdm")
    assert r.returncode == 0, r.stderr
    first, last = r.stdout.strip().splitlines()
    assert first.startswith("vssea emulator on 127.0.0.1:")
    assert "300 periods" in last and "missed 300" in last  # no host: every period without a command
    assert "scheduling" not in last  # no real-time priority asked for


def test_rt_priority_is_applied_or_refused_and_said():
    r = cli("emulate", "--addr", "127.0.0.1:0", "--seconds", "0.2", "--spring", "sdm", "--rt-priority", "30")
    assert r.returncode == 0, r.stderr
    last = r.stdout.strip().splitlines()[-1]
    assert "200 periods" in last and ("scheduling: SCHED_FIFO priority 30" in last or "refused" in last), last


def test_watchdog_trips_at_its_timeout_in_periods_latches_and_resets():
    with (
        EmulatorProcess("--spring", "sdm", "--watchdog-ms", str(WATCHDOG_MS), "--clock", "stepped") as emu,
        P.Link(emu.address) as link,
    ):
        link.command((0.0, 0.0), enable=False)  # announce: a disabling zero-current command
        s = link.step()  # period 0
        assert s is not None and s.status_names == () and s.command_seq == 1
        link.command((0.5, 0.0), enable=True)  # answers sample 0, taken at the start of period 0
        frames = [link.step() for _ in range(10)]  # periods 1-10: the host says nothing more
        names = [f.status_names for f in frames]
        # 5 ms after the command is the window of period 5: periods 1-5 sample enabled, 6 on tripped.
        assert names == [("enabled",)] * 5 + [("watchdog_tripped",)] * 5, names
        assert all(f.command_seq == 2 for f in frames)
        # Latched: an enabling command is not applied while tripped.
        link.command((0.5, 0.0), enable=True)
        assert link.step().status_names == ("watchdog_tripped",)
        link.reset_watchdog()
        assert link.step().status_names == ()
        link.command((0.5, 0.0), enable=True)
        assert link.step().status_names == ("enabled",)
        link.command((0.0, 0.0), enable=False)
        assert link.step().status_names == ()
        link.release()
        code, out, err = emu.stop()
    assert code == 0, err
    last = out.splitlines()[-1]
    assert "watchdog not tripped" in last, last  # the reset cleared it
    assert "14 periods" in last and "sessions 1" in last, last


# The emulator installs its handlers before it announces its address (which is how this test
# learns it), so the signal is handled wherever the emulator's main thread is when it lands; the
# generous wait is a guard against a hang, not a verdict on how soon a loaded machine schedules it.
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signals_stop_cleanly_with_counters(sig):
    with EmulatorProcess("--spring", "sdm", "--clock", "stepped") as emu, P.Link(emu.address) as link:
        link.command()
        assert link.step() is not None
        code, out, err = emu.stop(sig, timeout=300)
    assert code == 0 and "Traceback" not in err, err
    last = out.strip().splitlines()[-1]
    assert "periods;" in last and "received 1" in last and "sent " in last
