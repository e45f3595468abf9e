"""Figures of the paper's experiments (Figs. 9-15), with the paper's panels, from runs.

Each ``figN(runs)`` takes a mapping ``(mode, variant) -> Run`` (as :func:`vssea.report.run_all`
returns per experiment; missing panels raise ``KeyError``) and returns a matplotlib ``Figure``;
axes carry units. :func:`write_experiment_figures` saves all of them as PNG.
:func:`relative_damping` draws the sensitivity of Fig. 10 to the relative (VSAM) damping from
:func:`vssea.report.relative_damping_sensitivity`'s rows.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")  # headless by default
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = [
    "FIGURES",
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
    "speed_torque",
    "write_experiment_figures",
]


def _grid(nrows, ncols, title, figsize=None):
    fig, axes = plt.subplots(nrows, ncols, figsize=figsize or (5.2 * ncols, 3.2 * nrows), constrained_layout=True, squeeze=False)
    fig.suptitle(title)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    return fig, axes


def _positions(ax, run, measured: tuple[str, ...], title: str):
    ax.plot(run.t, run["ref"], "k--", lw=1, label="reference")
    for ch in measured:
        ax.plot(run.t, run[ch], label=ch)
    ax.set(xlabel="time [s]", ylabel="angle [rad]", title=title)
    ax.legend(fontsize=7)


def _loads(ax, run):
    ax.plot(run.t, run["tau_l"], label="load tau_l")
    ax.plot(run.t, run["tau_s"], label="spring torque tau_s")
    ax.set(xlabel="time [s]", ylabel="torque [Nm]")
    ax.legend(fontsize=7)


def _position_regulation(runs, measured, title):
    fig, axes = _grid(2, 2, title)
    for j, (mode, label) in enumerate((("stiff", "a) stiff mode"), ("soft", "b) soft mode"))):
        r = runs[(mode, None)]
        _positions(axes[0, j], r, measured, f"{label}, {r.params['stiffness']:.0f} Nm/rad")
        _loads(axes[1, j], r)
    return fig


def fig9(runs):
    """Fig. 9: gear-position PID (Eq. 12) at pi/2 with loads: a) stiff, b) soft."""
    return _position_regulation(runs, ("q_g", "q_l"), "Fig. 9: gear position control (Eq. 12), load on the link after 2 s")


def fig10(runs):
    """Fig. 10: link-position PID (Eq. 13) at pi/2 with loads: a) stiff, b) soft."""
    return _position_regulation(runs, ("q_l", "q_g"), "Fig. 10: link position control (Eq. 13) under load")


def fig11(runs, title: str = "Fig. 11: link trajectory tracking (Eq. 13), K (1 - cos(2 pi f (t - 1)))"):
    """Fig. 11: (1 - cos) tracking: a) soft 0.1 Hz, b) soft 1 Hz, c) stiff 0.1 Hz, d) stiff 1 Hz."""
    fig, axes = _grid(2, 2, title)
    for i, mode in enumerate(("soft", "stiff")):
        for j, variant in enumerate(("slow", "fast")):
            r = runs[(mode, variant)]
            letter = "abcd"[2 * i + j]
            _positions(
                axes[i, j],
                r,
                ("q_l",),
                f"{letter}) {mode} mode, f = {r.params['frequency']:g} Hz, K = {r.params['amplitude']:.3g} rad",
            )
    return fig


def fig12(runs):
    """Fig. 12: deflection (force) control: a) regulation soft, b) tracking soft, c) regulation stiff, d) tracking stiff."""
    fig, axes = _grid(2, 2, "Fig. 12: force control by the deflection PID (Eq. 14)")
    for i, mode in enumerate(("soft", "stiff")):
        for j, variant in enumerate(("regulation", "tracking")):
            r = runs[(mode, variant)]
            ax = axes[i, j]
            ax.plot(r.t, r["ref"], "k--", lw=1, label="deflection reference")
            ax.plot(r.t, r["deflection"], label="deflection q_l - q_g")
            ax.set(xlabel="time [s]", ylabel="deflection [rad]", title=f"{'abcd'[2 * i + j]}) {variant} control, {mode} mode")
            tw = ax.twinx()
            tw.plot(r.t, r["tau_s"], color="C3", lw=1, label="spring torque")
            tw.set_ylabel("spring torque tau_s [Nm]", color="C3")
            ax.legend(fontsize=7, loc="lower left")
    return fig


def _stiffness_and_current(ax_k, ax_i, r, title):
    ax_k.plot(r.t, r["stiffness_zero"], label="stiffness (zero deflection)")
    ax_k.plot(r.t, r["stiffness"], "--", lw=1, label="local stiffness")
    ax_k.set(xlabel="time [s]", ylabel="stiffness [Nm/rad]", title=title)
    ax_k.legend(fontsize=7)
    ax_i.plot(r.t, r["i_m2"], color="C2", label="motor-2 current i_m2")
    ax_i.set(xlabel="time [s]", ylabel="current [A]")
    ax_i.legend(fontsize=7)


def fig13(runs):
    """Fig. 13: stiffness modulation at equilibrium: a) 0.1 Hz, b) 1 Hz (stiffness and motor-2 current)."""
    fig, axes = _grid(2, 2, "Fig. 13: stiffness modulation at an equilibrium position")
    for j, (variant, label) in enumerate((("slow", "a) 0.1 Hz"), ("fast", "b) 1 Hz"))):
        r = runs[(None, variant)]
        _stiffness_and_current(axes[0, j], axes[1, j], r, f"{label} stiffness modulation")
    return fig


def fig14(runs):
    """Fig. 14: 10 % modulation off equilibrium: a) stiffness, b) torque and current (stiff); c), d) soft."""
    fig, axes = _grid(2, 2, "Fig. 14: stiffness modulation at non-equilibrium positions")
    for j, mode in enumerate(("stiff", "soft")):
        r = runs[(mode, None)]
        ax_k, ax_t = axes[0, j], axes[1, j]
        ax_k.plot(r.t, r["stiffness_zero"], label="stiffness (zero deflection)")
        ax_k.plot(r.t, r["ref_stiffness"], "k--", lw=1, label="reference")
        ax_k.set(xlabel="time [s]", ylabel="stiffness [Nm/rad]", title=f"{'ac'[j]}) stiffness modulation, {mode} mode")
        ax_k.legend(fontsize=7)
        ax_t.plot(r.t, r["tau_s"], label="output torque tau_s")
        ax_t.set(xlabel="time [s]", ylabel="torque [Nm]", title=f"{'bd'[j]}) output torque and motor current, {mode} mode")
        tw = ax_t.twinx()
        tw.plot(r.t, r["i_m2"], color="C2", lw=1)
        tw.set_ylabel("motor-2 current i_m2 [A]", color="C2")
        ax_t.legend(fontsize=7, loc="lower left")
    return fig


def fig15(runs):
    """Fig. 15: energy of stiffness modulation vs stored spring energy: a) stiff, b) soft (the Fig. 14 runs)."""
    fig, axes = _grid(1, 2, "Fig. 15: energy cost of stiffness modulation vs potential energy in the springs")
    for j, mode in enumerate(("stiff", "soft")):
        r = runs[(mode, None)]
        start = float(r.params.get("start", 2.0))
        i0 = int(np.searchsorted(r.t, start))
        ax = axes[0, j]
        ax.plot(r.t, r["spring_energy"], label="energy stored in the leaves")
        cost = np.where(r.t >= start, r["m2_elec_energy"] - r["m2_elec_energy"][i0], np.nan)
        ax.plot(r.t, cost, label="motor-2 electrical energy since the modulation starts")
        ax.plot(r.t, np.where(r.t >= start, r["m2_mech_energy"] - r["m2_mech_energy"][i0], np.nan), ":", label="motor-2 work")
        ax.set(xlabel="time [s]", ylabel="energy [J]", title=f"{'ab'[j]}) {mode} mode")
        ax.legend(fontsize=7)
    return fig


FIGURES = {"fig9": fig9, "fig10": fig10, "fig11": fig11, "fig12": fig12, "fig13": fig13, "fig14": fig14, "fig15": fig15}
"""Experiment name -> figure function."""


def write_experiment_figures(runs_by_experiment, out: str | os.PathLike) -> list[str]:
    """Save every figure whose runs are in ``runs_by_experiment`` (``name -> {(mode, variant): Run}``)
    as ``out/figN.png``; returns the paths. Fig. 15 uses the Fig. 14 runs if it has none of its own."""
    os.makedirs(out, exist_ok=True)
    paths = []
    for name, fn in FIGURES.items():
        runs = runs_by_experiment.get(name) or (runs_by_experiment.get("fig14") if name == "fig15" else None)
        if not runs:
            continue
        fig = fn(runs)
        path = os.path.join(os.fspath(out), f"{name}.png")
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths


def relative_damping(rows, chosen: float | None = None, traces=(1.0, 1.5, 3.0)):
    """Fig. 10 against the relative damping ``b_rel``: a) damping ratios (least damped closed-loop pole
    under Eq. 13, solid; open-loop spring mode, dashed) for soft and stiff; b) the simulated link
    oscillation of Fig. 10 (rad p-p, steady and transient); c) the soft Fig. 10 link angle at the
    ``traces`` values of ``b_rel`` (Nm s/rad) present in ``rows``. ``chosen``: the configured value, marked."""
    fig, axes = _grid(1, 3, "Sensitivity of Fig. 10 to the relative (VSAM) damping b_rel", figsize=(15, 4.2))
    b = [r["relative_damping"] for r in rows]
    ax = axes[0, 0]
    for mode, col in (("soft", "C0"), ("stiff", "C1")):
        ax.plot(b, [r[f"{mode}_closed_loop_damping"] for r in rows], "o-", color=col, label=f"{mode}: under Eq. 13")
        ax.plot(
            b,
            [min(r[f"{mode}_open_loop_damping"], 1.5) for r in rows],
            "--",
            color=col,
            label=f"{mode}: open loop (clipped at 1.5)",
        )
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set(xlabel="relative damping b_rel [Nm s/rad]", ylabel="damping ratio [1]", title="a) spring mode, linearised")
    ax = axes[0, 1]
    ax.plot(b, [max(r["soft_steady"], 1e-6) for r in rows], "o-", color="C0", label="soft, 4-5 s (before its load)")
    ax.plot(b, [max(r["stiff_steady"], 1e-6) for r in rows], "o-", color="C1", label="stiff, 4-5 s (after 10 Nm)")
    ax.plot(b, [r["soft_transient"] for r in rows], ":", color="C0", label="soft transient, 1.5-3 s")
    ax.axhline(0.05, color="k", ls=":", lw=1, label="0.05 rad p-p: does not settle")
    ax.set(
        xlabel="relative damping b_rel [Nm s/rad]",
        ylabel="link oscillation [rad p-p]",
        yscale="log",
        title="b) simulated Fig. 10: does the loop settle?",
    )
    ax = axes[0, 2]
    for r in rows:
        if r["relative_damping"] in traces and "runs" in r:
            run = r["runs"]["soft"]
            ax.plot(run.t, run["q_l"], lw=1, label=f"b_rel = {r['relative_damping']:g} Nm s/rad")
    ax.axhline(np.pi / 2, color="k", ls="--", lw=1, label="reference pi/2")
    ax.set(xlabel="time [s]", ylabel="link angle q_l [rad]", title="c) soft mode (21 Nm/rad), Fig. 10b")
    for a in axes.flat[:2]:
        if chosen is not None:
            a.axvline(chosen, color="gray", lw=6, alpha=0.25, label=f"configured: {chosen:g}")
    for a in axes.flat:
        a.legend(fontsize=7)
    return fig


def relative_damping_figure(rows, path: str | os.PathLike, chosen: float | None = None) -> str:
    """Save :func:`relative_damping` as a PNG at ``path``; returns the path."""
    fig = relative_damping(rows, chosen)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return os.fspath(path)


def speed_torque(curves: dict):
    """The motors' speed-torque lines against the catalogue's: one panel per motor from
    :func:`vssea.report.motor_curves`' result: the catalogue line at the nominal voltage (from its
    no-load speed and stall torque), the model's envelope ``kt min(I, (V - w / k_n) / R)`` at the
    nominal voltage and at the driver's largest output voltage, the drivers' peak and continuous
    current limits, the simulated spin-up at the peak current (the model's curve from a run) and the
    operating points of paper experiments."""
    fig, axes = _grid(1, 2, "Motors: speed-torque lines, catalogue vs model (motor shaft)", figsize=(12, 4.4))
    for j, m in enumerate((1, 2)):
        c = curves[m]
        ax = axes[0, j]
        n0, stall, u_n = c["catalogue"]["no_load_speed"], c["catalogue"]["stall_torque"], c["catalogue"]["voltage"]
        ax.plot(
            [0.0, n0], [stall, 0.0], "k-", lw=2.5, alpha=0.35, label=f"catalogue line at {u_n:g} V ({c['catalogue']['part']})"
        )
        w = np.linspace(0.0, c["model"]["no_load_speed_nominal"], 200)
        ax.plot(w, c["model"]["line_nominal"](w), "C0--", lw=1.2, label=f"model, {u_n:g} V at the terminals")
        w2 = np.linspace(0.0, c["model"]["no_load_speed_supply"], 200)
        ax.plot(
            w2,
            c["model"]["envelope"](w2),
            "C1-",
            lw=1.2,
            label=f"model envelope: {c['model']['v_max']:.2f} V, {c['model']['peak']:g} A",
        )
        ax.axhline(c["model"]["kt"] * c["model"]["continuous"], color="C3", lw=0.8, ls=":", label="continuous current limit")
        s = c["spin_up"]
        ax.plot(s["speed"], s["torque"], ".", ms=2.5, color="C2", label="simulated spin-up at the peak current")
        for name, (ws, ts) in c["operating"].items():
            ax.plot(ws, ts, ",", alpha=0.4, label=f"operating points: {name}")
        ax.set(
            xlabel="motor speed [rad/s]",
            ylabel="motor torque kt i [Nm]",
            title=f"{'ab'[j]}) motor {m}: {c['catalogue']['name']}",
            xlim=(0, 1.05 * max(n0, c["model"]["no_load_speed_nominal"])),
            ylim=(0, 1.05 * stall),
        )
        ax.legend(fontsize=6.5, loc="upper right")
    return fig


def fig7_modulation(runs: dict):
    """Fig. 7b, c: 90 % and 70 % stiffness modulation at non-equilibrium positions, from
    :func:`vssea.report.fig7_modulation_runs`' runs (``{(m, q): SimResult}``): the local stiffness at
    the deflection (large deflection model, the map) against its reference, the zero-deflection
    stiffness of the same roller position, the small deflection model's Eq. 9 at the same roller and
    deflection, and the output torque."""
    mods = sorted({m for m, _ in runs}, reverse=True)
    fig, axes = _grid(2, len(mods), "Fig. 7b, c: stiffness modulation at a deflection (stiffness control at the deflection)")
    for j, m in enumerate(mods):
        ax_k, ax_t = axes[0, j], axes[1, j]
        for i, q in enumerate(sorted(q for mm, q in runs if mm == m)):
            r = runs[(m, q)]
            col = f"C{i}"
            ax_k.plot(r.t, r["stiffness"], color=col, label=f"LDM at {q:g} rad ({np.degrees(q):.1f} deg)")
            ax_k.plot(r.t, r["stiffness_zero"], color=col, ls=":", lw=1)
            ax_k.plot(r.t, r["sdm_stiffness"], color=col, ls="-.", lw=1)
            ax_t.plot(r.t, np.abs(r["tau_s"]), color=col, label=f"{q:g} rad")
        r0 = runs[(m, min(q for mm, q in runs if mm == m))]
        ax_k.plot(r0.t, r0["ref_stiffness"], "k--", lw=1, label="reference (local stiffness)")
        ax_k.plot([], [], "k:", lw=1, label="zero-deflection stiffness of the roller position")
        ax_k.plot([], [], "k-.", lw=1, label="SDM (Eq. 9) at the same roller and deflection")
        ax_k.set(xlabel="time [s]", ylabel="stiffness [Nm/rad]", title=f"{'bc'[j]}) {100 * m:.0f} % stiffness modulation")
        ax_k.legend(fontsize=6.5)
        ax_t.set(xlabel="time [s]", ylabel="output torque |tau_s| [Nm]", title=f"{'bc'[j]}) output torque")
        ax_t.legend(fontsize=7)
    return fig


def identified_fig10(default_runs, identified_runs, labels=("prototype defaults", "identified")):
    """Fig. 10 with two configurations: the link angle of the stiff (a) and the soft (b) link-PID
    runs, the prototype's defaults beside an identified configuration (the relative damping decides
    whether the soft loop settles)."""
    fig, axes = _grid(1, 2, "Fig. 10 re-run: link position control (Eq. 13) under load, two configurations", (12, 4.2))
    for j, mode in enumerate(("stiff", "soft")):
        ax = axes[0, j]
        for runs, label, style in ((default_runs, labels[0], "-"), (identified_runs, labels[1], "--")):
            r = runs["fig10"][(mode, None)]
            ax.plot(r.t, r["q_l"], style, lw=1.0, label=f"q_l, {label}")
        ax.axhline(np.pi / 2, color="k", lw=0.6, ls=":")
        ax.set(xlabel="time [s]", ylabel="link angle [rad]", title=f"{'ab'[j]}) {mode} mode")
        ax.legend(loc="lower right", fontsize=8)
    return fig
