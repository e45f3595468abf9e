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

import json
import math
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
    "ScenarioError",
    "SimResult",
    "Simulator",
    "decode_faults",
    "profiles",
]

#: Every recorded channel, in row order: ``(name, unit, description)``.
CHANNELS: tuple[tuple[str, str, str], ...] = tuple(tuple(c) for c in _core.CHANNELS)
#: Fault names and their bits, in bit order (the ``faults`` channel holds these bit sets).
FAULT_NAMES: tuple[tuple[str, int], ...] = tuple(tuple(f) for f in _core.FAULT_NAMES)
#: Motor-1 modes: what the reference drives.
MODES: tuple[str, ...] = ("off", "torque", "gear_position", "link_position", "deflection")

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
        a = np.asarray(values, dtype=np.float64)
        if a.ndim != 1:
            raise ScenarioError(f"samples must be one-dimensional, got shape {a.shape}")
        return {"kind": "samples", "values": a.tolist()}


@dataclass(frozen=True, eq=False)
class SimResult:
    """One scenario's recording: every channel at the control rate, with the run summary."""

    data: np.ndarray
    """Channel-major recording, shape ``(len(CHANNELS), ticks)``; row ``c`` is ``CHANNELS[c]``."""
    channels: dict[str, np.ndarray]
    """Channel name -> its row of :attr:`data` (a view)."""
    ticks: int
    """Rows per channel (``round(duration / dt)``)."""
    fault_bits: int
    """Union of the faults of every tick (bit set)."""
    faults: tuple[str, ...]
    """The names of :attr:`fault_bits`."""
    final_state: dict[str, float]
    """Plant state after the last tick: ``q_m1, w_m1, q_l, w_l, q_m2, w_m2`` (rad, rad/s; motor side)."""
    spec: dict
    """The scenario spec that was run (plain data; :meth:`Simulator.run_spec` runs it again)."""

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
        return self.channels["t"]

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
            )
        )

    def run_spec(self, spec: Mapping[str, Any]) -> SimResult:
        """Run a scenario spec given as plain data (the JSON form of ``vssea_core::sim::spec::ScenarioSpec``)."""
        if isinstance(spec, Mapping):
            _check_samples(spec)
        plain = _encode(spec, "")
        if not isinstance(plain, dict):
            raise ScenarioError(f"a scenario spec is a mapping, got {type(spec).__name__}")
        needs_map = plain.get("spring", "map") == "map"
        raw_map = self.map._raw if needs_map else None
        data, summary = _core.run_scenario(self.config, raw_map, json.dumps(plain))
        channels = {name: data[i] for i, (name, _, _) in enumerate(CHANNELS)}
        return SimResult(
            data=data,
            channels=channels,
            ticks=summary["ticks"],
            fault_bits=summary["faults"],
            faults=tuple(summary["fault_names"]),
            final_state=summary["final_state"],
            spec=plain,
        )

    def experiment(self, name: ExperimentName | PanelName, **overrides: Unpack[RunArgs]) -> SimResult:
        """Run one of the paper's experiments (:data:`EXPERIMENTS`) with the paper's gains;
        ``overrides`` replace arguments of :meth:`run` (``spring="sdm"``, ``duration=2.0``, ...)."""
        return self.run(**{**self.experiment_kwargs(name), **overrides})

    def experiment_kwargs(self, name: ExperimentName | PanelName) -> dict[str, Any]:
        """The keyword arguments of :meth:`run` for experiment ``name``, from the core's table of
        the paper's experiments (``vssea_core::sim::experiments``)."""
        return _experiment_kwargs(self, name)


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
