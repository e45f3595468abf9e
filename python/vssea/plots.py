"""Figures of the mechanism: the paper's Fig. 5c, Fig. 7 and Fig. 8, from the model, and the
datasheet's figures (torque- and stiffness-deflection families, energy to change and hold stiffness).

Each function returns a matplotlib ``Figure`` (the caller saves or shows it); axes carry units.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")  # headless by default; callers with a GUI can switch backends first
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .mechanics import TorqueMap, Vsam  # noqa: E402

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


def fig7_torque_stiffness(vsam: Vsam, map_: TorqueMap | None = None):
    """Fig. 7: LDM vs SDM torque and stiffness over deflection at several roller positions.

    Solid: LDM inside the safe range; dotted: LDM past it (overstress, roller off the leaf or past
    the torque peak); dashed: the paper's SDM (Eqs. 8-9). Markers: torque-map lookups.
    """
    fig, (ax_t, ax_k) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    for x in _roller_positions(vsam):
        q, ldm, valid = _curves(vsam, x)
        k0 = float(vsam.sdm_stiffness(x, 0.0))
        (line,) = ax_t.plot(np.degrees(q[valid]), ldm.torque[valid], label=f"x_r = {1e3 * x:.1f} mm ({k0:.0f} Nm/rad)")
        col = line.get_color()
        ax_t.plot(np.degrees(q[~valid]), ldm.torque[~valid], ":", color=col)
        ax_t.plot(np.degrees(q), vsam.sdm_torque(x, q), "--", color=col, lw=1)
        ax_k.plot(np.degrees(q[valid]), ldm.stiffness[valid], color=col)
        ax_k.plot(np.degrees(q[~valid]), ldm.stiffness[~valid], ":", color=col)
        ax_k.plot(np.degrees(q), vsam.sdm_stiffness(x, q), "--", color=col, lw=1)
        if map_ is not None:
            qm = q[::20]
            lk = map_.lookup(np.full_like(qm, x), qm)
            ax_t.plot(np.degrees(qm), lk.torque, "o", ms=3, color=col)
            ax_k.plot(np.degrees(qm), lk.stiffness, "o", ms=3, color=col)
    ax_t.set(
        xlabel="deflection q = q_l - q_g [deg]", ylabel="spring torque tau_s [Nm]", title="a) torque: LDM (solid), SDM (dashed)"
    )
    ax_k.set(
        xlabel="deflection q = q_l - q_g [deg]",
        ylabel="stiffness d tau_s / dq [Nm/rad]",
        yscale="log",
        title="b) stiffness: LDM (solid), SDM (dashed)",
    )
    ax_t.legend(fontsize=7)
    for ax in (ax_t, ax_k):
        ax.grid(alpha=0.3)
    fig.suptitle("Fig. 7: output torque and stiffness of the VSAM (dotted: outside the safe range)")
    return fig


def fig5c_torque_components(vsam: Vsam):
    """Fig. 5c analogue: the output torque against the part carried by the lateral force.

    The paper's FEM shows ``tau_l`` vs ``tau_hat = F_y r``. In our model the lateral force per
    leaf ``F_y`` acts at lever ``r cos q`` (virtual work), so ``tau = n F_y r cos q``; the figure
    shows both ``n F_y r`` and ``tau`` with the normal-force magnitude ``n F_n r`` for scale.
    """
    fig, ax = plt.subplots(figsize=(6.5, 4.2), constrained_layout=True)
    n = vsam.config["leaf.count"]
    r = vsam.config["vsam.lever_radius"]
    for x in _roller_positions(vsam, 3):
        q, ldm, valid = _curves(vsam, x)
        (line,) = ax.plot(np.degrees(q), ldm.torque, label=f"tau_l, x_r = {1e3 * x:.1f} mm")
        col = line.get_color()
        ax.plot(np.degrees(q), n * ldm.lateral_force * r, "--", color=col, label="tau_hat = n F_y r")
        fn = np.hypot(ldm.lateral_force, ldm.axial_force / n)
        ax.plot(np.degrees(q), n * fn * r, ":", color=col, label="n F_n r")
    ax.set(
        xlabel="deflection q [deg]",
        ylabel="torque [Nm]",
        yscale="log",
        title="Fig. 5c: output torque and the lateral-force torque",
    )
    ax.legend(fontsize=7, ncol=1)
    ax.grid(alpha=0.3)
    return fig


def fig8_motor2_load(vsam: Vsam):
    """Fig. 8: motor-2 disturbance torque and output torque over deflection.

    LDM: ``eta * F_ax`` from the normal contact force; SDM: Eq. 11 with the ball-screw relation
    (``eta`` in place of the lever ``r``, docs/mechanics.md). Shown as magnitudes.
    """
    fig, (ax_d, ax_t) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    for x in _roller_positions(vsam, 4):
        q, ldm, valid = _curves(vsam, x)
        (line,) = ax_d.plot(np.degrees(q), 1e3 * np.abs(ldm.motor2_torque), label=f"x_r = {1e3 * x:.1f} mm")
        col = line.get_color()
        ax_d.plot(np.degrees(q), 1e3 * np.abs(vsam.sdm_motor2_torque(x, q)), "--", color=col, lw=1)
        ax_t.plot(np.degrees(q), ldm.torque, color=col)
        ax_t.plot(np.degrees(q[~valid]), ldm.torque[~valid], "x", ms=2, color=col)
    ax_d.set(
        xlabel="deflection q [deg]",
        ylabel="|tau_s^dis| on motor 2 [mNm]",
        yscale="log",
        title="a) motor-2 load: LDM (solid), SDM (dashed)",
    )
    ax_t.set(
        xlabel="deflection q [deg]",
        ylabel="static output torque tau_s = tau_l [Nm]",
        title="b) output torque (x: outside the safe range)",
    )
    ax_d.legend(fontsize=7)
    for ax in (ax_d, ax_t):
        ax.grid(alpha=0.3)
    fig.suptitle("Fig. 8: disturbance torque of the stiffness modulation motor")
    return fig


def write_mechanics_figures(vsam: Vsam, out_dir: str | os.PathLike, map_: TorqueMap | None = None) -> list[str]:
    """Write Fig. 5c, 7 and 8 as PNG files into ``out_dir``; returns the paths."""
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for name, fig in (
        ("fig5c_torque_components.png", fig5c_torque_components(vsam)),
        ("fig7_torque_stiffness.png", fig7_torque_stiffness(vsam, map_)),
        ("fig8_motor2_load.png", fig8_motor2_load(vsam)),
    ):
        path = os.path.join(os.fspath(out_dir), name)
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths


def datasheet_families(sheet: dict):
    """The datasheet's families (``vssea.datasheet.datasheet``): a) torque-deflection and
    b) stiffness-deflection at each stiffness setting, over the setting's maximum deflection."""
    fig, (ax_t, ax_k) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    for f in sheet["families"]:
        q = np.degrees(f["deflection"])
        (line,) = ax_t.plot(q, f["torque"], label=f"{f['stiffness']:.0f} Nm/rad (x_r = {1e3 * f['roller_position']:.1f} mm)")
        ax_k.plot(q, f["local_stiffness"], color=line.get_color())
    ax_t.set(xlabel="deflection q = q_l - q_g [deg]", ylabel="spring torque tau_s [Nm]", title="a) torque-deflection")
    ax_k.set(
        xlabel="deflection q = q_l - q_g [deg]",
        ylabel="stiffness d tau_s / dq [Nm/rad]",
        yscale="log",
        title="b) stiffness-deflection",
    )
    ax_t.legend(fontsize=7, title="zero-deflection stiffness", title_fontsize=7)
    for ax in (ax_t, ax_k):
        ax.grid(alpha=0.3)
    fig.suptitle("Datasheet: torque and stiffness over deflection per stiffness setting (to each setting's maximum deflection)")
    return fig


def datasheet_energy(sheet: dict, vsam: Vsam | None = None, map_: TorqueMap | None = None):
    """a) Energy to change stiffness softest -> each setting (up) and back, at equilibrium and at a
    deflection; b) copper power to hold each setting against the leaves' axial force over deflection
    (needs ``map_``; without it only panel a is drawn)."""
    fig, axes = plt.subplots(
        1, 2 if map_ is not None else 1, figsize=(11 if map_ is not None else 6, 4.2), constrained_layout=True, squeeze=False
    )
    ax = axes[0, 0]
    for at, marker in (("equilibrium", "o"), ("deflection", "s")):
        rows = [s for s in sheet["stiffness_steps"] if s["at"] == at]
        if not rows:
            continue
        k = [s["to_stiffness"] for s in rows]
        lab = "equilibrium" if at == "equilibrium" else f"at {np.degrees(sheet['energy_deflection']):.1f} deg"
        ax.plot(k, [s["energy_up"] for s in rows], marker + "-", label=f"softest -> k, {lab}")
        ax.plot(k, [s["energy_back"] for s in rows], marker + "--", label=f"k -> softest, {lab}")
    ax.set(
        xlabel="target zero-deflection stiffness k [Nm/rad]",
        ylabel="motor-2 electrical energy per move [J]",
        xscale="log",
        title=f"a) energy to change stiffness ({sheet['move_time']:g} s moves)",
    )
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    if map_ is not None:
        ax = axes[0, 1]
        cfg = map_.config
        for f, p in zip(sheet["families"], sheet["per_stiffness"], strict=True):
            q = np.geomspace(1e-3, 1.0, 60) * p["max_deflection"]
            tau2 = map_.motor2_torque(np.full_like(q, p["roller_position"]), q)
            power = cfg["motor2.resistance"] * (np.asarray(tau2) / cfg["motor2.torque_constant"]) ** 2
            ax.plot(np.degrees(q), power, label=f"{f['stiffness']:.0f} Nm/rad")
        ax.set(
            xlabel="deflection q [deg]",
            ylabel="motor-2 copper power to hold [W]",
            yscale="log",
            title="b) power to hold stiffness (0 W at q = 0)",
        )
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle("Datasheet: energy to change and to hold stiffness (motor 2)")
    return fig


def write_datasheet_figures(sheet: dict, out_dir: str | os.PathLike, map_: TorqueMap | None = None) -> list[str]:
    """Write ``datasheet_families.png`` and ``datasheet_energy.png`` into ``out_dir``; returns the paths."""
    os.makedirs(out_dir, exist_ok=True)
    if map_ is None:
        from ._core import ActuatorConfig

        map_ = TorqueMap.build(ActuatorConfig.from_toml_string(sheet["config_toml"])) if "config_toml" in sheet else None
    paths = []
    for name, fig in (
        ("datasheet_families.png", datasheet_families(sheet)),
        ("datasheet_energy.png", datasheet_energy(sheet, map_=map_)),
    ):
        path = os.path.join(os.fspath(out_dir), name)
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths
