"""Parameter identification from recorded runs: the model's inertias, friction, damping and
efficiencies fitted to what the encoders measured.

A lab that builds the actuator types in friction, damping and inertias it does not know; the
relative (VSAM) damping alone decides whether Fig. 10's soft loop settles. :func:`identify` fits
the parameters it is asked for to one or more recorded runs (simulated, or from a device via
``DeviceResult.to_run()``):

1. **Replay.** The run's recorded current set-points of both motors (``i_m1_cmd``, ``i_m2_cmd``)
   drive the Rust simulator in its current modes (no controller), in the run's environment
   (spring model, load, wall, disturbances, plant options, initial state). At the true
   parameters the replay *is* the run, bit for bit (``crates/vssea-core/tests/replay.rs``).
2. **Residual**, in encoder counts: for each encoder channel (``meas_q_g``, ``meas_q_l``,
   ``meas_q_m2``), ``(replayed angle + offset - reading) / resolution - 1/2``. An encoder reads
   ``floor(angle / resolution)``, whose mean is the angle less half a count, so at the true
   parameters the residual is the quantization (uniform, 1/sqrt(12) counts rms) plus the
   sensor's noise. The replayed angle is the simulator's true angle: the residual is smooth in
   the parameters (a quantized prediction would be a staircase).
3. **Least squares** (``scipy.optimize.least_squares``, trust-region reflective) in scaled
   parameters ``x = theta / scale`` (the start value, or a stated scale for a parameter that
   starts at zero), within the configuration schema's ranges. The residual and the columns of its
   forward-difference Jacobian are evaluated as one list of simulations (:func:`_run_batch`).
4. **Uncertainty**: ``cov = s^2 (J^T J)^-1`` with ``s^2 = |r|^2 / (m - p)`` at the solution (a
   pseudo-inverse where ``J^T J`` is singular); the correlation matrix and the singular values of
   the column-normalised Jacobian say which parameters this excitation cannot tell apart.

:func:`experiment` is the built-in identification experiment (multisine currents on each motor
within the drivers' continuous limits; runs in simulation and on a device), :func:`experiment_specs`
its scenario specs. ``vssea identify RUN... --params ... --out DIR`` writes the updated
configuration TOML, the fit report (JSON) and its figure. ``docs/identification.md`` describes the
method and what is identifiable from which excitation.

SI units and radians throughout; residuals in encoder counts.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from . import _core
from ._core import ActuatorConfig, VsseaError
from .simulation import CHANNELS, Simulator, _encode

__all__ = [
    "DEFAULT_PARAMS",
    "OFFSETS",
    "Identification",
    "IdentificationError",
    "experiment",
    "experiment_specs",
    "identify",
    "multisine",
    "replay",
    "replay_spec",
    "settle_spec",
]


class IdentificationError(VsseaError):
    """A fit that cannot be set up: an unknown or unfittable parameter name, a run without the
    channels the fit needs, a run with no configuration, an excitation beyond the limits."""


#: The measured channels fitted: reading -> (the replay's true angle, the encoder it comes from).
MEASURED: dict[str, tuple[str, str]] = {
    "meas_q_g": ("q_g", "motor 1 (at the gear output)"),
    "meas_q_l": ("q_l", "link"),
    "meas_q_m2": ("q_m2", "motor 2"),
}

#: Encoder offsets that can be fitted: name -> the channel it shifts. A reading is the angle plus
#: its offset (rad): the error of the zero the calibration found. Not part of the configuration
#: (a bench's zeros live in its calibration); fitted without a simulation (a constant column).
OFFSETS: dict[str, str] = {"offset.q_g": "meas_q_g", "offset.q_l": "meas_q_l", "offset.q_m2": "meas_q_m2"}

#: What the built-in experiment identifies (docs/identification.md, "what is identifiable"): motor 1
#: with the gear (``motor1.inertia`` stands for ``J_m1 + J_g / N^2``: the two are one parameter to
#: any run, as are ``motor1.viscous`` and ``gear.viscous``), the link, the relative damping, motor 2
#: with the screw. Not the gear's efficiency: with the link free the gear transmits only the link's
#: inertial torque, and the loss on it is nearly collinear with motor 1's Coulomb friction.
DEFAULT_PARAMS: tuple[str, ...] = (
    "motor1.inertia",
    "motor1.viscous",
    "motor1.coulomb",
    "link.inertia",
    "vsam.relative_damping",
    "motor2.inertia",
    "motor2.viscous",
    "motor2.coulomb",
)

#: Fields a torque map is built from (``ActuatorConfig::same_spring``): fitting one would rebuild
#: the map at every evaluation.
_SPRING_FIELDS = ("leaf.", "vsam.lever_radius", "vsam.deflection_limit", "rollers.", "ball_screw.lead")
#: Fields that are not parameters of the dynamics a replay can see.
_NOT_FITTED = ("encoders.", "motor1.current_", "motor2.current_", "motor1.max_speed", "motor2.max_speed")

_FIELDS = {name: (unit, lo, hi, integer) for name, unit, lo, hi, integer in ActuatorConfig.fields()}
_UNITS = {name: unit for name, unit, _ in CHANNELS}


# ---------------------------------------------------------------------------------------------
# Replay


def _filled(a: np.ndarray) -> np.ndarray:
    """A command channel with its NaN rows (nothing sent: the device held its last command) filled
    forward; 0 before the first command."""
    a = np.asarray(a, dtype=np.float64)
    ok = np.isfinite(a)
    if ok.all():
        return a
    idx = np.where(ok, np.arange(len(a)), -1)
    np.maximum.accumulate(idx, out=idx)
    return np.where(idx >= 0, a[np.maximum(idx, 0)], 0.0)


def _run_config(run, config: ActuatorConfig | None) -> ActuatorConfig:
    if config is not None:
        return config
    if not getattr(run, "config_toml", ""):
        raise IdentificationError(
            f"run {getattr(run, 'label', 'run')!r} carries no actuator configuration (a DeviceResult.to_run() without "
            "one): pass config= (the configuration the run was made with)"
        )
    return run.config


def _check_channels(run, needed: Sequence[str]) -> None:
    missing = [c for c in needed if c not in run.channels]
    if missing:
        raise IdentificationError(
            f"run {run.label!r} has no channel {', '.join(repr(m) for m in missing)}: a fit replays the recorded set-points "
            f"(i_m1_cmd, i_m2_cmd) and compares the encoder readings ({', '.join(MEASURED)}); this run has "
            f"{', '.join(run.channels) or 'no channels'}"
        )
    if run.rows < 2:
        raise IdentificationError(f"run {run.label!r} has {run.rows} rows: nothing to fit")


#: Scenario-spec fields of each motor's controller (kept when that motor replays its loop).
_LOOP_FIELDS = {
    "motor1": ("mode", "reference", "gains", "output_limit", "integral_limit", "derivative"),
    "motor2": ("motor2_mode", "stiffness", "motor2_gains", "motor2_output_limit", "motor2_integral_limit", "motor2_derivative"),
}
REPLAY_MODES = ("current", "loop")


def _replay_modes(run, replay) -> dict[str, str]:
    """``{"motor1": ..., "motor2": ...}`` from ``replay`` (a dict, a pair, or None: the run's own
    ``params["replay"]``, else both motors' currents)."""
    if replay is None:
        replay = (run.params or {}).get("replay") or {}
    if isinstance(replay, str):
        replay = {"motor1": replay, "motor2": replay}
    elif isinstance(replay, list | tuple):
        if len(replay) != 2:
            raise IdentificationError(f"replay = {replay!r}: expected (motor 1, motor 2), each 'current' or 'loop'")
        replay = dict(zip(("motor1", "motor2"), replay, strict=True))
    out = {"motor1": "current", "motor2": "current"}
    for k, v in dict(replay).items():
        if k not in out:
            raise IdentificationError(f"replay: unknown motor {k!r} (motor1, motor2)")
        if v not in REPLAY_MODES:
            raise IdentificationError(
                f"replay.{k} = {v!r}: expected 'current' (the recorded set-points) or 'loop' (its controller)"
            )
        out[k] = v
    return out


def replay_spec(run, config: ActuatorConfig | None = None, *, initial: str | Mapping = "spec", replay=None) -> dict:
    """The scenario spec that replays ``run`` in the run's environment (``dt``, ``substeps``, spring,
    plant options, load, disturbances, wall).

    ``replay`` says, per motor, what drives it: ``"current"`` (default) its recorded set-points (A)
    in the simulator's current mode, open loop; ``"loop"`` its recorded controller (mode, gains,
    reference), which then sees the run's sensor options (noise and seed: a simulated run replays
    bit for bit). A loop is what keeps a replay stable where the recorded currents alone would not
    be (the rollers under a held output torque). Given as ``{"motor1": ..., "motor2": ...}``, a pair
    or one string for both; default the run's ``params["replay"]`` (the built-in experiment's runs
    carry theirs), else both currents.

    ``initial``: ``"spec"`` (default) starts at the state the run's spec set up (the core's defaults
    where it gives none: gear and link at 0, the rollers where the motor-2 reference at ``t = 0`` put
    them, which the run's ``ref_x_r`` records); ``"measured"`` at the first readings plus half a count
    (a bench run whose start the spec does not describe); or a dict ``{"gear", "link", "roller"}``
    (rad, rad, m). Raises :class:`IdentificationError` for a run without the needed channels.
    """
    modes = _replay_modes(run, replay)
    _check_channels(run, tuple(f"i_m{i}_cmd" for i, m in ((1, "motor1"), (2, "motor2")) if modes[m] == "current"))
    cfg = _run_config(run, config)
    spec = dict(run.spec or {})
    dt = float(spec.get("dt", 1e-3) or 1e-3)
    out = {
        k: spec[k]
        for k in ("substeps", "spring", "plant", "load", "motor1_disturbance", "motor2_disturbance", "wall")
        if k in spec and spec[k] is not None
    }
    out.update(duration=run.rows * dt, dt=dt)
    if modes["motor1"] == "current":
        out.update(mode="current", reference={"kind": "samples", "values": _filled(run["i_m1_cmd"])})
    if modes["motor2"] == "current":
        out.update(motor2_mode="current", stiffness={"kind": "samples", "values": _filled(run["i_m2_cmd"])})
    for motor, fields in _LOOP_FIELDS.items():
        if modes[motor] == "loop":
            out.update({k: spec[k] for k in fields if spec.get(k) is not None})
    if "mode" not in out:
        raise IdentificationError(f"run {run.label!r}: replay.motor1 = 'loop', but the run's spec names no motor-1 mode")
    if "loop" in modes.values() and spec.get("sensors"):
        out["sensors"] = spec["sensors"]
    out["initial"] = _initial(run, cfg, spec, initial)
    return out


def _initial(run, cfg: ActuatorConfig, spec: Mapping, initial) -> dict:
    if isinstance(initial, Mapping):
        return {k: float(v) for k, v in initial.items()}
    if initial == "measured":
        _check_channels(run, tuple(MEASURED))
        res = _resolutions(cfg)
        first = {}
        for ch in MEASURED:
            v = run[ch][np.isfinite(run[ch])]
            if not v.size:
                raise IdentificationError(f"run {run.label!r}: channel {ch!r} has no reading to start from")
            first[ch] = float(v[0]) + 0.5 * res[ch]
        # Half a count past a roller stop is still at the stop.
        roller = min(max(cfg.eta * first["meas_q_m2"], cfg["rollers.min"]), cfg["rollers.max"])
        return {"gear": first["meas_q_g"], "link": first["meas_q_l"], "roller": roller}
    if initial != "spec":
        raise IdentificationError(f"initial = {initial!r}: expected 'spec', 'measured' or a dict of gear, link, roller")
    init = dict(spec.get("initial") or {})
    out = {"gear": float(init.get("gear", 0.0) or 0.0), "link": float(init.get("link", 0.0) or 0.0)}
    roller = init.get("roller")
    if roller is None:
        m2 = spec.get("motor2_mode", "stiffness")
        if m2 in ("off", "current"):
            roller = cfg["rollers.max"]  # the core's default for a free motor 2: the soft end
        else:
            x = run.channels.get("ref_x_r")
            if x is None or not np.isfinite(x[0]):
                raise IdentificationError(
                    f"run {run.label!r}: its spec leaves the rollers' start to the motor-2 reference and the run has no "
                    "ref_x_r at t = 0; pass initial='measured' or initial={'roller': m, ...}"
                )
            roller = float(x[0])
    out["roller"] = float(roller)
    return out


def replay(run, config: ActuatorConfig | None = None, *, simulator: Simulator | None = None, initial="spec", replay=None):
    """Replay ``run`` on ``config`` (default the run's): a :class:`~vssea.SimResult` (see
    :func:`replay_spec`). ``simulator`` supplies the torque map."""
    cfg = _run_config(run, config)
    sim = Simulator(cfg, map=simulator.map if simulator is not None else None)
    return sim.run_spec(replay_spec(run, cfg, initial=initial, replay=replay))


# ---------------------------------------------------------------------------------------------
# The evaluation of a list of parameter vectors


def _run_batch(jobs: Sequence[tuple[ActuatorConfig, str, object]], workers: int = 1) -> list[np.ndarray]:
    """Run every ``(config, spec JSON, raw map or None)`` and return, for each, the replayed true
    angles ``q_g, q_l, q_m2`` as a ``(3, ticks)`` array.

    The one place a fit runs simulations: the residual and every Jacobian column go through here
    as one batch of the core's batch runner (``vssea_core::sim::batch``, the GIL released), on
    ``workers`` threads, keeping only the three angles; each replay is bit-identical to the same
    scenario run alone.
    """
    if not jobs:
        return []
    from .simulation import _record

    record, _, _ = _record(list(_FITTED), None, None)
    batch_jobs = [(cfg, raw_map, text, None) for cfg, text, raw_map in jobs]
    flat, offsets, _, _ = _core.run_batch(batch_jobs, record, threads=max(1, workers))
    return [flat[offsets[i] : offsets[i + 1]].reshape(len(_FITTED), -1) for i in range(len(jobs))]


#: The channels a fit compares with the encoders' readings, in the order of the residual.
_FITTED = ("q_g", "q_l", "q_m2")


_INDEX = {name: i for i, (name, _, _) in enumerate(CHANNELS)}


def _resolutions(cfg: ActuatorConfig) -> dict[str, float]:
    """Angle per count of each encoder channel, rad: motor 1's at the gear output."""
    q = cfg["encoders.quadrature"]
    return {
        "meas_q_g": 2 * math.pi / (cfg["encoders.motor1_ppr"] * q * cfg["gear.ratio"]),
        "meas_q_l": 2 * math.pi / (cfg["encoders.link_ppr"] * q),
        "meas_q_m2": 2 * math.pi / (cfg["encoders.motor2_ppr"] * q),
    }


def _zero_scale(name: str, cfg: ActuatorConfig) -> float:
    """The scale of a parameter whose start value is 0 (its unit): a small but felt value."""
    n, kt1, kt2 = cfg["gear.ratio"], cfg["motor1.torque_constant"], cfg["motor2.torque_constant"]
    i1, i2 = cfg["motor1.current_continuous"], cfg["motor2.current_continuous"]
    table = {
        "motor1.coulomb": 0.01 * kt1 * i1,  # 1 % of the continuous torque, Nm at the motor
        "motor2.coulomb": 0.01 * kt2 * i2,
        "link.coulomb": 0.01 * n * kt1 * i1,  # Nm at the output
        "vsam.relative_friction": 0.01 * n * kt1 * i1,
        "motor1.viscous": 1e-4,  # Nm s/rad, the order of a flat motor's no-load friction
        "motor2.viscous": 1e-5,
        "gear.viscous": 1e-4 * n * n,  # referred to the output
        "link.viscous": 1e-2,
        "vsam.relative_damping": 1.0,
    }
    if name in table:
        return table[name]
    if name in OFFSETS:
        return _resolutions(cfg)[OFFSETS[name]]
    _, lo, hi, _ = _FIELDS[name]
    return max(abs(lo), abs(hi), 1.0) * 1e-6


def _check_params(params: Sequence[str], spring_is_map: bool) -> tuple[str, ...]:
    if isinstance(params, str):
        params = [p.strip() for p in params.split(",") if p.strip()]
    params = tuple(params)
    if not params:
        raise IdentificationError("params: give at least one parameter to fit")
    dup = sorted({p for p in params if params.count(p) > 1})
    if dup:
        raise IdentificationError(f"params: {', '.join(dup)} given more than once")
    fittable = sorted(n for n, (_, _, _, integer) in _FIELDS.items() if not integer and not n.startswith(_NOT_FITTED))
    for p in params:
        if p in OFFSETS:
            continue
        if p not in _FIELDS:
            raise IdentificationError(
                f"params: unknown parameter {p!r}; fittable are the configuration's fields ({', '.join(fittable)}) and the "
                f"encoder offsets ({', '.join(OFFSETS)})"
            )
        if _FIELDS[p][3] or p.startswith(_NOT_FITTED):
            raise IdentificationError(
                f"params: {p!r} is not a parameter of the dynamics a replay can fit (encoder resolutions, current and speed "
                "limits are set, not identified)"
            )
        if spring_is_map and p.startswith(_SPRING_FIELDS):
            raise IdentificationError(
                f"params: {p!r} changes the spring, and the replay's spring is the torque map (which would be rebuilt at "
                "every evaluation); fit it with the 'sdm' spring, or fit the dynamics with the spring fixed"
            )
    return params


# ---------------------------------------------------------------------------------------------
# The result


@dataclass(eq=False)
class Identification:
    """A fit: the values, their standard uncertainties, what the excitation could tell apart, the
    fitted configuration and the traces. Units: each parameter's own (:attr:`units`); residuals in
    encoder counts."""

    params: tuple[str, ...]
    """The parameters, in fit order (configuration fields and :data:`OFFSETS`)."""
    start: dict[str, float]
    """Start values (the base configuration's; offsets 0)."""
    values: dict[str, float]
    """Fitted values."""
    std: dict[str, float]
    """Standard uncertainties (``sqrt`` of the covariance's diagonal; ``inf`` where the runs do not
    determine a parameter)."""
    units: dict[str, str]
    correlation: np.ndarray
    """Correlation matrix of the estimates, in :attr:`params` order (NaN where undetermined)."""
    singular_values: np.ndarray
    """Singular values of the Jacobian with its columns scaled to unit norm, largest first: a small
    one (relative to the first) is a combination of parameters the runs cannot tell apart."""
    combinations: list[dict[str, float]]
    """For each singular value below ``1e-3`` of the largest: the parameters in its direction
    (weights of the right singular vector, those above 0.1)."""
    identifiable: dict[str, bool]
    """Whether the runs determine the parameter: relative standard uncertainty at most
    :attr:`tolerance` and not part of an undetermined combination."""
    reasons: dict[str, str]
    """Why a parameter is not identifiable (empty for those that are)."""
    tolerance: float
    config: ActuatorConfig
    """The base configuration with the fitted configuration fields."""
    base_config: ActuatorConfig
    offsets: dict[str, float]
    """Fitted encoder offsets, rad (only those asked for)."""
    rms: dict[str, dict[str, float]]
    """Per run label and channel: rms residual (counts) at the start and at the fit."""
    cost: float
    """``|r|^2 / 2`` at the fit (counts^2)."""
    s2: float
    """Residual variance ``|r|^2 / (m - p)`` (counts^2); 1/12 for pure quantization."""
    residuals: int
    """``m``, the number of residuals."""
    nfev: int
    njev: int
    simulations: int
    """Replays run in all (residuals and Jacobian columns)."""
    wall_time: float
    """s, the fit's own wall time (this machine, this load)."""
    status: int
    message: str
    floors: dict[str, float] = field(default_factory=dict)
    """Per parameter, the smallest value its relative uncertainty is taken against (its unit): a
    small but felt value (1 % of the continuous torque for a Coulomb friction, an offset's count)."""
    traces: list[dict] = field(default_factory=list, repr=False)
    """Per run: ``label``, ``t`` and per channel ``measured``, ``start``, ``fitted`` (rad) and
    ``residual`` (counts), for the figure."""

    def rel_std(self, name: str) -> float:
        """Standard uncertainty relative to the value, or to the parameter's felt scale where the
        value is smaller (:attr:`floors`: a friction fitted to about zero is determined, not
        infinitely uncertain)."""
        v = max(abs(self.values[name]), self.floors.get(name, 0.0))
        return self.std[name] / v if v > 0 else math.inf

    def summary(self) -> str:
        """The fit as a text table."""
        w = max(len(p) for p in self.params)
        lines = [
            f"{'parameter':<{w}}  {'start':>12}  {'fitted':>12}  {'std':>10}  {'rel':>8}  identifiable",
        ]
        for p in self.params:
            rel = self.rel_std(p)
            lines.append(
                f"{p:<{w}}  {self.start[p]:>12.6g}  {self.values[p]:>12.6g}  {self.std[p]:>10.3g}  "
                f"{rel:>8.2e}  {'yes' if self.identifiable[p] else 'no: ' + self.reasons[p]}"
            )
        for label, chans in self.rms.items():
            parts = [f"{c} {v['start']:.3g} -> {v['fit']:.3g}" for c, v in chans.items()]
            lines.append(f"rms residual [counts], {label}: " + ", ".join(parts))
        lines.append(
            f"{self.simulations} replays, {self.nfev} residual and {self.njev} Jacobian evaluations, {self.wall_time:.2f} s; "
            f"s^2 = {self.s2:.4g} counts^2 (quantization alone 1/12 = 0.0833); {self.message}"
        )
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """The fit report as plain JSON data."""

        def num(v):
            v = float(v)
            return v if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))

        return {
            "params": [
                {
                    "name": p,
                    "unit": self.units[p],
                    "start": num(self.start[p]),
                    "fitted": num(self.values[p]),
                    "std": num(self.std[p]),
                    "rel_std": num(self.rel_std(p)),
                    "identifiable": self.identifiable[p],
                    "reason": self.reasons[p],
                }
                for p in self.params
            ],
            "correlation": [[num(v) for v in row] for row in self.correlation],
            "singular_values": [num(v) for v in self.singular_values],
            "combinations": [{k: num(v) for k, v in c.items()} for c in self.combinations],
            "tolerance": self.tolerance,
            "offsets": {k: num(v) for k, v in self.offsets.items()},
            "rms_counts": {lab: {c: {k: num(v) for k, v in d.items()} for c, d in ch.items()} for lab, ch in self.rms.items()},
            "cost": num(self.cost),
            "s2": num(self.s2),
            "residuals": self.residuals,
            "nfev": self.nfev,
            "njev": self.njev,
            "simulations": self.simulations,
            "wall_time": self.wall_time,
            "status": self.status,
            "message": self.message,
            "vssea_version": _core.__version__,
        }

    def figure(self):
        """Measured against fitted traces and the residuals (counts), one column per run; the rules of
        :mod:`vssea._figstyle` (one legend below the axes, panels lettered a, b, c row by row)."""
        from ._figstyle import grid, legend

        n = len(self.traces)
        fig, axes = grid(
            4,
            n,
            "Identification: encoder readings, the replay at the start values and at the fit, residuals",
            figsize=(6.5 * n, 10.0),
            sharex="col",
        )
        panels = []  # (row, column, what the axes shows), lettered in reading order below
        for j, tr in enumerate(self.traces):
            t = tr["t"]
            for i, ch in enumerate(MEASURED):
                ax = axes[i, j]
                d = tr["channels"].get(ch)
                if d is None:
                    ax.set_visible(False)
                    continue
                ax.plot(t, d["measured"], color="0.6", lw=2.5, label="measured")
                ax.plot(t, d["start"], color="C3", lw=0.8, ls="--", label="start values")
                ax.plot(t, d["fitted"], color="C0", lw=0.9, label="fitted")
                ax.set(xlabel="t [s]", ylabel=f"{ch} [rad]")
                panels.append((i, j, f"{tr['label']}: {ch}"))
            ax = axes[3, j]
            rms = []
            for k, ch in enumerate(MEASURED):
                d = tr["channels"].get(ch)
                if d is not None:
                    # Colours apart from the traces' (C0 fitted, C3 start values): one legend names both.
                    ax.plot(t, d["residual"], lw=0.5, color=f"C{4 + k}", label=f"{ch} fit residual")
                    rms.append(f"{ch} {np.sqrt(np.nanmean(d['residual'] ** 2)):.2f}")
            ax.set(xlabel="t [s]", ylabel="fit residual [counts]")
            panels.append((3, j, f"{tr['label']}: residuals (rms {', '.join(rms)} counts)"))
        for k, (i, j, what) in enumerate(sorted(panels)):
            axes[i, j].set_title(f"{_panel_letter(k)}) {what}", fontsize=9)
        legend(fig)
        return fig

    def save(
        self,
        out: str | os.PathLike,
        *,
        stem: str = "identified",
        figure: bool = True,
        fmt: str = "png",
        dpi: float | None = None,
    ) -> dict:
        """Write ``stem.toml`` (the fitted configuration, the core's TOML), ``stem.json`` (the fit
        report) and the figure ``stem.<fmt>`` (``fmt`` png, svg or pdf, at ``dpi``: default 150) into
        ``out``; returns the paths."""
        out = os.fspath(out)
        os.makedirs(out, exist_ok=True)
        paths = {"config": os.path.join(out, f"{stem}.toml"), "report": os.path.join(out, f"{stem}.json")}
        with open(paths["config"], "w") as f:
            f.write(self.config.to_toml_string())
        with open(paths["report"], "w") as f:
            json.dump(self.to_dict(), f, indent=1, allow_nan=False)
            f.write("\n")
        if figure:
            from ._figstyle import save as save_figure

            paths["figure"] = save_figure(self.figure(), os.path.join(out, stem), fmt, dpi)
        return paths


def _panel_letter(k: int) -> str:
    """The ``k``-th panel letter (a, b, ..., z, then z again: the figures' letters stay one character)."""
    return "abcdefghijklmnopqrstuvwxyz"[min(k, 25)]


# ---------------------------------------------------------------------------------------------
# The fit


@dataclass
class _Problem:
    """What the residual needs, set up once: per run its replay spec (JSON), readings, masks."""

    base: ActuatorConfig
    params: tuple[str, ...]
    config_params: tuple[str, ...]
    scales: np.ndarray
    raw_map: object
    runs: list
    specs: list[str]
    channels: tuple[str, ...]
    readings: list[dict[str, np.ndarray]]
    masks: list[dict[str, np.ndarray]]
    res: dict[str, float]
    workers: int
    simulations: int = 0

    def config_of(self, theta: np.ndarray) -> ActuatorConfig:
        changes = {p: float(theta[i]) for i, p in enumerate(self.params) if p not in OFFSETS}
        return self.base.replace(changes) if changes else self.base

    def residuals(self, thetas: Sequence[np.ndarray]) -> list[np.ndarray]:
        """The residual vector (counts) of each parameter vector: one batch of replays."""
        configs = [self.config_of(th) for th in thetas]
        jobs = [(c, s, self.raw_map) for c in configs for s in self.specs]
        out = _run_batch(jobs, self.workers)
        self.simulations += len(jobs)
        nrun = len(self.specs)
        return [self._residual(thetas[k], out[k * nrun : (k + 1) * nrun]) for k in range(len(thetas))]

    def _residual(self, theta: np.ndarray, angles: list[np.ndarray]) -> np.ndarray:
        offs = {OFFSETS[p]: float(theta[i]) for i, p in enumerate(self.params) if p in OFFSETS}
        parts = []
        for r, ang in enumerate(angles):
            for ch in self.channels:
                sim = ang[list(MEASURED).index(ch)]
                m = self.masks[r][ch]
                parts.append((sim[m] + offs.get(ch, 0.0) - self.readings[r][ch][m]) / self.res[ch] - 0.5)
        out = np.concatenate(parts)
        if not np.all(np.isfinite(out)):
            # A replay that blew up (a parameter far outside what the plant can be): a large, finite
            # residual keeps the trust region shrinking instead of a NaN stopping the solver.
            out = np.where(np.isfinite(out), out, 1e12)
        return out

    def offset_column(self, name: str) -> np.ndarray:
        """d r / d offset (counts per rad): 1 / resolution on the offset's channel."""
        ch = OFFSETS[name]
        parts = []
        for r in range(len(self.specs)):
            for c in self.channels:
                n = int(self.masks[r][c].sum())
                parts.append(np.full(n, 1.0 / self.res[c] if c == ch else 0.0))
        return np.concatenate(parts)


def identify(
    runs,
    params: Sequence[str] | str = DEFAULT_PARAMS,
    *,
    config: ActuatorConfig | None = None,
    simulator: Simulator | None = None,
    channels: Sequence[str] = tuple(MEASURED),
    scales: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    initial="spec",
    replay=None,
    tolerance: float = 2e-3,
    step: float = 1e-6,
    max_nfev: int = 50,
    workers: int = 1,
    progress: Callable[[str], None] | None = None,
) -> Identification:
    """Fit ``params`` to one recorded run or a list of them (:class:`vssea.Run`; a device's via
    ``DeviceResult.to_run()``) by replaying their set-points and least squares on the encoder
    readings (module docs).

    - ``params``: dotted configuration fields as :meth:`ActuatorConfig.replace` takes them
      (``"link.inertia"``, ``"vsam.relative_damping"``, ...) and encoder offsets (:data:`OFFSETS`);
      a list or a comma-separated string. Default :data:`DEFAULT_PARAMS`.
    - ``config``: the start (and every unfitted value); default the first run's configuration.
    - ``simulator``: supplies the torque map (built once from ``config`` otherwise).
    - ``channels``: the readings fitted (default all three encoders).
    - ``scales``: per parameter, the scale of ``x = theta / scale`` (default the start value; for a
      start of 0 a small felt value in the parameter's unit).
    - ``bounds``: per parameter ``(lo, hi)`` inside the schema's range (default the schema's range).
    - ``initial``, ``replay``: the replay's start, and what drives each motor (:func:`replay_spec`;
      per run, default the run's own ``params["replay"]``).
    - ``tolerance``: the largest relative standard uncertainty a parameter may have to count as
      identifiable (default 0.2 %: a 1 % error is then a 5-sigma event).
    - ``step``: forward-difference step in ``x`` (relative to the scale).
    - ``workers``: threads the batch of replays runs on (1: one thread).

    Raises :class:`IdentificationError` naming what is wrong (an unknown parameter, a run without
    the needed channels or configuration, a bad bound or scale).
    """
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    run_list = list(runs) if isinstance(runs, list | tuple) else [runs]
    if not run_list:
        raise IdentificationError("runs: give at least one recorded run")
    base = config if config is not None else _run_config(run_list[0], None)
    channels = tuple(channels)
    for c in channels:
        if c not in MEASURED:
            raise IdentificationError(f"channels: {c!r} is not an encoder reading the fit can use ({', '.join(MEASURED)})")
    specs, readings, masks = [], [], []
    spring_is_map = False
    for run in run_list:
        _check_channels(run, channels)
        spec = replay_spec(run, base, initial=initial, replay=replay)
        spring_is_map |= spec.get("spring", "map") == "map"
        specs.append(json.dumps(_encode(spec, "")))
        readings.append({c: np.asarray(run[c], dtype=np.float64) for c in channels})
        masks.append({c: np.isfinite(run[c]) for c in channels})
    params = _check_params(params, spring_is_map)
    for c in channels:
        if any(p in OFFSETS and OFFSETS[p] not in channels for p in params):
            raise IdentificationError(f"params: an offset of a channel not fitted ({c}); add its channel to channels=")
    start = np.array([0.0 if p in OFFSETS else base[p] for p in params])
    scale = np.array(
        [float((scales or {}).get(p, abs(start[i]) if start[i] != 0 else _zero_scale(p, base))) for i, p in enumerate(params)]
    )
    for p, s in zip(params, scale, strict=True):
        if not (math.isfinite(s) and s > 0):
            raise IdentificationError(f"scales: {p} = {s!r}: a scale is a positive number in the parameter's unit")
    lo = np.array([-math.inf if p in OFFSETS else _FIELDS[p][1] for p in params])
    hi = np.array([math.inf if p in OFFSETS else _FIELDS[p][2] for p in params])
    for p, (a, b) in (bounds or {}).items():
        if p not in params:
            raise IdentificationError(f"bounds: {p!r} is not one of the fitted params")
        i = params.index(p)
        if not (a <= start[i] <= b and a >= lo[i] and b <= hi[i]):
            raise IdentificationError(
                f"bounds: {p} = ({a}, {b}) must contain the start value {start[i]} and lie within [{lo[i]}, {hi[i]}]"
            )
        lo[i], hi[i] = a, b
    sim = simulator or Simulator(base)
    raw_map = sim.map._raw if spring_is_map else None
    prob = _Problem(
        base=base,
        params=params,
        config_params=tuple(p for p in params if p not in OFFSETS),
        scales=scale,
        raw_map=raw_map,
        runs=run_list,
        specs=specs,
        channels=channels,
        readings=readings,
        masks=masks,
        res=_resolutions(base),
        workers=workers,
    )
    cache: dict[bytes, np.ndarray] = {}

    def theta(x):
        return np.clip(x * scale, lo, hi)

    def fun(x):
        r = prob.residuals([theta(x)])[0]
        cache.clear()
        cache[x.tobytes()] = r
        if progress:
            progress(f"cost {0.5 * float(r @ r):.6g}")
        return r

    def jac(x):
        r0 = cache.get(x.tobytes())
        if r0 is None:
            r0 = fun(x)
        cols, points, steps = {}, [], []
        for i, p in enumerate(params):
            if p in OFFSETS:
                cols[i] = prob.offset_column(p) * scale[i]
                continue
            h = step * max(abs(x[i]), 1.0)
            if (x[i] + h) * scale[i] > hi[i]:
                h = -h  # at the upper bound: the step goes inward
            xp = x.copy()
            xp[i] += h
            points.append((i, h))
            steps.append(theta(xp))
        for (i, h), r in zip(points, prob.residuals(steps) if steps else [], strict=True):
            cols[i] = (r - r0) / h
        return np.column_stack([cols[i] for i in range(len(params))])

    x0 = start / scale
    r_start = fun(x0)
    sol = least_squares(
        fun,
        x0,
        jac=jac,
        bounds=(lo / scale, hi / scale),
        method="trf",
        x_scale=1.0,
        ftol=1e-10,
        xtol=1e-10,
        gtol=1e-10,
        max_nfev=max_nfev,
    )
    x = sol.x
    r = cache.get(x.tobytes())
    if r is None:
        r = fun(x)
    J = jac(x)
    th = theta(x)
    m, p = len(r), len(params)
    s2 = float(r @ r) / max(m - p, 1)
    # Covariance in x, through the SVD; a direction the runs do not see at all (a singular value
    # below 1e-9 of the largest: an exact degeneracy, such as J_m1 against J_g / N^2) has infinite
    # variance, and so has every parameter in it.
    _, S, Vt = np.linalg.svd(J, full_matrices=False)
    seen = S > S[0] * 1e-9 if S.size and S[0] > 0 else np.zeros(S.shape, dtype=bool)
    w = np.where(seen, 1.0 / np.where(seen, S, 1.0) ** 2, 0.0)
    cov_x = (Vt.T * w) @ Vt * s2
    var_x = np.diag(cov_x).copy()
    null = {}
    for k in np.flatnonzero(~seen):
        for i in np.flatnonzero(np.abs(Vt[k]) > 1e-3):
            var_x[i] = np.inf
            null.setdefault(params[i], set()).update(params[j] for j in np.flatnonzero(np.abs(Vt[k]) > 1e-3) if j != i)
    std = np.sqrt(var_x) * scale
    d = np.sqrt(np.where(np.isfinite(var_x), var_x, np.nan))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov_x / np.outer(d, d)
    # Near-collinear columns: the column-normalised Jacobian's small singular values (below 1e-3 of
    # the largest) name the parameters the runs hardly tell apart.
    norms = np.linalg.norm(J, axis=0)
    Jn = J / np.where(norms > 0, norms, 1.0)
    _, Sn, Vnt = np.linalg.svd(Jn, full_matrices=False)
    combos = []
    for k in range(len(Sn)):
        if Sn[k] < 1e-3 * Sn[0]:
            combos.append({params[i]: float(Vnt[k, i]) for i in range(p) if abs(Vnt[k, i]) > 0.1})
    values = {q: float(th[i]) for i, q in enumerate(params)}
    floors = {q: float(_zero_scale(q, base)) for q in params}
    ident, reasons = {}, {}
    for i, q in enumerate(params):
        rel = std[i] / max(abs(values[q]), floors[q])
        partners = sorted({k for c in combos if q in c for k in c} - {q})
        if not norms[i] > 1e-12 * norms.max():
            ident[q], reasons[q] = False, "no effect on the readings of these runs"
        elif q in null:
            ident[q], reasons[q] = False, f"only in combination with {', '.join(sorted(null[q]))}"
        elif not rel <= tolerance:
            ident[q] = False
            reasons[q] = f"relative standard uncertainty {rel:.2g} > {tolerance:g}" + (
                f" (correlated with {', '.join(partners)})" if partners else ""
            )
        else:
            ident[q], reasons[q] = True, ""
        if ident[q] and sol.active_mask[i] != 0:
            ident[q], reasons[q] = False, "at its bound (the covariance does not hold there)"
    fitted_cfg = prob.config_of(th)
    # Traces for the figure: the replays at the start and at the fit (two more replays).
    angles_start = _run_batch([(base, s, raw_map) for s in specs])
    angles_fit = _run_batch([(fitted_cfg, s, raw_map) for s in specs])
    prob.simulations += 2 * len(specs)
    offs = {OFFSETS[q]: values[q] for q in params if q in OFFSETS}
    traces, rms = [], {}
    pos_start = pos_fit = 0
    for k, run in enumerate(run_list):
        label = run.label if run.label not in rms else f"{run.label} ({k + 1})"
        tr = {"label": label, "t": np.asarray(run["t"]), "channels": {}}
        rms[label] = {}
        for ch in channels:
            row = list(MEASURED).index(ch)
            mask = masks[k][ch]
            n = int(mask.sum())
            res_start = r_start[pos_start : pos_start + n]
            res_fit = r[pos_fit : pos_fit + n]
            pos_start += n
            pos_fit += n
            full = np.full(run.rows, np.nan)
            full[mask] = res_fit
            tr["channels"][ch] = {
                "measured": readings[k][ch],
                "start": angles_start[k][row],
                "fitted": angles_fit[k][row] + offs.get(ch, 0.0),
                "residual": full,
            }
            rms[label][ch] = {"start": float(np.sqrt(np.mean(res_start**2))), "fit": float(np.sqrt(np.mean(res_fit**2)))}
        traces.append(tr)
    return Identification(
        params=params,
        start={q: float(start[i]) for i, q in enumerate(params)},
        values=values,
        std={q: float(std[i]) for i, q in enumerate(params)},
        units={q: ("rad" if q in OFFSETS else _FIELDS[q][0]) for q in params},
        correlation=corr,
        singular_values=Sn,
        combinations=combos,
        identifiable=ident,
        reasons=reasons,
        tolerance=tolerance,
        config=fitted_cfg,
        base_config=base,
        offsets={q: values[q] for q in params if q in OFFSETS},
        rms=rms,
        cost=0.5 * float(r @ r),
        s2=s2,
        residuals=m,
        nfev=int(sol.nfev),
        njev=int(sol.njev or 0),
        simulations=prob.simulations,
        wall_time=time.perf_counter() - t0,
        status=int(sol.status),
        message=str(sol.message),
        floors=floors,
        traces=traces,
    )


# ---------------------------------------------------------------------------------------------
# The identification experiment


def multisine(
    duration: float,
    dt: float,
    band: tuple[float, float],
    amplitude: float,
    *,
    fade: float = 0.25,
    start: float = 0.0,
    ramp: float = 1.0,
) -> np.ndarray:
    """A Schroeder-phased multisine, one value per tick (``round(duration / dt)``): every harmonic of
    ``1 / (duration - start)`` in ``band`` (Hz) at equal amplitude, phases ``-pi k (k - 1) / K`` (a low
    crest factor), faded in and out over ``fade`` s (raised cosine) and corrected so that its integral
    and first moment vanish (a free inertia driven by it ends where it started, at rest), scaled to
    the peak ``amplitude``. Zero before ``start``. ``ramp`` (in (0, 1]): the envelope grows linearly
    from ``ramp`` to 1 over the span, so that the same frequencies are seen at several amplitudes (a
    loss proportional to the torque, as a gear's efficiency, then differs from a constant Coulomb
    torque, which a constant envelope would make nearly collinear)."""
    n = int(round(duration / dt))
    t = np.arange(n) * dt
    span = duration - start
    f_lo, f_hi = band
    if not (0 < f_lo < f_hi < 0.5 / dt and span > 2 * fade > 0):
        raise IdentificationError(
            f"multisine: band ({f_lo}, {f_hi}) Hz must lie within (0, {0.5 / dt:g}) and the span {span:g} s exceed twice the "
            f"fade {fade:g} s"
        )
    if not 0 < ramp <= 1:
        raise IdentificationError(f"multisine: ramp = {ramp!r} is outside the allowed range (0, 1]")
    k = np.arange(max(1, math.ceil(f_lo * span)), math.floor(f_hi * span) + 1)
    if k.size < 2:
        raise IdentificationError(f"multisine: band ({f_lo}, {f_hi}) Hz holds fewer than two harmonics of 1/{span:g} s")
    phase = -np.pi * np.arange(k.size) * (np.arange(k.size) - 1) / k.size
    tau = np.clip(t - start, 0.0, None)
    on = (t >= start) & (t < duration)
    s = np.where(on, np.sum(np.cos(2 * np.pi * np.outer(tau, k / span) + phase), axis=1), 0.0)
    w = np.where(on, np.minimum(1.0, np.minimum(tau, span - tau) / fade), 0.0)
    w = np.where(w < 1.0, 0.5 - 0.5 * np.cos(np.pi * np.clip(w, 0, 1)), 1.0) * on
    w = w * (ramp + (1.0 - ramp) * tau / span)
    s = s * w
    # Remove the sum and the first moment (over the ticks: what a free inertia integrates twice)
    # with the window itself, so that the ends stay at zero: sum(s) = sum(s k) = 0.
    basis = np.stack([w, w * (tau - 0.5 * span)])
    moments = np.stack([np.ones(n), np.arange(n, dtype=np.float64)])
    coef = np.linalg.solve(moments @ basis.T, moments @ s)
    s = s - coef @ basis
    return amplitude * s / np.max(np.abs(s))


def experiment_specs(
    config: ActuatorConfig | None = None,
    *,
    stiffness: float = 50.0,
    duration: float = 6.0,
    motor1_band: tuple[float, float] = (0.5, 40.0),
    motor2_band: tuple[float, float] = (1.0, 20.0),
    motor1_amplitude: float | None = None,
    motor2_amplitude: float | None = None,
    simulator: Simulator | None = None,
    spring="map",
    sensors: Mapping | None = None,
) -> dict[str, dict]:
    """The built-in identification experiment as scenario specs: ``{"identify_motor1": spec,
    "identify_motor2": spec}``, each ``duration`` s, starting at rest with the gear and the link at 0.

    - ``identify_motor1``: a multisine current on motor 1 (``motor1_band`` Hz; peak
      ``motor1_amplitude`` A, default half the driver's continuous limit) with the link free and the
      rollers held by motor 2's loop where the stiffness is ``stiffness`` Nm/rad (its spring mode,
      ``sqrt(k / J_l)``, then lies inside the band): motor 1 with the gear, the gear's loss, the link's
      inertia and the relative damping.
    - ``identify_motor2``: a multisine current on motor 2 (``motor2_band``; peak ``motor2_amplitude``
      A, default a fifth of its continuous limit) with motor 1 at zero current and the rollers
      starting at the same place: motor 2 with the screw (unloaded: the leaves push nothing at zero
      deflection, so the screw's efficiency is not seen).

    The currents stay within the drivers' continuous limits (no I^2t derating) and the safety
    limits' peak currents; :func:`experiment` checks the motions on the model before a device runs them.
    """
    cfg = config if config is not None else ActuatorConfig.paper_prototype()
    sim = simulator or Simulator(cfg)
    a1 = 0.5 * cfg["motor1.current_continuous"] if motor1_amplitude is None else float(motor1_amplitude)
    a2 = 0.2 * cfg["motor2.current_continuous"] if motor2_amplitude is None else float(motor2_amplitude)
    for name, a, m in (("motor1_amplitude", a1, "motor1"), ("motor2_amplitude", a2, "motor2")):
        lim = cfg[f"{m}.current_continuous"]
        if not (0 < a <= lim):
            raise IdentificationError(f"{name} = {a!r} A is outside the allowed range (0, {lim}] (the driver's continuous limit)")
    x0 = float(sim.map.roller_for_stiffness(stiffness)) if spring == "map" else float(_vsam(cfg).roller_for_stiffness(stiffness))
    dt = 1e-3
    init = {"gear": 0.0, "link": 0.0, "roller": x0}
    common = {"duration": duration, "dt": dt, "spring": spring, "initial": init}
    if sensors:
        common["sensors"] = dict(sensors)
    return {
        "identify_motor1": {
            **common,
            "mode": "current",
            "reference": {"kind": "samples", "values": multisine(duration, dt, motor1_band, a1, start=0.1, ramp=0.25)},
            "motor2_mode": "roller",
            "stiffness": {"kind": "constant", "value": x0},
        },
        "identify_motor2": {
            **common,
            "mode": "current",
            "reference": {"kind": "constant", "value": 0.0},
            "motor2_mode": "current",
            "stiffness": {"kind": "samples", "values": multisine(duration, dt, motor2_band, a2, start=0.1)},
        },
    }


#: What drives each motor when an experiment's run is replayed: its recorded current, except motor 2
#: in ``identify_motor1``, whose roller loop is replayed (its recorded currents, open loop, would
#: let the rollers drift wherever a mismatch of motor 2's own parameters takes them, and the fit of
#: motor 1 would then depend on them).
_EXPERIMENT_REPLAY = {
    "identify_motor1": {"motor1": "current", "motor2": "loop"},
    "identify_motor2": {"motor1": "current", "motor2": "current"},
}


def _vsam(cfg):
    from .mechanics import Vsam

    return Vsam(cfg)


def experiment(target=None, config: ActuatorConfig | None = None, **kwargs) -> list:
    """Run the built-in identification experiment (:func:`experiment_specs`, ``kwargs`` go there) on
    ``target``: a :class:`~vssea.Simulator` (default: the paper prototype) or a
    :class:`vssea.device.Device`. Returns the runs as :class:`vssea.Run` (``experiment`` =
    ``identify_motor1`` / ``identify_motor2``), ready for :func:`identify`.

    On a device the experiment is first simulated on ``config`` (the model it will be fitted from),
    and refused with :class:`IdentificationError` if the model's link speed, deflection or roller
    travel would leave the device's default safety limits (``SafetyLimits::from_config``).
    """
    from .device import Device
    from .results import Run

    on_device = isinstance(target, Device)  # a Device is a Simulator too: ask first
    if target is not None and not isinstance(target, Simulator):
        raise IdentificationError(f"target: expected a vssea.Simulator or a vssea.device.Device, got {type(target).__name__}")
    cfg = config if config is not None else (target.config if target is not None else ActuatorConfig.paper_prototype())
    model = target if target is not None and not on_device else Simulator(cfg)
    specs = experiment_specs(cfg, simulator=model, **kwargs)
    if on_device:
        for name, spec in specs.items():
            _check_safe(model.run_spec(spec), cfg, name, model)
    backend = target if target is not None else model
    out = []
    for name, spec in specs.items():
        if on_device:
            # A device starts where the previous run left it, possibly still moving: bring it to
            # rest where the run's replay starts (its fit then starts at the first readings).
            backend.run_spec(settle_spec(spec))
        res = backend.run_spec(spec)
        out.append(Run.from_sim(res, cfg, experiment=name, params={"replay": _EXPERIMENT_REPLAY[name]}))
    return out


def settle_spec(spec: Mapping, duration: float = 3.0) -> dict:
    """The run that brings a device to rest at ``spec``'s start before it runs ``spec``: motor 1's
    gear PID (Eq. 12, the paper's gains) at the start's gear angle, motor 2's roller loop at the
    start's roller position, for ``duration`` s. Not fitted (the device's state before it is
    unknown); the fit replays the run after it from its first readings (``initial="measured"``)."""
    init = dict(spec.get("initial") or {})
    out = {k: spec[k] for k in ("dt", "spring") if k in spec}
    out.update(
        duration=duration,
        mode="gear_position",
        reference={"kind": "constant", "value": float(init.get("gear", 0.0))},
        motor2_mode="roller",
        stiffness={"kind": "constant", "value": float(init["roller"])},
    )
    return out


def _check_safe(res, cfg: ActuatorConfig, name: str, model: Simulator) -> None:
    """The model's run of an experiment against the device's default safety limits and the leaves'
    safe deflection (below yield) at the rollers' position."""
    w_max = 16.0 * cfg.max_output_speed  # SafetyLimits::from_config: SPEED_MARGIN x nominal output speed
    checks = [
        ("link speed", float(np.max(np.abs(res["w_l"]))), w_max, "rad/s"),
        ("deflection", float(np.max(np.abs(res["deflection"]))), cfg["vsam.deflection_limit"], "rad"),
    ]
    x = res["x_r"]
    lo, hi = cfg["rollers.min"], cfg["rollers.max"]
    for what, value, limit, unit in checks:
        if value > limit:
            raise IdentificationError(
                f"{name}: the model's {what} reaches {value:.4g} {unit}, beyond the limit {limit:.4g} {unit}"
            )
    safe = np.asarray(model.map.safe_deflection(np.clip(x, lo, hi)))
    over = np.abs(res["deflection"]) > safe
    if over.any():
        i = int(np.argmax(over))
        raise IdentificationError(
            f"{name}: the model's deflection {abs(res['deflection'][i]):.4g} rad at t = {res.t[i]:.3f} s exceeds the leaves' "
            f"safe deflection {safe[i]:.4g} rad at x_r = {x[i]:.5f} m: lower motor1_amplitude or the stiffness"
        )
    if x.min() < lo or x.max() > hi:
        raise IdentificationError(
            f"{name}: the model's rollers leave their travel [{lo}, {hi}] m ({x.min():.5f} .. {x.max():.5f}): "
            "lower motor2_amplitude"
        )
