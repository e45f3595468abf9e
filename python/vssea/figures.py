"""Figures of the paper's experiments (Figs. 9-15), with the paper's panels, from runs.

Each ``figN(runs)`` takes a mapping ``(mode, variant) -> Run`` (as :func:`vssea.report.run_all`
returns per experiment; missing panels raise ``KeyError``) and returns a matplotlib ``Figure``;
axes carry units. :func:`write_experiment_figures` saves all of them (PNG, SVG or PDF).
:func:`relative_damping` draws the sensitivity of Fig. 10 to the relative (VSAM) damping from
:func:`vssea.report.relative_damping_sensitivity`'s rows; :func:`run_overview` is the figure of
``vssea run --plot``.

Every figure follows the rules of ``vssea._figstyle`` (one legend per figure, below the axes, never
over data; no twin axes; the paper's panel letters read row by row, a paper panel drawn on several
axes keeping its letter on each; quantized traces raw and filtered; reproducible files).
"""

from __future__ import annotations

import os

import numpy as np

from ._figstyle import COLOURS, DEFAULT_DPI, FORMATS, grid, legend, proxy, raw_and_filtered
from ._figstyle import save as save_figure

__all__ = [
    "DEFAULT_DPI",
    "FIGURES",
    "FORMATS",
    "fig9",
    "fig10",
    "fig11",
    "fig12",
    "fig13",
    "fig14",
    "fig15",
    "fig7_modulation",
    "relative_damping",
    "relative_damping_figure",
    "run_overview",
    "save_figure",
    "speed_torque",
    "write_experiment_figures",
]

_NAMES = {
    "q_g": "gear angle q_g",
    "q_l": "link angle q_l",
    "tau_l": "load tau_l",
    "tau_s": "spring torque tau_s",
}


def _angles(ax, run, measured: tuple[str, ...], title: str):
    ax.plot(run.t, run["ref"], "--", color=COLOURS["ref"], lw=1, zorder=3, label="reference")
    for ch in measured:
        ax.plot(run.t, run[ch], color=COLOURS[ch], label=_NAMES[ch])
    ax.set(xlabel="time [s]", ylabel="angle [rad]", title=title)


def _torques(ax, run, title: str):
    ax.plot(run.t, run["tau_l"], color=COLOURS["tau_l"], label=_NAMES["tau_l"])
    ax.plot(run.t, run["tau_s"], color=COLOURS["tau_s"], label=_NAMES["tau_s"])
    ax.set(xlabel="time [s]", ylabel="torque [Nm]", title=title)


def _position_regulation(runs, measured, title):
    """Figs. 9, 10: a) stiff, b) soft, each a row of its angles and its torques."""
    fig, axes = grid(2, 2, title, figsize=(11, 6.4))
    for i, (mode, letter) in enumerate((("stiff", "a"), ("soft", "b"))):
        r = runs[(mode, None)]
        _angles(axes[i, 0], r, measured, f"{letter}) {mode} mode, {r.params['stiffness']:.0f} Nm/rad: angles")
        _torques(axes[i, 1], r, f"{letter}) {mode} mode: torques")
    legend(fig, ncols=5)
    return fig


def fig9(runs):
    """Fig. 9: gear-position PID (Eq. 12) at pi/2 with loads: a) stiff, b) soft (angles, torques)."""
    return _position_regulation(runs, ("q_g", "q_l"), "Fig. 9: gear position control (Eq. 12), load on the link after 2 s")


def fig10(runs):
    """Fig. 10: link-position PID (Eq. 13) at pi/2 with loads: a) stiff, b) soft (angles, torques)."""
    return _position_regulation(runs, ("q_l", "q_g"), "Fig. 10: link position control (Eq. 13) under load")


def fig11(runs, title: str = "Fig. 11: link trajectory tracking (Eq. 13), K (1 - cos(2 pi f (t - 1)))"):
    """Fig. 11: (1 - cos) tracking: a) soft 0.1 Hz, b) soft 1 Hz, c) stiff 0.1 Hz, d) stiff 1 Hz."""
    fig, axes = grid(2, 2, title, figsize=(11, 6.4))
    for i, mode in enumerate(("soft", "stiff")):
        for j, variant in enumerate(("slow", "fast")):
            r = runs[(mode, variant)]
            letter = "abcd"[2 * i + j]
            _angles(
                axes[i, j],
                r,
                ("q_l",),
                f"{letter}) {mode} mode, f = {r.params['frequency']:g} Hz, K = {r.params['amplitude']:.3g} rad",
            )
    legend(fig)
    return fig


def fig12(runs):
    """Fig. 12: deflection (force) control: a) regulation soft, b) tracking soft, c) regulation stiff,
    d) tracking stiff; each a row of its deflection (against the reference) and its spring torque."""
    fig, axes = grid(4, 2, "Fig. 12: force control by the deflection PID (Eq. 14)", figsize=(11, 11))
    k = 0
    for mode in ("soft", "stiff"):
        for variant in ("regulation", "tracking"):
            r = runs[(mode, variant)]
            letter = "abcd"[k]
            ax, ax_t = axes[k, 0], axes[k, 1]
            ax.plot(r.t, r["ref"], "--", color=COLOURS["ref"], lw=1, zorder=3, label="deflection reference")
            ax.plot(r.t, r["deflection"], color=COLOURS["deflection"], label="deflection q_l - q_g")
            ax.set(xlabel="time [s]", ylabel="deflection [rad]", title=f"{letter}) {variant} control, {mode} mode: deflection")
            ax_t.plot(r.t, r["tau_s"], color=COLOURS["tau_s"], label=_NAMES["tau_s"])
            ax_t.set(xlabel="time [s]", ylabel="spring torque tau_s [Nm]", title=f"{letter}) {variant}, {mode}: spring torque")
            k += 1
    legend(fig)
    return fig


def _current(ax, r, title):
    raw_and_filtered(ax, r.t, r["i_m2"], colour=COLOURS["i_m2"], name="motor-2 current i_m2")
    ax.set(xlabel="time [s]", ylabel="motor-2 current i_m2 [A]", title=title)


def fig13(runs):
    """Fig. 13: stiffness modulation at equilibrium: a) 0.1 Hz, b) 1 Hz, each a row of its stiffness and
    its motor-2 current (raw, and a 50 ms centred moving average: the roller loop hunts one count)."""
    fig, axes = grid(2, 2, "Fig. 13: stiffness modulation at an equilibrium position", figsize=(11, 6.4))
    for i, (variant, label) in enumerate((("slow", "a) 0.1 Hz"), ("fast", "b) 1 Hz"))):
        r = runs[(None, variant)]
        ax_k = axes[i, 0]
        ax_k.plot(r.t, r["stiffness_zero"], color=COLOURS["stiffness_zero"], label="stiffness at zero deflection")
        ax_k.plot(r.t, r["stiffness"], "--", color=COLOURS["stiffness"], lw=1, label="local stiffness d tau_s / dq")
        ax_k.set(xlabel="time [s]", ylabel="stiffness [Nm/rad]", title=f"{label} stiffness modulation: stiffness")
        _current(axes[i, 1], r, f"{label}: motor-2 current")
    legend(fig, ncols=2)
    return fig


def fig14(runs):
    """Fig. 14: 10 % modulation off equilibrium, stiff (a: stiffness, b: output torque and motor-2
    current) and soft (c, d), one row per mode; the current raw and filtered."""
    fig, axes = grid(2, 3, "Fig. 14: stiffness modulation at non-equilibrium positions", figsize=(15, 6.4))
    for i, (mode, la, lb) in enumerate((("stiff", "a", "b"), ("soft", "c", "d"))):
        r = runs[(mode, None)]
        ax_k, ax_t, ax_i = axes[i]
        ax_k.plot(r.t, r["ref_stiffness"], "--", color=COLOURS["ref"], lw=1, zorder=3, label="stiffness reference")
        ax_k.plot(r.t, r["stiffness_zero"], color=COLOURS["stiffness_zero"], label="stiffness at zero deflection")
        ax_k.set(xlabel="time [s]", ylabel="stiffness [Nm/rad]", title=f"{la}) stiffness modulation, {mode} mode")
        ax_t.plot(r.t, r["tau_s"], color=COLOURS["tau_s"], label="output torque tau_s")
        ax_t.set(xlabel="time [s]", ylabel="torque [Nm]", title=f"{lb}) {mode} mode: output torque")
        _current(ax_i, r, f"{lb}) {mode} mode: motor-2 current")
    legend(fig, ncols=5)
    return fig


def fig15(runs):
    """Fig. 15: energy of stiffness modulation vs stored spring energy: a) stiff, b) soft (the Fig. 14 runs)."""
    fig, axes = grid(1, 2, "Fig. 15: energy cost of stiffness modulation vs potential energy in the springs", figsize=(11, 3.8))
    for j, mode in enumerate(("stiff", "soft")):
        r = runs[(mode, None)]
        start = float(r.params.get("start", 2.0))
        i0 = int(np.searchsorted(r.t, start))
        ax = axes[0, j]
        ax.plot(r.t, r["spring_energy"], color="C0", label="energy stored in the leaves")
        cost = np.where(r.t >= start, r["m2_elec_energy"] - r["m2_elec_energy"][i0], np.nan)
        ax.plot(r.t, cost, color="C1", label="motor-2 electrical energy since the modulation starts")
        work = np.where(r.t >= start, r["m2_mech_energy"] - r["m2_mech_energy"][i0], np.nan)
        ax.plot(r.t, work, ":", color="C2", label="motor-2 work since the modulation starts")
        ax.set(xlabel="time [s]", ylabel="energy [J]", title=f"{'ab'[j]}) {mode} mode")
    legend(fig, ncols=3)
    return fig


FIGURES = {"fig9": fig9, "fig10": fig10, "fig11": fig11, "fig12": fig12, "fig13": fig13, "fig14": fig14, "fig15": fig15}
"""Experiment name -> figure function."""


def write_experiment_figures(
    runs_by_experiment,
    out: str | os.PathLike,
    fmt: str = "png",
    dpi: float | None = None,
    progress=None,
    previews: dict | None = None,
) -> list[str]:
    """Save every figure whose runs are in ``runs_by_experiment`` (``name -> {(mode, variant): Run}``)
    as ``out/figN.<fmt>``; returns the paths. Fig. 15 uses the Fig. 14 runs if it has none of its own.
    ``progress(name)`` is called after each figure; ``previews``: see :func:`save_figure`."""
    os.makedirs(out, exist_ok=True)
    paths = []
    for name, fn in FIGURES.items():
        runs = runs_by_experiment.get(name) or (runs_by_experiment.get("fig14") if name == "fig15" else None)
        if not runs:
            continue
        paths.append(save_figure(fn(runs), os.path.join(os.fspath(out), name), fmt, dpi, previews))
        if progress:
            progress(name)
    return paths


def relative_damping(rows, chosen: float | None = None, traces=(1.0, 1.5, 3.0)):
    """Fig. 10 against the relative damping ``b_rel``: a) damping ratios (least damped closed-loop pole
    under Eq. 13, solid; open-loop spring mode, dashed) for soft and stiff; b) the simulated link
    oscillation of Fig. 10 (rad p-p, steady and transient); c) the soft Fig. 10 link angle at the
    ``traces`` values of ``b_rel`` (Nm s/rad) present in ``rows``. ``chosen``: the configured value, marked."""
    fig, axes = grid(1, 3, "Sensitivity of Fig. 10 to the relative (VSAM) damping b_rel", figsize=(15, 4.6))
    b = [r["relative_damping"] for r in rows]
    ax = axes[0, 0]
    for mode, col in (("soft", "C0"), ("stiff", "C1")):
        ax.plot(b, [r[f"{mode}_closed_loop_damping"] for r in rows], "o-", color=col, label=f"{mode}: least damping under Eq. 13")
        ax.plot(
            b,
            [min(r[f"{mode}_open_loop_damping"], 1.5) for r in rows],
            "--",
            color=col,
            label=f"{mode}: open-loop spring mode (clipped at 1.5)",
        )
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set(xlabel="relative damping b_rel [Nm s/rad]", ylabel="damping ratio [1]", title="a) spring mode, linearised")
    ax = axes[0, 1]
    ax.plot(b, [max(r["soft_steady"], 1e-6) for r in rows], "s-", color="C0", label="soft, 4-5 s (before its load)")
    ax.plot(b, [max(r["stiff_steady"], 1e-6) for r in rows], "s-", color="C1", label="stiff, 4-5 s (after 10 Nm)")
    ax.plot(b, [r["soft_transient"] for r in rows], ":", color="C0", label="soft transient, 1.5-3 s")
    ax.axhline(0.05, color="k", ls=":", lw=1, label="0.05 rad p-p: does not settle")
    ax.set(
        xlabel="relative damping b_rel [Nm s/rad]",
        ylabel="link oscillation [rad p-p]",
        yscale="log",
        title="b) simulated Fig. 10: does the loop settle?",
    )
    ax = axes[0, 2]
    colours = iter(("C4", "C5", "C6", "C8", "C9"))
    for r in rows:
        if r["relative_damping"] in traces and "runs" in r:
            run = r["runs"]["soft"]
            ax.plot(run.t, run["q_l"], lw=1, color=next(colours), label=f"soft q_l at b_rel = {r['relative_damping']:g} Nm s/rad")
    ax.axhline(np.pi / 2, color="k", ls="--", lw=1, label="reference pi/2")
    ax.set(xlabel="time [s]", ylabel="link angle q_l [rad]", title="c) soft mode (21 Nm/rad), Fig. 10b")
    if chosen is not None:
        for a in axes.flat[:2]:
            a.axvline(chosen, color="gray", lw=6, alpha=0.25, label=f"configured b_rel: {chosen:g} Nm s/rad")
    legend(fig, ncols=4)
    return fig


def relative_damping_figure(
    rows, path: str | os.PathLike, chosen: float | None = None, fmt: str = "png", dpi=None, previews=None
) -> str:
    """Save :func:`relative_damping` at ``path`` (without its extension; one of :data:`FORMATS` is
    added); returns the path."""
    base = os.fspath(path)
    for ext in FORMATS:
        if base.endswith("." + ext):
            base = base[: -len(ext) - 1]
    return save_figure(relative_damping(rows, chosen), base, fmt, dpi, previews)


def speed_torque(curves: dict):
    """The motors' speed-torque lines against the catalogue's: one panel per motor from
    :func:`vssea.report.motor_curves`' result: the catalogue line at the nominal voltage (from its
    no-load speed and stall torque), the model's envelope ``kt min(I, (V - w / k_n) / R)`` at the
    nominal voltage and at the driver's largest output voltage, the drivers' peak and continuous
    current limits, the simulated spin-up at the peak current (the model's curve from a run) and the
    operating points of paper experiments."""
    fig, axes = grid(1, 2, "Motors: speed-torque lines, catalogue vs model (motor shaft)", figsize=(12, 5.0))
    operating = iter(("C4", "C5", "C6", "C8"))
    for j, m in enumerate((1, 2)):
        c = curves[m]
        ax = axes[0, j]
        n0, stall, u_n = c["catalogue"]["no_load_speed"], c["catalogue"]["stall_torque"], c["catalogue"]["voltage"]
        ax.plot(
            [0.0, n0],
            [stall, 0.0],
            "-",
            color="0.5",
            lw=2.5,
            alpha=0.5,
            label=f"motor {m}: catalogue line at {u_n:g} V ({c['catalogue']['part']})",
        )
        w = np.linspace(0.0, c["model"]["no_load_speed_nominal"], 200)
        ax.plot(w, c["model"]["line_nominal"](w), "--", color="C0", lw=1.2, label="model at the catalogue's nominal voltage")
        w2 = np.linspace(0.0, c["model"]["no_load_speed_supply"], 200)
        ax.plot(
            w2,
            c["model"]["envelope"](w2),
            "-",
            color="C1",
            lw=1.2,
            label=f"motor {m}: model envelope, {c['model']['v_max']:.2f} V and {c['model']['peak']:g} A from its driver",
        )
        ax.axhline(c["model"]["kt"] * c["model"]["continuous"], color="C3", lw=0.8, ls=":", label="continuous current limit")
        s = c["spin_up"]
        ax.plot(s["speed"], s["torque"], ".", ms=2.5, color="C2", label="simulated spin-up at the peak current", rasterized=True)
        for name, (ws, ts) in c["operating"].items():
            ax.plot(ws, ts, ".", ms=1.0, alpha=0.4, color=next(operating), label=f"operating points: {name}", rasterized=True)
        ax.set(
            xlabel="motor speed [rad/s]",
            ylabel="motor torque kt i [Nm]",
            title=f"{'ab'[j]}) motor {m}: {c['catalogue']['name']}",
            xlim=(0, 1.05 * max(n0, c["model"]["no_load_speed_nominal"])),
            ylim=(0, 1.05 * stall),
        )
    legend(fig, ncols=3, fontsize=7.5)
    return fig


def fig7_modulation(runs: dict):
    """Fig. 7b, c: 90 % and 70 % stiffness modulation at non-equilibrium positions, from
    :func:`vssea.report.fig7_modulation_runs`' runs (``{(m, q): SimResult}``), one row per panel: the
    local stiffness at the deflection (large deflection model, the map) against its reference, the
    zero-deflection stiffness of the same roller position, the small deflection model's Eq. 9 at the
    same roller and deflection; and the output torque."""
    mods = sorted({m for m, _ in runs}, reverse=True)
    fig, axes = grid(
        len(mods), 2, "Fig. 7b, c: stiffness modulation at a deflection (stiffness control at the deflection)", figsize=(11, 6.6)
    )
    for i, m in enumerate(mods):
        ax_k, ax_t = axes[i, 0], axes[i, 1]
        letter = "bc"[i]
        qs = sorted(q for mm, q in runs if mm == m)
        for j, q in enumerate(qs):
            r = runs[(m, q)]
            col = f"C{j}"
            ax_k.plot(r.t, r["stiffness"], color=col, label=f"at {q:g} rad ({np.degrees(q):.1f} deg): local stiffness (LDM)")
            ax_k.plot(r.t, r["stiffness_zero"], color=col, ls=":", lw=1)
            ax_k.plot(r.t, r["sdm_stiffness"], color=col, ls="-.", lw=1)
            ax_t.plot(r.t, np.abs(r["tau_s"]), color=col)
        r0 = runs[(m, qs[0])]
        ax_k.plot(r0.t, r0["ref_stiffness"], "--", color=COLOURS["ref"], lw=1, zorder=3, label="reference (local stiffness)")
        ax_k.set(
            xlabel="time [s]", ylabel="stiffness [Nm/rad]", title=f"{letter}) {100 * m:.0f} % stiffness modulation: stiffness"
        )
        ax_t.set(xlabel="time [s]", ylabel="output torque |tau_s| [Nm]", title=f"{letter}) {100 * m:.0f} %: output torque")
    legend(
        fig,
        extra=[
            (proxy(color="k", ls=":", lw=1), "zero-deflection stiffness of the roller position"),
            (proxy(color="k", ls="-.", lw=1), "SDM (Eq. 9) at the same roller and deflection"),
            (proxy(color="0.4", lw=1.5), "output torque: the deflection's colour"),
        ],
        ncols=3,
    )
    return fig


def run_overview(run):
    """The figure of ``vssea run --plot``: a) the motor-1 reference and the angles (and the
    deflection), b) the spring and load torques, c) the motor currents (raw and filtered), d) the
    stiffness against its reference; a simulated run's channels or a device run's measurements."""
    ch = run.channels

    def pick(*names):
        return next((n for n in names if n in ch), None)

    fig, axes = grid(2, 2, f"vssea run: {run.label}", figsize=(11, 6.4), sharex=True)
    ax = axes[0, 0]
    torque_mode = run.spec.get("mode") == "torque"
    if not torque_mode:
        ax.plot(run.t, run["ref"], "--", color=COLOURS["ref"], lw=1, zorder=3, label="motor-1 reference")
    for name, colour, what in (
        (pick("q_g", "meas_q_g"), "C0", "gear angle"),
        (pick("q_l", "meas_q_l"), "C1", "link angle"),
        (pick("deflection", "meas_deflection"), "C4", "deflection"),
    ):
        if name:
            ax.plot(run.t, run[name], color=colour, label=f"{what} {name}")
    ax.set(xlabel="time [s]", ylabel="angle [rad]", title="a) reference and angles")
    ax = axes[0, 1]
    for name, colour in ((pick("tau_s"), COLOURS["tau_s"]), (pick("tau_l"), COLOURS["tau_l"]), (pick("tau_m"), "C5")):
        if name:
            ax.plot(run.t, run[name], color=colour, label=f"{name} [Nm]")
    ax.set(xlabel="time [s]", ylabel="torque [Nm]", title="b) torques")
    ax = axes[1, 0]
    for m, colour in ((1, "C6"), (2, COLOURS["i_m2"])):
        name = pick(f"i_m{m}", f"meas_i_m{m}")
        if name:
            raw_and_filtered(ax, run.t, run[name], colour=colour, name=f"motor-{m} current {name}")
    ax.set(xlabel="time [s]", ylabel="current [A]", title="c) motor currents")
    ax = axes[1, 1]
    if "ref_stiffness" in ch and run.spec.get("motor2_mode", "stiffness") != "roller":
        ax.plot(run.t, run["ref_stiffness"], "--", color=COLOURS["ref"], lw=1, zorder=3, label="stiffness reference")
    if "stiffness_zero" in ch:
        ax.plot(run.t, run["stiffness_zero"], color=COLOURS["stiffness_zero"], label="stiffness at zero deflection")
    ax.set(xlabel="time [s]", ylabel="stiffness [Nm/rad]", title="d) stiffness")
    legend(fig, ncols=4)
    return fig
