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
left it no second core (the 1-minute load average is printed with each round). ``--study FILE`` benchmarks another study
(e.g. ``examples/fig10_gains.toml``: simulations, the GIL released for the whole run).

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
