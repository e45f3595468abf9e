"""`vssea run`, `vssea reproduce`, `vssea datasheet` as a user runs them (subprocess)."""

import base64
import json
import re
import subprocess
import sys
from html.parser import HTMLParser

import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest

from vssea.results import Run


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "vssea.cli", *args], capture_output=True, text=True, cwd=cwd)


def _figure_has_data(path):
    img = mpimg.imread(path)
    assert img.shape[0] > 200 and img.shape[1] > 400
    assert np.std(img) > 0.01


def test_run_writes_a_reloadable_run(tmp_path):
    args = ["run", "fig11", "--mode", "stiff", "--variant", "fast", "--set", "amplitude=0.5", "--set", "duration=1.5"]
    r = run(*args, "--out", str(tmp_path), "--plot")
    assert r.returncode == 0, r.stderr
    # Compressed, under OUT/runs/, named so that no later run overwrites it; the figure beside it.
    assert not list(tmp_path.glob("*.csv*"))
    (side,) = sorted((tmp_path / "runs").glob("fig11_stiff_fast-*.json"))
    data = side.with_suffix(".csv.gz")
    assert f"- data: {data}" in r.stdout and f"- metadata: {side}" in r.stdout
    back = Run.load(side)
    assert back.rows == 1500 and back.params["amplitude"] == 0.5 and back.units["q_l"] == "rad"
    _figure_has_data(side.with_suffix(".png"))
    # The headline metrics, computed from the run itself.
    e = back["ref"] - back["q_l"]
    assert f"- RMS tracking error, link angle q_l: {np.sqrt(np.mean(e**2)):.4g} rad" in r.stdout
    assert f"- largest |tracking error|, link angle q_l: {np.max(np.abs(e)):.4g} rad" in r.stdout
    assert f"- largest |i_m1| (driver's peak 6.6 A): {np.max(np.abs(back['i_m1'])):.4g} A" in r.stdout
    assert "- faults: " in r.stdout
    # The same run again: a second file, the first untouched; a vector figure and Parquet on request.
    before = data.read_bytes()
    r = run(*args, "--out", str(tmp_path), "--plot", "--format", "svg", "--dpi", "72", "--runs-format", "parquet")
    assert r.returncode == 0, r.stderr
    assert data.read_bytes() == before
    sides = sorted((tmp_path / "runs").glob("fig11_stiff_fast-*.json"))
    assert len(sides) == 2
    (second,) = [p for p in sides if p != side]
    assert second.with_suffix(".parquet").exists() and second.with_suffix(".svg").read_bytes().startswith(b"<?xml")
    assert np.array_equal(Run.load(second)["q_l"], back["q_l"])
    r = run("run", "fig9_soft", "--set", "reference=pi/4", "--set", "duration=0.5", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    (side,) = (tmp_path / "runs").glob("fig9_soft-*.json")
    assert Run.load(side).params["reference"] == pytest.approx(np.pi / 4)
    # A constant reference: the settling time is given.
    assert "- settled within 2 % of the move" in r.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["run", "fig99"], "unknown experiment"),
        (["run", "fig9", "--set", "bogus=1"], "unknown parameter"),
        (["run", "fig9", "--set", "noequals"], "key=value"),
        (["run", "fig13", "--mode", "soft"], 'has no modes (got "soft")'),
        (["run", "fig9", "--set", "load=abc"], '"load" expects a number (Nm), got'),
        (["run", "fig9", "--dpi", "5"], "'5' is outside the allowed range [20, 1200] (dots per inch)"),
        (["run", "fig9", "--format", "jpg"], "invalid choice: 'jpg'"),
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


class _Page(HTMLParser):
    """The parts of report.html a reader sees: headings, tables (header and rows), images, links."""

    def __init__(self):
        super().__init__()
        self.headings, self.tables, self.images, self.links = [], [], [], []
        self._in, self._text, self._row = None, "", None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag in ("h1", "h2", "h4", "th", "td"):
            self._in, self._text = tag, ""
        elif tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self._row = []
        elif tag == "img":
            self.images.append((a.get("alt"), a.get("src", "")))
        elif tag == "a":
            self.links.append(a.get("href"))

    def handle_endtag(self, tag):
        if tag == self._in:
            if tag in ("th", "td"):
                self._row.append(self._text.strip())
            else:
                self.headings.append(self._text.strip())
            self._in = None
        elif tag == "tr":
            self.tables[-1].append(self._row)

    def handle_data(self, data):
        if self._in:
            self._text += data


def test_reproduce_end_to_end(tmp_path):
    r = run("reproduce", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "claims hold" in r.stdout and "does not hold: fig10-soft-threshold" in r.stdout
    report = (tmp_path / "report.md").read_text()
    assert "| fig11-stiff-fast |" in report and "**no**" in report and "| stiffness range |" in report
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    mechanism = ["fig5c_torque_components.png", "fig7_torque_stiffness.png", "fig8_motor2_load.png"]
    extra = ["datasheet_families.png", "datasheet_energy.png", "sensitivity_relative_damping.png"]
    extra += ["motors_speed_torque.png", "fig7bc_stiffness_modulation.png", "fig11_reachable.png"]
    assert set(pngs) == {f"fig{n}.png" for n in range(9, 16)} | set(mechanism) | set(extra)
    for name in pngs:
        assert f"![{name}]({name})" in report
        _figure_has_data(tmp_path / name)
    # The HTML report: self-contained (every figure embedded), each linked to its file, with the
    # claims table (one row per claim; the reason next to each that does not hold), Table I and the
    # sensitivity section.
    page = _Page()
    page.feed((tmp_path / "report.html").read_text())
    embedded = {alt: src for alt, src in page.images}
    assert set(embedded) == set(pngs)
    for name in pngs:
        assert embedded[name].startswith("data:image/png;base64,")
        assert base64.b64decode(embedded[name].split(",", 1)[1]) == (tmp_path / name).read_bytes()
        assert name in page.links
    claims = next(t for t in page.tables if t[0][:5] == ["claim", "figure", "paper", "ours", "holds"])
    n_claims = int(r.stdout.split(" of ")[1].split()[0])
    assert len(claims) - 1 == n_claims
    for row in claims[1:]:
        assert row[4] in ("yes", "no") and row[2] and row[3]
        if row[4] == "no":
            assert len(row[5]) > 20, row  # the reason
    table_i = next(t for t in page.tables if t[0][0] == "Table I column")
    assert ["stiffness range", "20 - 1000 Nm/rad", "21.0 - 984.6 Nm/rad"] == table_i[3][:3]
    assert "Sensitivity: the relative (VSAM) damping" in page.headings
    sens = next(t for t in page.tables if t[0][0] == "b_rel [Nm s/rad]")
    assert any("(configured)" in row[0] for row in sens[1:])
    # Data files of the datasheet and the sensitivity parse, with units in the column names.
    assert "torque [Nm]" in pd.read_csv(tmp_path / "datasheet_torque_deflection.csv").columns
    assert "relative_damping [Nm s/rad]" in pd.read_csv(tmp_path / "sensitivity_relative_damping.csv").columns
    assert json.loads((tmp_path / "datasheet.json").read_text())["format"] == "vssea-datasheet"
    sidecars = sorted((tmp_path / "runs").glob("*.json"))
    # Every panel of Figs. 9-14, the 8 side runs, the 2 motor spin-ups and the 6 Fig. 7b, c runs.
    assert len(sidecars) == 16 + 8 + 2 + 6
    for side in sidecars:
        meta = json.loads(side.read_text())
        assert meta["format"] == "vssea-run"
    assert Run.load(tmp_path / "runs" / "fig14_soft.json").experiment == "fig14"
    assert (tmp_path / "torque_map.vsmap").exists() and (tmp_path / "summary.md").exists()
    assert "vssea reproduce" in r.stderr  # the progress bar
    # ... counts every step (runs, saved runs, figures, files) and ends exactly at its total.
    done, total = map(int, re.findall(r"(\d+)/(\d+) \[", r.stderr)[-1])
    assert done == total >= len(pngs) + len(sidecars)
    # Contents, heading levels without a gap, coloured verdicts, the run's facts.
    html_text = (tmp_path / "report.html").read_text()
    levels = [int(h) for h in re.findall(r"<h([1-6])[ >]", html_text)]
    assert levels[0] == 1 and levels.count(1) == 1 and all(b - a <= 1 for a, b in zip(levels, levels[1:], strict=False))
    ids = [i for i in re.findall(r"<(?:h[23]|div|figure) id='([^']+)'", html_text) if i != "contents"]
    nav = html_text.split("<nav class='contents'>", 1)[1].split("</nav>", 1)[0]
    assert re.findall(r"href='#([^']+)'", nav) == ids and "sensitivity-the-relative-vsam-damping" in ids and "fig-12" in ids
    assert html_text.count("class='verdict-no'") == sum(row[4] == "no" for row in claims[1:]) >= 1
    assert html_text.count("class='verdict-yes'") == sum(row[4] == "yes" for row in claims[1:])
    for fact in ("generated", "vssea version", "commit", "run time"):
        assert f"<dt>{fact}</dt>" in html_text


def test_datasheet_command(tmp_path):
    r = run("datasheet", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "| stiffness range | 20 - 1000 Nm/rad |" in r.stdout
    assert "| Table I column |" in (tmp_path / "datasheet.md").read_text()
    for name in ("datasheet_torque_deflection.csv", "datasheet_stiffness_deflection.csv", "datasheet_per_stiffness.csv"):
        df = pd.read_csv(tmp_path / name)
        assert len(df) > 0 and all("[" in c for c in df.columns if c != "limited_by"), name
        assert f"- wrote {tmp_path / name}" in r.stdout
    steps = pd.read_csv(tmp_path / "datasheet_stiffness_change.csv", keep_default_na=False)
    assert (steps["energy_up [J]"] > 0).all() and set(steps["at"]) == {"equilibrium", "deflection"}
    for name in ("datasheet_families.png", "datasheet_energy.png"):
        _figure_has_data(tmp_path / name)
    quiet = tmp_path / "no_plots"
    r = run("datasheet", "--out", str(quiet), "--no-plots")
    assert r.returncode == 0, r.stderr
    assert not list(quiet.glob("*.png")) and (quiet / "datasheet.json").exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (["datasheet", "--bogus"], "unrecognized arguments: --bogus"),
        (["reproduce", "--out"], "expected one argument"),
        (["datasheet", "--config", "/nonexistent/vssea.toml"], "/nonexistent/vssea.toml"),
        (["reproduce", "--config", "/nonexistent/vssea.toml", "--out", "unused"], "/nonexistent/vssea.toml"),
    ],
)
def test_bad_datasheet_and_reproduce_arguments_give_one_line(args, message, tmp_path):
    r = run(*args, cwd=tmp_path)
    assert r.returncode == 2 and message in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and r.stderr.strip().count("\n") == 0
    assert not (tmp_path / "unused").exists()
