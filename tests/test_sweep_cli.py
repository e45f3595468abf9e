"""`vssea sweep STUDY` as a user runs it (subprocess): a tiny study end to end (table, metadata,
Pareto figure), TOML and YAML alike, the committed example file, and bad study files that name
the key, the value and what is allowed."""

import json
import pathlib
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import vssea
import vssea.sweep as S

ROOT = pathlib.Path(__file__).resolve().parent.parent

TINY = """
[study]
name = "tiny"
kind = "design"

[grid]
leaf.count = [6, 8]                         # unquoted dotted keys nest in TOML; both spellings work
"leaf.thickness" = { min = 1.2e-3, max = 1.8e-3, num = 3 }

[fixed]
"leaf.width" = 0.01

[pareto]
objectives = { peak_safe_torque = "max", mass = "min" }
constraints = ["stress_margin >= 1"]
"""

TINY_YAML = """
study: {name: tiny, kind: design}
grid:
  leaf.count: [6, 8]
  leaf.thickness: {min: 1.2e-3, max: 1.8e-3, num: 3}
fixed: {leaf.width: 0.01}
pareto:
  objectives: {peak_safe_torque: max, mass: min}
  constraints: ["stress_margin >= 1"]
"""


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "vssea.cli", *args], capture_output=True, text=True, cwd=cwd)


def test_cli_runs_a_tiny_study_end_to_end(tmp_path):
    study = tmp_path / "tiny.toml"
    study.write_text(TINY)
    out = tmp_path / "out"
    r = run("sweep", str(study), "--out", str(out), "--workers", "2", "--no-parquet", "--dpi", "72")
    assert r.returncode == 0, r.stderr
    assert "tiny: 6 points (0 failed)" in r.stdout and "Pareto front:" in r.stdout
    assert sorted(p.name for p in out.iterdir()) == ["tiny.csv", "tiny.json", "tiny_pareto.png"]
    res = S.SweepResult.load(out / "tiny.json")
    t = res.table
    assert len(t) == 6 and t["ok"].all()
    assert t["leaf.count"].tolist() == [6, 6, 6, 8, 8, 8] and (t["leaf.width"] == 0.01).all()
    np.testing.assert_allclose(t["leaf.thickness"][:3], [1.2e-3, 1.5e-3, 1.8e-3], rtol=1e-15)
    # The same study from Python gives the same table, bit for bit.
    again = vssea.sweep(S.Study.from_file(study), workers=1)
    pd.testing.assert_frame_equal(again.table, t, check_exact=True)
    meta = json.loads((out / "tiny.json").read_text())
    assert meta["vssea_version"] == vssea.__version__ and meta["created"] and "commit" in meta
    assert meta["study"]["grid"]["leaf.thickness"] == {"min": 1.2e-3, "max": 1.8e-3, "num": 3}
    assert meta["execution"]["engine"] == "local" and meta["execution"]["threads"] == 2
    assert meta["pareto"]["front"] == [int(i) for i in t["point"][res.pareto()]]
    assert meta["reference"]["stiffness_max"] == pytest.approx(984.62, abs=0.01)  # the prototype
    import matplotlib.image as mpimg

    img = mpimg.imread(out / "tiny_pareto.png")
    assert img.shape[:2] == (352, 374) and np.std(img) > 0.01  # --dpi 72: 5.2 in x 4.9 in
    # A saved sweep's metadata runs its study again; --format svg gives its figure as SVG.
    again = tmp_path / "again"
    r2 = run("sweep", str(out / "tiny.json"), "--out", str(again), "--format", "svg", "--no-parquet", "--workers", "1")
    assert r2.returncode == 0, r2.stderr
    assert sorted(p.name for p in again.iterdir()) == ["tiny.csv", "tiny.json", "tiny_pareto.svg"]
    assert (again / "tiny_pareto.svg").read_bytes().startswith(b"<?xml")
    r3 = run("sweep", str(out / "tiny.json"), "--out", str(tmp_path / "none"), "--no-plot", "--no-parquet", "--workers", "1")
    assert r3.returncode == 0, r3.stderr
    assert sorted(p.name for p in (tmp_path / "none").iterdir()) == ["tiny.csv", "tiny.json"]
    pd.testing.assert_frame_equal(S.SweepResult.load(again / "tiny.json").table, t, check_exact=True)


def test_yaml_study_is_the_toml_study(tmp_path):
    pytest.importorskip("yaml")
    (tmp_path / "tiny.toml").write_text(TINY)
    (tmp_path / "tiny.yaml").write_text(TINY_YAML)
    a, b = (S.Study.from_file(tmp_path / f"tiny.{ext}") for ext in ("toml", "yaml"))
    assert a.points() == b.points() and a.pareto == b.pareto and a.kind == b.kind == "design"


def test_the_example_study_file_is_valid():
    s = S.Study.from_file(ROOT / "examples" / "leaf_design.toml")
    pts = s.points()
    assert len(pts) == 1000 and s.kind == "design" and s.sample["method"] == "lhs"
    assert set(pts[0]) == {"leaf.thickness", "leaf.width", "leaf.count", "leaf.length", "rollers.min", "rollers.max"}
    # Every sampled configuration is one the core accepts (leaf.length above every rollers.max).
    for p in pts[::50]:
        vssea.ActuatorConfig.paper_prototype().replace(p)
    s = S.Study.from_file(ROOT / "examples" / "fig10_gains.toml")
    assert s.kind == "experiment" and len(s.points()) == 12


BAD = [
    ("[study]\nkind = 'desing'\n", "study.kind = 'desing': expected one of design, experiment, scenario"),
    ("[studdy]\nname = 'x'\n", "studdy: unknown section; expected one of study, fixed, grid, sample"),
    ("[study]\nnmae = 'x'\n", "study.nmae: unknown key; study takes name, kind, config"),
    ("[study]\nerrors = 'ignore'\n", "study.errors = 'ignore': expected one of raise, record"),
    ("[grid]\n'leaf.thicknes' = [1e-3]\n", 'no configuration field "leaf.thicknes"'),
    (
        "[grid]\n'leaf.thickness' = [1e-3, 0.5]\n",
        "grid.leaf.thickness[1]: leaf.thickness = 0.5 is outside the allowed range: in [1e-06, 0.1] m",
    ),
    (
        "[grid]\n'leaf.thickness' = []\n",
        "grid.leaf.thickness = []: expected a non-empty list of values or {min, max, num, scale}",
    ),
    (
        "[grid]\n'leaf.count' = { min = 4, max = 8, num = 0 }\n",
        "grid.leaf.count.num = 0: expected a whole number of values in [1, 10000000]",
    ),
    (
        "[sample]\nmethod = 'sobol'\nn = 1000\n[sample.bounds]\n'leaf.width' = [6e-3, 1.2e-2]\n",
        "sample.n = 1000: Sobol' points keep their balance only for a power of 2 (e.g. 512 or 1024)",
    ),
    (
        "[sample]\nmethod = 'grid'\nn = 10\n[sample.bounds]\n'leaf.width' = [6e-3, 1.2e-2]\n",
        "sample.method = 'grid': expected one of lhs, sobol",
    ),
    (
        "[sample]\nn = 10\n[sample.bounds]\n'leaf.width' = [1.2e-2, 6e-3]\n",
        "sample.bounds.leaf.width = [0.012, 0.006]: expected low < high",
    ),
    (
        "[sample]\nn = 10\n[sample.bounds]\n'leaf.width' = { min = 0.0, max = 1e-2, scale = 'log' }\n",
        "sample.bounds.leaf.width.min: leaf.width = 0.0 is outside the allowed range",
    ),
    (
        "[sample]\nn = 10\n[sample.bounds]\n'leaf.width' = { min = 1e-3, max = 1e-2, scale = 'ln' }\n",
        "sample.bounds.leaf.width.scale = 'ln': expected one of linear, log",
    ),
    ("[sample]\nn = 10\nseeds = 3\n", "sample.seeds: unknown key; sample takes method, n, seed, bounds"),
    ("[grid]\nstiffness = [21.0]\n", "grid.stiffness: a design study varies configuration fields only"),
    ("[experiment]\nname = 'fig99'\n", 'experiment: unknown experiment "fig99"'),
    ("[experiment]\nname = 'fig10'\nmode = 'medium'\n", "mode"),
    ("[experiment]\nname = 'fig10'\n[grid]\nlaod = [1.0]\n", "unknown parameter"),
    (
        "[experiment]\nname = 'fig10'\n[metrics]\np = { kind = 'peak', channel = 'q_l' }\n",
        "metrics.p.kind = 'peak': expected one of final, max, min, max_abs",
    ),
    (
        "[experiment]\nname = 'fig10'\n[metrics]\np = { kind = 'max', channel = 'q_link' }\n",
        "metrics.p.channel = 'q_link': not a channel; one of t, q_g",
    ),
    (
        "[experiment]\nname = 'fig10'\n[metrics]\np = { kind = 'step', channel = 'q_l', field = 'rise', target = 1.0 }\n",
        "metrics.p.field = 'rise': expected one of rise_time, overshoot",
    ),
    (
        "[experiment]\nname = 'fig10'\n[metrics]\np = { kind = 'max', channel = 'q_l', window = 1 }\n",
        "metrics.p.window: not an argument of a max metric; it takes channel, end, start",
    ),
    ("[experiment]\nname = 'fig10'\n[grid]\n'motor2_gains.kp' = [1.0]\n", "motor-2 gains are set all three together"),
    ("[metrics]\np = { kind = 'max', channel = 'q_l' }\n", "metrics: a design study computes every design metric"),
    (
        "[pareto]\nobjectives = { torque = 'max' }\n",
        "pareto.objectives.torque: not a metric or parameter; one of leaf_mass, mass",
    ),
    ("[pareto]\nobjectives = { mass = 'lowest' }\n", "pareto.objectives.mass = 'lowest': expected one of min, max"),
    (
        "[pareto]\nobjectives = { mass = 'min' }\nconstraints = ['mass < = 3']\n",
        "pareto.constraints[0] = 'mass < = 3': expected 'column <= value'",
    ),
    ("[grid]\n'leaf.count' = [6]\n[fixed]\n'leaf.count' = 8\n", "grid.leaf.count: leaf.count is already set in fixed"),
    ("[study]\nname = 'a b'\n", "study.name = 'a b': expected letters, digits"),
    ("[study]\nconfig = 'nowhere.toml'\n", "study.config = 'nowhere.toml'"),
    ("[grid\n", "not valid TOML"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m[:40] for _, m in BAD])
def test_bad_study_files_name_the_key_value_and_choices(tmp_path, text, message):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises((vssea.VsseaError, OSError)) as e:
        S.run_study(S.Study.from_file(p), workers=1) if "[grid" in text or "[sample" in text else S.Study.from_file(p)
    assert message in str(e.value)
    assert str(p) in str(e.value)  # the file first


def test_bad_study_on_the_command_line_is_one_line_exit_2(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[study]\nkind = 'desing'\n")
    r = run("sweep", str(p), "--out", str(tmp_path))
    assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.count("\n") == 1
    assert f"{p}: study.kind = 'desing': expected one of design, experiment, scenario" in r.stderr
    r = run("sweep", str(tmp_path / "absent.toml"))
    assert r.returncode == 2 and "absent.toml" in r.stderr and "Traceback" not in r.stderr
    (tmp_path / "s.txt").write_text("")
    r = run("sweep", str(tmp_path / "s.txt"))
    assert r.returncode == 2 and "expected .toml, .yaml, .yml or .json" in r.stderr


def test_an_unreachable_scheduler_is_one_line_exit_2_and_writes_nothing(tmp_path):
    study = tmp_path / "tiny.toml"
    study.write_text(TINY)
    out = tmp_path / "out"
    # Port 1 on the loopback: nothing listens there, so the client gives up after its timeout.
    r = run("sweep", str(study), "--out", str(out), "--scheduler", "tcp://127.0.0.1:1", "--connect-timeout", "1")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "tcp://127.0.0.1:1" in r.stderr.strip().splitlines()[-1]
    assert not out.exists()
