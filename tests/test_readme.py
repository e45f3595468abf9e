"""The README's two set-up commands are the ones CI and users run."""

import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent


def _command(marker: str) -> str:
    text = (ROOT / "README.md").read_text()
    m = re.search(rf"<!-- {marker} -->\s*```sh\n(.+?)\n```", text, re.S)
    assert m, marker
    return m.group(1).strip()


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert _command("test-command") in [line.strip() for line in ci]


@pytest.mark.parametrize(
    ("cargo", "pytest", "rc"), [("true", "true", 0), ("false", "true", 1), ("true", "false", 1), ("false", "false", 1)]
)
def test_a_failing_cargo_test_still_runs_pytest_under_ci_shell_options(cargo, pytest, rc):
    """The test command as ``.ci/run`` runs it (``set -euo pipefail``): pytest runs and reports
    whatever ``cargo test`` did, and the line fails if either failed. ``set -e`` is in force inside
    the final subshell, so a bare ``cargo test; r=$?`` would end it before pytest."""
    import subprocess

    cmd = _command("test-command")
    head, sep, tail = cmd.partition(" && (")
    assert sep and "pip install" in head, cmd
    body = "(" + tail
    body = body.replace("cargo test --no-fail-fast", f"{cargo}").replace(
        ".venv/bin/python -m pytest", f"echo PYTEST_RAN && {pytest}"
    )
    r = subprocess.run(["bash", "-c", f"set -euo pipefail\ntrue && {body}"], capture_output=True, text=True)
    assert "PYTEST_RAN" in r.stdout, (body, r.stdout, r.stderr)
    assert (r.returncode != 0) == bool(rc), (body, r.returncode)


def test_main_command_runs_the_full_report():
    cmd = _command("main-command")
    assert "vssea reproduce" in cmd and "pip install ." in cmd


def _python_blocks(section: str) -> list[str]:
    text = (ROOT / "README.md").read_text()
    body = text.split(f"## {section}\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.+?)\n```", body, re.S)


def test_use_from_python_runs_as_written(tmp_path, monkeypatch, capsys):
    """The README's Python blocks run as they stand, and what their comments claim is so."""
    monkeypatch.chdir(tmp_path)  # the map file they save
    ns: dict = {}
    for block in _python_blocks("Use from Python"):
        exec(compile(block, "README.md", "exec"), ns)
    assert ns["r"].faults == ()
    assert "()" in capsys.readouterr().out
    lo, hi = ns["vsam"].stiffness_range()
    assert (round(lo, 1), round(hi, 1)) == (21.0, 984.6)
    # The steps the text warns about saturate motor 1 as it says.
    vssea, sim = ns["vssea"], ns["sim"]
    smooth = vssea.profiles.one_minus_cos(0.5, 0.25, cycles=0.5)
    r = sim.run("link_position", 4.0, reference=vssea.profiles.step(1.0, ns["np"].pi / 2), stiffness=985.0)
    assert r.faults == ("current_limit_m1", "control_saturated", "voltage_limit_m1")
    r = sim.run("link_position", 4.0, reference=smooth, stiffness=985.0, load=vssea.profiles.step(3.0, 10.0))
    assert r.faults == ("current_limit_m1", "control_saturated")
    # The load step's: 14 ticks at the peak current (6.6 A, the prototype's motor1.current_peak).
    assert (r["faults"] != 0).sum() == 14 and abs(r["i_m1"]).max() == pytest.approx(ns["cfg"]["motor1.current_peak"], rel=1e-12)
