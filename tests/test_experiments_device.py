"""``vssea.experiments.run(..., simulator=device)``: a named experiment runs unchanged through the
real-time runner, on ``Device("sim")`` and on ``vssea emulate`` in a second process, and comes
back as a :class:`vssea.Run` with the device's run-log channels (the names shared with a
simulated run mean the same and have the same units) plus the timing channels; the run saves
and reloads bit for bit."""

import numpy as np
import pytest
from test_emulator import EmulatorProcess

import vssea
from vssea import device as D
from vssea import experiments as E

SPRING = "sdm"
SHARED = ("t", "ref", "meas_q_g", "meas_q_l", "error", "tau_m", "i_m1_cmd", "i_m2_cmd")
TIMING = ("period", "lateness", "compute", "read_io", "write_io", "overrun", "missed")
SHORT = {"hold": 0.2, "start": 0.2, "frequency": 2.0}  # fig13 fast, 0.9 s


def _bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def _round_trip(run, path):
    run.save(path)
    back = vssea.Run.load(path)
    assert list(back.channels) == list(run.channels)
    for name, a in run.channels.items():
        np.testing.assert_array_equal(_bits(back[name]), _bits(a), err_msg=name)
    assert back.metadata() == run.metadata()
    return back


def test_named_experiment_on_the_sim_device_is_the_simulation(tmp_path):
    dev = D.Device("sim", spring=SPRING, clock="stepped")
    run = E.run("fig13", variant="fast", simulator=dev, spring=SPRING, **SHORT)
    sim = E.run("fig13", variant="fast", spring=SPRING, **SHORT)
    assert run.source == "device:sim" and (run.experiment, run.mode, run.variant) == ("fig13", None, "fast")
    assert run.params["frequency"] == 2.0 and run.params["device"]["stop"] == "completed"
    assert run.spec == sim.spec and run.rows == sim.rows
    # Free run on the simulated backend: the loop is the simulation, bit for bit; same units.
    for ch in SHARED:
        np.testing.assert_array_equal(run[ch], sim[ch], err_msg=ch)
        assert run.units[ch] == sim.units[ch], ch
    assert all(run.units[ch] in ("s", "0/1") for ch in TIMING) and set(TIMING) <= set(run.channels)
    _round_trip(run, tmp_path / "sim_device")


def test_named_experiment_on_the_emulator(tmp_path):
    # Both on the stepped link clock: the same run under any load, with the default limits.
    with EmulatorProcess("--spring", SPRING, "--clock", "stepped") as emu:
        dev = D.connect(emu.address, clock="stepped")
        run = E.run("fig13", variant="fast", simulator=dev, **SHORT)
        emu.stop()
    dev_meta = run.params["device"]
    assert run.source == f"device:udp:{emu.address}" and dev_meta["stop"] == "completed", dev_meta
    assert dev_meta["rows"] == dev_meta["executed"] + dev_meta["missed"] == run.rows == 900
    assert run.params["link"]["sent"] > 0 and np.all(np.isfinite(run["period"][run["missed"] == 0][1:]))
    back = _round_trip(run, tmp_path / "udp_device")
    assert back.params["device"]["timing"]["period"]["count"] == dev_meta["timing"]["period"]["count"]


def test_config_changes_are_refused_on_a_device():
    with pytest.raises(vssea.ScenarioError, match=r"config.\* changes \(leaf.thickness\) cannot be applied on a device"):
        E.run("fig13", simulator=D.Device("sim", spring=SPRING), **{"config.leaf.thickness": 0.0016})
    with pytest.raises(TypeError, match="takes a SimResult or a DeviceResult"):
        vssea.Run.from_sim(object(), vssea.ActuatorConfig.paper_prototype())
