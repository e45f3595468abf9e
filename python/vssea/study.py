"""A study's definition: what its points change (configuration fields, gains, scenario
parameters), the points (grid, Latin hypercube or Sobol' samples), the metrics of a simulated run,
and the study file (TOML or YAML, ``docs/sweeps.md``). :mod:`vssea.sweep` runs a study.

Every bad key or value raises :class:`StudyError` (or the core's :class:`~vssea.ConfigError` /
:class:`~vssea.ScenarioError` for a configuration field or an experiment parameter) naming the
key (``sample.bounds.leaf.width``), the value and what is allowed; a study read from a file puts
the file's path first.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from . import _core
from ._core import ActuatorConfig, ConfigError, ScenarioError, VsseaError

__all__ = [
    "DEFAULT_METRICS",
    "ERRORS",
    "FORMAT",
    "KINDS",
    "MAX_POINTS",
    "METHODS",
    "METRIC_KINDS",
    "SCALES",
    "Study",
    "StudyError",
    "grid",
    "sample",
]

FORMAT = "vssea-sweep"
"""The format name of a saved sweep's metadata (its ``study`` section is a study definition)."""
KINDS = ("design", "experiment", "scenario")
ERRORS = ("raise", "record")
METHODS = ("lhs", "sobol")
SCALES = ("linear", "log")
#: Largest number of points one study may have (grid x sample).
MAX_POINTS = 10_000_000

_FIELDS = {name: (unit, lo, hi, integer) for name, unit, lo, hi, integer in ActuatorConfig.fields()}
_SECTIONS = sorted({name.split(".")[0] for name in _FIELDS})
_GAIN_GROUPS = ("gains", "motor2_gains")
_GAIN_KEYS = ("kp", "ki", "kd")
#: Scenario parameters that take whole numbers (sampled as integers).
_INTEGER_PARAMS = ("seed", "substeps", "sensors.seed")


#: Columns of every table besides the parameters and the metrics.
_RESERVED = ("point", "config_changes", "experiment", "mode", "variant", "params", "spec", "seed", "faults", "ok", "error")


class StudyError(VsseaError):
    """A study that cannot run as defined: a bad key, value, range or choice (the message names them)."""


# -------------------------------------------------------------------------------------------------
# Parameters: what a name changes


def _config_field(name: str) -> str | None:
    """The configuration field a parameter name changes, or None when it is not a configuration name."""
    field_name = name[len("config.") :] if name.startswith("config.") else name
    if field_name.split(".")[0] in _SECTIONS:
        return field_name
    return None


def _gain(name: str) -> tuple[str, str] | None:
    group, _, key = name.partition(".")
    if group in _GAIN_GROUPS:
        if key not in _GAIN_KEYS:
            raise StudyError(f"{name}: unknown gain; one of {', '.join(f'{group}.{k}' for k in _GAIN_KEYS)}")
        return group, key
    return None


def _check_name(name: str, kind: str, where: str) -> str:
    """``"config"``, ``"gain"`` or ``"scenario"``; raises for a name the study's kind cannot vary."""
    if not isinstance(name, str) or not name:
        raise StudyError(f"{where}: a parameter name is a non-empty string, got {name!r}")
    f = _config_field(name)
    if f is not None:
        try:
            ActuatorConfig.paper_prototype()[f]
        except ConfigError as e:  # the core's message for a name that is not a field, with the study's key
            raise ConfigError(f"{where}: {e}") from None
        return "config"
    if kind == "design":
        raise StudyError(
            f"{where}: a design study varies configuration fields only (dotted, e.g. leaf.thickness; sections "
            f"{', '.join(_SECTIONS)}); {name!r} is not one"
        )
    if _gain(name) is not None:
        return "gain"
    return "scenario"


def _is_integer(name: str) -> bool:
    f = _config_field(name)
    if f is not None:
        return _FIELDS[f][3]
    return name in _INTEGER_PARAMS


def _check_field_value(name: str, value, where: str) -> None:
    """A configuration value inside its field's own range (cross-field rules are checked per point by the core)."""
    f = _config_field(name)
    if f is None:
        return
    unit, lo, hi, integer = _FIELDS[f]
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        kind = "a whole number" if integer else "a number"
        raise ConfigError(f"{where}: {f} = {value!r}: expected {kind} ({unit}) in [{lo:g}, {hi:g}]")
    v = float(value)
    if not (lo <= v <= hi) or (integer and v != int(v)):
        rule = "a whole number in" if integer else "in"
        raise ConfigError(f"{where}: {f} = {value!r} is outside the allowed range: {rule} [{lo:g}, {hi:g}] {unit}")


# -------------------------------------------------------------------------------------------------
# Points


def _values(name: str, spec, where: str) -> list:
    """Grid values: a list, or ``{"min", "max", "num", "scale"}``."""
    if isinstance(spec, Mapping):
        unknown = sorted(set(spec) - {"min", "max", "num", "scale"})
        if unknown:
            raise StudyError(f"{where}.{unknown[0]}: unknown key; a range takes min, max, num, scale")
        lo, hi = _bounds(name, spec, where)
        num = spec.get("num")
        if isinstance(num, bool) or not isinstance(num, int) or not 1 <= num <= MAX_POINTS:
            raise StudyError(f"{where}.num = {num!r}: expected a whole number of values in [1, {MAX_POINTS}]")
        scale = _scale(spec.get("scale", "linear"), f"{where}.scale")
        v = np.geomspace(lo, hi, num) if scale == "log" else np.linspace(lo, hi, num)
        vals = [int(round(x)) for x in v] if _is_integer(name) else [float(x) for x in v]
        return list(dict.fromkeys(vals))  # rounding to whole numbers may repeat one
    if isinstance(spec, str | bytes) or not isinstance(spec, Sequence) or len(spec) == 0:
        raise StudyError(f"{where} = {spec!r}: expected a non-empty list of values or {{min, max, num, scale}}")
    for i, v in enumerate(spec):
        _check_field_value(name, v, f"{where}[{i}]")
    return list(spec)


def _scale(value, where: str) -> str:
    if value not in SCALES:
        raise StudyError(f"{where} = {value!r}: expected one of {', '.join(SCALES)}")
    return value


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating) or not math.isfinite(value):
        raise StudyError(f"{where} = {value!r}: expected a finite number")
    return float(value)


def _bounds(name: str, spec, where: str) -> tuple[float, float]:
    if isinstance(spec, Mapping):
        if "min" not in spec or "max" not in spec:
            raise StudyError(f"{where} = {spec!r}: expected min and max")
        lo, hi = spec["min"], spec["max"]
        lo_key, hi_key = f"{where}.min", f"{where}.max"
    elif isinstance(spec, Sequence) and not isinstance(spec, str | bytes) and len(spec) == 2:
        lo, hi = spec
        lo_key, hi_key = f"{where}[0]", f"{where}[1]"
    else:
        raise StudyError(f"{where} = {spec!r}: expected [low, high] or {{min, max, scale}}")
    lo, hi = _number(lo, lo_key), _number(hi, hi_key)
    if not lo < hi:
        raise StudyError(f"{where} = [{lo!r}, {hi!r}]: expected low < high")
    _check_field_value(name, lo, lo_key)
    _check_field_value(name, hi, hi_key)
    return lo, hi


def _grid_values(params: Mapping, where: str) -> list[list]:
    if not isinstance(params, Mapping):
        raise StudyError(f"{where} = {params!r}: expected a table of name = [values]")
    values = [_values(n, params[n], f"{where}.{n}") for n in params]
    total = math.prod(len(v) for v in values)
    if total > MAX_POINTS:
        raise StudyError(f"{where}: {total} points, at most {MAX_POINTS}")
    return values


def grid(params: Mapping[str, Sequence], *, where: str = "grid") -> list[dict]:
    """Every combination of ``params`` (``{name: [values]}`` or ``{name: {"min", "max", "num",
    "scale"}}``; the last name varies fastest). ``where`` prefixes error messages."""
    values = _grid_values(params, where)
    return [dict(zip(params, combo, strict=True)) for combo in itertools.product(*values)]


def _qmc_engine(method: str, d: int, seed: int):
    """A seeded ``scipy.stats.qmc`` engine. The seed goes in as a numpy ``Generator`` (PCG64), which
    both scipy's older ``seed=`` and newer ``rng=`` keyword take the same way."""
    import inspect

    from scipy.stats import qmc

    cls = qmc.LatinHypercube if method == "lhs" else qmc.Sobol
    key = "rng" if "rng" in inspect.signature(cls).parameters else "seed"
    return cls(d, **{key: np.random.default_rng(seed)})


def _sample_specs(bounds, n, method, seed, where: str) -> list[tuple]:
    """The checked bounds: ``[(name, low, high, scale, integer)]``."""
    if method not in METHODS:
        raise StudyError(f"{where}.method = {method!r}: expected one of {', '.join(METHODS)}")
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 1 <= n <= MAX_POINTS:
        raise StudyError(f"{where}.n = {n!r}: expected a whole number of points in [1, {MAX_POINTS}]")
    if method == "sobol" and n & (n - 1):
        lo = 1 << (int(n).bit_length() - 1)
        raise StudyError(
            f"{where}.n = {n}: Sobol' points keep their balance only for a power of 2 (e.g. {lo} or {2 * lo}); "
            "use one, or method = 'lhs'"
        )
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise StudyError(f"{where}.seed = {seed!r}: expected a whole number >= 0")
    if not isinstance(bounds, Mapping) or not bounds:
        raise StudyError(f"{where}.bounds = {bounds!r}: expected a table of name = [low, high]")
    specs = []
    for name, spec in bounds.items():
        key = f"{where}.bounds.{name}"
        if isinstance(spec, Mapping):
            unknown = sorted(set(spec) - {"min", "max", "scale"})
            if unknown:
                raise StudyError(f"{key}.{unknown[0]}: unknown key; a bound takes min, max, scale")
        lo, hi = _bounds(name, spec, key)
        scale = _scale(spec.get("scale", "linear") if isinstance(spec, Mapping) else "linear", f"{key}.scale")
        if scale == "log" and lo <= 0:
            raise StudyError(f"{key}.min = {lo!r}: a log scale needs low > 0")
        integer = _is_integer(name)
        if integer and math.ceil(lo) > math.floor(hi):
            raise StudyError(f"{key} = [{lo!r}, {hi!r}]: holds no whole number")
        specs.append((name, lo, hi, scale, integer))
    return specs


def sample(bounds: Mapping, n: int, *, method: str = "lhs", seed: int = 0, where: str = "sample") -> list[dict]:
    """``n`` points over ``bounds`` (``{name: (low, high)}`` or ``{name: {"min", "max", "scale"}}``;
    ``scale`` ``"log"`` samples evenly in the logarithm) from a Latin hypercube (``method="lhs"``,
    ``scipy.stats.qmc.LatinHypercube``) or a scrambled Sobol' sequence (``"sobol"``, ``n`` a power
    of 2 so that the sequence keeps its balance), seeded by ``seed``: the same arguments give the
    same points. Whole-number parameters (``leaf.count``, ``seed``) take each whole value of
    ``[low, high]`` with equal probability. ``where`` prefixes error messages."""
    specs = _sample_specs(bounds, n, method, seed, where)
    u = _qmc_engine(method, len(specs), int(seed)).random(int(n))
    points = [{} for _ in range(int(n))]
    for j, (name, lo, hi, scale, integer) in enumerate(specs):
        col = u[:, j]
        if integer:
            a, b = math.ceil(lo), math.floor(hi)
            vals = np.minimum(a + np.floor(col * (b - a + 1)), b).astype(int).tolist()
        elif scale == "log":
            vals = np.exp(math.log(lo) + col * (math.log(hi) - math.log(lo))).tolist()
        else:
            vals = (lo + col * (hi - lo)).tolist()
        for p, v in zip(points, vals, strict=True):
            p[name] = v
    return points


# -------------------------------------------------------------------------------------------------
# Metrics of a simulated run

METRIC_KINDS: dict[str, tuple[tuple[str, ...], str]] = {
    "final": ((), "the channel's last value (its unit)"),
    "max": ((), "largest value over [start, end) (its unit)"),
    "min": ((), "smallest value over [start, end) (its unit)"),
    "max_abs": ((), "largest |value| over [start, end) (its unit)"),
    "mean": ((), "mean over [start, end) (its unit)"),
    "rms": ((), "root mean square over [start, end) (its unit)"),
    "ptp": ((), "peak to peak over [start, end) (its unit)"),
    "oscillation": ((), "vssea.analysis.oscillation: detrended peak to peak over [start, end) (its unit)"),
    "step": (
        ("rise_time", "overshoot", "settling_time", "steady_state_error", "peak"),
        "vssea.analysis.step_metrics (target, t0, initial, band)",
    ),
    "tracking_error": (("rms", "peak", "relative_rms"), "vssea.analysis.tracking_error of channel against reference"),
    "disturbance": (
        ("peak_deviation", "final_deviation", "recovery_time"),
        "vssea.analysis.disturbance_rejection (t_dist, nominal, tolerance)",
    ),
    "force_tracking_error": (("rms", "peak", "relative_rms"), "vssea.analysis.force_tracking_error (deflection mode)"),
    "modulation_energy": (
        ("electrical", "mechanical", "stored_mean", "stored_max", "ratio", "max_current", "rms_current"),
        "vssea.analysis.modulation_energy (Fig. 15's quantities)",
    ),
}
"""Built-in metric kinds: ``kind -> (fields, what)``. A metric is ``{"kind": ..., "channel": ...,
"field": ..., other arguments}``; an argument written ``"$name"`` takes the run's parameter ``name``
(e.g. ``"t_dist": "$load_time"``, ``"target": "$reference"``)."""

_METRIC_ARGS = {
    "final": {"channel"},
    **{k: {"channel", "start", "end"} for k in ("max", "min", "max_abs", "mean", "rms", "ptp", "oscillation")},
    "step": {"channel", "field", "target", "t0", "initial", "band"},
    "tracking_error": {"channel", "field", "reference", "start", "end"},
    "disturbance": {"channel", "field", "t_dist", "nominal", "tolerance"},
    "force_tracking_error": {"field", "start", "end"},
    "modulation_energy": {"field", "start", "end"},
}
_FIELD_UNITS = {
    "rise_time": "s",
    "settling_time": "s",
    "recovery_time": "s",
    "overshoot": "1",
    "relative_rms": "1",
    "ratio": "1",
    "electrical": "J",
    "mechanical": "J",
    "stored_mean": "J",
    "stored_max": "J",
    "max_current": "A",
    "rms_current": "A",
}

DEFAULT_METRICS = {
    "error_rms": {"kind": "rms", "channel": "error"},
    "error_max_abs": {"kind": "max_abs", "channel": "error"},
    "i_m1_max_abs": {"kind": "max_abs", "channel": "i_m1"},
    "i_m2_max_abs": {"kind": "max_abs", "channel": "i_m2"},
    "m1_elec_energy": {"kind": "final", "channel": "m1_elec_energy"},
    "m2_elec_energy": {"kind": "final", "channel": "m2_elec_energy"},
}
"""Metrics of a simulation study that names none: the loop error, the peak currents, the motors' energy."""

_CHANNEL_UNITS = {name: unit for name, unit, _ in _core.CHANNELS}


def _check_metrics(metrics, kind: str, where: str = "metrics") -> dict:
    """The metrics as ``{name: spec or callable}``, each checked (channel, kind, field, arguments)."""
    if kind == "design":
        if metrics:
            raise StudyError(f"{where}: a design study computes every design metric (vssea.design.DESIGN_METRICS); remove it")
        return {}
    if metrics is None:
        return dict(DEFAULT_METRICS)
    if not isinstance(metrics, Mapping) or not metrics:
        raise StudyError(f"{where} = {metrics!r}: expected a table of name = {{kind = ..., channel = ...}}")
    out = {}
    for name, spec in metrics.items():
        key = f"{where}.{name}"
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.]*", name):
            raise StudyError(f"{key}: a metric name is letters, digits, _ and . (a column name)")
        if callable(spec):
            out[name] = spec
            continue
        if not isinstance(spec, Mapping):
            raise StudyError(f"{key} = {spec!r}: expected {{kind = ..., ...}} or a callable of the run")
        k = spec.get("kind")
        if k not in METRIC_KINDS:
            raise StudyError(f"{key}.kind = {k!r}: expected one of {', '.join(METRIC_KINDS)}")
        unknown = sorted(set(spec) - {"kind"} - _METRIC_ARGS[k])
        if unknown:
            raise StudyError(
                f"{key}.{unknown[0]}: not an argument of a {k} metric; it takes {', '.join(sorted(_METRIC_ARGS[k]))}"
            )
        fields = METRIC_KINDS[k][0]
        if fields and spec.get("field") not in fields:
            raise StudyError(f"{key}.field = {spec.get('field')!r}: expected one of {', '.join(fields)}")
        for ch_key in ("channel", "reference"):
            if ch_key in _METRIC_ARGS[k]:
                ch = spec.get(ch_key, "ref" if ch_key == "reference" else None)
                if ch not in _CHANNEL_UNITS:
                    raise StudyError(f"{key}.{ch_key} = {ch!r}: not a channel; one of {', '.join(_CHANNEL_UNITS)}")
        if k == "step" and "target" not in spec:
            raise StudyError(f"{key}.target: a step metric needs the target (a number or '$parameter')")
        if k == "disturbance" and ("t_dist" not in spec or "tolerance" not in spec):
            raise StudyError(f"{key}: a disturbance metric needs t_dist and tolerance")
        out[name] = dict(spec)
    return out


def _metric_unit(spec) -> str:
    if callable(spec):
        return ""
    f = spec.get("field")
    if f in _FIELD_UNITS:
        return _FIELD_UNITS[f]
    if spec["kind"] in ("force_tracking_error",):
        return "Nm"
    return _CHANNEL_UNITS.get(spec.get("channel", ""), "")


def _arg(value, run, name: str):
    if isinstance(value, str) and value.startswith("$"):
        p = value[1:]
        if p not in run.params:
            raise ScenarioError(f"metric {name}: '{value}' names no parameter of the run; it has {', '.join(run.params)}")
        return run.params[p]
    return value


def _metric(name: str, spec, run) -> float:
    from . import analysis as A

    if callable(spec):
        return float(spec(run))
    a = {k: _arg(v, run, name) for k, v in spec.items() if k != "kind"}
    kind = spec["kind"]
    start, end = float(a.get("start", 0.0)), float(a.get("end", math.inf))
    if kind == "final":
        return float(run[a["channel"]][-1])
    if kind in ("max", "min", "max_abs", "mean", "rms", "ptp"):
        y = run.window(a["channel"], start, end)
        if y.size == 0:
            raise ScenarioError(f"metric {name}: no samples of {a['channel']} in [{start}, {end})")
        f = {
            "max": np.max,
            "min": np.min,
            "max_abs": lambda v: np.max(np.abs(v)),
            "mean": np.mean,
            "rms": lambda v: np.sqrt(np.mean(v * v)),
            "ptp": np.ptp,
        }[kind]
        return float(f(y))
    if kind == "oscillation":
        return A.oscillation(run.t, run[a["channel"]], start=start, end=end)
    if kind == "step":
        m = A.step_metrics(
            run.t,
            run[a["channel"]],
            target=float(a["target"]),
            t0=float(a.get("t0", 0.0)),
            initial=None if a.get("initial") is None else float(a["initial"]),
            band=float(a.get("band", 0.02)),
        )
    elif kind == "tracking_error":
        m = A.tracking_error(run.t, run[a["channel"]], run[a.get("reference", "ref")], start=start, end=end)
    elif kind == "disturbance":
        m = A.disturbance_rejection(
            run.t,
            run[a["channel"]],
            t_dist=float(a["t_dist"]),
            nominal=None if a.get("nominal") is None else float(a["nominal"]),
            tolerance=float(a["tolerance"]),
        )
    elif kind == "force_tracking_error":
        m = A.force_tracking_error(run, start=start, end=end)
    else:
        m = A.modulation_energy(run, start=a.get("start"), end=end)
    return float(getattr(m, a["field"]))


# -------------------------------------------------------------------------------------------------
# The study


def _flatten(d: Mapping, prefix: str = "", leaf=None) -> dict:
    """``{"leaf": {"thickness": v}}`` -> ``{"leaf.thickness": v}`` (TOML's unquoted dotted keys
    nest); ``leaf(value)`` stops the descent at a value that is itself a table (a range, a bound)."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping) and not (leaf and leaf(v)):
            out.update(_flatten(v, key + ".", leaf))
        else:
            out[key] = v
    return out


def _is_range(v: Mapping) -> bool:
    return "min" in v or "max" in v or "num" in v


@dataclass
class Study:
    """A study's definition: what varies, over what, on which configuration and scenario, and what
    is measured. :meth:`from_file` reads one (TOML or YAML, ``docs/sweeps.md``); :meth:`to_dict`
    gives the plain data saved with the results (which :meth:`from_dict` reads back)."""

    name: str = "sweep"
    kind: str = "design"
    config: ActuatorConfig | None = None
    """The base configuration (default: the paper prototype)."""
    fixed: dict = field(default_factory=dict)
    grid: dict = field(default_factory=dict)
    sample: dict | None = None
    """``{"method": "lhs"|"sobol", "n": int, "seed": int, "bounds": {name: [low, high] | {min, max, scale}}}``."""
    experiment: dict | None = None
    """``{"name": "fig10", "mode": "stiff", "variant": None}``."""
    scenario: dict | None = None
    """Keyword arguments of :meth:`vssea.Simulator.run` (``mode``, ``duration``, ...)."""
    metrics: dict | None = None
    pareto: dict | None = None
    """``{"objectives": {metric: "min"|"max"}, "constraints": ["metric >= value", ...], "plot": [[x, y], ...]}``."""
    errors: str = "raise"
    """``"raise"``: the first failing point (in point order) raises; ``"record"``: it gets a row with its error."""
    chunk_size: int | None = None
    source: str = ""
    """Where the definition came from (a file name, for error messages)."""

    def __post_init__(self) -> None:
        self.validate()

    # -- checks --------------------------------------------------------------------------------
    def _where(self, key: str) -> str:
        return f"{self.source}: {key}" if self.source else key

    def validate(self) -> None:
        """Check every key (raises :class:`StudyError` or the core's error naming the key, the value
        and what is allowed)."""
        w = self._where
        if self.kind not in KINDS:
            raise StudyError(f"{w('study.kind')} = {self.kind!r}: expected one of {', '.join(KINDS)}")
        if self.errors not in ERRORS:
            raise StudyError(f"{w('study.errors')} = {self.errors!r}: expected one of {', '.join(ERRORS)}")
        if not isinstance(self.name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", self.name):
            raise StudyError(f"{w('study.name')} = {self.name!r}: expected letters, digits, '_', '-' or '.' (a file name)")
        if self.chunk_size is not None and (
            isinstance(self.chunk_size, bool) or not isinstance(self.chunk_size, int) or not 1 <= self.chunk_size <= 100_000
        ):
            raise StudyError(f"{w('study.chunk_size')} = {self.chunk_size!r}: expected a whole number in [1, 100000]")
        if self.config is None:
            self.config = ActuatorConfig.paper_prototype()
        if not isinstance(self.config, ActuatorConfig):
            raise StudyError(f"{w('study.config')}: expected an ActuatorConfig, got {type(self.config).__name__}")
        if self.kind == "design" and (self.experiment or self.scenario):
            raise StudyError(f"{w('study.kind')} = 'design': a design study runs no simulation; remove experiment / scenario")
        if self.kind == "experiment":
            self._check_experiment()
        if self.kind == "scenario":
            if not isinstance(self.scenario, Mapping) or "mode" not in self.scenario or "duration" not in self.scenario:
                raise StudyError(
                    f"{w('scenario')}: a scenario study needs the Simulator.run arguments, at least mode and duration"
                )
        for section in ("fixed", "grid"):
            value = getattr(self, section)
            if not isinstance(value, Mapping):
                raise StudyError(f"{w(section)} = {value!r}: expected a table of name = value")
        names: dict[str, str] = {}
        for section, keys in (
            ("fixed", self.fixed),
            ("grid", self.grid),
            ("sample.bounds", (self.sample or {}).get("bounds", {})),
        ):
            for name in keys:
                key = f"{section}.{name}"
                if name in names:
                    raise StudyError(f"{w(key)}: {name} is already set in {names[name]}; a parameter is set in one place")
                names[name] = section
                _check_name(name, self.kind, w(key))
        for name, v in self.fixed.items():
            _check_field_value(name, v, w(f"fixed.{name}"))
        sizes = [math.prod(len(v) for v in _grid_values(self.grid, w("grid")))]
        if self.sample is not None:
            if not isinstance(self.sample, Mapping):
                raise StudyError(f"{w('sample')} = {self.sample!r}: expected a table (method, n, seed, bounds)")
            unknown = sorted(set(self.sample) - {"method", "n", "seed", "bounds"})
            if unknown:
                raise StudyError(f"{w('sample.' + unknown[0])}: unknown key; sample takes method, n, seed, bounds")
            sp = self.sample
            _sample_specs(sp.get("bounds"), sp.get("n"), sp.get("method", "lhs"), sp.get("seed", 0), w("sample"))
            sizes.append(sp["n"])
        if math.prod(sizes) > MAX_POINTS:
            raise StudyError(f"{w('grid')}: {' x '.join(map(str, sizes))} = {math.prod(sizes)} points, at most {MAX_POINTS}")
        self._check_gains(names)
        self.metrics = _check_metrics(self.metrics, self.kind, w("metrics"))
        for m in self.metrics:
            if m in names or m in _RESERVED:
                raise StudyError(f"{w('metrics.' + m)}: the name of a parameter or a spec column; call the metric otherwise")
        self._check_pareto(names)

    def _check_experiment(self) -> None:
        from . import experiments as E

        w = self._where
        e = self.experiment
        if not isinstance(e, Mapping) or "name" not in e:
            raise StudyError(f"{w('experiment')}: an experiment study needs experiment.name (one of {', '.join(E.names())})")
        unknown = sorted(set(e) - {"name", "mode", "variant"})
        if unknown:
            raise StudyError(f"{w('experiment.' + unknown[0])}: unknown key; experiment takes name, mode, variant")
        try:
            exp, mode, variant = E.resolve(e["name"], e.get("mode"), e.get("variant"))
        except ScenarioError as err:
            raise ScenarioError(f"{w('experiment')}: {err}") from None
        self.experiment = {"name": exp.name, "mode": mode, "variant": variant}

    def _check_gains(self, names: Mapping[str, str]) -> None:
        m2 = [n for n in names if n.startswith("motor2_gains.")]
        if m2 and len(m2) != 3:
            missing = sorted(set(f"motor2_gains.{k}" for k in _GAIN_KEYS) - set(m2))
            raise StudyError(
                f"{self._where(names[m2[0]] + '.' + m2[0])}: motor-2 gains are set all three together (the core's defaults "
                f"are not exposed to Python); add {', '.join(missing)}"
            )

    def _check_pareto(self, names: Mapping[str, str]) -> None:
        from .design import DESIGN_METRICS

        if self.pareto is None:
            return
        w = self._where
        p = self.pareto
        if not isinstance(p, Mapping):
            raise StudyError(f"{w('pareto')} = {p!r}: expected a table (objectives, constraints, plot)")
        unknown = sorted(set(p) - {"objectives", "constraints", "plot"})
        if unknown:
            raise StudyError(f"{w('pareto.' + unknown[0])}: unknown key; pareto takes objectives, constraints, plot")
        columns = set(DESIGN_METRICS if self.kind == "design" else self.metrics) | set(names)
        obj = p.get("objectives")
        if not isinstance(obj, Mapping) or not obj:
            raise StudyError(f"{w('pareto.objectives')} = {obj!r}: expected a table of column = 'min' | 'max'")
        for k, sense in obj.items():
            if k not in columns:
                raise StudyError(
                    f"{w('pareto.objectives.' + str(k))}: not a metric or parameter; one of {', '.join(sorted(columns))}"
                )
            if sense not in ("min", "max"):
                raise StudyError(f"{w('pareto.objectives.' + k)} = {sense!r}: expected one of min, max")
        for i, c in enumerate(p.get("constraints", [])):
            col, _, _ = _constraint(c, f"{w('pareto.constraints')}[{i}]")
            if col not in columns:
                raise StudyError(f"{w('pareto.constraints')}[{i}] = {c!r}: {col} is not a metric or parameter")
        for i, pair in enumerate(p.get("plot", [])):
            if not (
                isinstance(pair, Sequence) and not isinstance(pair, str) and len(pair) == 2 and all(a in columns for a in pair)
            ):
                raise StudyError(f"{w('pareto.plot')}[{i}] = {pair!r}: expected [x, y], two metric or parameter names")

    # -- points --------------------------------------------------------------------------------
    def points(self) -> list[dict]:
        """Every point of the study: ``fixed`` on each, every ``grid`` combination with every ``sample`` point."""
        g = grid(self.grid, where=self._where("grid")) if self.grid else [{}]
        s = [{}]
        if self.sample is not None:
            sp = self.sample
            s = sample(sp["bounds"], sp["n"], method=sp.get("method", "lhs"), seed=sp.get("seed", 0), where=self._where("sample"))
        return [{**self.fixed, **a, **b} for a in g for b in s]

    def parameters(self) -> list[str]:
        """The names the study sets (fixed, grid, sample), in that order."""
        return [*self.fixed, *self.grid, *((self.sample or {}).get("bounds", {}))]

    # -- files ---------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The definition as plain data (the base configuration as TOML text; callables by name)."""

        def metric(spec):
            if callable(spec):
                return f"<python {getattr(spec, '__module__', '?')}.{getattr(spec, '__qualname__', repr(spec))}>"
            return dict(spec)

        d = {
            "study": {"name": self.name, "kind": self.kind, "errors": self.errors, "config_toml": self.config.to_toml_string()},
            "fixed": dict(self.fixed),
            "grid": {k: list(v) if not isinstance(v, Mapping) else dict(v) for k, v in self.grid.items()},
        }
        if self.chunk_size is not None:
            d["study"]["chunk_size"] = self.chunk_size
        for key in ("sample", "experiment", "scenario", "pareto"):
            v = getattr(self, key)
            if v is not None:
                d[key] = json.loads(json.dumps(v, default=_json_default))
        if self.kind != "design":
            d["metrics"] = {k: metric(v) for k, v in self.metrics.items()}
        return d

    @classmethod
    def from_dict(cls, d: Mapping, source: str = "", base_dir: str = "") -> Study:
        """A study from plain data (a parsed study file or :meth:`to_dict`); ``base_dir`` resolves a
        relative ``study.config`` path."""
        where = (lambda k: f"{source}: {k}") if source else (lambda k: k)
        if not isinstance(d, Mapping):
            raise StudyError(f"{where('(top level)')}: expected a table of sections, got {type(d).__name__}")
        sections = ("study", "fixed", "grid", "sample", "experiment", "scenario", "metrics", "pareto")
        unknown = [k for k in d if k not in sections]
        if unknown:
            raise StudyError(f"{where(str(unknown[0]))}: unknown section; expected one of {', '.join(sections)}")
        s = d.get("study", {})
        if not isinstance(s, Mapping):
            raise StudyError(f"{where('study')} = {s!r}: expected a table")
        keys = ("name", "kind", "config", "config_toml", "errors", "chunk_size")
        unknown = [k for k in s if k not in keys]
        if unknown:
            raise StudyError(f"{where('study.' + unknown[0])}: unknown key; study takes {', '.join(keys)}")
        config = None
        if "config_toml" in s:
            config = ActuatorConfig.from_toml_string(s["config_toml"])
        elif "config" in s:
            c = s["config"]
            if not isinstance(c, str):
                raise StudyError(f"{where('study.config')} = {c!r}: expected 'prototype' or the path of a configuration TOML")
            if c != "prototype":
                path = c if os.path.isabs(c) else os.path.join(base_dir, c)
                try:
                    config = ActuatorConfig.from_toml(path)
                except OSError as e:
                    raise OSError(f"{where('study.config')} = {c!r}: {path}: {e.strerror or e}") from None
        kind = s.get("kind", "experiment" if "experiment" in d else "scenario" if "scenario" in d else "design")
        sample_def = d.get("sample")
        if isinstance(sample_def, Mapping) and isinstance(sample_def.get("bounds"), Mapping):
            sample_def = {**sample_def, "bounds": _flatten(sample_def["bounds"], leaf=_is_range)}
        metrics = d.get("metrics")
        return cls(
            name=s.get("name", "sweep"),
            kind=kind,
            config=config,
            fixed=_flatten(d.get("fixed", {})) if isinstance(d.get("fixed", {}), Mapping) else d["fixed"],
            grid=_flatten(d.get("grid", {}), leaf=_is_range) if isinstance(d.get("grid", {}), Mapping) else d["grid"],
            sample=sample_def,
            experiment=d.get("experiment"),
            scenario=d.get("scenario"),
            metrics=metrics,
            pareto=d.get("pareto"),
            errors=s.get("errors", "raise"),
            chunk_size=s.get("chunk_size"),
            source=source,
        )

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> Study:
        """Read a study file: TOML (``.toml``) or YAML (``.yaml`` / ``.yml``, needs PyYAML); the format
        is in ``docs/sweeps.md``."""
        p = os.fspath(path)
        try:
            with open(p, "rb") as f:
                raw = f.read()
        except OSError as e:
            raise OSError(f"{p}: {e.strerror or e}") from None
        ext = os.path.splitext(p)[1].lower()
        if ext == ".toml":
            import tomllib

            try:
                data = tomllib.loads(raw.decode("utf-8"))
            except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
                raise StudyError(f"{p}: not valid TOML ({e})") from None
        elif ext in (".yaml", ".yml"):
            try:
                import yaml
            except ImportError:
                raise StudyError(f"{p}: reading YAML needs PyYAML (pip install pyyaml); or write the study as TOML") from None
            try:
                data = yaml.safe_load(raw.decode("utf-8"))
            except (yaml.YAMLError, UnicodeDecodeError) as e:
                raise StudyError(f"{p}: not valid YAML ({e})") from None
        elif ext == ".json":
            try:
                data = json.loads(raw.decode("utf-8"))
            except (json.JSONDecodeError, UnicodeDecodeError) as e:
                raise StudyError(f"{p}: not valid JSON ({e})") from None
            if isinstance(data, Mapping) and data.get("format") == FORMAT:
                data = data["study"]  # a saved sweep's metadata: run its study again
        else:
            raise StudyError(f"{p}: unknown study file type {ext!r}; expected .toml, .yaml, .yml or .json")
        return cls.from_dict(data or {}, source=p, base_dir=os.path.dirname(os.path.abspath(p)))


def _json_default(v):
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    if callable(v):
        return f"<python {getattr(v, '__qualname__', repr(v))}>"
    raise TypeError(f"cannot save a {type(v).__name__} in a study definition")


def _constraint(text, where: str) -> tuple[str, str, float]:
    m = re.fullmatch(r"\s*([A-Za-z_][A-Za-z0-9_.]*)\s*(<=|>=|<|>)\s*([-+0-9.eE]+|inf)\s*", text if isinstance(text, str) else "")
    if not m:
        raise StudyError(f"{where} = {text!r}: expected 'column <= value' (or >=, <, >)")
    try:
        value = float(m.group(3))
    except ValueError:
        raise StudyError(f"{where} = {text!r}: {m.group(3)!r} is not a number") from None
    return m.group(1), m.group(2), value
