"""A device that obeys only its host, and runs that survive an ordinary PC, as a user meets them:
`vssea emulate` in a second process, the CLI and `vssea.device` in this one, on the stepped link
clock (exact under any load) where a run is involved.

- ``vssea device reset ADDR`` clears a latched watchdog trip and says what it cleared.
- With ``--key-file`` on both ends every frame is authenticated; a host with another key gets
  no answer and the device counts the frames it refused.
- ``vssea run --device`` takes the overrun policy, the missed-read limit and the device
  watchdog's timeout; a device configuration's partial ``[limits]`` overlays the defaults.
- Binding the emulator where other hosts can reach it without a key prints a warning.
"""

import re
import subprocess
import sys

import pytest
from test_emulator import EmulatorProcess

import vssea
from vssea import device as D
from vssea import protocol as P

KEY = "5a" * 32


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "vssea.cli", *args], capture_output=True, text=True, timeout=120, **kw)


def _exit_line(emu) -> str:
    code, out, err = emu.stop()
    assert code == 0, err
    return out.strip().splitlines()[-1]


def test_device_reset_clears_a_latched_trip_and_says_so():
    with EmulatorProcess("--spring", "sdm", "--clock", "stepped") as emu:
        with P.Link(emu.address) as link:  # enable, then fall silent for 10 periods: the watchdog trips
            link.command()
            link.step()
            link.command((0.3, 0.0), enable=True)
            for _ in range(10):
                status = link.step().status_names
            link.release()
        assert status == ("watchdog_tripped",)
        r = cli("device", "reset", emu.address, "--clock", "stepped")
        assert r.returncode == 0, r.stderr
        assert "cleared a latched watchdog trip (status was: watchdog_tripped; now: none)" in r.stdout, r.stdout
        again = cli("device", "reset", emu.address, "--clock", "stepped")
        assert again.returncode == 0 and "nothing to clear" in again.stdout, again.stdout
        last = _exit_line(emu)
    assert "watchdog not tripped" in last and "sessions 3" in last, last


def test_a_shared_key_authenticates_and_another_key_is_refused(tmp_path):
    key_file = tmp_path / "link.key"
    key_file.write_text(KEY + "\n")
    other = tmp_path / "other.key"
    other.write_text("a5" * 32)
    with EmulatorProcess("--spring", "sdm", "--clock", "stepped", "--key-file", str(key_file)) as emu:
        dev = D.connect(emu.address, spring="sdm", clock="stepped", key_file=key_file)
        r = dev.run("gear_position", 0.2, reference=0.1, stiffness=985.0)
        assert r.completed and r.summary["stop_confirmed"] is True
        assert r.link["bad_mac"] == 0
        wrong = D.connect(emu.address, spring="sdm", clock="stepped", peer_timeout=0.3, key_file=other)
        with pytest.raises(D.RunFaulted, match="no answer from the device"):
            wrong.run("gear_position", 0.2, reference=0.1, stiffness=985.0)
        plain = D.connect(emu.address, spring="sdm", clock="stepped", peer_timeout=0.3)
        with pytest.raises(D.RunFaulted, match="no answer from the device"):
            plain.run("gear_position", 0.2, reference=0.1, stiffness=985.0)
        last = _exit_line(emu)
    # The two refused hosts' frames: each its announce, Step(0), and the safe stop's disabling
    # command and release; none acted on (one session, the keyed host's).
    assert "bad_mac 8" in last and "sessions 1" in last, last


def test_run_takes_the_limits_and_the_watchdog_and_a_partial_limits_table_overlays(tmp_path):
    with EmulatorProcess("--spring", "sdm", "--clock", "stepped") as emu:
        r = cli(
            "run", "fig13", "--variant", "fast", "--set", "hold=0.1", "--set", "start=0.1", "--set", "frequency=2.0",
            "--device", emu.address, "--clock", "stepped", "--max-missed-reads", "50", "--max-overruns", "0",
            "--watchdog-ms", "50", "--out", str(tmp_path), "--quiet",
        )  # fmt: skip
        assert r.returncode == 0, r.stdout + r.stderr
        # The device run's headline metrics, from its measurements.
        assert "- largest |meas_i_m2|" in r.stdout and "- faults: " in r.stdout, r.stdout
        path = tmp_path / "device.toml"
        dc = D.DeviceConfig(emu.address, actuator=vssea.ActuatorConfig.paper_prototype(), watchdog_timeout_us=40_000)
        dc.to_toml(path)
        path.write_text(path.read_text() + "\n[limits]\nmax_missed_reads = 20\nmax_consecutive_overruns = 0\n")
        back = D.DeviceConfig.from_toml(path)
        assert back.limits == {"max_missed_reads": 20, "max_consecutive_overruns": 0}
        resolved = back.resolve()["limits"]
        assert resolved == dict(D.default_limits(), max_missed_reads=20, max_consecutive_overruns=0)
        dev = D.connect(device_config=path, spring="sdm", clock="stepped")
        run = dev.run("gear_position", 0.1, reference=0.0, stiffness=985.0)
        assert run.completed and run.link["device_watchdog_us"] == 40_000
        last = _exit_line(emu)
    (saved,) = (tmp_path / "runs").glob("fig13_fast_device-*.json")
    meta = vssea.Run.load(saved).params
    assert meta["link"]["device_watchdog_us"] == 50_000, meta["link"]
    assert "watchdog not tripped" in last


def test_a_bad_partial_limits_table_names_the_field(tmp_path):
    dc = D.DeviceConfig("127.0.0.1:5005", actuator=vssea.ActuatorConfig.paper_prototype())
    with pytest.raises(D.DeviceConfigError, match="limits.max_speed: unknown field"):
        dc.limits = {"max_speed": 1.0}
    with pytest.raises(D.DeviceConfigError, match="limits.max_missed_reads = 0 is outside"):
        dc.limits = {"max_missed_reads": 0}


def test_binding_an_address_other_hosts_reach_without_a_key_warns():
    r = cli("emulate", "--addr", "0.0.0.0:0", "--seconds", "0.05", "--spring", "sdm")
    assert r.returncode == 0, r.stderr
    assert re.search(r"warning: 0\.0\.0\.0:0 is reachable from other machines and no --key-file is given", r.stderr), r.stderr
    quiet = cli("emulate", "--addr", "127.0.0.1:0", "--seconds", "0.05", "--spring", "sdm")
    assert "warning" not in quiet.stderr
