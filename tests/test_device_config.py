"""The bench's device configuration file (``vssea_core::link::device::DeviceConfig``) from Python:
``vssea.DeviceConfig`` round-trips exactly through TOML, rejects unknown fields and bad values
naming them (with the line of a TOML error), resolves its defaults like the core, and
configures ``vssea.device.connect`` / ``vssea run --device-config``. The end-to-end test
calibrates ``vssea emulate`` (encoders offset from power-up) with ``vssea calibrate --save``,
then runs an experiment from the saved file on the same emulator (each host process is a new
session of the device)."""

import subprocess
import sys

import pytest
from test_emulator import EmulatorProcess

import vssea
from vssea import device as D

OFFSET = (1000, -2000, 300_000)


def _full(tmp_path):
    cfg = vssea.ActuatorConfig.paper_prototype()
    cal = vssea._core.default_calibration(cfg)
    cal["zero_counts"] = [12, -34, 5_678_901]
    return D.DeviceConfig(
        "127.0.0.1:5005",
        actuator=cfg,
        calibration=cal,
        limits=D.default_limits(cfg),
        homing=dict(D.default_homing(), toward="min"),
    )


def test_round_trip_is_exact(tmp_path):
    dc = _full(tmp_path)
    path = dc.to_toml(tmp_path / "device.toml")
    back = D.DeviceConfig.from_toml(path)
    assert back == dc and back.to_toml_string() == dc.to_toml_string()
    assert back.path == path and back.base_dir == tmp_path
    assert back.calibration["zero_counts"] == [12, -34, 5_678_901] and back.homing["toward"] == "min"
    assert back.limits == D.default_limits(back.actuator) and back.actuator == vssea.ActuatorConfig.paper_prototype()
    # A minimal file: the actuator from its own file, every section defaulted as the core does.
    vssea.ActuatorConfig.paper_prototype().to_toml(str(tmp_path / "actuator.toml"))
    (tmp_path / "min.toml").write_text(
        'actuator_file = "actuator.toml"\n\n[link]\naddress = "127.0.0.1:5005"\nperiod_us = 1000\n'
        "read_timeout_us = 500\nwatchdog_timeout_us = 5000\n"
    )
    m = D.DeviceConfig.from_toml(tmp_path / "min.toml")
    assert m.calibration is None and m.limits is None and m.homing is None and m.actuator is None
    r = m.resolve()
    assert r["actuator"] == vssea.ActuatorConfig.paper_prototype() and not r["calibrated"]
    assert r["limits"] == D.default_limits() and r["homing"] == D.default_homing()
    assert r["calibration"]["zero_counts"] == [0, 0, 0]
    assert D.DeviceConfig.from_toml_string(m.to_toml_string()) == m


def test_unknown_fields_and_bad_values_are_named(tmp_path):
    text = _full(tmp_path).to_toml_string()
    cases = [
        ("period_us = 1000", "perod_us = 1000", ["perod_us", "line"]),
        ("max_missed_reads = 5", "max_missed_reads = 5\nmax_speed = 1.0", ["max_speed"]),
        ("read_timeout_us = 800", "read_timeout_us = 5000", ["link.read_timeout_us = 5000"]),
        ("current = 0.5", "current = 5.0", ["homing.current = 5"]),
        ('address = "127.0.0.1:5005"', 'address = "nowhere"', ['link.address = "nowhere"']),
        ("gear_ratio = 100.0", "gear_ratio = 0.0", ["calibration.gear_ratio = 0"]),
    ]
    for old, new, want in cases:
        assert old in text, old
        with pytest.raises(D.DeviceConfigError) as e:
            D.DeviceConfig.from_toml_string(text.replace(old, new, 1))
        assert all(w in str(e.value) for w in want), (new, str(e.value))
        assert isinstance(e.value, vssea.ConfigError)
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("[link]", "[link\n", 1))
    with pytest.raises(D.DeviceConfigError, match=r"at line \d+, column \d+"):
        D.DeviceConfig.from_toml(bad)
    with pytest.raises(OSError, match="nope.toml"):
        D.DeviceConfig.from_toml(tmp_path / "nope.toml")
    # Assigning a section checks it like the file does.
    dc = _full(tmp_path)
    with pytest.raises(
        D.DeviceConfigError, match="limits.max_speed: unknown field; allowed: max_consecutive_overruns, max_current"
    ):
        dc.limits = dict(D.default_limits(), max_speed=1.0)
    with pytest.raises(D.DeviceConfigError, match="limits.max_deflection = -1"):
        dc.limits = dict(D.default_limits(), max_deflection=-1.0)
    with pytest.raises(D.DeviceConfigError, match="calibration: missing field `current_scale`"):
        dc.calibration = {"rad_per_count": [1e-3] * 3, "gear_ratio": 100.0, "zero_counts": [0, 0, 0]}
    assert dc == _full(tmp_path), "a rejected assignment changes nothing"


def test_connect_takes_a_device_config(tmp_path):
    dc = _full(tmp_path)
    link = dc.link
    link.update(address="127.0.0.1:6001", period_us=2000, read_timeout_us=700)
    dc.link = link
    dc.to_toml(tmp_path / "device.toml")
    dev = D.connect(device_config=tmp_path / "device.toml")
    assert dev.backend.address == "127.0.0.1:6001" and dev.backend.timeout == pytest.approx(7e-4)
    assert dev.calibration == dc.calibration and dev.limits == dc.limits and dev.homing["toward"] == "min"
    assert dev.device_config == dc and D.connect("127.0.0.1:6002", device_config=dc).backend.address == "127.0.0.1:6002"
    # The device's period is the scenario's.
    with pytest.raises(vssea.ScenarioError, match="dt = 0.001 s differs from the device's link.period_us = 2000"):
        dev.run("gear_position", 0.1)
    other = vssea.ActuatorConfig.paper_prototype().replace({"leaf.thickness": 0.0016})
    with pytest.raises(D.DeviceConfigError, match="differs from the device configuration's"):
        D.connect(device_config=dc, config=other)
    # The dict form still works.
    d = D.connect("127.0.0.1:6003", device_config={"link": {"read_timeout_us": 500}, "limits": {"max_link_speed": 3.0}})
    assert d.backend.timeout == pytest.approx(5e-4) and d.limits == {"max_link_speed": 3.0}


def test_save_the_calibration_into_the_file(tmp_path):
    sim = vssea.Simulator(spring="sdm")
    dc = D.DeviceConfig("127.0.0.1:5005", actuator=sim.config)
    dc.to_toml(tmp_path / "device.toml")
    dev = D.Device("sim", spring="sdm", clock="stepped", device_config=tmp_path / "device.toml")
    res = dev.calibrate(encoder_offset=OFFSET, save=True, out=None)
    assert res.saved == str(tmp_path / "device.toml")
    back = D.DeviceConfig.from_toml(tmp_path / "device.toml")
    assert back.calibration == res.calibration and back.calibration["zero_counts"][:2] == list(OFFSET[:2])
    assert back.actuator == sim.config, "the rest of the file is kept"


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "vssea.cli", *args], capture_output=True, text=True, timeout=120)


def test_cli_calibrates_into_the_file_and_runs_from_it(tmp_path):
    path = tmp_path / "device.toml"
    offset = ",".join(map(str, OFFSET))
    with EmulatorProcess("--spring", "sdm", "--encoder-offset", offset, "--clock", "stepped") as emu:
        D.DeviceConfig(emu.address, actuator=vssea.ActuatorConfig.paper_prototype()).to_toml(path)
        r = _cli("calibrate", "--device-config", str(path), "--save", "--clock", "stepped")
        assert r.returncode == 0, r.stderr
        assert [ln.split(":")[0] for ln in r.stdout.splitlines() if ln.startswith("step")] == [f"step {i}/4" for i in range(1, 5)]
        zero = D.DeviceConfig.from_toml(path).calibration["zero_counts"]
        assert zero[:2] == list(OFFSET[:2]) and abs(zero[2] - OFFSET[2]) <= 2, zero
        # The same emulator, a new host process: the run from the file reads calibrated angles.
        r = _cli(
            "run", "fig13", "--variant", "fast", "--set", "hold=0.1", "--set", "start=0.1", "--set", "frequency=2.0",
            "--device", emu.address, "--device-config", str(path), "--out", str(tmp_path), "--quiet",
            "--clock", "stepped",
        )  # fmt: skip
        emu.stop()
    assert r.returncode == 0, r.stdout + r.stderr
    (saved,) = (tmp_path / "runs").glob("fig13_fast_device-*.json")
    run = vssea.Run.load(saved)
    assert run.experiment == "fig13" and run.variant == "fast"
    assert run.params["device"]["stop"] == "completed"
    x_max = vssea.ActuatorConfig.paper_prototype()["rollers.max"]
    assert abs(run["meas_q_l"][0]) < 1e-3 and abs(run["meas_x_r"][0] - x_max) < 1e-3, (run["meas_q_l"][0], run["meas_x_r"][0])
    # A missing file is one line naming it.
    bad = _cli("calibrate", "--device-config", str(tmp_path / "missing.toml"))
    assert bad.returncode == 2 and "missing.toml" in bad.stderr and "Traceback" not in bad.stderr
