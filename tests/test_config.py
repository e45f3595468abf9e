"""Configuration: schema, validation errors, TOML round trip."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vssea

FIELDS = vssea.ActuatorConfig.fields()
FLOAT_FIELDS = [f for f in FIELDS if not f[4]]


def test_prototype_headline_numbers(config, vsam):
    soft, stiff = vsam.stiffness_range()
    assert abs(soft / 21 - 1) < 0.01 and abs(stiff / 985 - 1) < 0.01  # paper Sec. V
    assert abs(config.peak_output_torque / 100 - 1) < 0.05  # paper Sec. II.A: ~100 Nm
    assert abs(config.max_output_speed / (3.141592653589793 / 2) - 1) < 0.1  # ~pi/2 rad/s
    lim = config["vsam.deflection_limit"]
    assert abs(lim - 25 * 3.141592653589793 / 180) < 1e-15  # Table I: +-25 deg
    x_soft = vsam.roller_limits[1]
    p = vsam.ldm(x_soft, lim)
    assert p.valid and p.arc_length < config["leaf.length"] and p.stress < config["leaf.yield_strength"]


def test_error_names_field_value_and_range(config):
    with pytest.raises(vssea.ConfigError, match=r"leaf\.thickness = -0\.001 is outside the allowed range \[0\.000001, 0\.1\]"):
        config.replace({"leaf.thickness": -0.001})
    with pytest.raises(vssea.ConfigError, match=r"rollers\.max = 0\.2 must be < leaf\.length = 0\.1"):
        config.replace({"rollers.max": 0.2})
    with pytest.raises(vssea.ConfigError, match="no configuration field"):
        config.replace({"leaf.colour": 1.0})
    with pytest.raises(vssea.ConfigError, match='no configuration field "nope"'):
        config["nope"]


def test_toml_file_round_trip(tmp_path, config):
    p = tmp_path / "c.toml"
    config.to_toml(p)
    assert vssea.ActuatorConfig.from_toml(p) == config
    p.write_text(p.read_text().replace("ratio = 100.0", "ratio = 0.5"))
    with pytest.raises(vssea.ConfigError, match=r"gear\.ratio = 0\.5"):
        vssea.ActuatorConfig.from_toml(p)
    p.write_text("[leaf]\ncount = 8\n")
    with pytest.raises(vssea.ConfigError, match="missing key `leaf.length`"):
        vssea.ActuatorConfig.from_toml(p)
    with pytest.raises(FileNotFoundError):
        vssea.ActuatorConfig.from_toml(tmp_path / "absent.toml")


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(FLOAT_FIELDS), st.floats(0.0, 1.0))
def test_any_valid_value_round_trips_exactly(config, field, t):
    name, _, lo, hi, _ = field
    value = lo + (min(hi, lo * 10 + 1) - lo) * t
    try:
        c = config.replace({name: value})
    except vssea.ConfigError as e:  # a cross-field constraint (e.g. rollers.max < leaf.length)
        assert "must be" in str(e)
        return
    back = vssea.ActuatorConfig.from_toml_string(c.to_toml_string())
    assert back == c and back[name] == value


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(FIELDS), st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just(float("nan"))))
def test_out_of_range_values_are_rejected_with_their_name(config, field, value):
    name, _, lo, hi, integer = field
    inside = value == value and lo <= value <= hi and (not integer or value == int(value))
    if inside:
        return
    with pytest.raises(vssea.ConfigError, match=name.replace(".", r"\.")):
        config.replace({name: value})
