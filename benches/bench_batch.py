"""What one simulation costs from Python, and many at once: each figure is a ratio against the
previous way of doing the same work, measured in the same process, in interleaved rounds (the
median of each), so the machine's load cancels out of the ratios.

1. One-point lookups: ``TorqueMap.torque(x, q)`` with Python floats (the float path) against the
   array path it used to take (the same call with ``numpy.float64`` arguments: broadcasting,
   1-element arrays, the array binding).
2. A 10 s closed loop with a 10,000-sample reference: the array crossing against the reference
   written element by element into the spec's JSON text (what every run did before).
3. What a run keeps: every channel at every tick against metrics only.
4. Batches (``vssea.batch``, metrics only): per core, lanes of 1 and 4 against single runs one
   after another (``Simulator.run`` with the same metrics); 2 threads against 1; the time for
   10,000 10 s runs extrapolated from the measured batch (labelled so).

Run: ``.venv/bin/python benches/bench_batch.py [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import numpy as np

import vssea
from vssea import _core, profiles
from vssea.simulation import _encode

CPU: dict = {}
"""Median CPU seconds (every thread of the process) per call, from the last :func:`rounds`."""


def rounds(fns: dict, n: int, reps: int = 1) -> dict:
    """Median wall seconds per call of each function, over ``n`` interleaved rounds of ``reps``
    calls; the median CPU seconds of the process per call go to :data:`CPU` (on a machine shared
    with other work, CPU time is what a core spent on the call, wall time includes the waits)."""
    times = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    for _ in range(n):
        for k, f in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(reps):
                f()
            times[k].append((time.perf_counter() - t0) / reps)
            cpu[k].append((time.process_time() - c0) / reps)
    CPU.clear()
    CPU.update({k: statistics.median(v) for k, v in cpu.items()})
    return {k: statistics.median(v) for k, v in times.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer rounds and a smaller batch")
    args = ap.parse_args()
    q = args.quick
    sim = vssea.Simulator()
    m = sim.map
    x0, x1, _, qmax, _ = m._raw.grid
    x, d = 0.5 * (x0 + x1), 0.3 * qmax

    print("1. one-point lookup (us per call)")
    t = rounds(
        {
            "float path": lambda: m.torque(x, d),
            "array path (before)": lambda: m.torque(np.float64(x), np.float64(d)),
            "lookup, float path": lambda: m.lookup(x, d),
        },
        15 if q else 31,
        2000,
    )
    c = dict(CPU)
    for k, v in t.items():
        print(f"   {k:24s} {v * 1e6:8.2f} wall {c[k] * 1e6:8.2f} CPU")
    print(f"   ratio array / float path: {t['array path (before)'] / t['float path']:.1f}x wall, "
          f"{c['array path (before)'] / c['float path']:.1f}x CPU")  # fmt: skip

    print("2. 10 s closed loop with a 10,000-sample reference (ms per run)")
    n = 10_000
    ref = 0.5 * (1 - np.cos(2 * math.pi * 0.5 * np.arange(n) * 1e-3))
    kw = dict(mode="gear_position", duration=10.0, reference=ref, stiffness=300.0, load=profiles.step(5.0, 2.0))
    spec = sim.spec(**kw)
    raw_map = m._raw

    def before():
        # The spec with the samples as a JSON list, built element by element, then parsed.
        plain = _encode({**spec, "reference": {"kind": "samples", "values": ref.tolist()}}, "")
        _core.run_scenario(sim.config, raw_map, json.dumps(plain))

    metrics = ["rms(error)", "max_abs(tau_m)", {"channel": "error", "statistic": "settling_time", "band": 0.01}]
    t = rounds(
        {
            "JSON samples (before)": before,
            "array samples": lambda: sim.run(**kw),
            "array samples, metrics only": lambda: sim.run(**kw, channels=[], metrics=metrics),
            "constant reference": lambda: sim.run(**{**kw, "reference": 0.5}),
        },
        5 if q else 9,
    )
    c = dict(CPU)
    for k, v in t.items():
        print(f"   {k:30s} {v * 1e3:8.2f} wall {c[k] * 1e3:8.2f} CPU")
    before, arr, only = "JSON samples (before)", "array samples", "array samples, metrics only"
    print(f"   ratio before / array: {t[before] / t[arr]:.2f}x wall, {c[before] / c[arr]:.2f}x CPU")
    print(f"3. every channel / metrics only: {t[arr] / t[only]:.2f}x wall, {c[arr] / c[only]:.2f}x CPU")

    print("4. batches of 10 s closed-loop runs, metrics only")
    nb = 8 if q else 16
    scen = [
        dict(
            mode="gear_position",
            duration=10.0,
            reference=profiles.one_minus_cos(0.5, 0.5),
            stiffness=300.0,
            load=profiles.step(5.0, 2.0),
            gains=(kp, 0.0, 0.6),
            seed=i,
        )  # fmt: skip
        for i, kp in enumerate(np.linspace(20.0, 60.0, nb))
    ]

    def single():
        for s in scen:
            sim.run(**s, channels=[], metrics=metrics)

    def lanes(threads, k):
        return lambda: vssea.batch(scen, simulator=sim, metrics=metrics, threads=threads, lanes=k, progress=False)

    t = rounds(
        {
            "single runs, 1 thread": single,
            "batch 1 thread x 1 lane": lanes(1, 1),
            "batch 1 thread x 4 lanes": lanes(1, 4),
            "batch 2 threads x 4 lanes": lanes(2, 4),
            "batch 2 threads x 1 lane": lanes(2, 1),
        },
        3 if q else 5,
    )
    c = dict(CPU)
    for k, v in t.items():
        print(f"   {k:28s} {v:7.3f} s wall, {c[k]:7.3f} s CPU for {nb} runs: {nb / v:6.1f} sims/s, {nb / c[k]:6.1f} per CPU-s")
    s1, c1 = t["single runs, 1 thread"], c["single runs, 1 thread"]
    for lanes_ in (4, 1):
        k = f"batch 1 thread x {lanes_} lane" + ("s" if lanes_ > 1 else "")
        print(f"   per core, {lanes_} lane(s) / single runs: {s1 / t[k]:.2f}x wall, {c1 / c[k]:.2f}x CPU")
    best1 = min(t["batch 1 thread x 4 lanes"], t["batch 1 thread x 1 lane"])
    best2 = min(t["batch 2 threads x 4 lanes"], t["batch 2 threads x 1 lane"])
    print(f"   2 threads / 1 thread: {best1 / best2:.2f}x wall (needs 2 idle cores to show the scaling)")
    print(f"   10,000 10 s runs to metrics: {best2 / nb * 10_000:.1f} s wall (extrapolated from {nb} runs on 2 threads)")
    cpu = min(c["batch 2 threads x 4 lanes"], c["batch 2 threads x 1 lane"]) / nb
    print(f"   10,000 10 s runs to metrics on 2 idle cores: {cpu * 10_000 / 2:.1f} s (extrapolated from the CPU time per run)")


if __name__ == "__main__":
    main()
