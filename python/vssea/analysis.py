"""Analysis of runs: step metrics, tracking and disturbance rejection, force tracking, the energy of
stiffness modulation (Fig. 15), and the actuator linearised at an operating point.

Every function takes plain arrays (time in s, signals in their own units) or a
:class:`~vssea.results.Run`, and returns a small frozen dataclass whose fields carry units in
their names' docs. Times are absolute (the run's clock), durations relative to the event.

Linearisation (:func:`linearize`). Eq. 1 referred to the gear output (``q_g = q_m1 / N``,
``tau_m = N kt1 i1`` as in the PIDs), with the roller position ``x_r`` an input (motor 2 and
its loop set it, so the third body drops out) and the spring replaced by its tangent plane at
the operating point ``(x_r0, q0)``, ``tau_s ~ tau_s0 + k dq + k_x dx_r``:

    J_g w_g' = tau_m - b_g w_g + k (q_l - q_g) + k_x x_r + b_rel (w_l - w_g)
    J_l w_l' = -k (q_l - q_g) - k_x x_r - b_rel (w_l - w_g) - b_l w_l - tau_l

in deviations from the operating point (an equilibrium with ``tau_m0 = tau_l0 = -tau_s0``), with
``J_g = N^2 J_m1 + J_gear``, ``b_g = N^2 b_m1 + b_gear`` (Eq. 1's ``J~_m1``, ``b~_m1`` times
``N^2``), ``k = d tau_s / dq`` and ``k_x = d tau_s / d x_r`` (the stiffness channel; 0 at
``q0 = 0``, where the spring holds no torque) from the torque map at the roller position that
gives the requested zero-deflection stiffness (the core's inverse, as the stiffness loop sets
it: ``x_r = cbrt(3 n E I r^2 / k0)`` for a uniform leaf). Coulomb terms are dropped (not
linearisable at rest; the prototype has none). :func:`discretize` gives the model the 1 ms loop
sees (zero-order hold, python-control's ``c2d``) and :func:`export_linear_model` writes both to
JSON. The spring mode's natural frequency is about
``sqrt(k (1/J_g + 1/J_l))``. :func:`closed_loop` closes one of the PIDs of Eqs. 12-14 around it
(continuous, derivative through the sensors' 50 Hz first-order filter; the 1 ms sampling is not
modelled), and :func:`stiffness_sweep` tabulates natural frequency and closed-loop bandwidth
against stiffness.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._core import ActuatorConfig, ScenarioError

__all__ = [
    "DisturbanceMetrics",
    "ModulationEnergy",
    "StepMetrics",
    "TrackingError",
    "closed_loop",
    "closed_loop_poles",
    "damping_sweep",
    "discretize",
    "disturbance_rejection",
    "export_linear_model",
    "headline",
    "moving_average",
    "operating_point",
    "force_tracking_error",
    "linearize",
    "loop_damping",
    "modulation_energy",
    "oscillation",
    "spring_mode",
    "step_metrics",
    "stiffness_sweep",
    "tracking_error",
]

PAPER_GAINS = {
    "gear_position": (15000.0, 75.0, 500.0),
    "link_position": (5000.0, 35.0, 95.0),
    "deflection": (2500.0, 15.0, 85.0),
}
"""The paper's (Kp, Ki, Kd) of Eqs. 12-14, referred to the gear output (Nm/rad, Nm/(rad s), Nm s/rad)."""


def _arr(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


@dataclass(frozen=True)
class StepMetrics:
    """Step response metrics (times in s after the step, fractions of the step size)."""

    rise_time: float
    """10 % -> 90 % of the step, s (inf if never reached)."""
    overshoot: float
    """Peak beyond the target as a fraction of the step (0 if none)."""
    settling_time: float
    """Time after the step until the response stays within ``band`` of the step around the target, s."""
    steady_state_error: float
    """``target - y`` at the end, in the signal's unit."""
    peak: float
    """Extreme value reached after the step, in the signal's unit."""


def step_metrics(t, y, *, target: float, t0: float = 0.0, initial: float | None = None, band: float = 0.02) -> StepMetrics:
    """Metrics of the response ``y(t)`` to a step to ``target`` at ``t0`` from ``initial``
    (default: ``y`` at ``t0``)."""
    t, y = _arr(t), _arr(y)
    sel = t >= t0
    ts, ys = t[sel] - t0, y[sel]
    if len(ts) < 2:
        raise ScenarioError(f"step_metrics: fewer than 2 samples after t0 = {t0}")
    y0 = float(ys[0]) if initial is None else float(initial)
    step = target - y0
    if step == 0:
        raise ScenarioError("step_metrics: zero step (target equals the initial value)")
    z = (ys - y0) / step  # normalised: 0 -> 1
    i10 = np.flatnonzero(z >= 0.1)
    i90 = np.flatnonzero(z >= 0.9)
    rise = float(ts[i90[0]] - ts[i10[0]]) if len(i90) and len(i10) else math.inf
    overshoot = max(0.0, float(z.max()) - 1.0)
    outside = np.flatnonzero(np.abs(z - 1.0) > band)
    if len(outside) == 0:
        settling = 0.0
    elif outside[-1] == len(z) - 1:
        settling = math.inf
    else:
        settling = float(ts[outside[-1] + 1])
    peak = float(ys[np.argmax(np.abs(ys - y0))])
    return StepMetrics(rise, overshoot, settling, float(target - ys[-1]), peak)


@dataclass(frozen=True)
class TrackingError:
    """Tracking error over a window (the signal's unit)."""

    rms: float
    peak: float
    relative_rms: float
    """RMS error over the reference's peak-to-peak range (inf if the reference is constant)."""


def tracking_error(t, y, ref, *, start: float = 0.0, end: float = math.inf) -> TrackingError:
    """RMS and peak of ``ref - y`` over ``start <= t < end``."""
    t, y, ref = _arr(t), _arr(y), _arr(ref)
    sel = (t >= start) & (t < end)
    e = ref[sel] - y[sel]
    if e.size == 0:
        raise ScenarioError(f"tracking_error: no samples in [{start}, {end})")
    span = float(np.ptp(ref[sel]))
    rms = float(np.sqrt(np.mean(e**2)))
    return TrackingError(rms, float(np.max(np.abs(e))), rms / span if span > 0 else math.inf)


@dataclass(frozen=True)
class DisturbanceMetrics:
    """Response to a disturbance applied at ``t_dist``."""

    peak_deviation: float
    """Largest ``|y - nominal|`` after the disturbance, in the signal's unit."""
    final_deviation: float
    """``y - nominal`` at the end (the static error the loop leaves), in the signal's unit."""
    recovery_time: float
    """Time after the disturbance until ``|y - nominal|`` stays within ``tolerance``, s (inf if never)."""


def disturbance_rejection(t, y, *, t_dist: float, nominal: float | None = None, tolerance: float) -> DisturbanceMetrics:
    """Peak deviation and recovery time of ``y`` from ``nominal`` (default: its value at ``t_dist``)
    after a disturbance at ``t_dist``."""
    t, y = _arr(t), _arr(y)
    sel = t >= t_dist
    ts, ys = t[sel] - t_dist, y[sel]
    if len(ts) == 0:
        raise ScenarioError(f"disturbance_rejection: no samples after t_dist = {t_dist}")
    y0 = float(ys[0]) if nominal is None else float(nominal)
    d = np.abs(ys - y0)
    outside = np.flatnonzero(d > tolerance)
    if len(outside) == 0:
        rec = 0.0
    elif outside[-1] == len(d) - 1:
        rec = math.inf
    else:
        rec = float(ts[outside[-1] + 1])
    return DisturbanceMetrics(float(d.max()), float(ys[-1] - y0), rec)


def oscillation(t, y, *, start: float, end: float) -> float:
    """Peak-to-peak of ``y`` over ``start <= t < end`` after removing its linear trend."""
    t, y = _arr(t), _arr(y)
    sel = (t >= start) & (t < end)
    ts, ys = t[sel], y[sel]
    if len(ts) < 3:
        raise ScenarioError(f"oscillation: fewer than 3 samples in [{start}, {end})")
    p = np.polyfit(ts, ys, 1)
    return float(np.ptp(ys - np.polyval(p, ts)))


def moving_average(x, window: int) -> np.ndarray:
    """Centred moving average of ``x`` over ``window`` samples (an odd count; an even one is made
    odd by adding one): the mean of the samples within ``window // 2`` of each; near the ends the
    window is cut to the samples that exist (no padding, so the ends are not pulled to zero). NaN
    samples make their windows NaN. The figures draw it over traces that hunt by one encoder count."""
    x = _arr(x)
    if x.ndim != 1:
        raise ScenarioError(f"moving_average: expected a 1-D array, got shape {x.shape}")
    if not (isinstance(window, int | np.integer) and window >= 1):
        raise ScenarioError(f"moving_average: window = {window!r} is outside the allowed range [1, inf) (samples)")
    h = int(window) // 2
    c = np.concatenate(([0.0], np.cumsum(x)))
    i = np.arange(len(x))
    lo, hi = np.maximum(i - h, 0), np.minimum(i + h + 1, len(x))
    return (c[hi] - c[lo]) / (hi - lo)


#: Which channel each motor-1 mode controls: (truth in a simulated run, measurement in a device run, what it is).
_LOOP_CHANNEL = {
    "gear_position": ("q_g", "meas_q_g", "gear angle q_g"),
    "link_position": ("q_l", "meas_q_l", "link angle q_l"),
    "deflection": ("deflection", "meas_deflection", "deflection q_l - q_g"),
}


def _pick(run, *names):
    return next((n for n in names if n in run.channels), None)


def headline(run, band: float = 0.02) -> list[tuple[str, float | str, str]]:
    """The numbers to look at first after a run (a :class:`~vssea.results.Run`, simulated or from
    a device), as ``(what, value, unit)`` rows:

    - the motor-1 loop's RMS and largest tracking error of the channel its mode controls (the
      truth in a simulation, the measurement on a device), over the rows that hold data;
    - its settling: the time from which the controlled channel stays within ``band`` (a fraction)
      of the move around the reference (the move: the larger of the reference's peak-to-peak
      range and its distance from the channel's initial value), when the reference is constant
      over the last fifth of the run (``inf``: it never stays; not given for moving references);
    - the stiffness loop's RMS and largest error (simulated runs: the zero-deflection stiffness,
      the local one with ``motor2_mode="stiffness_at_deflection"``, the roller position with
      ``"roller"``);
    - each motor's largest current, A (the simulated driver's, or the measured one on a device),
      with the driver's peak current from the run's configuration;
    - the faults the run flagged.
    """
    rows: list[tuple[str, float | str, str]] = []
    t = run.t
    mode = run.spec.get("mode")
    if mode in _LOOP_CHANNEL:
        truth, meas, what = _LOOP_CHANNEL[mode]
        ch = _pick(run, truth, meas)
        y, ref = run[ch], run["ref"]
        ok = np.isfinite(y) & np.isfinite(ref)
        if ok.any():
            e = ref[ok] - y[ok]
            unit = run.units.get(ch, "rad")
            rows.append((f"RMS tracking error, {what}", float(np.sqrt(np.mean(e**2))), unit))
            rows.append((f"largest |tracking error|, {what}", float(np.max(np.abs(e))), unit))
            tail = t[ok] >= t[ok][-1] - 0.2 * (t[ok][-1] - t[ok][0])
            span = max(float(np.ptp(ref[ok])), abs(float(ref[ok][-1] - y[ok][0])))
            if span > 0 and np.ptp(ref[ok][tail]) == 0:
                outside = np.flatnonzero(np.abs(e) > band * span)
                settle = (
                    float(t[ok][0])
                    if outside.size == 0
                    else (math.inf if outside[-1] == e.size - 1 else float(t[ok][outside[-1] + 1]))
                )
                rows.append((f"settled within {100 * band:g} % of the move ({band * span:.3g} {unit}) from t", settle, "s"))
    m2 = run.spec.get("motor2_mode", "stiffness")
    # In roller mode ``ref_stiffness`` holds the roller position reference (m); a device logs the roller, not the stiffness.
    roller = _pick(run, "x_r", "meas_x_r")
    k_ch = {"stiffness": "stiffness_zero", "stiffness_at_deflection": "stiffness", "roller": roller}.get(m2)
    if k_ch in run.channels and "ref_stiffness" in run.channels:
        y, ref = run[k_ch], run["ref_stiffness"]
        ok = np.isfinite(y) & np.isfinite(ref)
        if ok.any() and np.ptp(ref[ok]) + np.abs(ref[ok]).max() > 0:
            e = ref[ok] - y[ok]
            unit = run.units.get(k_ch, "")
            rows.append((f"RMS stiffness-loop error ({k_ch})", float(np.sqrt(np.mean(e**2))), unit))
            rows.append((f"largest |stiffness-loop error| ({k_ch})", float(np.max(np.abs(e))), unit))
    try:
        cfg = run.config if run.config_toml else None
    except (ValueError, OSError):
        cfg = None
    for m in (1, 2):
        ch = _pick(run, f"i_m{m}", f"meas_i_m{m}")
        if ch is None:
            continue
        a = np.abs(run[ch])
        a = a[np.isfinite(a)]
        if a.size:
            limit = f" (driver's peak {cfg[f'motor{m}.current_peak']:g} A)" if cfg is not None else ""
            rows.append((f"largest |{ch}|{limit}", float(a.max()), "A"))
    rows.append(("faults", ", ".join(run.faults) if run.faults else "none", ""))
    return rows


def force_tracking_error(run, *, start: float = 0.0, end: float = math.inf) -> TrackingError:
    """Spring-torque tracking error of a deflection-controlled run (Eq. 14), Nm.

    The reference torque is the spring torque at the reference deflection, to first order about
    the actual one: ``tau_ref = tau_s + k (Delta_q_ref - Delta_q)`` with the local stiffness
    ``k`` (channels ``tau_s``, ``stiffness``, ``ref``, ``deflection``, all in the paper's sign).
    """
    if run.spec.get("mode") != "deflection":
        raise ScenarioError(f"force_tracking_error: needs a deflection-controlled run, got mode {run.spec.get('mode')!r}")
    tau_ref = run["tau_s"] + run["stiffness"] * (run["ref"] - run["deflection"])
    return tracking_error(run.t, run["tau_s"], tau_ref, start=start, end=end)


@dataclass(frozen=True)
class ModulationEnergy:
    """Fig. 15: energy spent changing stiffness against the energy stored in the springs (J)."""

    electrical: float
    """Electrical energy into motor 2 over the window (work + copper loss; regeneration negative), J."""
    mechanical: float
    """Work of motor 2's torque over the window, J."""
    stored_mean: float
    """Mean elastic energy in the leaves over the window, J."""
    stored_max: float
    """Peak elastic energy in the leaves over the window, J."""
    ratio: float
    """``electrical / stored_mean``."""
    max_current: float
    """Peak ``|i_m2|`` over the window, A."""
    rms_current: float
    """RMS ``i_m2`` over the window, A."""


def modulation_energy(run, *, start: float | None = None, end: float = math.inf) -> ModulationEnergy:
    """Fig. 15's quantities for a Fig. 14 run: from the start of the stiffness modulation
    (``params["start"]``, default 2 s) to ``end``."""
    if start is None:
        start = float(run.params.get("start", 2.0))
    t = run.t
    sel = (t >= start) & (t < end)
    if not sel.any():
        raise ScenarioError(f"modulation_energy: no samples in [{start}, {end})")
    idx = np.flatnonzero(sel)
    i0, i1 = idx[0], idx[-1]
    el = float(run["m2_elec_energy"][i1] - run["m2_elec_energy"][i0])
    me = float(run["m2_mech_energy"][i1] - run["m2_mech_energy"][i0])
    u = run["spring_energy"][sel]
    i = run["i_m2"][sel]
    mean = float(u.mean())
    return ModulationEnergy(
        el, me, mean, float(u.max()), el / mean if mean > 0 else math.inf, float(np.abs(i).max()), float(np.sqrt(np.mean(i**2)))
    )


# -------------------------------------------------------------------------------------------------
# Linearisation


def _roller_for(config: ActuatorConfig, k0: float) -> float:
    """The roller position (m) with zero-deflection stiffness ``k0`` (Nm/rad), on the travel: the
    core's inverse (``cbrt(3 n E I r^2 / k0)`` for a uniform leaf, the profile's otherwise)."""
    from .mechanics import Vsam

    x = float(Vsam(config).roller_for_stiffness(float(k0)))
    return min(max(x, config["rollers.min"]), config["rollers.max"])


def linearize(config: ActuatorConfig | None = None, stiffness: float = 985.0, deflection: float = 0.0, map=None):
    """Eq. 1 linearised at zero-deflection stiffness ``stiffness`` (Nm/rad) and ``deflection`` (rad),
    as a python-control ``StateSpace`` (continuous time).

    States ``q_g, w_g, q_l, w_l`` (rad, rad/s, gear output side); inputs ``tau_m`` (Nm at the gear
    output), ``tau_l`` (Nm, Eq. 1's sign) and ``x_r`` (m, the roller position); outputs
    ``q_g, q_l, deflection`` (rad) and ``tau_s`` (Nm); all in deviations from the operating
    point (:func:`operating_point`). The spring's tangent comes from ``map`` (default: the
    configuration's 256 x 256 map). See the module doc for the equations.
    """
    import control

    a, b, c, d = _plant_matrices(config, stiffness, deflection, map)
    return control.ss(a, b, c, d, states=STATES, inputs=INPUTS, outputs=OUTPUTS)


STATES = ["q_g", "w_g", "q_l", "w_l"]
"""States of :func:`linearize` (rad, rad/s, rad, rad/s)."""
INPUTS = ["tau_m", "tau_l", "x_r"]
"""Inputs of :func:`linearize` (Nm, Nm, m)."""
OUTPUTS = ["q_g", "q_l", "deflection", "tau_s"]
"""Outputs of :func:`linearize` (rad, rad, rad, Nm)."""
UNITS = {
    "q_g": "rad",
    "w_g": "rad/s",
    "q_l": "rad",
    "w_l": "rad/s",
    "tau_m": "Nm",
    "tau_l": "Nm",
    "x_r": "m",
    "deflection": "rad",
    "tau_s": "Nm",
}
"""Unit of every state, input and output name."""

#: Step of the central difference of the map's torque along x_r (m): inside a cell the torque
#: interpolant is a cubic in x_r, so the difference is exact to ~(h / hx)^2 of its curvature.
_DX = 1e-7


def operating_point(config: ActuatorConfig | None = None, stiffness: float = 985.0, deflection: float = 0.0, map=None) -> dict:
    """The point :func:`linearize` expands about: ``x_r`` (m, the roller position for zero-deflection
    ``stiffness``), ``deflection`` (rad), ``tau_s`` (Nm, the spring torque there), ``k`` (Nm/rad,
    ``d tau_s / dq``) and ``k_x`` (Nm/m, ``d tau_s / d x_r``, central difference of the map's
    torque), the inputs that hold it at rest ``tau_m = tau_l = -tau_s`` (Nm), and ``map``."""
    from .mechanics import TorqueMap

    cfg = config if config is not None else ActuatorConfig.paper_prototype()
    m = map if map is not None else TorqueMap.build(cfg)
    x_r = _roller_for(cfg, stiffness)
    q0 = float(deflection)
    lo, hi = cfg["rollers.min"], cfg["rollers.max"]
    # One-sided at the ends of the travel (the map clamps x_r beyond them).
    xa, xb = max(x_r - _DX, lo), min(x_r + _DX, hi)
    k_x = float((m.torque(xb, q0) - m.torque(xa, q0)) / (xb - xa))
    tau = float(m.torque(x_r, q0))
    return {
        "x_r": x_r,
        "deflection": q0,
        "tau_s": tau,
        "k": float(m.stiffness(x_r, q0)),
        "k_x": k_x,
        "tau_m": -tau,
        "tau_l": -tau,
        "map": m,
    }


def discretize(plant, dt: float = 1e-3):
    """The continuous model of :func:`linearize` as the sampled loop sees it: inputs held over each
    period ``dt`` (s; default the paper's 1 ms, Sec. IV), zero-order hold (python-control's
    ``c2d``). ``x[k+1] = Ad x[k] + Bd u[k]``, ``y[k] = Cd x[k] + Dd u[k]`` with
    ``Ad = expm(A dt)``, ``Bd = int_0^dt expm(A s) ds B``."""
    import control

    if not (dt > 0 and math.isfinite(dt)):
        raise ScenarioError(f"discretize: dt = {dt} must be a positive number of seconds")
    return control.c2d(plant, dt, method="zoh")


def export_linear_model(
    path,
    config: ActuatorConfig | None = None,
    stiffness: float = 985.0,
    deflection: float = 0.0,
    map=None,
    dt: float = 1e-3,
) -> dict:
    """Write the linear model at ``(stiffness, deflection)`` to ``path`` as JSON: the continuous
    ``A, B, C, D``, the discrete ``Ad, Bd, Cd, Dd`` (zero-order hold, period ``dt`` s), the
    state / input / output names with their units, and the operating point (values in SI units,
    matrices as lists of rows). Returns what it wrote."""
    import json
    import os

    cfg = config if config is not None else ActuatorConfig.paper_prototype()
    op = operating_point(cfg, stiffness, deflection, map)
    plant = linearize(cfg, stiffness, deflection, op["map"])
    disc = discretize(plant, dt)

    def rows(m):
        return [[float(v) for v in r] for r in np.asarray(m)]

    out = {
        "format": "vssea-linear-model",
        "equations": "Eq. 1 of the paper at the gear output, roller position as an input, spring tangent at the "
        "operating point; deviations from it (vssea.analysis module doc)",
        "states": STATES,
        "inputs": INPUTS,
        "outputs": OUTPUTS,
        "units": UNITS,
        "operating_point": {
            "stiffness_setting": float(stiffness),
            **{k: v for k, v in op.items() if k != "map"},
            "units": {
                "stiffness_setting": "Nm/rad",
                "x_r": "m",
                "deflection": "rad",
                "tau_s": "Nm",
                "k": "Nm/rad",
                "k_x": "Nm/m",
                "tau_m": "Nm",
                "tau_l": "Nm",
            },
        },
        "continuous": {"A": rows(plant.A), "B": rows(plant.B), "C": rows(plant.C), "D": rows(plant.D)},
        "discrete": {
            "dt": float(dt),
            "hold": "zero-order",
            "A": rows(disc.A),
            "B": rows(disc.B),
            "C": rows(disc.C),
            "D": rows(disc.D),
        },
        "config_toml": cfg.to_toml_string(),
    }
    with open(os.fspath(path), "w") as f:
        json.dump(out, f, indent=1, allow_nan=False)
        f.write("\n")
    return out


def _plant_matrices(config, stiffness, deflection, map):
    """``A, B, C, D`` of :func:`linearize` as numpy arrays (no python-control needed)."""
    cfg = config if config is not None else ActuatorConfig.paper_prototype()
    op = operating_point(cfg, stiffness, deflection, map)
    k, kx = op["k"], op["k_x"]
    n = cfg["gear.ratio"]
    jg = n**2 * cfg["motor1.inertia"] + cfg["gear.inertia"]
    bg = n**2 * cfg["motor1.viscous"] + cfg["gear.viscous"]
    jl, bl, br = cfg["link.inertia"], cfg["link.viscous"], cfg["vsam.relative_damping"]
    a = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-k / jg, -(bg + br) / jg, k / jg, br / jg],
            [0.0, 0.0, 0.0, 1.0],
            [k / jl, br / jl, -k / jl, -(br + bl) / jl],
        ]
    )
    b = np.array([[0.0, 0.0, 0.0], [1.0 / jg, 0.0, kx / jg], [0.0, 0.0, 0.0], [0.0, -1.0 / jl, -kx / jl]])
    c = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0], [-1.0, 0, 1.0, 0], [-k, -br, k, br]])
    d = np.zeros((4, 3))
    d[3, 2] = kx
    return a, b, c, d


_LOOP_OUTPUT = {"gear_position": 0, "link_position": 1, "deflection": 2}


def closed_loop_poles(a, b, c, loop: str = "link_position", gains=None, velocity_cutoff: float = 50.0) -> np.ndarray:
    """Poles (1/s) of :func:`closed_loop` from the plant matrices alone (numpy; ``a, b, c`` as
    :func:`linearize` orders them): the PID's integral and derivative-filter states appended to the
    plant's, ``u = Kp e + Ki z + Kd (e - w) / tf`` with ``e = -y``, ``z' = e``, ``w' = (e - w) / tf``
    (and ``tau_m = -u`` for the deflection loop, as :func:`closed_loop`)."""
    if loop not in PAPER_GAINS:
        raise ScenarioError(f"closed_loop_poles: loop {loop!r} is not one of {', '.join(PAPER_GAINS)}")
    kp, ki, kd = gains if gains is not None else PAPER_GAINS[loop]
    tf = 1.0 / (2 * math.pi * velocity_cutoff)
    sgn = -1.0 if loop == "deflection" else 1.0
    bu = sgn * np.asarray(b)[:, :1]
    cy = np.asarray(c)[_LOOP_OUTPUT[loop] : _LOOP_OUTPUT[loop] + 1, :]
    n = np.asarray(a).shape[0]
    acl = np.zeros((n + 2, n + 2))
    acl[:n, :n] = np.asarray(a) - (kp + kd / tf) * bu @ cy
    acl[:n, n] = ki * bu[:, 0]
    acl[:n, n + 1] = -kd / tf * bu[:, 0]
    acl[n, :n] = -cy[0]
    acl[n + 1, :n] = -cy[0] / tf
    acl[n + 1, n + 1] = -1.0 / tf
    return np.linalg.eigvals(acl)


def closed_loop(plant, loop: str = "link_position", gains=None, velocity_cutoff: float = 50.0):
    """The plant of :func:`linearize` under one of Eqs. 12-14: reference (rad) -> controlled angle.

    ``loop``: ``"gear_position"`` (Eq. 12, output ``q_g``), ``"link_position"`` (Eq. 13, ``q_l``)
    or ``"deflection"`` (Eq. 14, ``q_l - q_g``, with our sign: ``tau_m = -PID``, see
    docs/dynamics.md). ``gains`` (Kp, Ki, Kd) default to the paper's; the derivative acts through
    a first-order filter at ``velocity_cutoff`` Hz, like the sensors' velocity estimate.
    """
    import control

    if loop not in PAPER_GAINS:
        raise ScenarioError(f"closed_loop: loop {loop!r} is not one of {', '.join(PAPER_GAINS)}")
    kp, ki, kd = gains if gains is not None else PAPER_GAINS[loop]
    tf = 1.0 / (2 * math.pi * velocity_cutoff)
    s = control.tf("s")
    pid = kp + ki / s + kd * s / (tf * s + 1)
    out = {"gear_position": "q_g", "link_position": "q_l", "deflection": "deflection"}[loop]
    p = control.ss2tf(plant[out, "tau_m"]) if hasattr(control, "ss2tf") else control.tf(plant[out, "tau_m"])
    if loop == "deflection":
        p = -p
    return control.feedback(pid * p, 1)


def _bandwidth(sys) -> float:
    import control

    try:
        bw = control.bandwidth(sys)
    except Exception:  # noqa: BLE001 - python-control raises generic errors for non-finite DC gains
        return math.nan
    return float(bw) if bw is not None and np.isfinite(bw) else math.nan


def stiffness_sweep(config: ActuatorConfig | None = None, stiffnesses=None, map=None, loop: str = "link_position") -> list[dict]:
    """Natural frequency, damping and closed-loop bandwidth against stiffness.

    Each row: ``stiffness`` (Nm/rad, zero deflection), ``local_stiffness`` (Nm/rad),
    ``natural_frequency`` (Hz, the open-loop spring mode), ``damping_ratio`` of that mode,
    ``bandwidth`` (Hz, -3 dB of the closed ``loop``; NaN if it has none), ``stable`` (closed loop).
    """
    import control

    from .mechanics import TorqueMap

    cfg = config if config is not None else ActuatorConfig.paper_prototype()
    m = map if map is not None else TorqueMap.build(cfg)
    ks = np.geomspace(21.0, 985.0, 8) if stiffnesses is None else _arr(stiffnesses)
    rows = []
    for k0 in ks:
        plant = linearize(cfg, float(k0), 0.0, m)
        poles = np.linalg.eigvals(plant.A)
        osc = poles[np.abs(poles.imag) > 1e-9]
        wn = float(np.abs(osc).max()) if osc.size else math.nan
        zeta = float(-osc[np.argmax(np.abs(osc))].real / wn) if osc.size else math.nan
        cl = closed_loop(plant, loop)
        stable = bool(np.all(np.real(control.poles(cl)) < 0))
        rows.append(
            {
                "stiffness": float(k0),
                "local_stiffness": float(-plant.C[3, 0]),
                "natural_frequency": wn / (2 * math.pi),
                "damping_ratio": zeta,
                "bandwidth": _bandwidth(cl) / (2 * math.pi) if stable else math.nan,
                "stable": stable,
            }
        )
    return rows


def spring_mode(plant) -> tuple[float, float]:
    """Natural frequency (Hz) and damping ratio of the spring mode of a :func:`linearize` plant (or its ``A``).

    The plant has a free rigid-body mode (a pole at 0 and a slow one set by the absolute viscous
    terms) and the spring mode; the spring mode is the remaining pole pair ``p1, p2``, complex or
    (overdamped) real: ``w_n = sqrt(p1 p2)``, ``zeta = -(p1 + p2) / (2 w_n)`` (> 1 when overdamped).
    """
    poles = np.linalg.eigvals(np.asarray(getattr(plant, "A", plant)))
    pair = poles[np.argsort(np.abs(poles))][2:]
    wn = math.sqrt(abs(float(np.real(pair[0] * pair[1]))))
    return wn / (2 * math.pi), float(-np.real(pair[0] + pair[1]) / (2 * wn))


def loop_damping(closed) -> dict:
    """The least damped pole of a closed loop (:func:`closed_loop`, or an array of its poles such as
    :func:`closed_loop_poles` returns): ``damping_ratio`` (``-Re p / |p|``
    of the least damped complex pole; -1 if a real pole is unstable, 1 if all poles are real and
    stable), ``frequency`` (Hz, ``|p|`` of that pole; 0 for a real one), ``max_real_part`` (1/s) and
    ``stable`` (no pole right of the imaginary axis by more than round-off, 1e-9 of the largest)."""
    if isinstance(closed, np.ndarray):
        poles = closed.astype(complex)
    else:
        import control

        poles = np.asarray(control.poles(closed), dtype=complex)
    cplx = poles[np.abs(poles.imag) > 1e-9 * np.maximum(1.0, np.abs(poles))]
    real = poles[np.abs(poles.imag) <= 1e-9 * np.maximum(1.0, np.abs(poles))]
    zeta, freq = 1.0, 0.0
    if cplx.size:
        z = -cplx.real / np.abs(cplx)
        i = int(np.argmin(z))
        zeta, freq = float(z[i]), float(np.abs(cplx[i]) / (2 * math.pi))
    # A pole within round-off of the imaginary axis is marginal, not unstable (the deflection loop
    # leaves the link's rigid-body pole at 0).
    tol = 1e-9 * max(1.0, float(np.abs(poles).max()))
    if real.size and float(real.real.max()) > tol:
        zeta, freq = -1.0, 0.0
    mr = float(poles.real.max())
    return {"damping_ratio": zeta, "frequency": freq, "max_real_part": mr, "stable": mr <= tol}


def damping_sweep(
    config: ActuatorConfig | None = None,
    relative_damping=(0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0),
    stiffnesses=(21.0, 985.0),
    map=None,
    loop: str = "link_position",
) -> list[dict]:
    """How the relative (VSAM) damping ``b_rel`` (``vsam.relative_damping``, Nm s/rad) sets the
    damping of the spring mode, open loop and under one of Eqs. 12-14 (default Eq. 13, whose
    derivative term gives the spring mode negative damping, docs/dynamics.md section 6).

    One row per ``(b_rel, stiffness)``: ``relative_damping`` (Nm s/rad), ``stiffness`` (Nm/rad,
    zero deflection), ``natural_frequency`` (Hz) and ``open_loop_damping`` of the spring mode
    (:func:`spring_mode`), ``closed_loop_damping``, ``closed_loop_frequency`` (Hz), ``stable``
    (:func:`loop_damping` of :func:`closed_loop_poles`, the poles of :func:`closed_loop` without
    importing python-control). The 1 ms sampling is not modelled.
    """
    from .mechanics import TorqueMap

    cfg = config if config is not None else ActuatorConfig.paper_prototype()
    m = map if map is not None else TorqueMap.build(cfg)  # the spring does not depend on b_rel
    rows = []
    for b in relative_damping:
        c = cfg.replace({"vsam.relative_damping": float(b)})
        for k0 in stiffnesses:
            a, b_, c_, _ = _plant_matrices(c, float(k0), 0.0, m)
            fn, zeta = spring_mode(a)
            cl = loop_damping(closed_loop_poles(a, b_, c_, loop))
            rows.append(
                {
                    "relative_damping": float(b),
                    "stiffness": float(k0),
                    "natural_frequency": fn,
                    "open_loop_damping": zeta,
                    "closed_loop_damping": cl["damping_ratio"],
                    "closed_loop_frequency": cl["frequency"],
                    "stable": cl["stable"],
                }
            )
    return rows
