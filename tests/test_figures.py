"""The figures cannot mislead: checked through matplotlib's artists, not by eye.

Every figure: one legend, outside every axes (ticks, labels and titles included); every curve drawn
is named in it (by its own label, or by its colour and its line style, each of which the legend
explains); no twin axes (no two axes share a place); every axes labelled with its unit; panel
letters read row by row. Then the figure-specific rules: Fig. 12's spring torque on its own
labelled axes, Fig. 5c's safe range marked, Figs. 13 and 14's currents raw and filtered, Fig. 8b
without markers, and the files (formats, dpi, reproducible bytes).
"""

import re
import struct
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.colors import to_rgb  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from vssea import ActuatorConfig  # noqa: E402
from vssea import experiments as E  # noqa: E402
from vssea import figures as F  # noqa: E402
from vssea import plots as P  # noqa: E402
from vssea._core import ScenarioError  # noqa: E402
from vssea.analysis import headline, moving_average  # noqa: E402
from vssea.mechanics import Vsam  # noqa: E402
from vssea.simulation import Simulator  # noqa: E402

# Shorter than the paper's runs where the figure does not need the whole run (the rules do not
# depend on the length); every panel of every figure is present.
_SHORT = {
    "fig9": {"duration": 2.5},
    "fig11": {"duration": 2.0},
    "fig12": {"duration": 2.0},
    "fig13": {"hold": 0.2},
    "fig14": {"duration": 3.0},
}


@pytest.fixture(scope="module")
def sim():
    return Simulator()


@pytest.fixture(scope="module")
def runs(sim):
    out = {}
    for name in ("fig9", "fig10", "fig11", "fig12", "fig13", "fig14"):
        exp = E.get(name)
        out[name] = {(m, v): E.run(name, m, v, simulator=sim, **_SHORT.get(name, {})) for m, v in exp.panels()}
    out["fig15"] = out["fig14"]
    return out


@pytest.fixture(scope="module")
def vsam():
    return Vsam(ActuatorConfig.paper_prototype())


def _drawn(fig):
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def _legend_entries(leg):
    labels = [t.get_text() for t in leg.get_texts()]
    handles = [h for h in leg.legend_handles if isinstance(h, Line2D)]  # a line's colour and style (not a scatter's)
    colours = {to_rgb(h.get_color()) for h in handles}
    styles = {h.get_linestyle() for h in handles}
    return labels, colours, styles


def check_rules(fig):
    """The rules every figure follows; returns its one legend."""
    renderer = _drawn(fig)
    # A colourbar is its panel's scale, not a panel: the legend stays off it, the rest is the panels'.
    colourbars = [ax for ax in fig.axes if ax.get_visible() and hasattr(ax, "_colorbar")]
    axes = [ax for ax in fig.axes if ax.get_visible() and ax not in colourbars]
    assert all(ax.get_legend() is None for ax in axes), "a legend inside an axes"
    assert len(fig.legends) == 1, "one legend per figure"
    leg = fig.legends[0]
    box = leg.get_window_extent(renderer)
    for ax in axes + colourbars:
        assert not box.overlaps(ax.get_tightbbox(renderer)), f"the legend covers {ax.get_title()!r}"
    # No twin axes: no two axes share a place on the page.
    for i, a in enumerate(axes):
        for b in axes[i + 1 :]:
            assert not a.get_position().overlaps(b.get_position()), (a.get_title(), b.get_title())
    # Every curve named: by its label, or by a colour and a line style both of which the legend explains.
    labels, colours, styles = _legend_entries(leg)
    for ax in axes:
        for line in ax.lines:
            if len(line.get_xdata()) == 0:
                continue
            lab = line.get_label()
            named = lab in labels
            by_style = to_rgb(line.get_color()) in colours and line.get_linestyle() in styles
            assert named or by_style, f"{ax.get_title()!r}: a curve ({lab!r}, {line.get_color()}) the legend does not explain"
        assert ax.get_xlabel() and ax.get_ylabel(), ax.get_title()
        assert re.search(r"\[.+\]", ax.get_ylabel()), f"no unit: {ax.get_ylabel()!r}"
    # Panel letters row by row: a) ... in reading order, each the same as the one before or the next.
    if len(axes) > 1:
        letters = []
        for ax in _reading_order(axes):
            m = re.match(r"^([a-z])\) ", ax.get_title())
            assert m, f"no panel letter: {ax.get_title()!r}"
            letters.append(m.group(1))
        steps = np.diff([ord(c) for c in letters])
        assert ((steps == 0) | (steps == 1)).all(), letters
    return leg


def _reading_order(axes):
    return sorted(axes, key=lambda ax: (ax.get_subplotspec().rowspan.start, ax.get_subplotspec().colspan.start))


def _letters(fig):
    return [ax.get_title()[0] for ax in _reading_order(fig.axes)]


@pytest.mark.parametrize("name", list(F.FIGURES))
def test_experiment_figures_follow_the_rules(runs, name):
    fig = F.FIGURES[name](runs[name])
    try:
        check_rules(fig)
    finally:
        plt.close(fig)


def test_one_panel_lettering_across_figures_11_12_14(runs):
    for name, expected in (
        ("fig11", list("abcd")),
        ("fig12", list("aabbccdd")),
        ("fig14", list("abbcdd")),
    ):
        fig = F.FIGURES[name](runs[name])
        assert _letters(fig) == expected, name
        plt.close(fig)


def test_fig12_spring_torque_has_its_own_labelled_axes(runs):
    fig = F.fig12(runs["fig12"])
    leg = check_rules(fig)
    labels = [t.get_text() for t in leg.get_texts()]
    torque_axes = [ax for ax in fig.axes if "spring torque" in ax.get_ylabel()]
    deflection_axes = [ax for ax in fig.axes if "deflection" in ax.get_ylabel()]
    assert len(torque_axes) == 4 and len(deflection_axes) == 4
    for ax in torque_axes:
        assert "[Nm]" in ax.get_ylabel()
        assert [line.get_label() for line in ax.lines] == ["spring torque tau_s"]
    assert "spring torque tau_s" in labels
    # The torque is never drawn in the deflection's units: the deflection axes hold only rad quantities.
    for ax in deflection_axes:
        ref, y = ax.lines
        assert (ref.get_label(), y.get_label()) == ("deflection reference", "deflection q_l - q_g")
        # The reference over the curve that tracks it: an exact track leaves both visible.
        assert ref.get_zorder() > y.get_zorder() and ref.get_linestyle() == "--"
    plt.close(fig)


@pytest.mark.parametrize("name, rows", [("fig13", 2), ("fig14", 2)])
def test_currents_raw_and_filtered(runs, name, rows):
    fig = F.FIGURES[name](runs[name])
    current = [ax for ax in fig.axes if "current" in ax.get_ylabel()]
    assert len(current) == rows
    for ax in current:
        raw, filt = ax.lines
        assert "raw" in raw.get_label() and "moving average" in filt.get_label()
        # The filtered trace is the moving average of the raw one, drawn over it, heavier and smoother.
        y = np.asarray(raw.get_ydata())
        assert np.allclose(filt.get_ydata(), moving_average(y, 51))
        assert filt.get_linewidth() > raw.get_linewidth() and raw.get_alpha() < 1
        assert np.std(np.diff(filt.get_ydata())) < 0.5 * np.std(np.diff(y))
    # Fig. 13a: the motor-2 current at 0.1 Hz hunts by one encoder count (the raw trace jumps by far
    # more than its filtered mean moves), which is why both are drawn.
    if name == "fig13":
        raw, filt = current[0].lines
        assert np.ptp(np.asarray(raw.get_ydata()) - filt.get_ydata()) > 2 * np.ptp(filt.get_ydata()[1000:-1000])
    plt.close(fig)


def test_mechanism_figures(vsam):
    fig = P.fig5c_torque_components(vsam)
    leg = check_rules(fig)
    labels = [t.get_text() for t in leg.get_texts()]
    ax = fig.axes[0]
    limit = vsam.config["vsam.deflection_limit"]
    stiff = max(vsam.sdm_stiffness(x, 0.0) for x in P._roller_positions(vsam, 3))
    x_stiff = next(x for x in P._roller_positions(vsam, 3) if vsam.sdm_stiffness(x, 0.0) == stiff)
    q_safe = float(vsam.safe_deflection(x_stiff))
    assert q_safe < 0.1 < limit  # the stiff setting's safe range ends far inside the hard stop
    # Its legend entry gives where the safe range ends; its torque is solid up to there, dotted past it.
    entry = next(t for t in labels if f"({stiff:.0f} Nm/rad)" in t)
    assert f"safe to {np.degrees(q_safe):.1f} deg" in entry
    solid = next(line for line in ax.lines if line.get_label() == entry)
    assert max(solid.get_xdata()) <= np.degrees(q_safe) + 1e-9
    colour = solid.get_color()
    dotted = [line for line in ax.lines if line.get_color() == colour and line.get_linestyle() == ":"]
    assert dotted and min(min(line.get_xdata()) for line in dotted) <= np.degrees(q_safe) + 0.5
    assert max(max(line.get_xdata()) for line in dotted) == pytest.approx(np.degrees(limit))
    bar = [line for line in ax.lines if line.get_color() == colour and len(set(line.get_xdata())) == 1]
    assert bar and bar[0].get_xdata()[0] == pytest.approx(np.degrees(q_safe))
    plt.close(fig)

    fig = P.fig8_motor2_load(vsam)
    check_rules(fig)
    for ax in fig.axes:
        for line in ax.lines:
            assert line.get_marker() in (None, "", "None"), f"{ax.get_title()}: marker {line.get_marker()!r}"
    plt.close(fig)
    fig = P.fig7_torque_stiffness(vsam, None)
    check_rules(fig)
    plt.close(fig)


def test_run_overview_and_headline(runs):
    run = runs["fig9"][("stiff", None)]
    fig = F.run_overview(run)
    check_rules(fig)
    plt.close(fig)
    rows = {what: (value, unit) for what, value, unit in headline(run)}
    e = run["ref"] - run["q_g"]
    assert rows["RMS tracking error, gear angle q_g"] == (pytest.approx(np.sqrt(np.mean(e**2))), "rad")
    assert rows["largest |tracking error|, gear angle q_g"][0] == pytest.approx(np.max(np.abs(e)))
    # Settling: from the first tick after the last one outside 2 % of the move (pi/2 from rest).
    settle = next(v for k, (v, _) in rows.items() if k.startswith("settled within 2 %"))
    outside = np.flatnonzero(np.abs(e) > 0.02 * np.pi / 2)
    assert settle == pytest.approx(run.t[outside[-1] + 1])
    assert np.all(np.abs(e[run.t >= settle]) <= 0.02 * np.pi / 2)
    assert rows["largest |i_m1| (driver's peak 6.6 A)"][0] == pytest.approx(np.max(np.abs(run["i_m1"])))
    assert rows["faults"][0] == (", ".join(run.faults) or "none")


def test_moving_average():
    x = np.arange(10.0) ** 2
    y = moving_average(x, 3)
    assert y[1:-1] == pytest.approx(np.convolve(x, np.ones(3) / 3, mode="valid"))
    assert y[0] == pytest.approx((x[0] + x[1]) / 2) and y[-1] == pytest.approx((x[-2] + x[-1]) / 2)
    assert moving_average(x, 4) == pytest.approx(moving_average(x, 5))
    assert moving_average(x, 1) == pytest.approx(x)
    with pytest.raises(ScenarioError, match="window = 0 is outside the allowed range"):
        moving_average(x, 0)
    with pytest.raises(ScenarioError, match="1-D"):
        moving_average(np.ones((2, 2)), 3)


def test_pareto_figure_follows_the_rules():
    """The sweep's Pareto figure (three objectives: two panels, each with the third as its colourbar)."""
    import vssea

    pareto = {"objectives": {"peak_safe_torque": "max", "mass": "min", "stiffness_max": "max"}}
    r = vssea.sweep(grid={"leaf.thickness": [1.2e-3, 1.5e-3, 1.8e-3], "leaf.count": [6, 10]}, pareto=pareto, workers=1)
    fig = r.plot_pareto()
    try:
        assert len([ax for ax in fig.axes if hasattr(ax, "_colorbar")]) == 2
        leg = check_rules(fig)
        assert {"infeasible", "feasible", "paper prototype"} <= {t.get_text() for t in leg.get_texts()}
        assert [t[:3] for t in (ax.get_title() for ax in _reading_order(fig.axes[:2]))] == ["a) ", "b) "]
    finally:
        plt.close(fig)


def _figure():
    fig, ax = plt.subplots(figsize=(4.0, 3.0))
    ax.plot([0, 1], [0, 1], label="x")
    return fig


@pytest.mark.parametrize("fmt, magic", [("png", b"\x89PNG"), ("svg", b"<?xml"), ("pdf", b"%PDF")])
def test_save_formats_dpi_and_reproducible(tmp_path, fmt, magic):
    previews: dict = {}
    a = F.save_figure(_figure(), tmp_path / "a", fmt, 100, previews)
    b = F.save_figure(_figure(), tmp_path / "b", fmt, 100, previews)
    assert a.endswith("." + fmt)
    data = Path(a).read_bytes()
    assert data.startswith(magic)
    assert data == Path(b).read_bytes()  # no date in the file
    if fmt == "png":
        w, h = struct.unpack(">II", data[16:24])
        assert (w, h) == (400, 300)
        assert F.save_figure(_figure(), tmp_path / "c", fmt, 200).endswith(".png")
        assert struct.unpack(">II", (tmp_path / "c.png").read_bytes()[16:24]) == (800, 600)
    if fmt == "pdf":
        assert previews[a].startswith(b"\x89PNG")  # the report's view of it
    else:
        assert not previews


def test_save_bad_format(tmp_path):
    with pytest.raises(ValueError, match="figure format 'jpg': expected one of png, svg, pdf"):
        F.save_figure(_figure(), tmp_path / "a", "jpg")
    assert not list(tmp_path.iterdir())
