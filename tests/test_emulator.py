"""`vssea emulate` as a user runs it: a second process on a free loopback port, talked to with the
pure-Python protocol client. Checks states and counters, never timing numbers (the machine is
shared): the watchdog is checked on the device's own clock (frame timestamps)."""

import signal
import subprocess
import sys
import time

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
        self.address = line.removeprefix("vssea emulator on ").strip()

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
        (["--addr", "127.0.0.1:0", "--experiment", "fig99"], "unknown experiment 'fig99'"),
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


def test_watchdog_zeroes_within_timeout_latches_and_resets():
    with EmulatorProcess("--spring", "sdm", "--watchdog-ms", str(WATCHDOG_MS)) as emu, P.Link(emu.address) as link:
        s = link.query()
        assert s is not None and s.status_names == ()
        link.command((0.5, 0.0), enable=True)
        frames = []
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:  # the host is silent from here on
            f = link.receive(0.2)
            if f is not None:
                frames.append(f)
        answered = [f for f in frames if f.command_seq == link.seq - 1 and "enabled" in f.status_names]
        assert answered, "the enabling command was applied"
        t0 = answered[0].timestamp_us
        late = [f for f in frames if f.timestamp_us > t0 + WATCHDOG_MS * 1e3 + 3e3]
        assert late, "frames kept coming after the timeout"
        # Device clock: from one timeout (+ the period in flight) after the last command, zero current, latched.
        assert all(f.status_names == ("watchdog_tripped",) and f.currents == (0.0, 0.0) for f in late)
        # Latched: an enabling command is not applied while tripped.
        link.command((0.5, 0.0), enable=True)
        time.sleep(0.02)
        s = link.drain()
        assert s.status_names == ("watchdog_tripped",) and s.currents == (0.0, 0.0)
        link.reset_watchdog()
        s = link.query()
        assert s.status_names == ()
        code, out, err = emu.stop()
    assert code == 0, err
    assert "watchdog not tripped" in out.splitlines()[-1]  # the reset cleared it


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signals_stop_cleanly_with_counters(sig):
    with EmulatorProcess("--spring", "sdm") as emu, P.Link(emu.address) as link:
        assert link.query() is not None
        code, out, err = emu.stop(sig)
    assert code == 0 and "Traceback" not in err, err
    last = out.strip().splitlines()[-1]
    assert "periods;" in last and "received 1" in last and "sent " in last
