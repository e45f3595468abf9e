"""The VSA datasheet (Grioli et al., "Variable stiffness actuators: the user's point of view",
IJRR 2015) computed from the model, and the paper's Table I row for the VSSEA next to the paper's.

What comes from where (SI units, radians; every key of :func:`datasheet` is listed with its unit
in :data:`UNITS`):

- **Static quantities** (torque-deflection and stiffness-deflection families, maximum deflection,
  peak torque and stored energy per stiffness, the holding load) come from the simulator's spring:
  the torque map of the large deflection model. The stiffness settings are spaced evenly in log
  stiffness from softest to stiffest; each setting is the roller position the stiffness loop sets
  (``x_r = cbrt(3 n E I r^2 / k)``). The maximum deflection of a setting is the smaller of the hard
  stop (25 deg, Table I) and the model's safe deflection (leaf stress at yield, roller at the leaf
  end, or the torque peak).
- **Stiffness change time and modulation speed** (the one definition the report quotes too): a
  simulated stiffness step softest -> stiffest at 0.2 s and back at 1.2 s, at zero deflection
  (motor 1 holding the gear at 0, no load), motor 2 at its driver's peak current and as fast as its
  supply voltage lets it run (the electrical motor model: the back-EMF caps its speed). The change
  time is until the zero-deflection stiffness stays within 2 % of the log-range around the target;
  the average speed is the range over that time, the peak is the largest ``|dk/dt|``.
- **Energy to change stiffness**, per step softest -> each setting and back: simulated roller
  moves of one (1 - cos) half cycle in 0.5 s each way (the half period of the paper's 1 Hz
  modulation, Fig. 13b), held for 0.5 s in between, (a) at equilibrium and (b) at a fixed
  deflection: the gear held by Eq. 12 at ``+q`` and the link pressed against a rigid wall at 0, so
  the spring stays wound up by ``q``. The energy is motor 2's electrical energy (work plus copper
  loss, regeneration negative) over each move. At equilibrium it is the VSAM's inertia and
  viscous loss alone (the leaves load the rollers with exactly 0 N at zero deflection); at a
  deflection the stiffening move also lifts the potential energy of the leaves by ``dU`` (listed)
  and the softening move gets part of it back.
- **Energy to hold stiffness**: zero at equilibrium (the axial load is exactly 0 N; the paper's
  ZEC, Sec. IV-C and Fig. 13); at a deflection the copper power ``R (eta F_ax / kt2)^2`` motor 2
  needs to hold the rollers against the leaves' axial force (no help from screw friction: the
  friction model has no static friction), from the model, and as measured in the hold phase.

- **Torque density and mass**: the peak output torque of motor 1 through the gear over the
  actuator's mass from :mod:`vssea.mass` (catalogue masses of the motors and the harmonic drive,
  the rest from the geometry and materials), with the range of that model's low and high
  estimates; the springs' own limit (the largest torque within the safe deflection) beside it.
- **The other actuators of Table I** (:data:`PAPER_TABLE_I_ACTUATORS`): the paper's values as
  printed, for comparison; they are data, not computed here.

The paper's numbers are cited where they are used (:data:`PAPER_TABLE_I`, :data:`PAPER`).
"""

from __future__ import annotations

import csv
import json
import math
import os

import numpy as np

from . import analysis as A
from . import experiments as E
from . import mass as M
from ._core import ActuatorConfig
from ._tables import Table
from .mechanics import Vsam
from .simulation import Simulator, profiles

__all__ = [
    "PAPER",
    "PAPER_TABLE_I",
    "PAPER_TABLE_I_ACTUATORS",
    "UNITS",
    "datasheet",
    "stiffness_change_energy",
    "tables",
    "to_markdown",
    "write",
]

PAPER_TABLE_I = {
    "deflection_range": "+-25 deg",
    "motion_range": "no limitation",
    "stiffness_range": "20 - 1000 Nm/rad",
    "energy_fixed_stiffness": "ZEC",
    "energy_modulation": "BEC",
    "torque_density": "35.72 Nm/kg",
    "modulation_speed": "3000 Nm/rad/s",
}
"""The paper's Table I row for the VSSEA, as printed (Table I, Sec. I)."""

_T1 = (
    "deflection_range",
    "motion_range",
    "stiffness_range",
    "energy_fixed_stiffness",
    "energy_modulation",
    "torque_density",
    "modulation_speed",
)


def _actuator(name, ref, values, numbers):
    row = {"actuator": name, "reference": ref, **dict(zip(_T1, values, strict=True))}
    keys = ("deflection_range_deg", "stiffness_min", "stiffness_max", "torque_density_value", "modulation_speed_value")
    return {**row, **dict(zip(keys, numbers, strict=True))}


PAPER_TABLE_I_ACTUATORS = [
    _actuator(
        "VSSEA",
        "this paper",
        ("+-25", "no limitation", "20 - 1000 [b]", "ZEC", "BEC", "35.72", "3000"),
        (25.0, 20.0, 1000.0, 35.72, 3000.0),
    ),
    _actuator("Maccepa", "[28]", ("+-60", "+-90 [c]", "5 - 110", "NZEC", "NA", "20.83", "40"), (60.0, 5.0, 110.0, 20.83, 40.0)),
    _actuator(
        "DLR-VSJ", "[29]", ("+-15", "+-180", "50 - 820", "NZEC", "NA", "22.27", "2350"), (15.0, 50.0, 820.0, 22.27, 2350.0)
    ),
    _actuator("AWAS", "[31, 32]", ("+-12", "+-120", "30 - 1500", "ZEC", "NA", "31.1", "420"), (12.0, 30.0, 1500.0, 31.1, 420.0)),
    _actuator("AWAS-II", "", ("+-18", "+-150", "10 - 10000", "ZEC", "NA", "9.76", "4000"), (18.0, 10.0, 10000.0, 9.76, 4000.0)),
    _actuator(
        "vsaUT-II",
        "[34, 35]",
        ("+-45", "+-180 [a]", "0.5N - 100", "ZEC", "NBEC", "8.7", "1000"),
        (45.0, None, 100.0, 8.7, 1000.0),
    ),
    _actuator("VSA-I", "[36]", ("+-12", "NA", "250 - 3000 [b]", "ZEC", "BEC", "6.1", "NA"), (12.0, 250.0, 3000.0, 6.1, None)),
    _actuator(
        "VSA-II",
        "[30]",
        ("+-75", "+-75", "10 - 8000 [b]", "ZEC", "BEC", "Passive (3kg)", "10000"),
        (75.0, 10.0, 8000.0, None, 10000.0),
    ),
]
"""Every row of the paper's Table I as printed (deflection and motion range in degrees, stiffness
in Nm/rad, torque density Nm/kg, modulation speed Nm/rad/s; ``reference``: the paper's reference
numbers, from Table I where it gives them and from Sec. I otherwise; none for AWAS-II),
with the numbers parsed where the cell is one (``None`` where it is not: "0.5N" of vsaUT-II,
VSA-I's NA speed, VSA-II's "Passive (3kg)"). The paper's notes: [a] although vsaUT-II's motion
range is limited, mvsaUT can move without limit; [b] infinite-range stiffness modulation with leaf
springs; [c] Maccepa's motion range can be increased. ZEC / NZEC: zero / non-zero energy
consumption holding a stiffness at equilibrium; BEC / NBEC: bounded / unbounded energy in
infinite-range modulation; NA: cannot modulate over an infinite range. The paper prepared the
table from the cited papers' experimental results (Table I's note)."""

TABLE_I_UNITS = {
    "actuator": "",
    "reference": "",
    **{k: "" for k in _T1},
    "deflection_range_deg": "deg",
    "stiffness_min": "Nm/rad",
    "stiffness_max": "Nm/rad",
    "torque_density_value": "Nm/kg",
    "modulation_speed_value": "Nm/rad/s",
}
"""Columns of ``datasheet_table_i.csv`` (the printed cells, then the parsed numbers)."""

PAPER = {
    "stiffness_soft": (21.0, "Nm/rad", "Sec. IV-A (Fig. 9a soft mode), Sec. V"),
    "stiffness_stiff": (985.0, "Nm/rad", "Sec. IV-A (Fig. 9b stiff mode), Sec. V"),
    "stiffness_ratio": (50.0, "1", "Sec. V and VI: ~50 times"),
    "change_time_soft_to_stiff": (1.0, "s", "Sec. V (Fig. 13): softest to stiffest within a second"),
    "modulation_speed": (3000.0, "Nm/rad/s", "Table I; abstract ~3000 Nm/rad/s"),
    "deflection_range": (math.radians(25.0), "rad", "Table I: +-25 deg"),
    "output_torque": (100.0, "Nm", "Sec. II-A: ~100 Nm output torque"),
    "output_speed": (math.pi / 2, "rad/s", "Sec. II-A: ~pi/2 rad/s output speed"),
    "torque_density": (35.72, "Nm/kg", "Table I (abstract: ~36 Nm/kg)"),
}
"""Other datasheet numbers the paper states: key -> (value, unit, where)."""

UNITS = {
    "stiffness_range": "Nm/rad",
    "deflection_limit": "rad",
    "motion_range": "rad",
    "change_time_soft_to_stiff": "s",
    "change_time_stiff_to_soft": "s",
    "step_overshoot": "m",
    "modulation_speed_average": "Nm/rad/s",
    "modulation_speed_peak": "Nm/rad/s",
    "hold_power_equilibrium": "W",
    "hold_load_equilibrium": "Nm",
    "energy_soft_to_stiff": "J",
    "energy_stiff_to_soft": "J",
    "energy_deflection": "rad",
    "move_time": "s",
    "peak_output_torque": "Nm",
    "max_output_speed": "rad/s",
    "no_load_output_speed": "rad/s",
    "fig14_soft_max_motor2_current": "A",
    "max_stored_energy": "J (its 'value'; 'stiffness' Nm/rad, 'roller_position' m, 'deflection' rad)",
    "mass": "kg",
    "mass_low": "kg",
    "mass_high": "kg",
    "torque_density": "Nm/kg",
    "torque_density_low": "Nm/kg",
    "torque_density_high": "Nm/kg",
    "spring_torque": "Nm",
    "spring_torque_density": "Nm/kg",
}
"""Unit of every scalar key of :func:`datasheet` (tables: see their column names)."""

PER_STIFFNESS_UNITS = {
    "stiffness": "Nm/rad",
    "roller_position": "m",
    "max_deflection": "rad",
    "limited_by": "",
    "peak_torque": "Nm",
    "max_energy": "J",
    "axial_force_at_energy_deflection": "N",
    "hold_power_at_energy_deflection": "W",
    "axial_force_at_max_deflection": "N",
    "hold_power_at_max_deflection": "W",
}
"""Units of the per-stiffness rows."""

STEP_UNITS = {
    "at": "",
    "deflection": "rad",
    "deflection_held": "rad",
    "from_stiffness": "Nm/rad",
    "to_stiffness": "Nm/rad",
    "roller_from": "m",
    "roller_to": "m",
    "move_time": "s",
    "energy_up": "J",
    "energy_back": "J",
    "work_up": "J",
    "work_back": "J",
    "potential_change": "J",
    "hold_power": "W",
    "hold_power_model": "W",
    "max_current": "A",
    "faults": "",
}
"""Units of the stiffness-change rows (:func:`stiffness_change_energy`)."""

#: Roller targets stay this far inside the travel (m), so no move presses an end stop.
ROLLER_MARGIN = 1e-4
#: Stiffness of the wall that holds the link in the at-deflection runs (Nm/rad, 100x the stiffest
#: spring) and its damping (Nm s/rad, damping ratio ~0.4 against the 0.03 kg m^2 link).
WALL_STIFFNESS, WALL_DAMPING = 1e6, 150.0


def _change_time(t, k, t0, target, lo, hi, band=0.02) -> float:
    lk = (np.log(k) - math.log(lo)) / (math.log(hi) - math.log(lo))
    lt = (math.log(target) - math.log(lo)) / (math.log(hi) - math.log(lo))
    sel = t >= t0
    ts, z = t[sel], lk[sel]
    outside = np.flatnonzero(np.abs(z - lt) > band)
    if len(outside) == 0:
        return 0.0
    if outside[-1] == len(z) - 1:
        return math.inf
    return float(ts[outside[-1] + 1] - t0)


def _hold_power(cfg: ActuatorConfig, motor2_torque) -> np.ndarray:
    """Copper power (W) of motor 2 holding ``motor2_torque`` (Nm) with no help from friction."""
    return cfg["motor2.resistance"] * (np.asarray(motor2_torque) / cfg["motor2.torque_constant"]) ** 2


def _roller_move(x0: float, x1: float, dt: float, move: float, settle: float, hold: float, tail: float):
    """Roller set-points: ``x0`` for ``settle`` s, a (1 - cos) half cycle to ``x1`` in ``move`` s, ``hold``,
    back the same way, ``tail``; and the tick indices where each phase starts."""
    n = [round(v / dt) for v in (settle, move, hold, move, tail)]
    s_up = 0.5 * (1 - np.cos(np.pi * np.arange(n[1]) / n[1]))
    s_dn = 0.5 * (1 - np.cos(np.pi * np.arange(n[3]) / n[3]))
    xs = np.concatenate(
        [np.full(n[0], x0), x0 + (x1 - x0) * s_up, np.full(n[2], x1), x1 + (x0 - x1) * s_dn, np.full(n[4] + 1, x0)]
    )
    return xs, np.cumsum([0, *n])


def stiffness_change_energy(
    simulator: Simulator, targets, *, deflection: float = 0.0, move_time: float = 0.5, hold: float = 0.5
) -> list[dict]:
    """Energy to change stiffness softest -> each of ``targets`` (zero-deflection stiffness, Nm/rad)
    and back, by simulation; one row per target (keys and units: :data:`STEP_UNITS`).

    Each run: the rollers at the softest setting (less :data:`ROLLER_MARGIN`) for 0.5 s, a (1 - cos)
    roller move to the target in ``move_time`` s (roller-position control of motor 2, as the
    paper's Fig. 13), ``hold`` s there, the same move back, 0.3 s. Motor 1 holds the gear at
    ``deflection`` (rad) by Eq. 12; with ``deflection > 0`` the link is pressed against a wall at 0
    (:data:`WALL_STIFFNESS`), so the spring is wound up by ``deflection`` throughout.
    ``energy_up`` / ``energy_back`` are motor 2's electrical energy over each move (J),
    ``work_*`` its mechanical work, ``potential_change`` the leaves' ``U(x_to, q) - U(x_from, q)``
    at the nominal deflection (map), ``hold_power`` the mean copper power while holding the target
    (the last 0.4 s of the hold) and ``hold_power_model`` :func:`_hold_power` of the map's
    motor-2 torque at the target and the nominal deflection.
    """
    sim, cfg, m = simulator, simulator.config, simulator.map
    lo, hi = cfg["rollers.min"] + ROLLER_MARGIN, cfg["rollers.max"] - ROLLER_MARGIN
    dt = 1e-3
    x0 = hi
    rows = []
    for k in targets:
        x1 = min(max(A._roller_for(cfg, float(k)), lo), hi)
        xs, idx = _roller_move(x0, x1, dt, move_time, 0.5, hold, 0.3)
        kw = {
            "reference": deflection,
            "stiffness": profiles.samples(xs),
            "motor2_mode": "roller",
            "initial": {"gear": deflection, "roller": x0},
        }
        if deflection > 0:
            kw["wall"] = {"angle": 0.0, "stiffness": WALL_STIFFNESS, "damping": WALL_DAMPING, "side": "above"}
        r = sim.run("gear_position", len(xs) * dt, **kw)
        e, w = r["m2_elec_energy"], r["m2_mech_energy"]
        held = slice(idx[2] + round(0.1 / dt), idx[3])
        rows.append(
            {
                "at": "deflection" if deflection > 0 else "equilibrium",
                "deflection": deflection,
                "deflection_held": float(-np.mean(r["deflection"][held])),
                "from_stiffness": float(m.zero_deflection_stiffness(x0)),
                "to_stiffness": float(m.zero_deflection_stiffness(x1)),
                "roller_from": x0,
                "roller_to": x1,
                "move_time": move_time,
                "energy_up": float(e[idx[2]] - e[idx[1]]),
                "energy_back": float(e[idx[4]] - e[idx[3]]),
                "work_up": float(w[idx[2]] - w[idx[1]]),
                "work_back": float(w[idx[4]] - w[idx[3]]),
                "potential_change": float(m.energy(x1, deflection) - m.energy(x0, deflection)),
                "hold_power": float(cfg["motor2.resistance"] * np.mean(r["i_m2"][held] ** 2)),
                "hold_power_model": float(_hold_power(cfg, m.motor2_torque(x1, deflection))),
                "max_current": float(np.abs(r["i_m2"]).max()),
                "faults": " ".join(f for f in r.faults if f != "wall_contact"),
            }
        )
    return rows


def datasheet(
    config: ActuatorConfig | None = None,
    *,
    simulator: Simulator | None = None,
    n_curves: int = 5,
    energy_deflection: float | None = None,
    move_time: float = 0.5,
    runs: dict | None = None,
) -> dict:
    """Every datasheet quantity (units: :data:`UNITS`, :data:`PER_STIFFNESS_UNITS`, :data:`STEP_UNITS`)
    and the computed Table I row.

    ``n_curves`` stiffness settings (log-spaced, softest to stiffest) make the families and the
    per-stiffness table; ``energy_deflection`` (rad; default 0.75 of the smallest maximum
    deflection, so it is safe in every setting) is the deflection of the at-deflection energy
    runs; ``runs`` (``{experiment: {(mode, variant): Run}}``, as :func:`vssea.report.run_all`
    returns) supplies the Fig. 14 soft run instead of simulating it again.
    """
    sim = simulator or Simulator(config)
    cfg = sim.config
    vsam = Vsam(cfg)
    m = sim.map
    soft, stiff = vsam.stiffness_range()
    lim = cfg["vsam.deflection_limit"]

    def q_max(x):
        return min(float(vsam.safe_deflection(x)), lim)

    ks = np.geomspace(soft, stiff, n_curves)
    xs = [A._roller_for(cfg, float(k)) for k in ks]
    q_lims = [q_max(x) for x in xs]
    q_e = 0.75 * min(q_lims) if energy_deflection is None else float(energy_deflection)
    per, families = [], []
    for k0, x, qm in zip(ks, xs, q_lims, strict=True):
        f_e, f_m = (-float(m.motor2_torque(x, q)) / vsam.eta for q in (q_e, qm))
        per.append(
            {
                "stiffness": float(k0),
                "roller_position": x,
                "max_deflection": qm,
                "limited_by": vsam.safe_deflection_reason(x) if qm < lim else "hard stop",
                "peak_torque": float(m.torque(x, qm)),
                "max_energy": float(m.energy(x, qm)),
                "axial_force_at_energy_deflection": f_e,
                "hold_power_at_energy_deflection": float(_hold_power(cfg, vsam.eta * f_e)),
                "axial_force_at_max_deflection": f_m,
                "hold_power_at_max_deflection": float(_hold_power(cfg, vsam.eta * f_m)),
            }
        )
        q = np.linspace(-qm, qm, 101)
        lk = m.lookup(np.full_like(q, x), q)
        families.append(
            {
                "stiffness": float(k0),
                "roller_position": x,
                "deflection": q,
                "torque": np.asarray(lk.torque),
                "local_stiffness": np.asarray(lk.stiffness),
            }
        )
    # Largest elastic energy the leaves can hold: over a fine sweep of roller positions.
    fine = [A._roller_for(cfg, float(k)) for k in np.geomspace(soft, stiff, 96)]
    u = [float(m.energy(x, q_max(x))) for x in fine]
    j = int(np.argmax(u))
    max_energy = {
        "value": u[j],
        "stiffness": float(m.zero_deflection_stiffness(fine[j])),
        "roller_position": fine[j],
        "deflection": q_max(fine[j]),
    }
    # Stiffness change time at zero deflection: softest -> stiffest -> softest, a step each way.
    x_soft = A._roller_for(cfg, soft)
    n = 2400
    r = sim.run(
        "gear_position",
        n * 1e-3,
        reference=0.0,
        stiffness=profiles.samples(np.where((np.arange(n) >= 200) & (np.arange(n) < 1200), stiff, soft)),
        initial={"roller": x_soft},
    )
    t, k = r.t, r["stiffness_zero"]
    up = _change_time(t[t < 1.2], k[t < 1.2], 0.2, stiff, soft, stiff)
    down = _change_time(t, k, 1.2, soft, soft, stiff)
    rate = float(np.max(np.abs(np.gradient(k, t))))
    overshoot = max(0.0, cfg["rollers.min"] - float(r["x_r"].min()))
    speed = (stiff - soft) / up if up > 0 else math.inf
    # Energy to change and to hold stiffness, per step.
    steps = stiffness_change_energy(sim, ks[1:], deflection=0.0, move_time=move_time)
    steps += stiffness_change_energy(sim, ks[1:], deflection=q_e, move_time=move_time)
    eq = [s for s in steps if s["at"] == "equilibrium"]
    hold_load = float(np.abs(m.motor2_torque(np.asarray(fine), np.zeros(len(fine)))).max())
    # Bounded modulation off equilibrium: the Fig. 14 soft run, and every at-deflection step.
    f14 = (runs or {}).get("fig14", {}).get(("soft", None))
    if f14 is None:
        f14 = E.run("fig14", "soft", simulator=sim)
    f14_i = float(np.abs(f14["i_m2"]).max())
    peak_i = cfg["motor2.current_peak"]
    bounded = (
        f14_i < peak_i
        and "current_limit_m2" not in f14.faults
        and all(s["max_current"] < peak_i for s in steps if s["at"] == "deflection")
    )
    td = M.torque_density(cfg)
    parts = M.mass_model(cfg)
    row = {
        "deflection_range": f"+-{math.degrees(lim):.1f} deg",
        "motion_range": "no limitation",
        "stiffness_range": f"{soft:.1f} - {stiff:.1f} Nm/rad",
        "energy_fixed_stiffness": "ZEC" if hold_load == 0.0 else "NZEC",
        "energy_modulation": "BEC" if bounded else "NBEC",
        "torque_density": f"{td['value']:.1f} Nm/kg ({td['low']:.1f} - {td['high']:.1f})",
        "modulation_speed": f"{speed:.0f} Nm/rad/s average, {rate:.0f} peak",
    }
    return {
        "stiffness_range": (soft, stiff),
        "deflection_limit": lim,
        "motion_range": math.inf,
        "per_stiffness": per,
        "families": families,
        "max_stored_energy": max_energy,
        "change_time_soft_to_stiff": up,
        "change_time_stiff_to_soft": down,
        "modulation_speed_average": speed,
        "modulation_speed_peak": rate,
        "step_faults": r.faults,
        "step_overshoot": overshoot,
        "hold_power_equilibrium": max(s["hold_power"] for s in eq),
        "hold_load_equilibrium": hold_load,
        "energy_deflection": q_e,
        "move_time": move_time,
        "stiffness_steps": steps,
        "energy_soft_to_stiff": eq[-1]["energy_up"],
        "energy_stiff_to_soft": eq[-1]["energy_back"],
        "peak_output_torque": cfg.peak_output_torque,
        "max_output_speed": cfg.max_output_speed,
        "no_load_output_speed": cfg["motor1.output_voltage_ratio"]
        * cfg["motor1.supply_voltage"]
        * cfg["motor1.speed_constant"]
        / cfg["gear.ratio"],
        "fig14_soft_max_motor2_current": f14_i,
        "table_i": row,
        "mass": td["mass"],
        "mass_low": td["mass_low"],
        "mass_high": td["mass_high"],
        "torque_density": td["value"],
        "torque_density_low": td["low"],
        "torque_density_high": td["high"],
        "spring_torque": td["spring_torque"],
        "spring_torque_density": td["spring_value"],
        "mass_parts": [
            {
                "name": p.name,
                "group": p.group,
                "count": p.count,
                "unit_mass": p.unit_mass,
                "low": p.low,
                "high": p.high,
                "source": p.source,
            }
            for p in parts
        ],
        "config_toml": cfg.to_toml_string(),
    }


_NOTES = {
    "deflection_range": "the hard stop of the configuration; but only the soft settings reach it: from about 50 Nm/rad "
    "up the leaf stress reaches yield first (maximum deflection per stiffness below); the paper gives no leaf "
    "dimensions, so ours are a choice (the configuration's [leaf] table: count, length, width, thickness, steel)",
    "motion_range": "the model has no link stop (Fig. 11c turns through 4 pi)",
    "stiffness_range": "zero-deflection stiffness at the roller end positions (the prototype's rollers were placed for 21 / 985)",
    "energy_fixed_stiffness": "ZEC: at zero deflection the leaves load the rollers with exactly 0 N in every setting, so "
    "holding needs no torque (the small measured copper loss is the roller loop hunting one encoder count)",
    "energy_modulation": "BEC: motor-2 current bounded below its peak while modulating at a deflection (Fig. 14 soft and "
    "every at-deflection step below)",
    "torque_density": None,  # computed from the sheet: _torque_density_note
    "modulation_speed": "average = range / (softest -> stiffest time) of a step with motor 2 at its peak current and "
    "supply voltage (the report's claims use the same step); the paper does not say how it measures its 3000",
}


_TABLE_I_CAPTION = (
    "The paper's Table I as printed (prepared from the cited papers' experimental results; bracketed numbers are "
    "the paper's references), with the model's row below it. [a] vsaUT-II's motion range is limited, mvsaUT's is "
    "not; [b] infinite-range stiffness modulation with leaf springs; [c] Maccepa's motion range can be increased. "
    "ZEC / NZEC: zero / non-zero energy holding a stiffness at equilibrium; BEC / NBEC: bounded / unbounded energy "
    "in infinite-range modulation; NA: no infinite-range modulation."
)


def _torque_density_note(sheet: dict) -> str:
    paper_mass = sheet["peak_output_torque"] / PAPER["torque_density"][0]
    return (
        f"peak output torque {sheet['peak_output_torque']:.1f} Nm (motor 1 + gear) over the mass model's "
        f"{sheet['mass']:.2f} kg ({sheet['mass_low']:.2f} - {sheet['mass_high']:.2f} kg: catalogue motors and harmonic "
        f"drive, structure from geometry, table below); the paper's 35.72 Nm/kg implies {paper_mass:.2f} kg. The springs "
        f"alone carry {sheet['spring_torque']:.1f} Nm (stiffest setting at its safe deflection): "
        f"{sheet['spring_torque_density']:.1f} Nm/kg"
    )


def _note(sheet: dict, key: str) -> str:
    return _torque_density_note(sheet) if key == "torque_density" else _NOTES[key]


def _fmt_time(v: float) -> str:
    return f"{v:.3f} s" if math.isfinite(v) else "not reached"


def tables(sheet: dict) -> list[Table]:
    """The datasheet as :class:`~vssea._tables.Table` s: Table I, the other paper numbers, the
    per-stiffness limits and the energy to change stiffness."""
    row = sheet["table_i"]
    t1 = Table(
        "Table I row: paper vs model",
        ["Table I column", "paper (Table I)", "ours", "note"],
        [[k.replace("_", " "), PAPER_TABLE_I[k], row[k], _note(sheet, k)] for k in PAPER_TABLE_I],
    )
    soft, stiff = sheet["stiffness_range"]
    per = sheet["per_stiffness"]
    tau_lo, tau_hi = min(p["peak_torque"] for p in per), max(p["peak_torque"] for p in per)
    mx = sheet["max_stored_energy"]
    steps = [s for s in sheet["stiffness_steps"] if s["at"] == "deflection"]
    hold_def = max(p["hold_power_at_max_deflection"] for p in per)
    p = PAPER
    t2 = Table(
        "Datasheet quantities (Grioli et al. 2015) against the paper's statements",
        ["quantity", "paper (where)", "ours", "note"],
        [
            [
                "stiffness softest / stiffest (zero deflection)",
                f"{p['stiffness_soft'][0]:g} / {p['stiffness_stiff'][0]:g} Nm/rad ({p['stiffness_soft'][2]})",
                f"{soft:.1f} / {stiff:.1f} Nm/rad (ratio {stiff / soft:.0f})",
                "ratio: the paper says ~50 times (Sec. V, VI)",
            ],
            [
                "stiffness change time softest -> stiffest",
                f"within {p['change_time_soft_to_stiff'][0]:g} s ({p['change_time_soft_to_stiff'][2]})",
                _fmt_time(sheet["change_time_soft_to_stiff"]),
                "a step, motor 2 at its peak current and supply voltage; the bang-bang arrival overshoots the stiff end stop by "
                f"{1e3 * sheet['step_overshoot']:.2f} mm (faults: " + (", ".join(sheet["step_faults"]) or "none") + ")",
            ],
            [
                "stiffness change time stiffest -> softest",
                "not given",
                _fmt_time(sheet["change_time_stiff_to_soft"]),
                "the leaves push the rollers toward the soft end, so it is not slower",
            ],
            [
                "stiffness modulation speed",
                f"{p['modulation_speed'][0]:g} Nm/rad/s ({p['modulation_speed'][2]})",
                f"{sheet['modulation_speed_average']:.0f} average, {sheet['modulation_speed_peak']:.0f} peak Nm/rad/s",
                "the peak is at the stiff end, where dk/dx_r = -3 k / x_r is steepest",
            ],
            [
                "energy to hold stiffness at equilibrium",
                "zero (Sec. IV-C, Fig. 13; Sec. III, Fig. 8)",
                f"{sheet['hold_load_equilibrium']:.1g} Nm needed (model), {sheet['hold_power_equilibrium']:.1e} W measured",
                "the measured power is the roller loop hunting the encoder's quantization",
            ],
            [
                "energy to hold stiffness at a deflection",
                "'lower energy ... at fixed stiffness' (Sec. IV-C, Fig. 15), no value",
                f"{per[-1]['hold_power_at_energy_deflection']:.3f} W at {math.degrees(sheet['energy_deflection']):.1f} deg "
                f"(stiffest); at most {hold_def:.2f} W at the maximum deflections",
                "copper power to hold the rollers against the axial force; a self-locking screw would need none",
            ],
            [
                "energy to change stiffness softest -> stiffest / back, equilibrium",
                "'low' (Sec. V, Fig. 15), no value",
                f"{sheet['energy_soft_to_stiff']:.2f} J / {sheet['energy_stiff_to_soft']:.2f} J ({sheet['move_time']:g} s moves)",
                "inertia and viscous loss of motor 2 and screw only; per step below",
            ],
            [
                "energy to change stiffness softest -> stiffest / back, at a deflection",
                "higher than at equilibrium, larger deflection costs more (Sec. IV-C, Fig. 15)",
                f"{steps[-1]['energy_up']:.2f} J / {steps[-1]['energy_back']:.2f} J at "
                f"{math.degrees(sheet['energy_deflection']):.1f} deg",
                f"stiffening lifts the leaves' energy by {steps[-1]['potential_change']:.2f} J; softening returns part of it",
            ],
            [
                "maximum stored energy",
                "not given",
                f"{mx['value']:.2f} J at {mx['stiffness']:.0f} Nm/rad, {math.degrees(mx['deflection']):.1f} deg",
                "over all settings within their maximum deflection; softer settings are limited by the hard stop, "
                "stiffer ones by yield",
            ],
            [
                "peak output torque",
                f"~{p['output_torque'][0]:g} Nm ({p['output_torque'][2]})",
                f"motor 1 + gear {sheet['peak_output_torque']:.1f} Nm; springs {tau_lo:.1f} - {tau_hi:.1f} Nm "
                "at their maximum deflection",
                "with our leaf dimensions (the paper gives none) the springs, not motor 1, limit the output torque",
            ],
            [
                "output speed",
                f"~pi/2 rad/s ({p['output_speed'][2]})",
                f"{sheet['max_output_speed']:.3f} rad/s rated, {sheet['no_load_output_speed']:.2f} rad/s no load",
                "EC 90 flat rated speed / 100; no load: the driver's output voltage over the back-EMF constant, / 100",
            ],
            ["motion range", "no limitation (Table I; Sec. V, Figs. 11a, c)", "unlimited", "no link stop in the model"],
        ],
    )
    t3 = Table(
        "Maximum deflection, peak torque and stored energy per stiffness",
        [
            "stiffness [Nm/rad]",
            "roller x_r [mm]",
            "max deflection [deg]",
            "limited by",
            "peak torque [Nm]",
            "max stored energy [J]",
            f"axial force at {math.degrees(sheet['energy_deflection']):.1f} deg [N]",
            "hold power there / at max deflection [W]",
        ],
        [
            [
                f"{r['stiffness']:.1f}",
                f"{1e3 * r['roller_position']:.2f}",
                f"{math.degrees(r['max_deflection']):.1f}",
                r["limited_by"],
                f"{r['peak_torque']:.1f}",
                f"{r['max_energy']:.3f}",
                f"{r['axial_force_at_energy_deflection']:.1f}",
                f"{r['hold_power_at_energy_deflection']:.2g} / {r['hold_power_at_max_deflection']:.2g}",
            ]
            for r in per
        ],
        "Peak torque and stored energy at the maximum deflection; hold power from the model (copper power of motor 2 "
        "holding the rollers against the axial force). Every yield-limited setting ends at the same axial force: at the "
        "clamp's yield moment F_y x_r is fixed, and the leaf slope at the roller grows as F_y x_r^2, so F_ax ~ F_y x_r "
        "does not depend on x_r.",
    )
    t4 = Table(
        "Energy to change stiffness, softest -> each setting and back",
        [
            "at",
            "from -> to [Nm/rad]",
            "deflection held [deg]",
            "electrical energy up / back [J]",
            "motor-2 work up / back [J]",
            "leaf energy change dU [J]",
            "hold power sim / model [W]",
            "peak |i_m2| [A]",
        ],
        [
            [
                s["at"],
                f"{s['from_stiffness']:.1f} -> {s['to_stiffness']:.1f}",
                f"{abs(math.degrees(s['deflection_held'])):.2f}",
                f"{s['energy_up']:.3f} / {s['energy_back']:.3f}",
                f"{s['work_up']:.3f} / {s['work_back']:.3f}",
                f"{s['potential_change']:.3f}",
                f"{s['hold_power']:.2g} / {s['hold_power_model']:.2g}",
                f"{s['max_current']:.2f}",
            ]
            for s in sheet["stiffness_steps"]
        ],
        f"Each move is a (1 - cos) roller half cycle of {sheet['move_time']:g} s (the half period of Fig. 13b's 1 Hz). "
        "At equilibrium the cost is motor 2's inertia and viscous loss, growing with the roller travel; at a deflection "
        "the stiffening move also lifts the leaves' energy by dU (the held deflection is a little below the nominal one "
        "at the stiff end: the gear loop yields by tau / Kp) and the softening move recovers part of it. The rollers stay "
        f"{1e3 * ROLLER_MARGIN:.1f} mm inside their travel, so the end settings are a little inside 21 / 985 Nm/rad.",
    )
    t5 = Table(
        "Table I: the paper's actuators beside the model",
        [
            "actuator",
            "deflection range [deg]",
            "motion range [deg]",
            "stiffness range [Nm/rad]",
            "energy, fixed stiffness at equilibrium",
            "energy, infinite-range modulation",
            "torque density [Nm/kg]",
            "stiffness modulation speed [Nm/rad/s]",
        ],
        [
            [
                " ".join(filter(None, [a["actuator"], a["reference"] if a["reference"] != "this paper" else "(paper)"])),
                *(a[k] for k in _T1),
            ]
            for a in PAPER_TABLE_I_ACTUATORS
        ]
        + [["VSSEA (this model)", *(row[k] for k in _T1)]],
        _TABLE_I_CAPTION,
    )
    parts = sheet["mass_parts"]
    t6 = Table(
        "Mass model (torque density)",
        ["part", "count", "mass each [g]", "total [g]", "range [g]", "source"],
        [
            [
                p["name"],
                str(p["count"]),
                f"{1e3 * p['unit_mass']:.1f}",
                f"{1e3 * p['count'] * p['unit_mass']:.1f}",
                f"{1e3 * p['count'] * p['low']:.0f} - {1e3 * p['count'] * p['high']:.0f}",
                p["source"],
            ]
            for p in parts
        ]
        + [
            [
                "total",
                "",
                "",
                f"{1e3 * sheet['mass']:.0f}",
                f"{1e3 * sheet['mass_low']:.0f} - {1e3 * sheet['mass_high']:.0f}",
                f"torque density {sheet['torque_density']:.1f} Nm/kg ({sheet['torque_density_low']:.1f} - "
                f"{sheet['torque_density_high']:.1f}); paper 35.72 (Table I)",
            ]
        ],
        "Catalogue masses with their source tags ([C] maker's document, [T] third party quoting the maker, [M] from "
        "memory, [E] estimated, method stated); the structure's dimensions (housing, shafts, bearings, encoders) are design "
        "assumptions stated in each row, not measurements. The motor drivers and cables are not counted.",
    )
    return [t1, t2, t3, t4, t5, t6]


def to_markdown(sheet: dict) -> str:
    """The datasheet as Markdown: each of :func:`tables` under a heading."""
    return "\n\n".join(f"### {t.title}\n\n{t.markdown()}" for t in tables(sheet))


def _write_csv(path: str, units: dict, rows: list[dict]) -> str:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([f"{k} [{u}]" if u else k for k, u in units.items()])
        for r in rows:
            w.writerow([repr(r[k]) if isinstance(r[k], float) else r[k] for k in units])
    return path


def _plain(v):
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return [_plain(float(x)) for x in v]
    if isinstance(v, float | np.floating):
        v = float(v)
        return v if math.isfinite(v) else ("inf" if v > 0 else "-inf" if v < 0 else "nan")
    return v


def write(
    sheet: dict,
    out: str | os.PathLike,
    *,
    plots: bool = True,
    map=None,
    fmt: str = "png",
    dpi: float | None = None,
    progress=None,
    previews: dict | None = None,
) -> list[str]:
    """Write the datasheet into ``out``: ``datasheet.md``, ``datasheet.json`` (every scalar with its
    unit, the tables, the paper's values), the families and tables as CSV (column names carry the
    unit in brackets: ``deflection [rad]``) and, with ``plots``, ``datasheet_families`` and
    ``datasheet_energy`` as ``fmt`` (png, svg or pdf) at ``dpi`` (``map``: the configuration's torque
    map for the hold-power panel; built if not given; ``progress(name)`` after each figure). Returns
    the paths written."""
    out = os.fspath(out)
    os.makedirs(out, exist_ok=True)
    paths = []
    fam_rows = [
        {
            "stiffness_setting": f["stiffness"],
            "roller_position": f["roller_position"],
            "deflection": float(q),
            "torque": float(t),
            "stiffness": float(k),
        }
        for f in sheet["families"]
        for q, t, k in zip(f["deflection"], f["torque"], f["local_stiffness"], strict=True)
    ]
    base = {"stiffness_setting": "Nm/rad", "roller_position": "m", "deflection": "rad"}
    paths.append(_write_csv(os.path.join(out, "datasheet_torque_deflection.csv"), {**base, "torque": "Nm"}, fam_rows))
    paths.append(_write_csv(os.path.join(out, "datasheet_stiffness_deflection.csv"), {**base, "stiffness": "Nm/rad"}, fam_rows))
    paths.append(_write_csv(os.path.join(out, "datasheet_per_stiffness.csv"), PER_STIFFNESS_UNITS, sheet["per_stiffness"]))
    paths.append(_write_csv(os.path.join(out, "datasheet_stiffness_change.csv"), STEP_UNITS, sheet["stiffness_steps"]))
    ours = {
        "actuator": "VSSEA",
        "reference": "this model",
        **sheet["table_i"],
        "deflection_range_deg": math.degrees(sheet["deflection_limit"]),
        "stiffness_min": sheet["stiffness_range"][0],
        "stiffness_max": sheet["stiffness_range"][1],
        "torque_density_value": sheet["torque_density"],
        "modulation_speed_value": sheet["modulation_speed_average"],
    }
    t1_rows = [{**a, "reference": f"{a['reference']} (paper's Table I)"} for a in PAPER_TABLE_I_ACTUATORS] + [ours]
    paths.append(_write_csv(os.path.join(out, "datasheet_table_i.csv"), TABLE_I_UNITS, t1_rows))
    mass_units = {"name": "", "group": "", "count": "", "unit_mass": "kg", "low": "kg", "high": "kg", "source": ""}
    paths.append(_write_csv(os.path.join(out, "datasheet_mass.csv"), mass_units, sheet["mass_parts"]))
    meta = {
        "format": "vssea-datasheet",
        "units": {**UNITS, "per_stiffness": PER_STIFFNESS_UNITS, "stiffness_steps": STEP_UNITS, "mass_parts": M.PART_UNITS},
        "paper_table_i": PAPER_TABLE_I,
        "paper_table_i_actuators": PAPER_TABLE_I_ACTUATORS,
        "table_i_units": TABLE_I_UNITS,
        "paper": {k: {"value": v, "unit": u, "source": s} for k, (v, u, s) in PAPER.items()},
        **{k: _plain(v) for k, v in sheet.items() if k != "families"},
    }
    path = os.path.join(out, "datasheet.json")
    with open(path, "w") as f:
        json.dump(meta, f, indent=1, allow_nan=False)
        f.write("\n")
    paths.append(path)
    path = os.path.join(out, "datasheet.md")
    with open(path, "w") as f:
        f.write("# vssea datasheet\n\n" + to_markdown(sheet) + "\n")
    paths.append(path)
    if plots:
        from .plots import write_datasheet_figures

        paths += write_datasheet_figures(sheet, out, map, fmt=fmt, dpi=dpi, progress=progress, previews=previews)
    return paths
