"""Static design quantities of one actuator configuration: what a leaf-geometry study compares.

:func:`design_metrics` computes, from the mechanism alone (no simulation, no torque map: the
large deflection model of :class:`vssea.Vsam` evaluated exactly), for a configuration's leaves
(``leaf.thickness``, ``leaf.width``, ``leaf.count``, ``leaf.length``, the free length from the
clamp) and roller travel (``rollers.min`` .. ``rollers.max``):

- ``stiffness_min`` / ``stiffness_max`` (Nm/rad): zero-deflection stiffness at the roller end
  positions (softest at ``rollers.max``, stiffest at ``rollers.min``); ``stiffness_ratio`` their
  ratio (the paper's prototype: 21 - 985 Nm/rad, "~50 times", Sec. V).
- ``safe_deflection`` (rad): the smallest safe deflection over the travel (every ``|q|`` up to it
  is valid at every roller position: leaf stress below yield, roller on the leaf, below the torque
  peak, capped at the hard stop ``vsam.deflection_limit``); ``safe_deflection_soft`` (rad): the
  softest setting's.
- ``peak_safe_torque`` (Nm): the largest spring torque any setting carries within its safe
  deflection, ``max over x_r of |tau_s(x_r, q_safe(x_r))|`` (at the stiff end when the leaves
  yield first).
- ``stress_margin`` (1): yield strength over the peak leaf stress of the softest setting at the
  hard stop. At least 1 means the softest setting keeps the whole deflection range (the paper's
  +-25 deg, Table I) without yielding; the prototype's leaf thickness was chosen for this.
- ``motor2_holding_torque`` (Nm): the largest torque motor 2 must apply to hold the rollers
  anywhere in the safe envelope, ``max over x_r of |motor2_torque(x_r, q_safe(x_r))|`` (zero at
  zero deflection, so it is the holding load at a deflection; Eq. 1's ``tau_s^dis``; flat over
  the settings where the leaves yield first, since there the axial force at yield does not depend
  on ``x_r``);
  ``motor2_hold_margin`` (1): motor 2's continuous torque ``kt2 * I_cont`` over it.
- ``leaf_mass`` (kg): the leaves, from their profile's volume (:mod:`vssea.mass`); ``mass`` (kg):
  the whole actuator's mass model.

The maxima over the travel are taken on :data:`TRAVEL_SAMPLES` roller positions (even in log
stiffness, both ends included) and refined by a bounded scalar search (scipy's
``minimize_scalar``) around the best sample, so an interior peak is not missed by the sampling.
"""

from __future__ import annotations

import math

import numpy as np

from . import mass as M
from ._core import ActuatorConfig
from .mechanics import Vsam

__all__ = ["DESIGN_METRICS", "TRAVEL_SAMPLES", "design_metrics"]

DESIGN_METRICS: dict[str, tuple[str, str]] = {
    "stiffness_min": ("Nm/rad", "zero-deflection stiffness at rollers.max (softest)"),
    "stiffness_max": ("Nm/rad", "zero-deflection stiffness at rollers.min (stiffest)"),
    "stiffness_ratio": ("1", "stiffness_max / stiffness_min"),
    "safe_deflection": ("rad", "smallest safe deflection over the roller travel"),
    "safe_deflection_soft": ("rad", "safe deflection of the softest setting"),
    "peak_safe_torque": ("Nm", "largest |spring torque| within the safe deflection over the travel"),
    "peak_safe_torque_roller": ("m", "roller position of peak_safe_torque"),
    "stress_margin": ("1", "yield strength / peak leaf stress of the softest setting at the hard stop"),
    "motor2_holding_torque": ("Nm", "largest |motor-2 torque| holding the rollers within the safe deflection"),
    "motor2_hold_margin": ("1", "motor 2's continuous torque (kt2 I_cont) / motor2_holding_torque"),
    "leaf_mass": ("kg", "mass of all leaves (their profile's volume, spring steel)"),
    "mass": ("kg", "the actuator's mass model (vssea.mass)"),
}
"""Every key of :func:`design_metrics`: ``name -> (unit, meaning)``."""

#: Roller positions sampled along the travel for the maxima (then refined).
TRAVEL_SAMPLES = 33


def _max_over_travel(f, xs: np.ndarray, values: np.ndarray) -> tuple[float, float]:
    """``(max f, argmax)`` over ``[xs[0], xs[-1]]`` from the samples ``values = f(xs)``, refined by a
    bounded search between the best sample's neighbours (f may have a kink where the binding limit
    changes; the bounded search needs no derivative)."""
    from scipy.optimize import minimize_scalar

    i = int(np.argmax(values))
    best, x_best = float(values[i]), float(xs[i])
    lo, hi = xs[max(i - 1, 0)], xs[min(i + 1, len(xs) - 1)]
    if hi > lo:
        r = minimize_scalar(lambda x: -f(x), bounds=(float(lo), float(hi)), method="bounded", options={"xatol": 1e-7})
        if r.success and -r.fun > best:
            best, x_best = float(-r.fun), float(r.x)
    return best, x_best


def design_metrics(config: ActuatorConfig) -> dict[str, float]:
    """The static design quantities of ``config`` (keys and units: :data:`DESIGN_METRICS`)."""
    v = Vsam(config)
    x_min, x_max = config["rollers.min"], config["rollers.max"]
    soft, stiff = v.stiffness_range()
    # Even in log stiffness: the roller positions a stiffness schedule visits evenly.
    xs = np.asarray(v.roller_for_stiffness(np.geomspace(soft, stiff, TRAVEL_SAMPLES)), dtype=float)
    xs[0], xs[-1] = x_max, x_min
    xs = np.sort(np.clip(xs, x_min, x_max))
    q_safe = np.asarray(v.safe_deflection(xs), dtype=float)
    at_safe = v.ldm(xs, q_safe)

    raw = v._raw  # scalar calls in the refinement: skip the broadcasting wrappers

    def at_safe_deflection(x: float, field: str) -> float:
        xa = np.array([x])
        fields, _ = raw.ldm(xa, raw.safe_deflection(xa)[0])
        return abs(float(fields[field][0]))

    def torque(x: float) -> float:
        return at_safe_deflection(x, "torque")

    def hold(x: float) -> float:
        return at_safe_deflection(x, "motor2_torque")

    tau, x_tau = _max_over_travel(torque, xs, np.abs(np.asarray(at_safe.torque)))
    m2, _ = _max_over_travel(hold, xs, np.abs(np.asarray(at_safe.motor2_torque)))
    stop = v.ldm(x_max, config["vsam.deflection_limit"])
    parts = M.mass_model(config)
    leaf = next(p for p in parts if p.name.startswith("leaf springs"))
    continuous = config["motor2.torque_constant"] * config["motor2.current_continuous"]
    return {
        "stiffness_min": float(soft),
        "stiffness_max": float(stiff),
        "stiffness_ratio": float(stiff / soft),
        "safe_deflection": float(q_safe.min()),
        "safe_deflection_soft": float(v.safe_deflection(x_max)),
        "peak_safe_torque": tau,
        "peak_safe_torque_roller": x_tau,
        "stress_margin": float(config["leaf.yield_strength"] / float(stop.stress)),
        "motor2_holding_torque": m2,
        "motor2_hold_margin": continuous / m2 if m2 > 0 else math.inf,
        "leaf_mass": leaf.mass,
        "mass": M.total_mass(parts)[0],
    }
