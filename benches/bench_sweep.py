"""Sweep benchmark: a 1000-point design study (``examples/leaf_design.toml``: leaf thickness,
width, count, free length and roller travel -> the static design metrics) run three ways in one
process, in interleaved rounds:

1. locally on one thread (``workers=1``: the baseline);
2. locally on every core this process may use (a thread pool; the core releases the GIL while it
   solves, the Python around it does not);
3. on a Dask ``LocalCluster`` of one single-threaded worker process per core, warmed up first (a
   small sweep, so each worker has imported vssea and scipy before the timed rounds); its start-up
   time is reported apart.

Before anything is timed the three tables are checked to be equal bit for bit. Reported: the
median of each way, per-round ratios to the one-thread run of the same round (the machine is
shared, so only ratios within a round mean much), and the CPU seconds each way used (this
process's for the local ways, the workers' for the cluster): CPU / wall is the number of cores
the way actually got, which tells a study that cannot scale from a machine whose other work
left it no second core (the 1-minute load average is printed with each round). First, for a
design study, the share of a point's time spent inside the core's calls (which release the GIL)
is measured on one thread: it bounds what threads can give, and processes are not bound by it.

``--study FILE`` benchmarks another study (e.g. ``examples/fig10_gains.toml``: simulations, the
GIL released for the whole run).

Run: ``python benches/bench_sweep.py [--rounds 3] [--study FILE] [--points N] [--json OUT]`` (needs
``pip install '.[cluster]'``).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import statistics
import time

import pandas as pd

import vssea
import vssea.sweep as S

ROOT = pathlib.Path(__file__).resolve().parent.parent


def timed(f):
    t = time.perf_counter()
    out = f()
    return time.perf_counter() - t, out


def _worker_cpu(client) -> float:
    """The CPU seconds the cluster's worker processes have used so far, summed."""
    return sum(client.run(time.process_time).values())


class _TimedCalls:
    """Wraps a ``vssea._core.Vsam``: every method call's CPU time (this thread's, so preemption by
    the machine's other work does not count) is added to ``total[0]``."""

    def __init__(self, raw, total: list[float]):
        self._raw, self._total = raw, total

    def __getattr__(self, name):
        f = getattr(self._raw, name)
        if not callable(f):
            return f

        def timed_call(*a, **k):
            t = time.thread_time()
            try:
                return f(*a, **k)
            finally:
                self._total[0] += time.thread_time() - t

        return timed_call


def core_share(study, n: int = 60) -> float:
    """The fraction of a design point's time (one thread) spent inside the core's ``Vsam`` calls,
    which release the GIL; the rest (scipy's bounded search, numpy, the mass model) holds it, so
    two threads can give at most ``1 / (1 - f + f / 2)`` one thread's speed. Measured on the
    first ``n`` points of the study, the calls timed one by one in this thread's CPU time (the
    timing's own cost counts as Python, so ``f`` is a lower bound)."""
    from vssea import mechanics
    from vssea.design import design_metrics

    configs = [study.config.replace(p) for p in study.points()[:n]]
    design_metrics(configs[0])  # first-call tables out of the timing
    total = [0.0]
    init = mechanics.Vsam.__init__

    def timed_init(self, *a, **k):
        init(self, *a, **k)
        self._raw = _TimedCalls(self._raw, total)

    mechanics.Vsam.__init__ = timed_init
    try:
        t = time.thread_time()
        for c in configs:
            design_metrics(c)
        cpu = time.thread_time() - t
    finally:
        mechanics.Vsam.__init__ = init
    return total[0] / cpu


def main() -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--study", default=str(ROOT / "examples" / "leaf_design.toml"))
    ap.add_argument("--points", type=int, help="a sampled study with this many points instead of the file's n")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args()
    from distributed import Client, LocalCluster

    study = S.Study.from_file(args.study)
    if args.points:
        if not study.sample:
            raise SystemExit(f"--points: {args.study} has no [sample] section")
        study = S.Study.from_dict({**study.to_dict(), "sample": {**study.to_dict()["sample"], "n": args.points}})
    cores = S._cores()
    n = len(study.points())
    print(f"{study.name}: {n} points; {cores} cores; vssea {vssea.__version__}, Python {platform.python_version()}")
    shares = [core_share(study) for _ in range(3)] if study.kind == "design" else []
    if shares:
        f = max(shares)
        print(
            f"in the core's calls (GIL released): {min(shares):.2f}-{f:.2f} of a design point's time on one thread; "
            f"bound for 2 threads: {1 / (1 - f + f / 2):.2f}x"
        )
    t_start, cluster = timed(lambda: LocalCluster(n_workers=cores, threads_per_worker=1, processes=True, dashboard_address=None))
    client = Client(cluster)
    try:
        # Every worker imports vssea and scipy and runs a few points before the timed rounds.
        d = study.to_dict()
        if study.sample:
            d["sample"] = {**d["sample"], "method": "lhs", "n": 4 * cores}
        t_warm, _ = timed(lambda: S.run_study(S.Study.from_dict(d), client=client, chunk_size=1))
        print(f"LocalCluster start {t_start:.2f} s, warm-up {t_warm:.2f} s (imports on the workers)")
        ways = {
            "local, 1 thread": lambda: S.run_study(study, workers=1),
            f"local, {cores} threads": lambda: S.run_study(study, workers=cores),
            f"LocalCluster, {cores} processes": lambda: S.run_study(study, client=client),
        }
        cluster_way = f"LocalCluster, {cores} processes"
        times: dict[str, list[float]] = {k: [] for k in ways}
        cpu: dict[str, list[float]] = {k: [] for k in ways}
        loads: list[float] = []
        tables = {}
        for r in range(args.rounds):
            loads.append(os.getloadavg()[0])
            for name, f in ways.items():
                c0 = _worker_cpu(client) if name == cluster_way else time.process_time()
                t, res = timed(f)
                c1 = _worker_cpu(client) if name == cluster_way else time.process_time()
                times[name].append(t)
                cpu[name].append(c1 - c0)
                tables[name] = res.table
            base = times["local, 1 thread"][-1]
            print(
                f"round {r + 1} (load {loads[-1]:.1f}): "
                + ", ".join(f"{k} {v[-1]:.2f} s ({base / v[-1]:.2f}x, {cpu[k][-1] / v[-1]:.2f} cores)" for k, v in times.items())
            )
            if r == 0:
                first = next(iter(tables.values()))
                for t in tables.values():
                    pd.testing.assert_frame_equal(t, first, check_exact=True)  # the same table every way
                print("tables equal bit for bit across the three ways")
    finally:
        client.close()
        cluster.close()
    base = times["local, 1 thread"]
    summary = {
        "study": study.name,
        "points": n,
        "cores": cores,
        "cluster_start_s": t_start,
        "cluster_warmup_s": t_warm,
        "median_s": {k: statistics.median(v) for k, v in times.items()},
        "per_point_ms": {k: 1e3 * statistics.median(v) / n for k, v in times.items()},
        "speedup_vs_1_thread": {k: [b / x for b, x in zip(base, v, strict=True)] for k, v in times.items()},
        "cpu_s": cpu,
        "cores_used": {k: [c / w for c, w in zip(cpu[k], v, strict=True)] for k, v in times.items()},
        "cpu_ms_per_point": {k: 1e3 * statistics.median(v) / n for k, v in cpu.items()},
        "load_1min": loads,
        "rounds": times,
        "core_call_share": shares,
        "machine": {"platform": platform.platform(), "python": platform.python_version(), "load": os.getloadavg()},
    }
    print(
        "median: "
        + ", ".join(f"{k} {v:.2f} s ({summary['per_point_ms'][k]:.2f} ms/point)" for k, v in summary["median_s"].items())
    )
    for k, v in summary["speedup_vs_1_thread"].items():
        used = summary["cores_used"][k]
        print(
            f"  {k}: {min(v):.2f}-{max(v):.2f}x one thread (per round); {min(used):.2f}-{max(used):.2f} cores used, "
            f"{summary['cpu_ms_per_point'][k]:.2f} CPU ms/point"
        )
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(summary, indent=1) + "\n")
    return summary


if __name__ == "__main__":
    main()
