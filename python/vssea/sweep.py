"""Sweeps and design studies: many points over configuration fields, gains and scenario
parameters, evaluated on all local cores or on a Dask cluster, returned as a tidy table.

``vssea.sweep(...)`` (this module is callable) runs one study::

    import vssea
    r = vssea.sweep(grid={"leaf.thickness": [1.2e-3, 1.5e-3, 1.8e-3], "leaf.count": [6, 8]})   # a design study
    r.table                                    # pandas DataFrame: one row per point, its full spec, the metrics
    r = vssea.sweep(experiment="fig10", mode="stiff", grid={"gains.kp": [3000.0, 5000.0, 8000.0]},
                    metrics={"peak": {"kind": "max_abs", "channel": "error"}})
    r = vssea.sweep(sample={"method": "lhs", "n": 1000, "seed": 1,
                            "bounds": {"leaf.thickness": (1e-3, 2e-3), "leaf.width": (6e-3, 12e-3)}},
                    client=dask_client)        # the same call on a Dask cluster
    r.save("out")                              # out/NAME.csv + out/NAME.json (+ .parquet with pyarrow)

**What a point can change.** A parameter name is one of

- a configuration field, dotted as :class:`~vssea.ActuatorConfig` takes it (``leaf.thickness``,
  ``rollers.min``; ``config.leaf.thickness`` means the same): the point runs on
  ``base.replace({...})``, so a bad name or value raises the core's :class:`~vssea.ConfigError`;
- a gain, ``gains.kp`` / ``gains.ki`` / ``gains.kd`` (motor 1, referred to the gear output, in
  the loop's units: Nm/rad, Nm/(rad s), Nm s/rad; the unchanged ones keep the paper's gains of
  the mode, Eqs. 12-14) or ``motor2_gains.kp|ki|kd`` (all three: the motor-2 defaults are not
  exposed to Python);
- a scenario parameter: for an experiment study (``experiment="fig10"``) any parameter of the
  paper's experiment (:meth:`vssea.experiments.Experiment.params`: ``stiffness``, ``load``,
  ``load_time``, ..., ``seed``, ``spring``), validated by the core's table; for a scenario study
  (``scenario={...}``: the keyword arguments of :meth:`vssea.Simulator.run`) any of its keys,
  dotted into nested ones (``load.after``, ``sensors.angle_noise``, ``plant.speed_limit``).

**Kinds.** ``design`` (neither ``experiment`` nor ``scenario`` given): configuration fields only,
the static quantities of :func:`vssea.design.design_metrics` (no simulation). ``experiment`` and
``scenario``: one simulation per point, reduced to metrics (:data:`METRIC_KINDS`, from
:mod:`vssea.analysis`, or a Python callable of the :class:`~vssea.Run`).

**Points.** ``grid`` (``{name: [values]}`` or ``{name: {"min", "max", "num", "scale"}}``: every
combination, the last name varying fastest), ``sample`` (Latin hypercube or Sobol' from
``scipy.stats.qmc``, seeded: :func:`sample`), both (every grid point with every sample point) and
``fixed`` (``{name: value}`` on every point).

**Execution.** Points are grouped by configuration and cut into chunks; one function,
:func:`_evaluate_chunk`, evaluates a chunk (each point's result depends on its spec alone, so
the table is the same, bit for bit, whatever the chunking, the thread count or the machine
running it). Locally the chunks run on a thread pool over all cores (the core releases the GIL);
with a ``distributed.Client`` each chunk is one Dask task. A torque map is built once per
distinct configuration in each process (threads share it) and kept for that process's later
chunks: maps do not pickle, and sending one (6.3 MB for 256 x 256) costs more than building it
on the worker (~0.1 s). Errors travel back as data and are raised in point order, so the error
reported is the same under any schedule.
"""

from __future__ import annotations

import concurrent.futures as cf
import datetime as _dt
import hashlib
import io
import json
import math
import os
import platform
import re
import subprocess
import sys
import textwrap
import threading
import time
import types
import uuid
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from . import _core
from ._core import ActuatorConfig, VsseaError
from ._core import __version__ as _version
from .study import (
    _FIELDS,
    _GAIN_KEYS,
    DEFAULT_METRICS,
    FORMAT,
    KINDS,
    METRIC_KINDS,
    Study,
    StudyError,
    _config_field,
    _constraint,
    _gain,
    _json_default,
    _metric,
    _metric_unit,
    grid,
    sample,
)

__all__ = [
    "DEFAULT_METRICS",
    "FORMAT",
    "FORMAT_VERSION",
    "KINDS",
    "METRIC_KINDS",
    "Study",
    "StudyError",
    "SweepResult",
    "grid",
    "pareto_front",
    "plot_pareto",
    "run_study",
    "sample",
    "sweep",
]

FORMAT_VERSION = 1


# -------------------------------------------------------------------------------------------------
# Evaluation: ONE function evaluates a chunk of points, in this process or on a Dask worker


_MAPS: OrderedDict[str, object] = OrderedDict()
_MAPS_LOCK = threading.Lock()
_MAP_BUILDS: dict[str, threading.Lock] = {}
#: Torque maps kept per process (6.3 MB each at 256 x 256).
MAP_CACHE_SIZE = 8


def _map_for(config: ActuatorConfig):
    """The default 256 x 256 torque map of ``config``, built once per process (threads wait for the
    one build) and kept for later points of the same configuration."""
    key = config.to_toml_string()
    with _MAPS_LOCK:
        m = _MAPS.get(key)
        if m is not None:
            _MAPS.move_to_end(key)
            return m
        build_lock = _MAP_BUILDS.setdefault(key, threading.Lock())
    with build_lock:
        with _MAPS_LOCK:
            m = _MAPS.get(key)
        if m is None:
            m = _core.TorqueMap.build(config, 256, 256, None)
            with _MAPS_LOCK:
                _MAPS[key] = m
                while len(_MAPS) > MAP_CACHE_SIZE:
                    _MAPS.popitem(last=False)
                _MAP_BUILDS.pop(key, None)
    return m


def _simulator(config: ActuatorConfig):
    """A simulator whose torque map comes from the per-process cache (only when a run needs it)."""
    from .simulation import Simulator

    class _Cached(Simulator):
        @property
        def map(self):
            from .mechanics import TorqueMap

            if self._map is None:
                self._map = _map_for(self.config)
            return TorqueMap(self._map)

    return _Cached(config)


def _split(point: Mapping) -> tuple[dict, dict, dict]:
    """A point's configuration changes, gains ``{group: {key: value}}`` and scenario parameters."""
    changes, gains, scen = {}, {}, {}
    for name, v in point.items():
        f = _config_field(name)
        if f is not None:
            changes[f] = v
            continue
        g = _gain(name)
        if g is not None:
            gains.setdefault(g[0], {})[g[1]] = v
            continue
        scen[name] = v
    return changes, gains, scen


def _set_path(d: dict, path: str, value) -> None:
    keys = path.split(".")
    for k in keys[:-1]:
        nxt = d.get(k)
        if not isinstance(nxt, dict):
            nxt = {} if nxt is None or not isinstance(nxt, Mapping) else dict(nxt)
            d[k] = nxt
        d = nxt
    d[keys[-1]] = value


def _apply_gains(kwargs: dict, gains: Mapping) -> None:
    from .analysis import PAPER_GAINS

    for group, g in gains.items():
        if group == "gains":
            base = kwargs.get("gains")
            if base is None:
                mode = kwargs.get("mode")
                base = dict(zip(_GAIN_KEYS, PAPER_GAINS.get(mode, PAPER_GAINS["gear_position"]), strict=True))
            elif not isinstance(base, Mapping):
                base = dict(zip(_GAIN_KEYS, base, strict=True))
            kwargs["gains"] = {**base, **g}
        else:
            kwargs["motor2_gains"] = {**(kwargs.get("motor2_gains") or {}), **g}


def _simulate(sim, runs: list[dict]) -> list:
    """Run a chunk's simulations on one simulator (one configuration, one map) in one call of the
    core's batch runner (:func:`vssea.batch`, every channel kept: the metrics are computed from a
    :class:`~vssea.results.Run`). One thread per call: the local pool and Dask spread the chunks
    over the cores. Each result equals ``sim.run(**kw)`` bit for bit. A scenario the core rejects
    is that point's error (the batch names it; it is run again without it); an error the batch
    does not pin on one scenario makes the chunk run one scenario at a time, so that each point
    still gets its own."""
    from .simulation import batch

    out: list = [None] * len(runs)
    pending = list(range(len(runs)))
    while pending:
        try:
            done = batch([runs[i] for i in pending], simulator=sim, channels=None, threads=1, progress=False).runs
        except VsseaError as e:
            m = re.match(r"scenario (\d+) of the batch: (.*)", str(e), re.S)
            if m is None:
                for i in pending:
                    try:
                        out[i] = sim.run(**runs[i])
                    except VsseaError as one:
                        out[i] = one
                break
            out[pending.pop(int(m.group(1)))] = type(e)(m.group(2))
            continue
        for i, r in zip(pending, done, strict=True):
            out[i] = r
        break
    return out


def _error(e: BaseException) -> dict:
    """An error as data: the core's exception classes do not pickle, and a worker's error must reach the client."""
    return {"class": type(e).__name__, "message": str(e)}


def _reraise(err: Mapping, prefix: str):
    import vssea

    cls = getattr(vssea, err["class"], None)
    if isinstance(cls, type) and issubclass(cls, VsseaError):
        raise cls(f"{prefix}{err['message']}")
    raise StudyError(f"{prefix}{err['class']}: {err['message']}")


def _evaluate_chunk(task: Mapping) -> list[dict]:
    """Evaluate the points of one chunk; THE one evaluation function, run by the local thread pool
    and by Dask workers alike. ``task``: plain data (``study``: the kind, experiment, scenario and
    metrics; ``config_toml``: the base configuration; ``points``: ``[(index, {name: value})]``).
    Returns one row per point: ``point``, the spec columns, the metrics, ``faults``, ``error``."""
    from . import experiments as E
    from .design import design_metrics
    from .results import Run

    st = task["study"]
    kind, metrics = st["kind"], st["metrics"]
    base = ActuatorConfig.from_toml_string(task["config_toml"])
    rows: list[dict] = []
    # Points of one configuration share one simulator (and its map).
    by_config: dict[str, list] = {}
    for index, point in task["points"]:
        changes, gains, scen = _split(point)
        row = {"point": index, "config_changes": json.dumps(changes, sort_keys=True, default=_json_default)}
        try:
            cfg = base.replace(changes) if changes else base
        except VsseaError as e:
            rows.append({**row, "error": _error(e)})
            continue
        if kind == "design":
            try:
                rows.append({**row, **design_metrics(cfg), "error": None})
            except VsseaError as e:
                rows.append({**row, "error": _error(e)})
            continue
        by_config.setdefault(cfg.to_toml_string(), []).append((row, cfg, gains, scen))
    if kind == "experiment" and by_config:
        e = st["experiment"]
        exp, mode, variant = E.resolve(e["name"], e["mode"], e["variant"])
    for items in by_config.values():
        sim = _simulator(items[0][1])
        prepared, runs = [], []
        for row, _cfg, gains, scen in items:
            try:
                if kind == "experiment":
                    params = exp.params(mode, variant, **scen)
                    kw = E.run_kwargs(sim, exp, params, mode, variant)
                    label = {"experiment": exp.name, "mode": mode, "variant": variant}
                else:
                    kw = json.loads(json.dumps(st["scenario"]))
                    for path, v in scen.items():
                        _set_path(kw, path, v)
                    params = kw
                    label = {}
                _apply_gains(kw, gains)
            except VsseaError as e:
                rows.append({**row, "error": _error(e)})
                continue
            prepared.append((row, params, label))
            runs.append(kw)
        for (row, params, label), result in zip(prepared, _simulate(sim, runs), strict=True):
            if isinstance(result, BaseException):
                rows.append({**row, "params": json.dumps(params, sort_keys=True, default=_json_default), "error": _error(result)})
                continue
            run = Run.from_sim(result, sim.config, params=params, **label)
            out = {
                **row,
                "params": json.dumps(params, sort_keys=True, default=_json_default),
                "spec": json.dumps(result.spec, sort_keys=True),
                "seed": run.seed,
                "faults": " ".join(result.faults),
            }
            try:
                for name, spec in metrics.items():
                    out[name] = _metric(name, spec, run)
                out["error"] = None
            except (VsseaError, ArithmeticError, ValueError, KeyError, TypeError) as e:
                out["error"] = _error(e)
            rows.append(out)
    return rows


# -------------------------------------------------------------------------------------------------
# Running a study


def _chunks(points: list[dict], size: int) -> list[list[tuple[int, dict]]]:
    """Points grouped by their configuration changes (first appearance order), cut into chunks."""
    groups: dict[str, list] = {}
    for i, p in enumerate(points):
        changes, _, _ = _split(p)
        groups.setdefault(json.dumps(changes, sort_keys=True, default=_json_default), []).append((i, p))
    ordered = [item for g in groups.values() for item in g]
    return [ordered[i : i + size] for i in range(0, len(ordered), size)]


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _commit() -> dict:
    """The git commit of the source tree vssea runs from, if it runs from a checkout (this file
    tracked by git: an installed copy inside some repository's venv is not that repository)."""
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        tracked = subprocess.run(
            ["git", "-C", here, "ls-files", "--error-unmatch", os.path.basename(__file__)], capture_output=True, timeout=5
        )
        head = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if tracked.returncode != 0 or head.returncode != 0:
            return {"commit": None}
        dirty = subprocess.run(
            ["git", "-C", here, "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True, timeout=5
        )
        return {"commit": head.stdout.strip(), "dirty": bool(dirty.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None}


def _core_digest() -> str:
    """SHA-256 of the compiled core this process loaded (the same wheel gives the same digest)."""
    with open(_core.__file__, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def _worker_info() -> dict:
    import vssea

    return {
        "vssea": vssea.__version__,
        "core_sha256": _core_digest(),
        "python": platform.python_version(),
        "machine": platform.machine(),
    }


def _check_workers(client) -> dict:
    """Every worker's vssea version and core digest; a worker without vssea, or with another
    version, stops the study before any point runs."""
    try:
        info = client.run(_worker_info)
    except ModuleNotFoundError as e:
        raise StudyError(f"a Dask worker cannot import vssea ({e}): install the same vssea wheel on every worker") from None
    if not info:
        raise StudyError("the Dask cluster has no workers")
    bad = {w: i["vssea"] for w, i in info.items() if i["vssea"] != _version}
    if bad:
        w, v = next(iter(bad.items()))
        raise StudyError(f"Dask worker {w} runs vssea {v}, this process {_version}: install the same vssea wheel on every worker")
    return info


def _progress(iterable, total: int, enabled: bool, desc: str):
    if not enabled:
        return iterable
    from tqdm.auto import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="chunk")


def run_study(
    study: Study,
    *,
    client=None,
    workers: int | None = None,
    chunk_size: int | None = None,
    progress: bool = False,
) -> SweepResult:
    """Evaluate every point of ``study``: on ``workers`` local threads (default: every core this
    process may use; ``1`` runs in this thread) or, with a Dask ``distributed.Client``, as one task
    per chunk on its cluster. ``chunk_size`` points per chunk (default: about four chunks per
    worker thread, at most 64 points)."""
    points = study.points()
    if study.errors == "raise":
        _validate_points(study, points)
    t0 = time.perf_counter()
    if client is not None:
        worker_info = _check_workers(client)
        threads = sum(client.nthreads().values())
        execution = {"engine": "dask", "scheduler": client.scheduler.address, "workers": len(worker_info), "threads": threads}
    else:
        threads = workers if workers is not None else _cores()
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise StudyError(f"workers = {workers!r}: expected a whole number of threads >= 1")
        worker_info = {}
        execution = {"engine": "local", "threads": threads}
    size = chunk_size or study.chunk_size or max(1, min(64, math.ceil(len(points) / (4 * threads))))
    if isinstance(size, bool) or not isinstance(size, int) or size < 1:
        raise StudyError(f"chunk_size = {chunk_size!r}: expected a whole number >= 1")
    chunks = _chunks(points, size)
    st = {"kind": study.kind, "experiment": study.experiment, "scenario": study.scenario, "metrics": study.metrics}
    toml = study.config.to_toml_string()
    tasks = [{"study": st, "config_toml": toml, "points": c} for c in chunks]
    rows: list[dict] = []
    if client is not None:
        token = uuid.uuid4().hex[:12]  # keys unique per call: Dask would reuse a live result of the same key
        futures = client.map(_evaluate_chunk, tasks, key=[f"vssea-sweep-{study.name}-{token}-{i}" for i in range(len(tasks))])
        if progress:
            from distributed import as_completed

            for _ in _progress(as_completed(futures), len(futures), True, study.name):
                pass
        for part in client.gather(futures):
            rows += part
    elif threads == 1 or len(tasks) == 1:
        for t in _progress(tasks, len(tasks), progress, study.name):
            rows += _evaluate_chunk(t)
    else:
        with cf.ThreadPoolExecutor(max_workers=threads, thread_name_prefix="vssea-sweep") as pool:
            futures = [pool.submit(_evaluate_chunk, t) for t in tasks]
            for f in _progress(cf.as_completed(futures), len(futures), progress, study.name):
                rows += f.result()
    elapsed = time.perf_counter() - t0
    rows.sort(key=lambda r: r["point"])
    if study.errors == "raise":
        for r in rows:
            if r.get("error"):
                _reraise(r["error"], f"{study._where(study.name)}, point {r['point']} ({_describe(points[r['point']])}): ")
    # The reference: the base configuration unchanged (by default the paper's prototype), on the
    # study's scenario with its fixed scenario parameters, the swept ones at their defaults.
    ref_point = {k: v for k, v in study.fixed.items() if _config_field(k) is None}
    ref = _evaluate_chunk({"study": st, "config_toml": toml, "points": [(-1, ref_point)]})[0]
    execution.update(chunk_size=size, chunks=len(chunks), elapsed_s=elapsed)
    return SweepResult._build(study, points, rows, ref, execution, worker_info)


def _validate_points(study: Study, points: list[dict]) -> None:
    """Every point's configuration (the core's checks, cross-field rules included) and, for an
    experiment, its parameters (the core's table), before anything runs: a bad point fails at once."""
    exp = None
    if study.kind == "experiment":
        from . import experiments as E

        e = study.experiment
        exp, mode, variant = E.resolve(e["name"], e["mode"], e["variant"])
    seen: set[str] = set()
    for i, p in enumerate(points):
        changes, _, scen = _split(p)
        key = json.dumps(changes, sort_keys=True, default=_json_default)
        try:
            if key not in seen:
                if changes:
                    study.config.replace(changes)
                seen.add(key)
            if exp is not None:
                exp.params(mode, variant, **scen)
        except VsseaError as err:
            raise type(err)(f"{study._where(study.name)}, point {i} ({_describe(p)}): {err}") from None


def _pandas():
    try:
        import pandas
    except ImportError:
        raise StudyError("vssea.sweep's tables need pandas: pip install 'vssea[sweep]'") from None
    return pandas


def _describe(point: Mapping) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in point.items()) or "no changes"


def sweep(
    study: Study | str | os.PathLike | None = None,
    *,
    grid: Mapping | None = None,
    sample: Mapping | None = None,
    fixed: Mapping | None = None,
    experiment: str | None = None,
    mode: str | None = None,
    variant: str | None = None,
    scenario: Mapping | None = None,
    metrics: Mapping | None = None,
    config: ActuatorConfig | None = None,
    pareto: Mapping | None = None,
    errors: str = "raise",
    name: str = "sweep",
    client=None,
    workers: int | None = None,
    chunk_size: int | None = None,
    progress: bool = False,
) -> SweepResult:
    """Run a sweep or design study and return its :class:`SweepResult` (the module's docstring
    describes the parameters; ``docs/sweeps.md`` the study file).

    ``study``: a :class:`Study` or the path of a study file; otherwise the study is built from the
    keywords: ``grid`` / ``sample`` / ``fixed`` (the points), ``experiment`` (+ ``mode``,
    ``variant``) or ``scenario`` (the :meth:`~vssea.Simulator.run` arguments) or neither (a design
    study), ``metrics`` (``{name: {"kind": ..., ...}}`` or ``{name: callable(run)}``; default
    :data:`DEFAULT_METRICS`), ``config`` (the base, default the paper prototype), ``pareto``
    (``{"objectives": {column: "min"|"max"}, "constraints": [...]}``), ``errors`` (``"raise"`` or
    ``"record"``). ``client``: a Dask ``distributed.Client`` to run on its cluster; ``workers``:
    local threads (default all cores); ``progress``: a progress bar (tqdm).
    """
    if study is None:
        kind = "experiment" if experiment else "scenario" if scenario is not None else "design"
        study = Study(
            name=name,
            kind=kind,
            config=config,
            fixed=dict(fixed or {}),
            grid=dict(grid or {}),
            sample=dict(sample) if sample is not None else None,
            experiment={"name": experiment, "mode": mode, "variant": variant} if experiment else None,
            scenario=dict(scenario) if scenario is not None else None,
            metrics=dict(metrics) if metrics is not None else None,
            pareto=dict(pareto) if pareto is not None else None,
            errors=errors,
        )
    elif not isinstance(study, Study):
        study = Study.from_file(study)
    return run_study(study, client=client, workers=workers, chunk_size=chunk_size, progress=progress)


# -------------------------------------------------------------------------------------------------
# Results


def pareto_front(values, senses: Sequence[str]) -> np.ndarray:
    """The non-dominated rows of ``values`` (shape ``(n, k)``): a boolean mask. ``senses[j]`` is
    ``"min"`` or ``"max"`` for column ``j``. A row is dominated when another is at least as good
    in every column and better in one; rows with a NaN are on no front (an infeasible or failed
    point), equal rows are both kept."""
    v = np.asarray(values, dtype=float)
    if v.ndim != 2 or v.shape[1] != len(senses):
        raise StudyError(f"pareto_front: values of shape {v.shape} for {len(senses)} objectives")
    for s in senses:
        if s not in ("min", "max"):
            raise StudyError(f"pareto_front: sense {s!r}, expected min or max")
    sign = np.array([1.0 if s == "min" else -1.0 for s in senses])
    cost = v * sign  # everything minimised
    ok = ~np.isnan(cost).any(axis=1)
    front = np.zeros(len(v), dtype=bool)
    idx = np.flatnonzero(ok)
    c = cost[idx]
    keep = np.ones(len(idx), dtype=bool)
    # Blocks of rows against all rows: O(n^2 k) comparisons in bounded memory.
    block = max(1, 2_000_000 // max(1, len(idx) * max(1, v.shape[1])))
    for s in range(0, len(idx), block):
        a = c[s : s + block, None, :]
        le = (c[None, :, :] <= a).all(axis=2)
        lt = (c[None, :, :] < a).any(axis=2)
        keep[s : s + block] = ~(le & lt).any(axis=1)
    front[idx[keep]] = True
    return front


@dataclass(eq=False)
class SweepResult:
    """A study's results: :attr:`table` (one row per point), the :attr:`study`, the :attr:`reference`
    row (the base configuration, unchanged) and the :attr:`metadata` saved with them."""

    table: object
    """``pandas.DataFrame``: ``point``, one column per parameter, the spec (``config_changes``, and for
    simulations ``experiment`` / ``mode`` / ``variant``, ``params``, ``spec``, ``seed``, ``faults``),
    the metrics, ``ok`` and ``error``."""
    study: Study
    reference: dict
    metadata: dict

    @classmethod
    def _build(cls, study: Study, points: list[dict], rows: list[dict], ref: dict, execution: dict, workers: dict) -> SweepResult:
        pd = _pandas()

        from .design import DESIGN_METRICS

        params = study.parameters()
        metric_names = list(DESIGN_METRICS) if study.kind == "design" else list(study.metrics)
        spec_cols = ["config_changes"]
        if study.kind == "experiment":
            spec_cols += ["experiment", "mode", "variant"]
        if study.kind != "design":
            spec_cols += ["params", "spec", "seed", "faults"]
        spec_cols = [c for c in spec_cols if c not in params]  # a swept seed is its own column
        records = []
        for r in rows:
            rec = {"point": r["point"], **{p: points[r["point"]].get(p) for p in params}}
            if study.kind == "experiment":
                e = study.experiment
                r = {**r, "experiment": e["name"], "mode": e["mode"] or "", "variant": e["variant"] or ""}
            for c in spec_cols:
                rec[c] = r.get(c, "" if c != "seed" else None)
            for m in metric_names:
                rec[m] = r.get(m, math.nan)
            err = r.get("error")
            rec["ok"] = err is None
            rec["error"] = "" if err is None else f"{err['class']}: {err['message']}"
            records.append(rec)
        table = pd.DataFrame.from_records(records, columns=["point", *params, *spec_cols, *metric_names, "ok", "error"])
        units = {"point": "", "ok": "", "error": ""}
        for p in params:
            f = _config_field(p)
            units[p] = _FIELDS[f][0] if f else _param_unit(study, p)
        units.update(dict.fromkeys(spec_cols, ""))
        for m in metric_names:
            units[m] = DESIGN_METRICS[m][0] if study.kind == "design" else _metric_unit(study.metrics[m])
        reference = {k: v for k, v in ref.items() if k not in ("point",)}
        if reference.get("error"):
            reference["error"] = f"{reference['error']['class']}: {reference['error']['message']}"
        meta = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "name": study.name,
            "vssea_version": _version,
            **_commit(),
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "python": platform.python_version(),
            "platform": platform.platform(),
            "core_sha256": _core_digest(),
            "study": study.to_dict(),
            "points": len(points),
            "failed": int((~table["ok"]).sum()),
            "columns": [{"name": c, "unit": units.get(c, ""), "dtype": str(table[c].dtype)} for c in table.columns],
            "reference": json.loads(json.dumps(reference, default=_json_default)),
            "execution": execution,
            "dask_workers": workers,
        }
        result = cls(table, study, reference, meta)
        if study.pareto:
            mask = result.pareto()
            meta["pareto"] = {**json.loads(json.dumps(study.pareto)), "front": [int(i) for i in table["point"][mask]]}
        return result

    @property
    def units(self) -> dict[str, str]:
        """Column -> unit."""
        return {c["name"]: c["unit"] for c in self.metadata["columns"]}

    def feasible(self, constraints: Sequence[str] | None = None) -> np.ndarray:
        """Rows that ran (``ok``) and meet every constraint (``"column >= value"``; default: the study's)."""
        if constraints is None:
            constraints = (self.study.pareto or {}).get("constraints", [])
        mask = self.table["ok"].to_numpy(dtype=bool).copy()
        ops = {"<=": np.less_equal, ">=": np.greater_equal, "<": np.less, ">": np.greater}
        for i, c in enumerate(constraints):
            col, op, value = _constraint(c, f"constraints[{i}]")
            if col not in self.table.columns:
                raise StudyError(f"constraints[{i}] = {c!r}: no column {col}")
            mask &= ops[op](self.table[col].to_numpy(dtype=float), value)
        return mask

    def pareto(self, objectives: Mapping[str, str] | None = None, constraints: Sequence[str] | None = None) -> np.ndarray:
        """Mask of the rows on the Pareto front of ``objectives`` (``{column: "min"|"max"}``; default:
        the study's) among the :meth:`feasible` ones."""
        if objectives is None:
            objectives = (self.study.pareto or {}).get("objectives")
        if not objectives:
            raise StudyError("pareto: no objectives (give them, or a [pareto] objectives table in the study)")
        for c in objectives:
            if c not in self.table.columns:
                raise StudyError(f"pareto.objectives.{c}: no such column; the table has {', '.join(self.table.columns)}")
        v = self.table[list(objectives)].to_numpy(dtype=float).copy()
        v[~self.feasible(constraints)] = np.nan
        return pareto_front(v, list(objectives.values()))

    def point(self, i: int) -> dict:
        """The parameters of point ``i`` (as the study set them)."""
        return self.study.points()[i]

    def rerun(self, i: int):
        """Evaluate point ``i`` again, by hand: a design study gives its metrics (a dict), a
        simulation study its :class:`~vssea.Run`."""
        from . import experiments as E
        from .design import design_metrics
        from .results import Run
        from .simulation import Simulator

        changes, gains, scen = _split(self.point(i))
        cfg = self.study.config.replace(changes) if changes else self.study.config
        if self.study.kind == "design":
            return design_metrics(cfg)
        sim = Simulator(cfg)
        if self.study.kind == "experiment":
            e = self.study.experiment
            exp, mode, variant = E.resolve(e["name"], e["mode"], e["variant"])
            params = exp.params(mode, variant, **scen)
            kw = E.run_kwargs(sim, exp, params, mode, variant)
            _apply_gains(kw, gains)
            return Run.from_sim(sim.run(**kw), cfg, experiment=exp.name, mode=mode, variant=variant, params=params)
        kw = json.loads(json.dumps(self.study.scenario))
        for path, v in scen.items():
            _set_path(kw, path, v)
        params = json.loads(json.dumps(kw))
        _apply_gains(kw, gains)
        return Run.from_sim(sim.run(**kw), cfg, params=params)

    # -- files ---------------------------------------------------------------------------------
    def save(self, out: str | os.PathLike, *, parquet: bool | None = None) -> list[str]:
        """Write ``out/NAME.csv`` (floats as shortest round-trip text), ``out/NAME.json`` (the
        metadata: version, commit, date, the study definition, units, the reference, the execution,
        the CSV's SHA-256 and size) and, with pyarrow installed (or ``parquet=True``),
        ``out/NAME.parquet``. Returns the paths."""
        out = os.fspath(out)
        os.makedirs(out, exist_ok=True)
        base = os.path.join(out, self.study.name)
        buf = io.StringIO()
        self.table.to_csv(buf, index=False, lineterminator="\n", float_format=None)
        payload = buf.getvalue().encode("utf-8")
        paths = [base + ".csv"]
        with open(paths[0], "wb") as f:
            f.write(payload)
        meta = dict(self.metadata)
        meta.update(
            data_file=os.path.basename(paths[0]),
            rows=len(self.table),
            bytes=len(payload),
            sha256=hashlib.sha256(payload).hexdigest(),
        )
        if parquet is None:
            try:
                import pyarrow  # noqa: F401

                parquet = True
            except ImportError:
                parquet = False
        if parquet:
            self.table.to_parquet(base + ".parquet", index=False)
            meta["parquet_file"] = os.path.basename(base + ".parquet")
            paths.append(base + ".parquet")
        with open(base + ".json", "w") as f:
            json.dump(meta, f, indent=1, allow_nan=False, default=_json_default)
            f.write("\n")
        paths.append(base + ".json")
        return paths

    @classmethod
    def load(cls, path: str | os.PathLike) -> SweepResult:
        """Read a saved sweep (``NAME.json`` or ``NAME.csv``); the CSV must match the metadata's
        SHA-256, size and rows (:class:`StudyError` naming what is wrong otherwise)."""
        pd = _pandas()

        p = os.fspath(path)
        base = p[: -len(".json")] if p.endswith(".json") else p[: -len(".csv")] if p.endswith(".csv") else p
        try:
            with open(base + ".json") as f:
                meta = json.load(f)
        except FileNotFoundError:
            raise StudyError(f"{base}.json: no such sweep metadata") from None
        except json.JSONDecodeError as e:
            raise StudyError(f"{base}.json: damaged metadata, not valid JSON ({e})") from None
        if meta.get("format") != FORMAT:
            raise StudyError(f"{base}.json: not a {FORMAT} file")
        if meta.get("format_version") != FORMAT_VERSION:
            raise StudyError(f"{base}.json: format version {meta.get('format_version')!r}, this vssea reads {FORMAT_VERSION}")
        data = os.path.join(os.path.dirname(base + ".json"), meta["data_file"])
        try:
            with open(data, "rb") as f:
                payload = f.read()
        except FileNotFoundError:
            raise StudyError(f"{data}: data file missing (named by {base}.json)") from None
        if len(payload) != meta["bytes"] or hashlib.sha256(payload).hexdigest() != meta["sha256"]:
            raise StudyError(f"{data}: size or SHA-256 does not match {base}.json: the file is truncated, damaged or was changed")
        # pandas < 3 needs the round-trip parser asked for; pandas 3 parses exactly by default (and
        # deprecates the option).
        exact = {"float_precision": "round_trip"} if int(pd.__version__.split(".")[0]) < 3 else {}
        kinds = {c["name"]: c.get("dtype", "float64") for c in meta["columns"]}
        text = [c for c, k in kinds.items() if k in ("str", "object", "string")]
        table = pd.read_csv(
            io.BytesIO(payload),
            dtype={c: str for c in text},
            keep_default_na=False,
            na_values={c: ["", "NaN", "nan"] for c in kinds if c not in text},
            **exact,
        )
        if len(table) != meta["rows"] or list(table.columns) != list(kinds):
            raise StudyError(f"{data}: rows or columns do not match {base}.json")
        study = Study.from_dict(meta["study"], source=base + ".json") if "<python" not in json.dumps(meta["study"]) else None
        return cls(table, study, meta.get("reference", {}), meta)

    def plot_pareto(
        self,
        path: str | os.PathLike | None = None,
        axes: Sequence[Sequence[str]] | None = None,
        *,
        fmt: str | None = None,
        dpi: float | None = None,
    ):
        """The Pareto front (:func:`plot_pareto`) of the study's objectives; saved to ``path`` if given."""
        return plot_pareto(self, path, axes, fmt=fmt, dpi=dpi)


def _param_unit(study: Study, name: str) -> str:
    """The unit of a gain or scenario parameter ('' where the study cannot know it)."""
    if name.startswith("gains."):
        # Motor 1's gains, referred to the gear output (Eqs. 12-14); motor 2's are not listed.
        return {"kp": "Nm/rad", "ki": "Nm/(rad s)", "kd": "Nm s/rad"}[name.split(".")[1]]
    if study.kind == "experiment":
        from . import experiments as E

        return E.get(study.experiment["name"]).units.get(name, "")
    return {"duration": "s", "dt": "s"}.get(name, "")


def plot_pareto(
    result: SweepResult,
    path: str | os.PathLike | None = None,
    axes: Sequence[Sequence[str]] | None = None,
    *,
    fmt: str | None = None,
    dpi: float | None = None,
):
    """One panel per ``[x, y]`` pair of columns (default: the study's ``pareto.plot``, else the first
    objective against each other one): every feasible point, the Pareto front of the study's
    objectives highlighted, infeasible points faint, and the reference (the base configuration: the
    paper's prototype by default) marked with a star; the rules of :mod:`vssea._figstyle` (one
    legend below the axes, panels lettered a, b, c). Returns the matplotlib figure.

    With ``path`` it is saved there (and closed) as ``fmt`` (png, svg or pdf; default: ``path``'s
    extension, else png) at ``dpi`` (default 150); an extension of ``path`` that is a figure format
    is replaced by ``fmt``'s."""
    from ._figstyle import FORMATS, grid, legend
    from ._figstyle import save as save_figure

    study = result.study
    obj = (study.pareto or {}).get("objectives") if study else None
    if not obj:
        raise StudyError("plot_pareto: the study has no pareto objectives")
    names = list(obj)
    if axes is None:
        axes = (study.pareto or {}).get("plot") or [[names[0], n] for n in names[1:]] or [[names[0], names[0]]]
    t = result.table
    front = result.pareto()
    feas = result.feasible()
    units = result.units
    fig, axs = grid(1, len(axes), "", figsize=(5.2 * len(axes), 4.9))
    colour = names[2] if len(names) > 2 else None
    ref_label = "paper prototype" if study.config == ActuatorConfig.paper_prototype() else "base configuration"
    for k, (ax, (x, y)) in enumerate(zip(axs[0], axes, strict=True)):
        ax.scatter(t[x][~feas], t[y][~feas], s=6, c="0.85", label="infeasible", zorder=1)
        ax.scatter(t[x][feas & ~front], t[y][feas & ~front], s=8, c="0.55", label="feasible", zorder=2)
        sc = ax.scatter(
            t[x][front],
            t[y][front],
            s=22,
            c=t[colour][front] if colour else "tab:blue",
            cmap="viridis" if colour else None,
            edgecolors="k",
            linewidths=0.3,
            label=f"Pareto front ({int(front.sum())})",
            zorder=3,
        )
        ref = result.reference
        if x in ref and y in ref and isinstance(ref[x], int | float) and isinstance(ref[y], int | float):
            ax.scatter([ref[x]], [ref[y]], marker="*", s=260, c="tab:red", edgecolors="k", zorder=4, label=ref_label)
        ax.set_xlabel(f"{x} [{units.get(x, '')}] ({obj.get(x, 'not an objective')})")
        ax.set_ylabel(f"{y} [{units.get(y, '')}] ({obj.get(y, 'not an objective')})")
        ax.set_title(f"{'abcdefghijklmnopqrstuvwxyz'[min(k, 25)]}) {y} against {x}", fontsize=9)
        if colour and front.any():
            fig.colorbar(sc, ax=ax, label=f"{colour} [{units.get(colour, '')}]")
    cons = (study.pareto or {}).get("constraints", [])
    title = f"{study.name}: {len(t)} points, objectives {', '.join(f'{k} {v}' for k, v in obj.items())}"
    title += f"; constraints {', '.join(cons)}" if cons else ""
    if len(names) > 2:
        title += f" (a front in {len(names)} objectives, seen in 2-D projections)"
    fig.suptitle("\n".join(textwrap.wrap(title, 150)), fontsize=9)
    legend(fig)
    if path is not None:
        base, ext = os.path.splitext(os.fspath(path))
        if ext[1:].lower() not in FORMATS:
            base, ext = os.fspath(path), ""
        save_figure(fig, base, fmt or ext[1:].lower() or "png", dpi)
    return fig


# The module is callable: ``vssea.sweep(...)`` runs :func:`sweep`, while ``vssea.sweep.grid``,
# ``from vssea.sweep import Study`` and ``import vssea.sweep`` keep working (a function of the same
# name would hide the module).
class _CallableModule(types.ModuleType):
    def __call__(self, *args, **kwargs) -> SweepResult:
        return sweep(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
