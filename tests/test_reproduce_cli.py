"""`vssea run`, `vssea reproduce`, `vssea datasheet` as a user runs them (subprocess)."""

import json
import subprocess
import sys

import matplotlib.image as mpimg
import numpy as np
import pytest

from vssea.results import Run


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "vssea.cli", *args], capture_output=True, text=True, cwd=cwd)


def _figure_has_data(path):
    img = mpimg.imread(path)
    assert img.shape[0] > 200 and img.shape[1] > 400
    assert np.std(img) > 0.01


def test_run_writes_a_reloadable_run(tmp_path):
    r = run(
        "run",
        "fig11",
        "--mode",
        "stiff",
        "--variant",
        "fast",
        "--set",
        "amplitude=0.5",
        "--set",
        "duration=1.5",
        "--out",
        str(tmp_path),
        "--plot",
    )
    assert r.returncode == 0, r.stderr
    back = Run.load(tmp_path / "fig11_stiff_fast.json")
    assert back.rows == 1500 and back.params["amplitude"] == 0.5 and back.units["q_l"] == "rad"
    _figure_has_data(tmp_path / "fig11_stiff_fast.png")
    r = run("run", "fig9_soft", "--set", "reference=pi/4", "--set", "duration=0.5", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert Run.load(tmp_path / "fig9_soft").params["reference"] == pytest.approx(np.pi / 4)


@pytest.mark.parametrize(
    "args, message",
    [
        (["run", "fig99"], "unknown experiment"),
        (["run", "fig9", "--set", "bogus=1"], "unknown parameter"),
        (["run", "fig9", "--set", "noequals"], "key=value"),
        (["run", "fig13", "--mode", "soft"], "takes no mode"),
        (["run", "fig9", "--set", "load=abc"], "'load' expects a float (Nm)"),
    ],
)
def test_bad_arguments_give_one_line(tmp_path, args, message):
    r = run(*args, "--out", str(tmp_path))
    assert r.returncode == 2 and message in r.stderr
    assert "Traceback" not in r.stderr and r.stderr.strip().count("\n") == 0


def test_help_on_new_commands():
    for args in (["run", "--help"], ["reproduce", "--help"], ["datasheet", "--help"], ["experiments", "--help"]):
        r = run(*args)
        assert r.returncode == 0 and "usage" in r.stdout
    r = run("experiments")
    assert r.returncode == 0 and "fig15" in r.stdout


def test_reproduce_end_to_end(tmp_path):
    r = run("reproduce", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "claims hold" in r.stdout and "does not hold: fig10-soft-threshold" in r.stdout
    report = (tmp_path / "report.md").read_text()
    assert "| fig11-stiff-fast |" in report and "**no**" in report and "| stiffness range |" in report
    for n in range(9, 16):
        assert f"![fig{n}.png](fig{n}.png)" in report
        _figure_has_data(tmp_path / f"fig{n}.png")
    sidecars = sorted((tmp_path / "runs").glob("*.json"))
    assert len(sidecars) == 16 + 6  # every panel of Figs. 9-14 and the side runs
    for side in sidecars:
        meta = json.loads(side.read_text())
        assert meta["format"] == "vssea-run"
    assert Run.load(tmp_path / "runs" / "fig14_soft.json").experiment == "fig14"
    assert "vssea reproduce" in r.stderr  # the progress bar


def test_datasheet_command(tmp_path):
    r = run("datasheet", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "| stiffness range | 20 - 1000 Nm/rad |" in r.stdout
    assert "| Table I column |" in (tmp_path / "datasheet.md").read_text()
