"""Bad input never hangs, never confuses: every public elastica / Vsam / TorqueMap / config call, over
the whole float range (subnormals, +-0, 1e-300, 1e300, NaN, inf) and with wrong types, returns a result
or raises a named vssea error; the inputs that used to hang or mislead are kept as regressions.

The bound on the work of each call is the core's (a counted number of Carlson duplication steps,
`crates/vssea-core/tests/bounded.rs`); here a call that never returned would hang the test run, and every
hypothesis example is run in a worker thread that must finish (joined with a generous limit that is a
safety net, not a measurement: the calls take microseconds)."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vssea
from vssea import elastica

EXTREMES = [0.0, -0.0, 5e-324, 2.2250738585072014e-308, 1e-300, 1e-12, 0.5, 0.99, 1.0, 1e4, 1e300, math.inf, -math.inf, math.nan]
ANY = st.one_of(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True), st.sampled_from(EXTREMES))


def returns(fn, *args):
    """``fn(*args)``: its result, or the vssea error it raised (anything else fails the test)."""
    out = {}

    def call():
        try:
            out["value"] = fn(*args)
        except vssea.VsseaError as e:
            out["error"] = e
        except BaseException as e:  # noqa: BLE001 - recorded and asserted below
            out["other"] = e

    t = threading.Thread(target=call, daemon=True)
    t.start()
    t.join(60)
    assert not t.is_alive(), f"{fn.__name__}{args} did not return"
    assert "other" not in out, f"{fn.__name__}{args} raised {type(out['other']).__name__}: {out['other']}"
    if "error" in out:
        msg = str(out["error"])
        assert len(msg) > 15 and "NaN is outside the allowed range [0, 1" not in msg[:5], msg
    return out.get("value"), out.get("error")


# ---------------------------------------------------------------------------------------------
# The inputs of the report


@pytest.mark.parametrize("y", [1e5, 1e6, 1e15, 1e300])
def test_deflections_out_of_reach_return_a_named_error(y):
    _, e = returns(elastica.load_for_deflection, y)
    assert isinstance(e, vssea.ElasticaError)
    assert str(e).startswith(
        f"y = {y:g}".replace("e+", "e") if y >= 1e16 else f"y = {y:g}"
    ) or "is outside the allowed range [0, 0.99414" in str(e)
    assert "0.99414" in str(e)


def test_inputs_that_used_to_hang_return():
    t, e = returns(elastica.tip_load, 5e-324)
    assert e is None and t.y >= 0.0
    a, e = returns(elastica.load_for_deflection, 4.65388791e-243, 1.3234449903626064e-103)
    assert e is None and a == pytest.approx(3 * 4.65388791e-243, rel=1e-15)
    a, e = returns(elastica.load_for_deflection, 2.2250738585072014e-308, 2.16e-37)
    assert e is None and a == pytest.approx(3 * 2.2250738585072014e-308, rel=1e-15)


def test_messages_do_not_contradict_the_input(vsam):
    a = elastica.load_for_deflection(0.99)  # reachable: alpha <= 1e4 bends the tip to 0.9941
    assert elastica.tip_load(a).y == pytest.approx(0.99, abs=1e-13)
    assert elastica.load_for_deflection(5e-324) > 0.0
    with pytest.raises(vssea.ElasticaError, match=r"^y = 0\.999 is outside the allowed range \[0, 0\.99414"):
        elastica.load_for_deflection(0.999)
    with pytest.raises(vssea.ElasticaError, match=r"^x_r = 0 is outside the allowed range \[0\.0015, 0\.1\]$"):
        vsam.ldm(0.0, 0.1)
    with pytest.raises(vssea.ElasticaError) as e:
        elastica.load_for_deflection(5e-324 * 0 + math.nan)
    assert "y = nan" in str(e.value).lower() and "[0, inf)" in str(e.value)


def test_tiny_loads_match_linear_theory():
    # Euler-Bernoulli: y = F L^3 / 3EI (lateral part), tip slope F L^2 / 2EI, clamp moment F L.
    for alpha in (1e-14, 1e-12, 1e-9, 1e-7):
        for beta in (-1.2, 0.0, 0.3, 1.2):
            t = elastica.tip_load(alpha, beta)
            lin = alpha * math.cos(beta)
            second = 1 + 0.4 * alpha * math.sin(beta)  # the beam-column term
            assert t.y == pytest.approx(lin / 3 * second, rel=1e-12, abs=0)
            assert t.tip_angle == pytest.approx(lin / 2, rel=1e-12 + alpha)
            assert t.clamp_moment == pytest.approx(lin, rel=1e-12 + alpha)
    assert elastica.tip_load(1e-12, 0.3).y == pytest.approx(1e-12 * math.cos(0.3) / 3, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# The whole float range


@settings(max_examples=300, deadline=None)
@given(ANY, ANY)
def test_elastica_calls_return_a_result_or_a_named_error(a, b):
    for fn in (elastica.tip_load, elastica.load_for_deflection):
        v, e = returns(fn, a, b)
        if e is None:
            values = [v] if isinstance(v, float) else [v.tip_angle, v.x, v.y, v.clamp_moment]
            assert all(math.isfinite(x) for x in values), (fn.__name__, a, b, v)
        else:
            assert isinstance(e, vssea.ElasticaError)
    c, e = returns(elastica.roller_contact, a)
    assert e is not None or (math.isfinite(c.force) and math.isfinite(c.angle))


@settings(max_examples=150, deadline=None)
@given(ANY, ANY)
def test_mechanism_and_map_calls_return_a_result_or_a_named_error(vsam, small_map, x, q):
    p, e = returns(vsam.ldm, x, q)
    assert e is not None or math.isfinite(p.torque)
    qs, e = returns(vsam.safe_deflection, x)
    assert e is None and 0.0 <= qs <= vsam.config["vsam.deflection_limit"]
    lk, e = returns(small_map.lookup, x, q)
    assert e is None  # a lookup always answers (clamped or extended, counted in n_outside)
    k, e = returns(small_map.roller_for_stiffness, x)
    assert e is None or isinstance(e, vssea.MapError)


@pytest.fixture(scope="module")
def small_map(config):
    return vssea.TorqueMap.build(config, 8, 8)


# ---------------------------------------------------------------------------------------------
# Wrong types and names: named vssea errors, never a bare TypeError / KeyError / OverflowError


def test_wrong_types_and_names_are_named_errors(config):
    with pytest.raises(vssea.ConfigError, match=r"leaf\.youngs_modulus = None: expected a number \(Pa\)"):
        config.replace({"leaf.youngs_modulus": None})
    with pytest.raises(vssea.ConfigError, match='no configuration field "bogus"'):
        config["bogus"]
    with pytest.raises(vssea.ConfigError, match="dotted strings"):
        config[3]
    with pytest.raises(vssea.MapError, match=r"^nx = -1 is outside the allowed range \[4, 4096\]$"):
        vssea.TorqueMap.build(config, -1, 64)
    with pytest.raises(vssea.MapError, match=r"nq = 1e\+?30"):
        vssea.TorqueMap.build(config, 8, 10**30)
    with pytest.raises(vssea.MapError, match="nx = 'abc'"):
        vssea.TorqueMap.build(config, "abc", 8)
    with pytest.raises(vssea.MapError, match="q_max"):
        vssea.TorqueMap.build(config, 8, 8, q_max=2.0)
    with pytest.raises(vssea.ElasticaError, match="alpha = 'x'"):
        elastica.tip_load("x")
    # numpy would turn None into NaN: refused instead of computed with.
    small = vssea.TorqueMap.build(config, 4, 4)
    with pytest.raises(vssea.MapError, match="x_r = None: expected a number"):
        small.lookup(None, 0.1)
    with pytest.raises(vssea.MapError, match=r"x_r = \[0.05, None\]"):
        small.torque([0.05, None], 0.1)
    with pytest.raises(vssea.ScenarioError, match="mode: expected a name in quotes"):
        vssea.Simulator(config, spring="sdm").run(3, 0.1)


# ---------------------------------------------------------------------------------------------
# Files


def test_missing_files_are_file_not_found_with_the_path(tmp_path, config):
    missing = tmp_path / "absent.toml"
    for call in (
        lambda: vssea.ActuatorConfig.from_toml(missing),
        lambda: vssea.TorqueMap.load(missing),
        lambda: vssea.DeviceConfig.from_toml(missing),
    ):
        with pytest.raises(FileNotFoundError) as e:
            call()
        assert e.value.filename == str(missing) and e.value.errno == 2


def test_config_files_report_every_error_with_key_line_and_column(tmp_path, config):
    text = config.to_toml_string()
    lines = text.splitlines()
    bad = text.replace("thickness = 0.0015", 'thickness = "abc"', 1).replace("ratio = 100.0", "ratio = 0.5", 1)
    i = next(k for k, line in enumerate(bad.splitlines()) if line.startswith("inertia"))
    bad = "\n".join(line for k, line in enumerate(bad.splitlines()) if k != i) + "\n"
    p = tmp_path / "bad.toml"
    p.write_text(bad)
    with pytest.raises(vssea.ConfigError) as e:
        vssea.ActuatorConfig.from_toml(p)
    msg = str(e.value)
    line = next(k for k, t in enumerate(lines) if t.startswith("thickness")) + 1
    assert str(p) in msg and "(3 errors)" in msg
    assert f'line {line}, column 13 (leaf.thickness): leaf.thickness = "abc": expected a number (m)' in msg
    assert "(motor1.inertia): missing key `motor1.inertia`" in msg
    assert "(gear.ratio): gear.ratio = 0.5 is outside the allowed range [1, 100000]" in msg
    with pytest.raises(vssea.ConfigError, match=r"line 1, column 6"):
        vssea.ActuatorConfig.from_toml_string("[leaf\ncount = 8\n")
    p.write_bytes(b"[leaf]\ncount = 8\nlength = \xff\n")
    with pytest.raises(vssea.ConfigError, match=r"not UTF-8 text \(invalid byte at line 3, column 10\)"):
        vssea.ActuatorConfig.from_toml(p)


def test_map_files_damaged_inside_a_valid_crc_are_map_errors(tmp_path, config):
    import struct
    import zlib

    m = vssea.TorqueMap.build(config, 4, 4)
    p = tmp_path / "m.vsmap"
    m.save(p)
    raw = p.read_bytes()
    h = struct.unpack("<I", raw[12:16])[0]
    header = raw[16 : 16 + h].decode().replace("thickness = 0.0015", "thickness = -1.0", 1)

    def seal(b: bytes) -> bytes:
        return b[:-4] + struct.pack("<I", zlib.crc32(b[:-4]))

    p.write_bytes(seal(raw[:12] + struct.pack("<I", len(header)) + header.encode() + raw[16 + h :]))
    with pytest.raises(vssea.MapError, match=r"configuration stored in the torque map file is invalid: leaf\.thickness = -1"):
        vssea.TorqueMap.load(p)
    neg = raw[:-12] + struct.pack("<d", -0.1) + raw[-4:]
    p.write_bytes(seal(neg))
    with pytest.raises(vssea.MapError, match=r"safe_deflection\[3\] = -0\.1 is outside the allowed range"):
        vssea.TorqueMap.load(p)


# ---------------------------------------------------------------------------------------------
# Scenarios


def test_scenario_errors_name_the_field_not_a_json_position(config):
    sim = vssea.Simulator(config, map=None)
    with pytest.raises(vssea.ScenarioError) as e:
        sim.run_spec({"mode": "link_positon", "duration": 0.1, "spring": "sdm"})
    msg = str(e.value)
    assert msg.startswith("mode: unknown variant `link_positon`, expected one of"), msg
    assert "line" not in msg and "column" not in msg and "near" not in msg


def test_unreachable_stiffness_is_refused_not_clamped(config):
    sim = vssea.Simulator(config, map=None)
    with pytest.raises(vssea.ScenarioError, match=r"scenario\.stiffness = 5000 is outside the allowed range \[20\.99"):
        sim.run("gear_position", 0.1, stiffness=5000.0, spring="sdm")
    r = sim.run("gear_position", 0.1, stiffness=985.0, spring="sdm")  # the paper's round value: the stiff end
    assert r["ref_stiffness"][0] == 985.0


def test_a_reference_longer_than_the_run_is_refused_before_it_is_copied(config):
    sim = vssea.Simulator(config, map=None)
    with pytest.raises(vssea.ScenarioError, match=r"reference: 10000000 samples for a run of 100 ticks"):
        sim.run("gear_position", 0.1, reference=np.zeros(10_000_000), spring="sdm")
    r = sim.run("gear_position", 0.1, reference=np.zeros(100), spring="sdm")
    assert r.ticks == 100
