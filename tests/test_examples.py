"""Every script of ``examples/`` runs, as a user runs it (``python examples/NAME.py``), and says
what it claims; ``python -m vssea`` is the command line."""

import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"


def _run(*args: str, cwd: pathlib.Path = ROOT) -> str:
    r = subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout


def test_every_example_is_run_here():
    tested = {"paper_experiments", "custom_actuator", "stiffness_sweep", "runs_to_pandas", "mock_driver"}
    assert {p.stem for p in EXAMPLES.glob("*.py")} == tested


def test_paper_experiments(tmp_path):
    import vssea

    out = _run(str(EXAMPLES / "paper_experiments.py"), "--plot", str(tmp_path))
    rows = [ln.split()[0] for ln in out.splitlines()[1:] if ln.startswith("fig")]
    assert rows == list(vssea.EXPERIMENTS)
    assert sorted(p.stem for p in tmp_path.glob("*.png")) == sorted(vssea.EXPERIMENTS)


def test_custom_actuator():
    out = _run(str(EXAMPLES / "custom_actuator.py"))
    assert "stiffness range" in out and "faults: -" in out


def test_stiffness_sweep():
    out = _run(str(EXAMPLES / "stiffness_sweep.py"), "--points", "4")
    rows = [ln.split() for ln in out.splitlines()[1:]]
    assert len(rows) == 4
    ks = [float(r[0]) for r in rows]
    q = [float(r[1]) for r in rows]
    linear = [float(r[2]) for r in rows]
    sdm = [float(r[4]) for r in rows]
    assert ks == sorted(ks) and q == sorted(q, reverse=True)  # stiffer: less deflection
    # Never stiffer than the commanded zero-deflection stiffness (the leaves soften as they bend,
    # Eq. 8's sin(q/2) already does), and equal to it where the deflection is small.
    assert all(a >= b * 0.999 for a, b in zip(q, sdm, strict=True)) and all(a >= b for a, b in zip(sdm, linear, strict=True))
    assert q[-1] == pytest.approx(linear[-1], rel=2e-3) and q[-1] < 0.01


def test_runs_to_pandas(tmp_path):
    out = _run(str(EXAMPLES / "runs_to_pandas.py"), "--out", str(tmp_path))
    assert sorted(p.name for p in tmp_path.glob("*.csv.gz")) == ["fig9_soft.csv.gz", "fig9_stiff.csv.gz"]
    assert "fig9/soft" in out and "fig9/stiff" in out and "units: q_l rad" in out


def test_mock_driver():
    out = _run(str(EXAMPLES / "mock_driver.py"), "--seconds", "0.2")
    assert "200 ticks, completed: True" in out
    assert "201 writes; the last (the safe stop): (0.0, 0.0, False)" in out


def test_python_m_vssea_is_the_command_line():
    assert "reproduce" in _run("-m", "vssea", "--help")
    out = _run("-m", "vssea", "docs")
    assert "mechanics" in out and "dynamics" in out


@pytest.mark.parametrize("name", ["dynamics", "docs/dynamics.md"])
def test_vssea_docs_prints_a_document(name):
    text = _run("-m", "vssea", "docs", name)
    assert text == (ROOT / "docs" / "dynamics.md").read_text()


def test_vssea_docs_names_what_there_is():
    r = subprocess.run([sys.executable, "-m", "vssea", "docs", "nope"], capture_output=True, text=True)
    assert r.returncode == 2 and "no document 'nope'" in r.stderr and "mechanics" in r.stderr
