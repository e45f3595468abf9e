"""The scenario runner from Python: the channel table, shapes, determinism, the same bits as the Rust
API (the golden-hash scenario), the GIL released, named errors, and the paper's experiments."""

from __future__ import annotations

import math
import pathlib
import re
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vssea
from vssea import profiles
from vssea.simulation import FAULT_NAMES, MODES, decode_faults

ROOT = pathlib.Path(__file__).resolve().parent.parent

SOFT, STIFF = 21.0, 985.0


@pytest.fixture(scope="module")
def sim(config, torque_map):
    return vssea.Simulator(config, map=torque_map)


@pytest.fixture(scope="module")
def sdm(config):
    return vssea.Simulator(config, spring="sdm")


def fnv1a(data: np.ndarray) -> int:
    """FNV-1a over the little-endian bytes of every value, in buffer order (as golden_hash.rs)."""
    h = 0xCBF29CE484222325
    for b in np.ascontiguousarray(data, dtype="<f8").tobytes():
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def committed_hash(name: str) -> int:
    text = (ROOT / "crates" / "vssea-core" / "tests" / "golden_hash.rs").read_text()
    m = re.search(rf"const {name}: u64 = (0x[0-9a-fA-F_]+);", text)
    assert m, f"{name} not found in golden_hash.rs"
    return int(m.group(1).replace("_", ""), 16)


def rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(v))))


# ---------------------------------------------------------------------------------------------
# The channel table


def test_channel_table_names_units_and_meaning():
    names = [c[0] for c in vssea.CHANNELS]
    assert len(names) == len(set(names)) == len(vssea._core.CHANNELS)
    assert all(isinstance(u, str) and u and d for _, u, d in vssea.CHANNELS)
    units = dict((n, u) for n, u, _ in vssea.CHANNELS)
    # Every state, command, current, spring torque, stiffness, deflection and energy flow.
    expected = {
        "t": "s",
        "q_g": "rad",
        "w_g": "rad/s",
        "q_l": "rad",
        "w_l": "rad/s",
        "q_m2": "rad",
        "w_m2": "rad/s",
        "x_r": "m",
        "deflection": "rad",
        "tau_m": "Nm",
        "tau_m2": "Nm",
        "i_m1_cmd": "A",
        "i_m1": "A",
        "i_m2_cmd": "A",
        "i_m2": "A",
        "tau_s": "Nm",
        "stiffness": "Nm/rad",
        "stiffness_zero": "Nm/rad",
        "axial_force": "N",
        "tau_s_dis": "Nm",
        "tau_l": "Nm",
        "spring_energy": "J",
        "kinetic_energy": "J",
        "m1_mech_energy": "J",
        "m1_elec_energy": "J",
        "m2_mech_energy": "J",
        "m2_elec_energy": "J",
        "load_work": "J",
    }
    for name, unit in expected.items():
        assert units[name] == unit, name
    assert names[0] == "t" and names[-1] == "faults"


def test_result_shapes_views_and_time(sdm):
    r = sdm.run("gear_position", 0.25, reference=0.1)
    assert r.data.shape == (len(vssea.CHANNELS), 250) and r.data.dtype == np.float64
    assert r.data.flags.c_contiguous and r.ticks == 250
    assert list(r.channels) == [c[0] for c in vssea.CHANNELS]
    for i, (name, unit, _) in enumerate(vssea.CHANNELS):
        assert np.shares_memory(r[name], r.data) and r[name] is r.channels[name]
        np.testing.assert_array_equal(r[name], r.data[i])
        assert r.units[name] == unit
    # t = tick * dt, never accumulated.
    np.testing.assert_array_equal(r.t, np.arange(250) * 1e-3)
    assert r.window("t", 0.1, 0.2).size == 100
    r2 = sdm.run("gear_position", 0.25, reference=0.1, dt=2e-3, substeps=20)
    assert r2.ticks == 125 and r2.t[-1] == 124 * 2e-3
    assert sdm.run("off", 0.0).data.shape == (len(vssea.CHANNELS), 0)
    assert set(r.final_state) == {"q_m1", "w_m1", "q_l", "w_l", "q_m2", "w_m2"}


def test_faults_are_named(sdm):
    r = sdm.run("gear_position", 0.2, reference=1.0)  # a 1 rad step saturates motor 1
    assert "control_saturated" in r.faults and "current_limit_m1" in r.faults
    assert decode_faults(r.fault_bits) == r.faults
    per_tick = np.bitwise_or.reduce(r["faults"].astype(np.int64))
    assert per_tick == r.fault_bits
    assert [n for n, _ in FAULT_NAMES] == list(decode_faults(sum(b for _, b in FAULT_NAMES)))


# ---------------------------------------------------------------------------------------------
# Determinism and the same bits as the Rust API


def golden_scenario(config, with_map: bool) -> vssea.SimResult:
    """crates/vssea-core/tests/golden_hash.rs::scenario_hash, from Python."""
    if with_map:
        s = vssea.Simulator(config, map=vssea.TorqueMap.build(config, nx=32, nq=32))
    else:
        s = vssea.Simulator(config, spring="sdm")
    return s.run(
        "link_position",
        0.4,
        reference=profiles.one_minus_cos(0.3, 1.0, offset=0.0, start=0.05),
        stiffness=profiles.ramp(0.0, 0.4, 985.0, 400.0),
        load=profiles.sine(2.0, 3.0, offset=1.0, phase=0.5, start=0.1),
        motor1_disturbance=profiles.step(0.2, 0.02),
        motor2_disturbance=profiles.sine(0.01, 5.0),
        sensors={"angle_noise": 0.4, "current_noise": 0.02},
        seed=42,
    )


@pytest.mark.parametrize(("with_map", "name"), [(False, "GOLDEN_LOOP"), (True, "GOLDEN_WITH_MAP")])
def test_python_gives_the_rust_golden_bits(config, with_map, name):
    r = golden_scenario(config, with_map)
    assert r.data.size == len(vssea.CHANNELS) * 400
    h = fnv1a(r.data)
    assert h == committed_hash(name), f"{name}: Python run hashes to {h:#018x}"


def test_same_inputs_same_bits(sim):
    kw = dict(
        reference=profiles.sine(0.3, 2.0),
        stiffness=profiles.ramp(0.0, 1.0, 900.0, 100.0),
        load=np.linspace(0.0, 3.0, 1000),
        sensors={"angle_noise": 0.3, "current_noise": 0.01},
    )
    a = sim.run("link_position", 1.0, seed=7, **kw)
    b = sim.run("link_position", 1.0, seed=7, **kw)
    assert a.data.tobytes() == b.data.tobytes()
    c = sim.run("link_position", 1.0, seed=8, **kw)
    assert not np.array_equal(a["meas_q_l"], c["meas_q_l"])


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-50.0, 50.0, allow_subnormal=True), min_size=1, max_size=200))
def test_sample_profiles_cross_bit_exactly(sdm, values):
    r = sdm.run("torque", len(values) * 1e-3, reference=values, motor2_mode="off")
    np.testing.assert_array_equal(r["ref"], np.asarray(values))


@pytest.mark.wallclock
def test_the_gil_is_released(sdm):
    """While one thread runs a long scenario, another keeps running Python: the longest pause of
    the main thread is far shorter than the Rust call. Opt-in wall-clock tier: the pauses are the
    scheduler's as much as the GIL's, so a loaded machine can fail it without a fault in vssea
    (the default tier keeps the deterministic half: threads give the same results)."""
    inside = {}

    def work():
        t0 = time.perf_counter()
        inside["result"] = sdm.run("link_position", 60.0, reference=profiles.sine(0.2, 1.0), stiffness=300.0)
        inside["time"] = time.perf_counter() - t0

    th = threading.Thread(target=work)
    last = time.perf_counter()
    longest = 0.0
    th.start()
    while th.is_alive():
        now = time.perf_counter()
        longest = max(longest, now - last)
        last = now
    th.join()
    assert inside["time"] > 0.03, "the scenario is too short to tell"
    assert longest < 0.5 * inside["time"], (longest, inside["time"])


def test_threads_give_the_same_results(sdm):
    specs = [dict(reference=profiles.sine(0.1 * (i + 1), 1.0), stiffness=200.0 + 100 * i) for i in range(4)]
    serial = [sdm.run("gear_position", 2.0, **kw).data for kw in specs]
    out: list = [None] * len(specs)

    def work(i):
        out[i] = sdm.run("gear_position", 2.0, **specs[i]).data

    threads = [threading.Thread(target=work, args=(i,)) for i in range(len(specs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for a, b in zip(serial, out, strict=True):
        assert a.tobytes() == b.tobytes()


# ---------------------------------------------------------------------------------------------
# Errors


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        (dict(mode="position"), ["unknown variant", "position"]),
        (dict(foo=1), ["unknown field `foo`"]),
        (dict(duration=-1.0), ["scenario.duration", "-1"]),
        (dict(duration=math.nan), ["scenario.duration", "NaN"]),
        (dict(duration="long"), ["duration", "long"]),
        (dict(dt=0.0), ["scenario.dt"]),
        (dict(duration=1e5), ["scenario.ticks", str(vssea._core.MAX_TICKS)]),
        (dict(substeps=0), ["plant.substeps"]),
        (dict(gains=(math.nan, 0.0, 0.0)), ["pid.kp"]),
        (dict(gains={"kp": 1.0, "ki": 0.0}), ["missing field `kd`"]),
        (dict(output_limit=-1.0), ["pid.output_limit"]),
        (dict(reference=profiles.ramp(1.0, 1.0, 0.0, 1.0)), ["scenario.reference"]),
        (dict(load={"kind": "square", "value": 1.0}), ["square"]),
        (dict(load={"kind": "step", "time": 1.0, "afterr": 2.0}), ["afterr"]),
        (dict(stiffness=[1.0, math.inf]), ["scenario.stiffness"]),
        (dict(wall={"angle": 0.0, "stiffness": -1.0, "damping": 0.0}), ["wall.stiffness"]),
        (dict(initial={"roller": 1.0}), ["scenario.initial.roller"]),
        (dict(sensors={"velocity_cutoff": 0.0}), ["sensors.velocity_cutoff"]),
        (dict(plant={"current_limit": "sometimes"}), ["sometimes"]),
        (dict(plant={"friction_speed": 0.0}), ["plant.friction_speed"]),
        (dict(spring="springy"), ["springy"]),
        (dict(spring={"linear": -5.0}), ["plant.spring.stiffness"]),
    ],
)
def test_bad_scenarios_raise_named_errors(sdm, kwargs, words):
    args = {"mode": "gear_position", "duration": 0.1, **kwargs}
    with pytest.raises(vssea.ScenarioError) as e:
        sdm.run(**args)
    assert isinstance(e.value, vssea.VsseaError) and isinstance(e.value, ValueError)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_python_side_errors_are_scenario_errors(sdm):
    with pytest.raises(vssea.ScenarioError, match="one-dimensional"):
        sdm.run("torque", 0.1, reference=np.zeros((2, 2)))
    with pytest.raises(vssea.ScenarioError, match="reference"):
        sdm.run("torque", 0.1, reference=object())
    with pytest.raises(vssea.ScenarioError, match="gains"):
        sdm.run("torque", 0.1, gains=(1.0, 2.0))
    with pytest.raises(vssea.ScenarioError, match="unknown experiment"):
        sdm.experiment("fig99")


def test_map_must_match_the_configuration(config, torque_map):
    other = config.replace({"leaf.thickness": 0.0014})
    with pytest.raises(vssea.MapError, match="different actuator configuration: its spring differs"):
        vssea.Simulator(other, map=torque_map).run("off", 0.1)
    # A spring model without the map never looks at it.
    vssea.Simulator(other, map=torque_map, spring="sdm").run("off", 0.1)


def test_a_map_serves_every_configuration_with_its_spring(config, torque_map):
    """Inertias, friction, damping and efficiencies do not enter the map: a configuration that
    differs only in them runs on the same map, bit for bit as on a map built from itself."""
    other = config.replace({"link.inertia": 0.05, "vsam.relative_damping": 2.5, "ball_screw.efficiency": 0.9})
    kw = dict(reference=0.3, stiffness=200.0, load=vssea.profiles.step(0.3, 3.0))
    shared = vssea.Simulator(other, map=torque_map).run("link_position", 0.6, **kw)
    own = vssea.Simulator(other, map=vssea.TorqueMap.build(other)).run("link_position", 0.6, **kw)
    np.testing.assert_array_equal(shared.data.view(np.uint64), own.data.view(np.uint64))
    base = vssea.Simulator(config, map=torque_map).run("link_position", 0.6, **kw)
    assert not np.array_equal(base["q_l"], shared["q_l"])  # the changed fields did act


_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**70), 2**70),
    st.text(max_size=5),
    st.booleans(),
    st.none(),
    st.lists(st.floats(-1e3, 1e3), max_size=3),
    st.dictionaries(st.sampled_from(["kind", "value", "kp", "ki", "kd", "x", "linear"]), st.floats(-10, 10), max_size=3),
)
_keys = st.sampled_from(
    ["dt", "substeps", "gains", "output_limit", "integral_limit", "derivative", "motor2_mode", "reference", "stiffness"]
    + ["load", "wall", "initial", "spring", "sensors", "plant", "motor2_gains", "bogus"]
)


@settings(max_examples=150, deadline=None)
@given(mode=st.sampled_from([*MODES, "nope"]), duration=st.floats(-1.0, 0.05), extra=st.dictionaries(_keys, _values, max_size=4))
def test_nothing_panics_across_the_boundary(sdm, mode, duration, extra):
    """Any spec either runs or raises a VsseaError (a Rust panic would surface as PanicException)."""
    try:
        r = sdm.run(mode, duration, **extra)
    except vssea.VsseaError:
        return
    assert r.data.shape[0] == len(vssea.CHANNELS)


# ---------------------------------------------------------------------------------------------
# Energy channels


def test_energy_channels_mean_what_they_say(config, sdm):
    k = 300.0
    r = sdm.run(
        "gear_position",
        2.0,
        reference=profiles.sine(0.3, 1.0),
        load=profiles.sine(2.0, 2.0),
        stiffness=profiles.sine(50.0, 0.5, offset=250.0),
    )
    dt = 1e-3
    ideal = sdm.run(
        "gear_position",
        2.0,
        reference=profiles.sine(0.3, 1.0),
        load=profiles.sine(2.0, 2.0),
        stiffness=profiles.sine(50.0, 0.5, offset=250.0),
        plant={"motor_model": "current_source"},
    )
    for m, i in (("m1", "i_m1"), ("m2", "i_m2")):
        # Electrical = back-EMF work + copper loss: the back-EMF constant over the torque constant
        # times the mechanical work, plus R i^2 accumulated over the ticks before row k. With the
        # ideal driver the current is constant over a tick, so the copper loss is R i^2 dt exactly.
        res, ke_kt = (
            config[f"motor{m[1]}.resistance"],
            1 / (config[f"motor{m[1]}.speed_constant"] * config[f"motor{m[1]}.torque_constant"]),
        )
        copper = ideal[f"{m}_elec_energy"] - ke_kt * ideal[f"{m}_mech_energy"]
        loss = np.concatenate([[0.0], np.cumsum(res * ideal[i][:-1] ** 2 * dt)])
        np.testing.assert_allclose(copper, loss, rtol=1e-9, atol=1e-12)
        # With the current loop the current varies over a tick: its copper loss is at least that
        # of its mean (Cauchy-Schwarz), and close to it.
        copper = np.diff(r[f"{m}_elec_energy"] - ke_kt * r[f"{m}_mech_energy"])
        floor = res * r[i][:-1] ** 2 * dt
        assert np.all(copper >= floor * (1 - 1e-9) - 1e-15)
        assert copper.sum() < 1.2 * floor.sum()
    assert np.ptp(r["m2_mech_energy"]) > 0 and np.all(r["spring_energy"] >= 0)
    lin = vssea.Simulator(config, spring={"linear": k}).run("torque", 0.5, reference=profiles.step(0.1, 5.0), motor2_mode="off")
    np.testing.assert_allclose(lin["spring_energy"], 0.5 * k * lin["deflection"] ** 2, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(lin["tau_s"], k * lin["deflection"], rtol=1e-12, atol=1e-15)
    assert np.all(lin["stiffness"] == k)


# ---------------------------------------------------------------------------------------------
# The paper's experiments, from Python (their full checks are in tests/paper_experiments.rs)


def test_every_named_experiment_runs(sim):
    assert len(vssea.EXPERIMENTS) >= 16
    for name in vssea.EXPERIMENTS:
        r = sim.experiment(name)
        assert r.ticks == round(r.spec["duration"] / 1e-3), name
        assert np.all(np.isfinite(r.data)), name


@pytest.mark.parametrize(("name", "k", "load"), [("fig9_soft", SOFT, 5.0), ("fig9_stiff", STIFF, 15.0)])
def test_fig9_gear_pid_holds_and_the_link_deflects_by_load_over_stiffness(sim, name, k, load):
    r = sim.experiment(name)
    assert np.max(np.abs(r.window("deflection", 1.5, 2.0))) < 1e-4
    assert abs(r["q_g"][-1] - math.pi / 2) < 1.5 * load / 15000 + 1e-4
    q = r["deflection"][-1]
    assert q < 0 and abs(abs(q) / (load / k) - 1) < 0.1, q
    assert np.ptp(r.window("deflection", 4.0, 4.5)) < 1e-3


def test_fig11_stiff_follows_1_hz_without_the_torque_limit(sim):
    limited = sim.experiment("fig11_stiff_fast")
    assert "control_saturated" in limited.faults
    # Without the drivers' limits: no current limit, and an ideal current source (no supply voltage).
    free = sim.experiment(
        "fig11_stiff_fast", output_limit=math.inf, plant={"current_limit": "none", "motor_model": "current_source"}
    )
    assert free.spec["output_limit"] == "inf"
    err = np.max(np.abs(free.window("error", 1.0, 2.5)))
    assert err < 0.03 * 2 * math.pi < np.max(np.abs(limited.window("error", 1.0, 2.5)))


def test_fig12_the_link_presses_the_wall_with_the_spring_torque(sim):
    r = sim.experiment("fig12_stiff")
    tau_s, wall = r["tau_s"][-1], r["tau_wall"][-1]
    assert -tau_s > 0 and abs(wall - tau_s) < 0.02 * abs(tau_s)
    assert "wall_contact" in r.faults


def test_fig13_motor2_holds_at_no_current_and_modulates_within_a_second(sim):
    slow, fast = sim.experiment("fig13_slow"), sim.experiment("fig13_fast")
    for r, f in ((slow, 0.1), (fast, 1.0)):
        assert rms(r.window("i_m2", 0.0, 1.0)) < 0.05
        assert rms(r.window("i_m2", 1.5 + 1 / f, 2.0 + 1 / f)) < 0.05
        assert np.max(np.abs(r["tau_s_dis"])) < 1e-9
    i_slow = rms(slow.window("i_m2", 1.0, 11.0))
    i_fast = rms(fast.window("i_m2", 1.0, 2.0))
    assert i_slow < 0.2 and i_fast > 5 * i_slow
    k = fast.window("stiffness_zero", 1.0, 1.5)
    assert k[0] < 1.05 * SOFT and k[-1] > 0.95 * STIFF


def test_fig14_motor2_current_bounded_and_larger_when_soft(sim, config):
    soft, stiff = sim.experiment("fig14_soft"), sim.experiment("fig14_stiff")
    i_soft, i_stiff = soft.window("i_m2", 2.0, 4.0), stiff.window("i_m2", 2.0, 4.0)
    cont = config["motor2.current_continuous"]
    assert np.max(np.abs(i_soft)) < cont and np.max(np.abs(i_stiff)) < cont
    assert rms(i_soft) > 2 * rms(i_stiff)
    # Equal output torque: the references add Eq. 14's P offset (5 Nm / Kp), so both modes settle at 5 Nm.
    assert abs(abs(soft["tau_s"][1999]) / 5.0 - 1) < 0.05
    assert abs(abs(stiff["tau_s"][1999]) / 5.0 - 1) < 0.05


def test_stiffness_control_at_the_deflection_tracks_the_local_stiffness(sim):
    """``motor2_mode="stiffness_at_deflection"``: the reference is the local stiffness at the measured
    deflection (the map's inverse in both arguments); the zero-deflection mode sets the stiffness at
    q = 0 instead, which at 0.08 rad differs from the local one by several percent."""
    wall = {"angle": 0.0, "stiffness": 1e5, "damping": 100.0, "side": "below"}
    k = profiles.one_minus_cos(-105.0, 0.5, offset=300.0, start=0.5, cycles=0.5)  # 300 -> 90 Nm/rad, smoothly
    kw = dict(reference=-0.08, initial={"gear": -0.08}, stiffness=k, wall=wall)
    at = sim.run("gear_position", 2.0, motor2_mode="stiffness_at_deflection", **kw)
    zero = sim.run("gear_position", 2.0, motor2_mode="stiffness", **kw)
    assert "unsafe_deflection" not in at.faults
    sel = at.t > 0.3
    assert np.max(np.abs(at["stiffness"][sel] / at["ref_stiffness"][sel] - 1)) < 5e-3
    assert np.max(np.abs(zero["stiffness_zero"][sel] / zero["ref_stiffness"][sel] - 1)) < 5e-3
    assert np.max(np.abs(zero["stiffness"][sel] / zero["ref_stiffness"][sel] - 1)) > 0.03
