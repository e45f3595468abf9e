"""Figures of the mechanism: the paper's Fig. 5c, Fig. 7 and Fig. 8, from the model, and the
datasheet's figures (torque- and stiffness-deflection families, energy to change and hold stiffness).

Each function returns a matplotlib ``Figure`` (the caller saves or shows it); axes carry units;
the rules of ``vssea._figstyle`` hold (one legend below the axes, the paper's panel letters row by
row, the safe deflection marked: solid inside it, dotted past it).
"""

from __future__ import annotations

import os

import numpy as np

from ._figstyle import grid, legend, proxy
from ._figstyle import save as _save
from .mechanics import TorqueMap, Vsam

__all__ = [
    "datasheet_energy",
    "datasheet_families",
    "fig5c_torque_components",
    "fig7_torque_stiffness",
    "fig8_motor2_load",
    "write_datasheet_figures",
    "write_mechanics_figures",
]


def _roller_positions(vsam: Vsam, n: int = 5) -> np.ndarray:
    """Roller positions spaced evenly in log stiffness from softest to stiffest."""
    soft, stiff = vsam.stiffness_range()
    ks = np.geomspace(soft, stiff, n)
    lo, hi = vsam.roller_limits
    return np.clip(vsam.roller_for_stiffness(ks), lo, hi)


def _curves(vsam: Vsam, x: float, n: int = 200):
    limit = vsam.config["vsam.deflection_limit"]
    q = np.linspace(0.0, limit, n)
    ldm = vsam.ldm(np.full_like(q, x), q)
    return q, ldm, np.asarray(ldm.valid)


def _split(ax, q_deg, y, valid, colour, label=None, **kw):
    """``y`` solid where ``valid`` (the safe range), dotted past it (sharing the boundary point)."""
    inside = np.flatnonzero(valid)
    last = inside[-1] if inside.size else -1
    ax.plot(q_deg[: last + 1], y[: last + 1], color=colour, label=label, **kw)
    if last + 1 < len(q_deg):
        ax.plot(q_deg[max(last, 0) :], y[max(last, 0) :], ":", color=colour, **kw)


_SAFE_STYLES = [
    (proxy(color="k", lw=1.5), "inside the safe deflection (leaves below yield, roller on the leaf, before the torque peak)"),
    (proxy(color="k", ls=":", lw=1.5), "past the safe deflection (not reachable without damage)"),
]


def fig7_torque_stiffness(vsam: Vsam, map_: TorqueMap | None = None):
    """Fig. 7a: LDM vs SDM torque over deflection at several roller positions, and its stiffness.

    Solid: LDM inside the safe range; dotted: LDM past it (overstress, roller off the leaf or past
    the torque peak); dashed: the paper's SDM (Eqs. 8-9). Markers: torque-map lookups.
    """
    fig, axes = grid(1, 2, "Fig. 7a: output torque and stiffness of the VSAM over deflection", figsize=(11, 4.8))
    ax_t, ax_k = axes[0]
    for i, x in enumerate(_roller_positions(vsam)):
        q, ldm, valid = _curves(vsam, x)
        col = f"C{i}"
        k0 = float(vsam.sdm_stiffness(x, 0.0))
        qd = np.degrees(q)
        _split(ax_t, qd, ldm.torque, valid, col, label=f"x_r = {1e3 * x:.1f} mm ({k0:.0f} Nm/rad)")
        ax_t.plot(qd, vsam.sdm_torque(x, q), "--", color=col, lw=1)
        _split(ax_k, qd, ldm.stiffness, valid, col)
        ax_k.plot(qd, vsam.sdm_stiffness(x, q), "--", color=col, lw=1)
        if map_ is not None:
            qm = q[::20]
            lk = map_.lookup(np.full_like(qm, x), qm)
            ax_t.plot(np.degrees(qm), lk.torque, "o", ms=3, color=col)
            ax_k.plot(np.degrees(qm), lk.stiffness, "o", ms=3, color=col)
    ax_t.set(xlabel="deflection q = q_l - q_g [deg]", ylabel="spring torque tau_s [Nm]", title="a) static output torque")
    ax_k.set(
        xlabel="deflection q = q_l - q_g [deg]",
        ylabel="stiffness d tau_s / dq [Nm/rad]",
        yscale="log",
        title="a) its stiffness d tau_s / dq",
    )
    extra = [(proxy(color="k", lw=1.5), "LDM (large deflection model), inside the safe deflection")]
    extra += [
        (proxy(color="k", ls=":", lw=1.5), "LDM past the safe deflection"),
        (proxy(color="k", ls="--", lw=1), "SDM (Eqs. 8, 9)"),
    ]
    if map_ is not None:
        extra.append((proxy(color="k", marker="o", ms=3, ls=""), "torque-map lookups"))
    legend(fig, extra=extra, ncols=3)
    return fig


def fig5c_torque_components(vsam: Vsam):
    """Fig. 5c analogue: the output torque against the part carried by the lateral force.

    The paper's FEM shows ``tau_l`` vs ``tau_hat = F_y r``. In our model the lateral force per
    leaf ``F_y`` acts at lever ``r cos q`` (virtual work), so ``tau = n F_y r cos q``; the figure
    shows both ``n F_y r`` and ``tau`` with the normal-force magnitude ``n F_n r`` for scale.
    Each setting is drawn solid up to its safe deflection and dotted past it; a bar marks where its
    safe range ends, and its legend entry gives the angle, the torque there and the reason.
    """
    fig, axes = grid(1, 1, "Fig. 5c: output torque and the lateral-force torque", figsize=(9.0, 5.6))
    ax = axes[0, 0]
    n = vsam.config["leaf.count"]
    r = vsam.config["vsam.lever_radius"]
    limit = vsam.config["vsam.deflection_limit"]
    for i, x in enumerate(_roller_positions(vsam, 3)):
        q, ldm, valid = _curves(vsam, x)
        col = f"C{i}"
        qd = np.degrees(q)
        k0 = float(vsam.sdm_stiffness(x, 0.0))
        q_safe = float(vsam.safe_deflection(x))
        # Where the safe range ends goes into the legend, not onto the axes (no text over the curves).
        if q_safe < limit - 1e-9:
            tau_safe = float(vsam.ldm(x, q_safe).torque)
            ax.plot([np.degrees(q_safe)] * 2, [tau_safe / 2.2, tau_safe * 2.2], color=col, lw=2.5)
            safe = f"safe to {np.degrees(q_safe):.1f} deg, {tau_safe:.0f} Nm ({vsam.safe_deflection_reason(x)})"
        else:
            safe = f"safe to the {np.degrees(limit):.0f} deg hard stop"
        _split(ax, qd, ldm.torque, valid, col, label=f"x_r = {1e3 * x:.1f} mm ({k0:.0f} Nm/rad): {safe}")
        _split(ax, qd, n * ldm.lateral_force * r, valid, col, lw=1, dashes=(5, 2))
        fn = np.hypot(ldm.lateral_force, ldm.axial_force / n)
        _split(ax, qd, n * fn * r, valid, col, lw=0.8, alpha=0.6)
    ax.set(xlabel="deflection q [deg]", ylabel="torque [Nm]", yscale="log")
    legend(
        fig,
        extra=[
            (proxy(color="k", lw=1.5), "tau_l, the output torque (LDM)"),
            (proxy(color="k", lw=1, dashes=(5, 2)), "tau_hat = n F_y r, the lateral force's part"),
            (proxy(color="k", lw=0.8, alpha=0.6), "n F_n r, the normal force for scale"),
            (proxy(color="k", ls=":", lw=1.5), "dotted: past the setting's safe deflection"),
            (proxy(color="k", lw=2.5), "bar: where the setting's safe range ends"),
        ],
        ncols=2,
    )
    return fig


def fig8_motor2_load(vsam: Vsam):
    """Fig. 8: motor-2 disturbance torque and output torque over deflection.

    LDM: ``eta * F_ax`` from the normal contact force; SDM: Eq. 11 with the ball-screw relation
    (``eta`` in place of the lever ``r``, docs/mechanics.md). Shown as magnitudes; the LDM solid
    inside the safe deflection, dotted past it.
    """
    fig, axes = grid(1, 2, "Fig. 8: disturbance torque of the stiffness modulation motor", figsize=(11, 4.8))
    ax_d, ax_t = axes[0]
    for i, x in enumerate(_roller_positions(vsam, 4)):
        q, ldm, valid = _curves(vsam, x)
        col = f"C{i}"
        qd = np.degrees(q)
        _split(ax_d, qd, 1e3 * np.abs(ldm.motor2_torque), valid, col, label=f"x_r = {1e3 * x:.1f} mm")
        ax_d.plot(qd, 1e3 * np.abs(vsam.sdm_motor2_torque(x, q)), "--", color=col, lw=1)
        _split(ax_t, qd, ldm.torque, valid, col)
    ax_d.set(xlabel="deflection q [deg]", ylabel="|tau_s^dis| on motor 2 [mNm]", yscale="log", title="a) motor-2 load")
    ax_t.set(xlabel="deflection q [deg]", ylabel="static output torque tau_s = tau_l [Nm]", title="b) output torque")
    legend(
        fig,
        extra=[
            (proxy(color="k", lw=1.5), "LDM, inside the safe deflection"),
            (proxy(color="k", ls=":", lw=1.5), "LDM past the safe deflection"),
            (proxy(color="k", ls="--", lw=1), "SDM (Eq. 11)"),
        ],
        ncols=4,
    )
    return fig


def write_mechanics_figures(
    vsam: Vsam,
    out_dir: str | os.PathLike,
    map_: TorqueMap | None = None,
    *,
    fmt: str = "png",
    dpi: float | None = None,
    progress=None,
    previews: dict | None = None,
) -> list[str]:
    """Write Fig. 5c, 7 and 8 (``fmt``: png, svg or pdf; ``dpi``) into ``out_dir``; returns the paths.
    ``progress(name)`` after each figure."""
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for name, make in (
        ("fig5c_torque_components", lambda: fig5c_torque_components(vsam)),
        ("fig7_torque_stiffness", lambda: fig7_torque_stiffness(vsam, map_)),
        ("fig8_motor2_load", lambda: fig8_motor2_load(vsam)),
    ):
        paths.append(_save(make(), os.path.join(os.fspath(out_dir), name), fmt, dpi, previews))
        if progress:
            progress(name)
    return paths


def datasheet_families(sheet: dict):
    """The datasheet's families (``vssea.datasheet.datasheet``): a) torque-deflection and
    b) stiffness-deflection at each stiffness setting, over the setting's maximum deflection."""
    fig, axes = grid(
        1,
        2,
        "Datasheet: torque and stiffness over deflection per stiffness setting (to each setting's maximum deflection)",
        figsize=(11, 4.8),
    )
    ax_t, ax_k = axes[0]
    for i, f in enumerate(sheet["families"]):
        q = np.degrees(f["deflection"])
        ax_t.plot(q, f["torque"], color=f"C{i}", label=f"{f['stiffness']:.0f} Nm/rad (x_r = {1e3 * f['roller_position']:.1f} mm)")
        ax_k.plot(q, f["local_stiffness"], color=f"C{i}")
    ax_t.set(xlabel="deflection q = q_l - q_g [deg]", ylabel="spring torque tau_s [Nm]", title="a) torque-deflection")
    ax_k.set(
        xlabel="deflection q = q_l - q_g [deg]",
        ylabel="stiffness d tau_s / dq [Nm/rad]",
        yscale="log",
        title="b) stiffness-deflection",
    )
    lg = legend(fig, ncols=5)
    if lg is not None:
        lg.set_title("zero-deflection stiffness of each setting", prop={"size": 8})
    return fig


def datasheet_energy(sheet: dict, vsam: Vsam | None = None, map_: TorqueMap | None = None):
    """a) Energy to change stiffness softest -> each setting (up) and back, at equilibrium and at a
    deflection; b) copper power to hold each setting against the leaves' axial force over deflection
    (needs ``map_``; without it only panel a is drawn)."""
    fig, axes = grid(
        1,
        2 if map_ is not None else 1,
        "Datasheet: energy to change and to hold stiffness (motor 2)",
        figsize=(11 if map_ is not None else 6, 4.8),
    )
    ax = axes[0, 0]
    styles = {("equilibrium", "up"): ("C0", "o-"), ("equilibrium", "back"): ("C1", "o--")}
    styles.update({("deflection", "up"): ("C2", "s-"), ("deflection", "back"): ("C3", "s--")})
    for at in ("equilibrium", "deflection"):
        rows = [s for s in sheet["stiffness_steps"] if s["at"] == at]
        if not rows:
            continue
        k = [s["to_stiffness"] for s in rows]
        lab = "equilibrium" if at == "equilibrium" else f"at {np.degrees(sheet['energy_deflection']):.1f} deg"
        for way, text in (("up", f"softest -> k, {lab}"), ("back", f"k -> softest, {lab}")):
            col, fmt = styles[(at, way)]
            ax.plot(k, [s[f"energy_{way}"] for s in rows], fmt, color=col, label=text)
    ax.set(
        xlabel="target zero-deflection stiffness k [Nm/rad]",
        ylabel="motor-2 electrical energy per move [J]",
        xscale="log",
        title=f"a) energy to change stiffness ({sheet['move_time']:g} s moves)",
    )
    if map_ is not None:
        ax = axes[0, 1]
        cfg = map_.config
        for i, (f, p) in enumerate(zip(sheet["families"], sheet["per_stiffness"], strict=True)):
            q = np.geomspace(1e-3, 1.0, 60) * p["max_deflection"]
            tau2 = map_.motor2_torque(np.full_like(q, p["roller_position"]), q)
            power = cfg["motor2.resistance"] * (np.asarray(tau2) / cfg["motor2.torque_constant"]) ** 2
            ax.plot(np.degrees(q), power, color=f"C{i + 4}", label=f"hold {f['stiffness']:.0f} Nm/rad")
        ax.set(
            xlabel="deflection q [deg]",
            ylabel="motor-2 copper power to hold [W]",
            yscale="log",
            title="b) power to hold stiffness (0 W at q = 0)",
        )
    legend(fig, ncols=3)
    return fig


def write_datasheet_figures(
    sheet: dict,
    out_dir: str | os.PathLike,
    map_: TorqueMap | None = None,
    *,
    fmt: str = "png",
    dpi: float | None = None,
    progress=None,
    previews: dict | None = None,
) -> list[str]:
    """Write ``datasheet_families`` and ``datasheet_energy`` (``fmt``: png, svg or pdf; ``dpi``) into
    ``out_dir``; returns the paths. ``progress(name)`` after each figure."""
    os.makedirs(out_dir, exist_ok=True)
    if map_ is None:
        from ._core import ActuatorConfig

        map_ = TorqueMap.build(ActuatorConfig.from_toml_string(sheet["config_toml"])) if "config_toml" in sheet else None
    paths = []
    for name, make in (
        ("datasheet_families", lambda: datasheet_families(sheet)),
        ("datasheet_energy", lambda: datasheet_energy(sheet, map_=map_)),
    ):
        paths.append(_save(make(), os.path.join(os.fspath(out_dir), name), fmt, dpi, previews))
        if progress:
            progress(name)
    return paths
