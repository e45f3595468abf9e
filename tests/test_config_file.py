"""The actuator configuration file as a user meets it: ``vssea config show`` with each value's unit
and allowed range as comments (and the same configuration when read back), the layout ``version``
(a file without it is version 1 and migrates; a newer one is refused naming the field, the value
and the supported versions), and ``vssea experiments`` with the unit of every parameter."""

import re

import numpy as np
from test_cli import run

import vssea

FIELDS = vssea.ActuatorConfig.fields()


def _plain(x: float) -> str:
    """A number as the core writes it: positional, no exponent, no trailing zeros (``0.000001``, ``64``)."""
    return np.format_float_positional(x, trim="-")


def test_config_show_has_units_and_ranges_and_reads_back_the_same(tmp_path):
    r = run("config", "show")
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0].startswith("# vssea actuator configuration, file layout version 1")
    assert "\nversion = 1\n" in r.stdout
    p = tmp_path / "c.toml"
    p.write_text(r.stdout)
    assert vssea.ActuatorConfig.from_toml(p) == vssea.ActuatorConfig.paper_prototype()
    assert run("config", "validate", str(p)).returncode == 0
    # Every field: its line carries its unit and range, as the schema gives them.
    section = None
    seen = set()
    for line in r.stdout.splitlines():
        if m := re.fullmatch(r"\[(\w+)\]", line):
            section = m.group(1)
        elif " = " in line and section:
            key, rest = line.split(" = ", 1)
            name = f"{section}.{key}"
            f = next(f for f in FIELDS if f[0] == name)
            _, unit, lo, hi, integer = f
            comment = rest.split("  # ", 1)[1]
            assert comment.endswith(f", in [{_plain(lo)}, {_plain(hi)}]"), line
            shown = "count (whole number)" if unit == "1" and integer else "dimensionless" if unit == "1" else unit
            assert comment.startswith(shown + ", in ["), line
            seen.add(name)
    assert seen == {f[0] for f in FIELDS}
    assert "thickness = 0.0015  # m, in [0.000001, 0.1]" in r.stdout
    # A changed configuration, through the file and back: the same values, comments and all.
    cfg = vssea.ActuatorConfig.paper_prototype().replace({"leaf.thickness": 0.0012, "gear.ratio": 120.0})
    p.write_text(cfg.to_toml_string(comments=True))
    shown = run("config", "show", str(p))
    assert shown.returncode == 0 and vssea.ActuatorConfig.from_toml_string(shown.stdout) == cfg
    bare = run("config", "show", "--bare", str(p))
    assert "#" not in bare.stdout and bare.stdout == cfg.to_toml_string()


def test_a_file_without_version_is_version_one_and_show_migrates_it(tmp_path):
    current = vssea.ActuatorConfig.paper_prototype().to_toml_string()
    assert current.startswith("version = 1\n")
    old = current.replace("version = 1\n", "", 1)  # a file written before the key existed
    p = tmp_path / "old.toml"
    p.write_text(old)
    assert vssea.ActuatorConfig.from_toml(p) == vssea.ActuatorConfig.paper_prototype()
    r = run("config", "show", "--bare", str(p))
    assert r.returncode == 0 and r.stdout == current


def test_a_newer_version_is_refused_naming_field_value_and_supported_versions(tmp_path):
    body = vssea.ActuatorConfig.paper_prototype().to_toml_string().replace("version = 1", "version = 3", 1)
    p = tmp_path / "future.toml"
    p.write_text(body)
    r = run("config", "validate", str(p))
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "(version): version = 3: the file has a newer layout than this vssea" in r.stderr
    assert "supported versions: 1 to 1" in r.stderr and "Traceback" not in r.stderr
    try:
        vssea.ActuatorConfig.from_toml_string(body.replace("version = 3", 'version = "2"'))
    except vssea.ConfigError as e:
        assert 'version = "2": expected a whole number' in str(e)
    else:
        raise AssertionError("a version that is a string was read")


def test_experiments_show_the_unit_of_every_parameter():
    r = run("experiments")
    assert r.returncode == 0, r.stderr
    text = r.stdout
    assert re.search(r"fig11/stiff/slow: .*stiffness=\S+ Nm/rad", text), text
    assert re.search(r"fig11/stiff/slow: .*amplitude=\S+ rad\b", text)
    assert re.search(r"fig11/stiff/slow: .*frequency=\S+ Hz", text)
    assert re.search(r"fig10/stiff: .*load=\S+ Nm\b", text)
    # Fig. 12's amplitude is a fraction of the deflection step, not an angle.
    line = next(ln for ln in text.splitlines() if "fig12/stiff/tracking:" in ln)
    assert re.search(r"amplitude=[0-9.e+-]+(,|$)", line) and "tracking=True" in line, line
    assert vssea.experiments.get("fig12").units["amplitude"] == "1"
    # Every numeric parameter shown carries its experiment's unit (none for ratios and flags).
    for exp in vssea.experiments.EXPERIMENTS.values():
        for mode, variant in exp.panels():
            line = next(ln for ln in text.splitlines() if ln.strip().startswith(exp.label(mode, variant) + ":"))
            for k, v in exp.params(mode, variant).items():
                unit = exp.units[k]
                if isinstance(v, float) and unit not in ("1", "bool"):
                    assert f"{k}={v:g} {unit}" in line, (line, k)
