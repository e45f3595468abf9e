"""Scenarios on the simulated actuator: controllers, references, stiffness schedules, loads, walls.

A scenario runs entirely in the Rust core (``vssea_core::sim::run_into``, the same
``read -> update -> write`` loop as the firmware), with the GIL released, and comes back as one
float64 array per channel at the control rate (:data:`CHANNELS` lists them with their units).

Units are SI and radians. Motor-1 references are rad (gear / link position, deflection in the
paper's sign ``q_l - q_g``) or Nm at the gear output (torque mode); the motor-2 reference is the
zero-deflection stiffness in Nm/rad (or the roller position in m with ``motor2_mode="roller"``);
the load ``tau_l`` is in Nm and, as in Eq. 1, a positive load deflects the link negatively.
PID gains are the paper's (Eqs. 12-14) unless given, referred to the gear output: ``kp`` Nm/rad,
``ki`` Nm/(rad s), ``kd`` Nm s/rad (``docs/dynamics.md``, section 3).

Example (Fig. 9, soft)::

    import math, vssea
    from vssea import profiles
    sim = vssea.Simulator(vssea.ActuatorConfig.paper_prototype())
    r = sim.run("gear_position", 4.5, reference=math.pi / 2, stiffness=21.0, load=profiles.step(2.0, 5.0))
    r["deflection"][-1]          # -0.255 rad: about -load / stiffness
    r.units["deflection"], r.t   # "rad", the time of each row (s)
"""

from __future__ import annotations

import itertools
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from . import _core
from ._core import ScenarioError
from .mechanics import TorqueMap

if TYPE_CHECKING:
    from numpy.typing import ArrayLike
    from typing_extensions import Unpack

    from .types import (
        ExperimentName,
        GainsArg,
        Mode,
        PanelName,
        ProfileArg,
        RunArgs,
        ScenarioOptions,
        SensorOptions,
        SpringModel,
        Wall,
    )

__all__ = [
    "CHANNELS",
    "EXPERIMENTS",
    "FAULT_NAMES",
    "MODES",
    "BatchResult",
    "ScenarioError",
    "SimResult",
    "Simulator",
    "batch",
    "decode_faults",
    "grid",
    "profiles",
]

#: Every recorded channel, in row order: ``(name, unit, description)``.
CHANNELS: tuple[tuple[str, str, str], ...] = tuple(tuple(c) for c in _core.CHANNELS)
#: Fault names and their bits, in bit order (the ``faults`` channel holds these bit sets).
FAULT_NAMES: tuple[tuple[str, int], ...] = tuple(tuple(f) for f in _core.FAULT_NAMES)
#: Motor-1 modes: what the reference drives (the last, "current", replays a recorded current set-point, A).
MODES: tuple[str, ...] = ("off", "torque", "gear_position", "link_position", "deflection", "current")

_UNITS = {name: unit for name, unit, _ in CHANNELS}
_DESCRIPTIONS = {name: doc for name, _, doc in CHANNELS}


def decode_faults(bits: int | float) -> tuple[str, ...]:
    """The fault names in a bit set (a summary's ``fault_bits`` or a value of the ``faults`` channel)."""
    b = int(bits)
    return tuple(name for name, bit in FAULT_NAMES if b & bit)


class profiles:
    """Builders of the time profiles of a scenario (references, stiffness schedules, loads).

    Values are in the units of the quantity driven; times in s, frequencies in Hz, phases in rad.
    Each returns the plain dict of the scenario spec (``{"kind": ..., ...}``).
    """

    @staticmethod
    def constant(value: float) -> dict:
        """``value`` at all times."""
        return {"kind": "constant", "value": value}

    @staticmethod
    def step(time: float, after: float, before: float = 0.0) -> dict:
        """``before`` until ``time``, ``after`` from ``time`` on."""
        return {"kind": "step", "time": time, "before": before, "after": after}

    @staticmethod
    def ramp(start: float, end: float, from_: float, to: float) -> dict:
        """``from_`` until ``start``, linear to ``to`` at ``end`` (> ``start``), then ``to``."""
        return {"kind": "ramp", "start": start, "end": end, "from": from_, "to": to}

    @staticmethod
    def sine(
        amplitude: float,
        frequency: float,
        offset: float = 0.0,
        phase: float = 0.0,
        start: float = 0.0,
        cycles: float = math.inf,
    ) -> dict:
        """``offset + amplitude sin(2 pi frequency (t - start) + phase)`` from ``start`` for ``cycles`` periods."""
        return {
            "kind": "sine",
            "offset": offset,
            "amplitude": amplitude,
            "frequency": frequency,
            "phase": phase,
            "start": start,
            "cycles": cycles,
        }

    @staticmethod
    def one_minus_cos(
        amplitude: float, frequency: float, offset: float = 0.0, start: float = 0.0, cycles: float = math.inf
    ) -> dict:
        """The paper's Fig. 11 trajectory ``offset + amplitude (1 - cos(2 pi frequency (t - start)))``."""
        return {
            "kind": "one_minus_cos",
            "offset": offset,
            "amplitude": amplitude,
            "frequency": frequency,
            "start": start,
            "cycles": cycles,
        }

    @staticmethod
    def samples(values: ArrayLike) -> dict:
        """One value per control tick (value ``k`` at ``t = k dt``), the last held after the end."""
        a = _samples_array(values, "samples")
        return {"kind": "samples", "values": a}


@dataclass(frozen=True, eq=False)
class SimResult:
    """One scenario's recording: every channel at the control rate, with the run summary."""

    data: np.ndarray
    """Channel-major recording, shape ``(len(channels), rows)``: every channel of :data:`CHANNELS`
    at every tick unless the run chose ``channels`` / ``decimate``."""
    channels: dict[str, np.ndarray]
    """Channel name -> its row of :attr:`data` (a view), in the order kept."""
    ticks: int
    """Ticks run (``round(duration / dt)``); the rows kept are every ``decimate``-th of them."""
    fault_bits: int
    """Union of the faults of every tick (bit set)."""
    faults: tuple[str, ...]
    """The names of :attr:`fault_bits`."""
    final_state: dict[str, float]
    """Plant state after the last tick: ``q_m1, w_m1, q_l, w_l, q_m2, w_m2`` (rad, rad/s; motor side)."""
    spec: dict
    """The scenario spec that was run (plain data; :meth:`Simulator.run_spec` runs it again)."""
    metrics: dict[str, float] = None  # type: ignore[assignment]
    """Metric name -> value, computed in the core over every tick (see :meth:`Simulator.run`)."""
    decimate: int = 1
    """Row ``r`` is tick ``r * decimate``."""

    @property
    def units(self) -> dict[str, str]:
        """Channel name -> unit."""
        return _UNITS

    @property
    def descriptions(self) -> dict[str, str]:
        """Channel name -> meaning."""
        return _DESCRIPTIONS

    @property
    def t(self) -> np.ndarray:
        """Time of each row, ``tick * dt``, s."""
        if "t" in self.channels:
            return self.channels["t"]
        rows = self.data.shape[1]
        return (np.arange(rows) * self.decimate).astype(np.float64) * float(self.spec.get("dt", 1e-3))

    def __getitem__(self, name: str) -> np.ndarray:
        return self.channels[name]

    def __repr__(self) -> str:
        mode, duration = self.spec.get("mode"), self.spec.get("duration")
        return f"SimResult(mode={mode!r}, duration={duration!r}, ticks={self.ticks}, faults={self.faults!r})"

    def window(self, name: str, start: float, end: float) -> np.ndarray:
        """The samples of channel ``name`` with ``start <= t < end``."""
        t = self.t
        return self.channels[name][(t >= start) & (t < end)]


def _check_samples(spec: Mapping) -> None:
    """Refuse a samples profile longer than the run before it is encoded (one sample per tick;
    the core refuses the same, but a long list would first cost its copy into JSON)."""
    try:
        duration, dt = float(spec.get("duration")), float(spec.get("dt", 1e-3) or 1e-3)
    except (TypeError, ValueError):
        return  # the core names the bad duration or dt
    n = duration / dt
    if not (math.isfinite(n) and n >= 0):
        return
    ticks = max(int(n + 0.5), 1)
    for name in ("reference", "stiffness", "load"):
        p = spec.get(name)
        if isinstance(p, Mapping) and p.get("kind") == "samples":
            count = len(p.get("values", ()))
            if count > ticks:
                raise ScenarioError(
                    f"{name}: {count} samples for a run of {ticks} ticks (duration {duration} s / dt {dt} s): "
                    f"at most one sample per tick; pass the first {ticks}"
                )


_PROFILE_FIELDS = ("reference", "stiffness", "load", "motor1_disturbance", "motor2_disturbance")


def _samples_array(values, name: str) -> np.ndarray:
    """A contiguous 1-D float64 copy of ``values`` (None is refused: numpy would make it a NaN nobody passed)."""
    raw = np.asarray(values)
    if raw.dtype == object and any(x is None for x in raw.reshape(-1)):
        raise ScenarioError(f"{name}: None is not a number")
    try:
        a = np.array(raw, dtype=np.float64, order="C")
    except (TypeError, ValueError) as e:
        raise ScenarioError(f"{name}: expected numbers ({e})") from None
    if a.ndim != 1:
        raise ScenarioError(f"{name}: samples must be one-dimensional, got shape {a.shape}")
    return a


def _encode_spec(spec: Mapping) -> tuple[dict, dict[str, np.ndarray]]:
    """The spec as JSON-able data without its sample arrays, and the arrays."""
    if not isinstance(spec, Mapping):
        raise ScenarioError(f"a scenario spec is a mapping, got {type(spec).__name__}")
    _check_samples(spec)
    bare = {
        k: ({**v, "values": []} if k in _PROFILE_FIELDS and isinstance(v, Mapping) and v.get("kind") == "samples" else v)
        for k, v in spec.items()
    }
    plain = _encode(bare, "")
    arrays = {
        k: _samples_array(v["values"], f"{k}.values")
        for k, v in spec.items()
        if k in _PROFILE_FIELDS and isinstance(v, Mapping) and v.get("kind") == "samples" and "values" in v
    }
    return plain, arrays


_METRIC = re.compile(r"^\s*(\w+)\s*\(\s*(\w+)\s*\)\s*$")


def _metric(value, i: int) -> tuple[str, dict]:
    """``(name, RecordSpec metric)`` from ``"rms(error)"`` or a dict (``channel``, ``statistic``,
    ``start``, ``end``, ``band``, ``target``, optional ``name``)."""
    if isinstance(value, str):
        m = _METRIC.match(value)
        if not m:
            raise ScenarioError(f"metrics[{i}] = {value!r}: expected 'statistic(channel)', e.g. 'rms(error)'")
        return value.strip(), {"statistic": m.group(1), "channel": m.group(2)}
    if isinstance(value, Mapping):
        d = {k: v for k, v in value.items() if k != "name"}
        name = value.get("name") or f"{d.get('statistic')}({d.get('channel')})"
        return str(name), d
    raise ScenarioError(f"metrics[{i}]: expected 'statistic(channel)' or a dict, got {type(value).__name__}")


def _record(channels, decimate, metrics) -> tuple[str | None, tuple[str, ...], list[str]]:
    """The record JSON (None: every channel at every tick, no metrics), the channel names kept and
    the metric names."""
    if channels is None and decimate is None and not metrics:
        return None, tuple(c[0] for c in CHANNELS), []
    if isinstance(channels, str):
        channels = [channels]
    if isinstance(metrics, Mapping):
        items = [(str(k), _metric(v, i)[1]) for i, (k, v) in enumerate(metrics.items())]
    else:
        items = [_metric(v, i) for i, v in enumerate(metrics or ())]
    names = [n for n, _ in items]
    if len(set(names)) != len(names):
        raise ScenarioError(f"metrics: names must be unique, got {names}")
    rec = {"metrics": [m for _, m in items]}
    if channels is not None:
        rec["channels"] = list(channels)
    if decimate is not None:
        rec["decimate"] = decimate
    kept = tuple(rec["channels"]) if channels is not None else tuple(c[0] for c in CHANNELS)
    return json.dumps(_encode(rec, "record")), kept, names


def _encode(value, path: str):
    """Plain JSON-able data; non-finite floats as the strings the core accepts."""
    if isinstance(value, bool | str) or value is None:
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        v = float(value)
        if math.isfinite(v):
            return v
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(value, Mapping):
        return {str(k): _encode(v, f"{path}.{k}" if path else str(k)) for k, v in value.items() if v is not None}
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, Sequence) and not isinstance(value, bytes):
        return [_encode(v, f"{path}[{i}]") for i, v in enumerate(value)]
    raise ScenarioError(f"{path}: cannot use a {type(value).__name__} in a scenario")


def _profile(value, name: str):
    """A profile from a dict (see :class:`profiles`), a number (constant) or a 1-D sequence (samples)."""
    if value is None or isinstance(value, Mapping):
        return value
    if isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool):
        return profiles.constant(value)
    if isinstance(value, np.ndarray | Sequence) and not isinstance(value, str):
        try:
            return profiles.samples(value)
        except (TypeError, ValueError) as e:
            raise ScenarioError(f"{name}: {e}") from None
    raise ScenarioError(f"{name}: expected a number, a profile dict or a 1-D array, got {type(value).__name__}")


def _gains(value, name: str):
    if value is None or isinstance(value, Mapping):
        return value
    try:
        kp, ki, kd = value
    except (TypeError, ValueError):
        raise ScenarioError(f"{name}: expected {{'kp', 'ki', 'kd'}} or a (kp, ki, kd) triple, got {value!r}") from None
    return {"kp": kp, "ki": ki, "kd": kd}


def _spring(value):
    """``"map"``, ``"sdm"``, ``"sdm_eq11"``, ``{"linear": k}`` or a number ``k`` (linear)."""
    if isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool):
        return {"linear": value}
    return value


def _raw_map(m):
    if m is None or isinstance(m, _core.TorqueMap):
        return m
    if isinstance(m, TorqueMap):
        return m._raw
    raise TypeError(f"map must be a vssea.TorqueMap, got {type(m).__name__}")


class Simulator:
    """Runs scenarios on an actuator configuration.

    ``map`` is the torque map of ``config`` for the map spring model (the default, the large
    deflection model); when it is needed and not given, the default 256 x 256 map is built once
    (~0.1 s) on first use. ``spring`` is the default spring model of :meth:`run`: ``"map"``,
    ``"sdm"`` (Eq. 8, conservative axial force), ``"sdm_eq11"`` (Eq. 8 with Eq. 11's axial force)
    or ``{"linear": k}`` (Nm/rad, no axial force).
    """

    def __init__(
        self,
        config: _core.ActuatorConfig | None = None,
        map: TorqueMap | _core.TorqueMap | None = None,
        spring: SpringModel = "map",
    ) -> None:
        self.config = config if config is not None else _core.ActuatorConfig.paper_prototype()
        self._map = _raw_map(map)
        self.spring = spring

    @property
    def map(self) -> TorqueMap:
        """The torque map (built on first use if none was given)."""
        if self._map is None:
            self._map = _core.TorqueMap.build(self.config, 256, 256, None)
        return TorqueMap(self._map)

    def spec(
        self,
        mode: Mode,
        duration: float,
        *,
        reference: ProfileArg | None = None,
        stiffness: ProfileArg | None = None,
        load: ProfileArg | None = None,
        motor1_disturbance: ProfileArg | None = None,
        motor2_disturbance: ProfileArg | None = None,
        wall: Wall | None = None,
        gains: GainsArg | None = None,
        seed: int | None = None,
        spring: SpringModel | None = None,
        sensors: SensorOptions | None = None,
        **options: Unpack[ScenarioOptions],
    ) -> dict:
        """The scenario spec :meth:`run` would run, as plain data (see :meth:`run`)."""
        if sensors is not None and not isinstance(sensors, Mapping):
            raise ScenarioError(f"sensors: expected a mapping of sensor options, got {type(sensors).__name__}")
        sensors = dict(sensors or {})
        if seed is not None:
            sensors["seed"] = seed
        spec = {
            "mode": mode,
            "duration": duration,
            "reference": _profile(reference, "reference"),
            "stiffness": _profile(stiffness, "stiffness"),
            "load": _profile(load, "load"),
            "motor1_disturbance": _profile(motor1_disturbance, "motor1_disturbance"),
            "motor2_disturbance": _profile(motor2_disturbance, "motor2_disturbance"),
            "wall": wall,
            "gains": _gains(gains, "gains"),
            "spring": _spring(self.spring if spring is None else spring),
            "sensors": sensors or None,
        }
        for key, value in options.items():
            if key == "motor2_gains":
                value = _gains(value, key)
            spec[key] = value
        return {k: v for k, v in spec.items() if v is not None}

    def run(
        self,
        mode: Mode,
        duration: float,
        *,
        reference: ProfileArg | None = None,
        stiffness: ProfileArg | None = None,
        load: ProfileArg | None = None,
        motor1_disturbance: ProfileArg | None = None,
        motor2_disturbance: ProfileArg | None = None,
        wall: Wall | None = None,
        gains: GainsArg | None = None,
        seed: int | None = None,
        spring: SpringModel | None = None,
        sensors: SensorOptions | None = None,
        channels: Sequence[str] | None = None,
        decimate: int | None = None,
        metrics: Mapping[str, Any] | Sequence[Any] | None = None,
        **options: Unpack[ScenarioOptions],
    ) -> SimResult:
        """Run a scenario of ``duration`` s with motor 1 in ``mode`` (one of :data:`MODES`).

        - ``reference``, ``stiffness``, ``load``: a number (constant), a :class:`profiles` dict,
          or a 1-D array of one value per tick. Defaults: 0, the stiffest setting, no load.
        - ``motor1_disturbance``, ``motor2_disturbance``: Eq. 1's ``tau_m1^dis`` and ``tau_m2^dis``
          (Nm at the motor shafts; they enter Eq. 1 as ``-tau^dis``), given like ``load``; default 0.
        - ``wall``: ``{"angle": rad, "stiffness": Nm/rad, "damping": Nm s/rad, "side": "above"|"below"}``.
        - ``gains``: ``{"kp", "ki", "kd"}`` or a triple (default: the paper's for the mode).
        - ``seed``: seed of the sensor noise; ``sensors``: ``velocity_cutoff`` (Hz),
          ``angle_noise`` (counts), ``current_noise`` (A), ``seed``.
        - ``spring``: overrides the simulator's spring model for this run.
        - ``channels``, ``decimate``, ``metrics``: what the run keeps (default every channel at
          every tick, no metrics): the channel names (:data:`CHANNELS`), every ``decimate``-th
          tick, and metrics computed in the core over every tick, each ``"statistic(channel)"``
          (``"rms(error)"``, ``"max_abs(tau_m)"``) or a dict with ``channel``, ``statistic``
          (``mean``, ``rms``, ``max_abs``, ``min``, ``max``, ``first``, ``last``, ``change``,
          ``integral``, ``settling_time``), ``start`` / ``end`` (s, the window ``start <= t < end``),
          ``band`` / ``target`` (settling band, channel units) and ``name``; a mapping gives names.
          A NaN sample makes its metric NaN.
        - ``options``: any other field of the scenario spec (``vssea_core::sim::spec::ScenarioSpec``):
          ``dt`` (s), ``substeps``, ``output_limit``, ``integral_limit`` (Nm), ``derivative``
          (``"on_error"``, ``"on_measurement"``), ``motor2_mode`` (``"stiffness"``, ``"roller"``,
          ``"off"``), ``motor2_gains``, ``motor2_output_limit``, ``motor2_integral_limit``,
          ``motor2_derivative``, ``initial`` (``{"gear": rad, "link": rad, "roller": m}``) and
          ``plant`` (``friction_speed`` (rad/s at the motor shafts), ``link_friction_speed`` (rad/s),
          ``motor_model`` (``"electrical"``, the default, or ``"current_source"``),
          ``deflection_stop_stiffness``, ``deflection_stop_damping``,
          ``roller_stop_stiffness``, ``roller_stop_damping``, ``current_limit`` (``"none"``,
          ``"peak"``, ``"peak_then_continuous"``), ``thermal_time_constant``, ``speed_limit``).

        Raises :class:`~vssea.ScenarioError` (a bad or unknown field, named), :class:`~vssea.ConfigError`
        (an invalid configuration) or :class:`~vssea.MapError` (a map from another configuration).
        """
        return self.run_spec(
            self.spec(
                mode,
                duration,
                reference=reference,
                stiffness=stiffness,
                load=load,
                motor1_disturbance=motor1_disturbance,
                motor2_disturbance=motor2_disturbance,
                wall=wall,
                gains=gains,
                seed=seed,
                spring=spring,
                sensors=sensors,
                **options,
            ),
            # Only when asked: a subclass's run_spec (a device run) may keep every channel only.
            **{k: v for k, v in (("channels", channels), ("decimate", decimate), ("metrics", metrics)) if v is not None},
        )

    def run_spec(
        self,
        spec: Mapping[str, Any],
        *,
        channels: Sequence[str] | None = None,
        decimate: int | None = None,
        metrics: Mapping[str, Any] | Sequence[Any] | None = None,
    ) -> SimResult:
        """Run a scenario spec given as plain data (the JSON form of ``vssea_core::sim::spec::ScenarioSpec``;
        sample profiles may hold arrays, which cross as arrays); ``channels``, ``decimate`` and
        ``metrics`` as in :meth:`run`."""
        plain, arrays = _encode_spec(spec)
        record, kept, names = _record(channels, decimate, metrics)
        data, values, summary = _core.run_scenario(self.config, *self._raw_args(plain, arrays), record)
        return _result(data, values, summary, kept, names, _with_arrays(plain, arrays), decimate)

    def _raw_args(self, plain: Mapping, arrays: dict):
        needs_map = plain.get("spring", "map") == "map"
        return (self.map._raw if needs_map else None, json.dumps(plain), arrays or None)

    def _job(self, spec: Mapping):
        plain, arrays = _encode_spec(spec)
        return (self.config, *self._raw_args(plain, arrays)), _with_arrays(plain, arrays)

    def run_many(self, scenarios=None, *, grid: Mapping | None = None, **kwargs) -> BatchResult:
        """Run many scenarios on this simulator at once: see :func:`batch` (``scenarios`` are
        keyword-argument dicts of :meth:`run`; ``grid`` their product)."""
        return batch(scenarios, grid=grid, simulator=self, **kwargs)

    def experiment(self, name: ExperimentName | PanelName, **overrides: Unpack[RunArgs]) -> SimResult:
        """Run one of the paper's experiments (:data:`EXPERIMENTS`) with the paper's gains;
        ``overrides`` replace arguments of :meth:`run` (``spring="sdm"``, ``duration=2.0``, ...)."""
        return self.run(**{**self.experiment_kwargs(name), **overrides})

    def experiment_kwargs(self, name: ExperimentName | PanelName) -> dict[str, Any]:
        """The keyword arguments of :meth:`run` for experiment ``name``, from the core's table of
        the paper's experiments (``vssea_core::sim::experiments``)."""
        return _experiment_kwargs(self, name)


def _with_arrays(plain: dict, arrays: dict) -> dict:
    """The spec that was run: the JSON-able spec with its sample arrays back in."""
    return {**plain, **{k: {**plain[k], "values": a} for k, a in arrays.items()}}


def _result(data, values, summary, kept, names, spec, decimate) -> SimResult:
    return SimResult(
        data=data,
        channels={name: data[i] for i, name in enumerate(kept)},
        ticks=summary["ticks"],
        fault_bits=summary["faults"],
        faults=tuple(summary["fault_names"]),
        final_state=summary["final_state"],
        spec=spec,
        metrics={n: float(v) for n, v in zip(names, values, strict=True)},
        decimate=1 if decimate is None else int(decimate),
    )


def grid(base: Mapping | None = None, **axes) -> list[dict]:
    """Every combination of ``axes`` (keyword argument of :meth:`Simulator.run` -> list of values)
    over ``base``, in row-major order (the last axis varies fastest)::

        vssea.grid({"mode": "gear_position", "duration": 10.0, "reference": 1.0},
                   gains=[(kp, 0.0, 0.5) for kp in (10, 20, 40)], seed=range(4))   # 12 scenarios
    """
    names = list(axes)
    combos = itertools.product(*(list(axes[n]) for n in names))
    return [{**(base or {}), **dict(zip(names, combo, strict=True))} for combo in combos]


_product = grid


@dataclass(frozen=True, eq=False)
class BatchResult:
    """The runs of a batch, in scenario order: metrics as one array, the kept channels per run."""

    scenarios: list[dict]
    """The keyword arguments of each scenario (as given, or from the grid)."""
    metric_names: tuple[str, ...]
    """The metrics' names (columns of :attr:`values`)."""
    values: np.ndarray
    """Metrics, shape ``(len(scenarios), len(metric_names))``, computed in the core."""
    runs: list[SimResult]
    """Each scenario's :class:`SimResult` (its kept channels; ``metrics`` as a dict)."""

    @property
    def metrics(self) -> dict[str, np.ndarray]:
        """Metric name -> its value for each scenario."""
        return {n: self.values[:, i] for i, n in enumerate(self.metric_names)}

    @property
    def faults(self) -> np.ndarray:
        """The fault bit set of each run."""
        return np.array([r.fault_bits for r in self.runs], dtype=np.int64)

    def __len__(self) -> int:
        return len(self.runs)

    def to_pandas(self):
        """One row per scenario: the scalar arguments that vary (tuples as tuples), the metrics and
        the fault bits (needs pandas)."""
        import pandas as pd

        keys = [k for k in dict.fromkeys(k for s in self.scenarios for k in s) if k != "simulator"]

        def cell(v):
            if isinstance(v, int | float | str | bool | np.number) or v is None:
                return v
            return repr(v)

        cols = {k: [cell(s.get(k)) for s in self.scenarios] for k in keys}
        varying = {k: v for k, v in cols.items() if len(set(map(repr, v))) > 1}
        return pd.DataFrame({**varying, **self.metrics, "faults": self.faults})


def batch(
    scenarios=None,
    *,
    grid: Mapping | None = None,
    simulator: Simulator | None = None,
    channels=(),
    decimate: int | None = None,
    metrics=None,
    threads: int = 0,
    lanes: int = 4,
    progress: bool = True,
    chunk: int | None = None,
) -> BatchResult:
    """Run many scenarios at once in the core (``vssea_core::sim::batch``): interleaved ``lanes``
    per thread, over ``threads`` threads (0: every core), with the GIL released. Each run equals the
    same scenario run alone bit for bit.

    - ``scenarios``: keyword-argument dicts of :meth:`Simulator.run` (a ``"simulator"`` key runs
      that one on another :class:`Simulator`, i.e. another configuration or map; scenarios of one
      simulator share its map), or ``grid``: ``{argument: values}`` whose product is run
      (``grid={"base": {...}, "seed": range(8)}`` with a ``base`` entry for the fixed arguments).
    - ``channels``, ``decimate``, ``metrics``: what each run keeps, as in :meth:`Simulator.run`;
      by default no channels (metrics only: a 10 s run of every channel is 4.3 MB).
    - ``progress``: a tqdm progress bar (shown on a terminal); the batch is then run in ``chunk``
      pieces (default: about 2 % of it, at least 8 scenarios per thread).
    """
    if grid is not None:
        if scenarios is not None:
            raise ScenarioError("batch: give scenarios or a grid, not both")
        axes = dict(grid)
        base = axes.pop("base", None)
        scenarios = _product(base, **axes)
    if scenarios is None:
        raise ScenarioError("batch: no scenarios (give a list of run arguments or a grid)")
    scenarios = [dict(s) for s in scenarios]
    default = simulator or Simulator()
    record, kept, names = _record(None if channels is None else list(channels), decimate, metrics)
    if record is None:
        record, kept, names = _record(None, 1, [])
    jobs, specs = [], []
    for i, kw in enumerate(scenarios):
        kw = dict(kw)
        sim = kw.pop("simulator", None) or default
        try:
            job, spec = sim._job(sim.spec(**kw))
        except TypeError as e:
            raise ScenarioError(f"scenario {i} of the batch: {e}") from None
        except ScenarioError as e:
            raise ScenarioError(f"scenario {i} of the batch: {e}") from None
        jobs.append(job)
        specs.append(spec)
    n = len(jobs)
    per = chunk or max(8 * max(threads or (os.cpu_count() or 1), 1) * lanes // 4, -(-n // 50))
    if not progress:
        per = max(n, 1)
    values = np.empty((n, len(names)))
    runs: list[SimResult] = []
    from tqdm.auto import tqdm

    with tqdm(total=n, unit="run", disable=None if progress else True) as bar:
        for lo in range(0, n, per):
            part = jobs[lo : lo + per]
            try:
                flat, offsets, vals, summaries = _core.run_batch(part, record, threads, lanes)
            except ScenarioError as e:
                raise ScenarioError(_renumber(str(e), lo)) from None
            values[lo : lo + len(part)] = vals
            for j, summary in enumerate(summaries):
                rows = -(-summary["ticks"] // (decimate or 1))
                block = flat[offsets[j] : offsets[j + 1]].reshape(len(kept), rows)
                runs.append(_result(block, vals[j], summary, kept, names, specs[lo + j], decimate))
            bar.update(len(part))
    return BatchResult(scenarios=scenarios, metric_names=tuple(names), values=values, runs=runs)


def _renumber(message: str, offset: int) -> str:
    """A chunk's "scenario i of the batch" as the index in the whole batch."""
    m = re.match(r"scenario (\d+) of the batch: (.*)", message, re.S)
    return f"scenario {int(m.group(1)) + offset} of the batch: {m.group(2)}" if m else message


# ---------------------------------------------------------------------------------------------
# The paper's experiments (Section IV): the table is the core's (vssea_core::sim::experiments);
# vssea.experiments gives its parameters, this their flat panel names.

SOFT: float = _core.SOFT
"""Softest zero-deflection stiffness of the prototype, Nm/rad (paper, Section IV)."""
STIFF: float = _core.STIFF
"""Stiffest zero-deflection stiffness of the prototype, Nm/rad (paper, Section IV)."""

_NEEDS_MAP = {e["name"]: e["needs_map"] for e in _core.experiment_table()}


def _experiment_kwargs(sim: Simulator, name: str, mode=None, variant=None, params: Mapping | None = None) -> dict:
    """:meth:`Simulator.run` keyword arguments of a panel (``params``: scenario parameters)."""
    exp, _, _, _ = _core.experiment_params(name, mode, variant, None)
    raw_map = sim.map._raw if _NEEDS_MAP[exp] else None
    return json.loads(_core.experiment_spec(sim.config, raw_map, name, mode, variant, dict(params or {})))


def _deflection_for_torque(sim: Simulator, k: float, tau: float) -> float:
    """Deflection (rad) at which the map's spring torque is ``tau`` (Nm) at stiffness ``k`` (Nm/rad),
    with the rollers where the stiffness loop puts them (the core's inverse, profile-aware)."""
    return _core.deflection_for_torque(sim.config, sim.map._raw, k, tau)


#: The paper's experiments :meth:`Simulator.experiment` runs, by panel name: name -> what it shows.
EXPERIMENTS: dict[PanelName, str] = {name: doc for name, _, _, _, doc in _core.experiment_panels()}
