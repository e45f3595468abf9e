"""Simulator benchmark from Python: 10 s of closed-loop operation (1 ms control, 10 RK4 substeps,
the default 256 x 256 torque map), in one process, in interleaved rounds (median, per-round ratios).

What runs in each round, on the same scenario (Eq. 13 link PID tracking a 1 - cos trajectory
while the stiffness loop modulates the stiffness, a sinusoidal load, sensor noise on):

1. ``vssea.Simulator.run`` with the map spring: the figure the README sets a target for
   (<= 10 ms per 10 s simulated, >= 1000x real time).
2. ``vssea._core.run_scenario`` on the same spec JSON: the call without the Python layer
   (spec building, encoding, result wrapping); the difference is the Python overhead.
3. Baselines in the same process: the same scenario with the small deflection model (Eq. 8 in
   closed form instead of map lookups) and with a linear spring (the loop, integrator and
   recording without any spring model cost), and numpy filling an array of the recording's size
   (the memory floor of returning every channel).

Run: ``python benches/bench_simulator.py [rounds]`` (needs numpy; ``pip install '.[test]'``).
"""

from __future__ import annotations

import json
import statistics
import sys
import time

import numpy as np

import vssea
from vssea import _core, profiles

SIMULATED = 10.0  # s


def timed(f) -> float:
    t = time.perf_counter()
    f()
    return time.perf_counter() - t


def scenario(spring) -> dict:
    return dict(
        mode="link_position",
        duration=SIMULATED,
        reference=profiles.one_minus_cos(0.5, 0.5, start=0.5),
        stiffness=profiles.sine(200.0, 0.5, offset=600.0, start=1.0),
        load=profiles.sine(2.0, 1.5, start=2.0),
        sensors={"angle_noise": 0.3, "current_noise": 0.01},
        seed=1,
        spring=spring,
    )


def main(rounds: int = 21) -> dict:
    cfg = vssea.ActuatorConfig.paper_prototype()
    t0 = time.perf_counter()
    sim = vssea.Simulator(cfg)
    raw_map = sim.map._raw  # built here, outside the timings
    map_build = time.perf_counter() - t0
    sdm = vssea.Simulator(cfg, spring="sdm")
    lin = vssea.Simulator(cfg, spring={"linear": 600.0})
    spec_json = json.dumps(sim.run(**scenario("map")).spec)
    shape = (len(vssea.CHANNELS), int(round(SIMULATED / 1e-3)))

    cases = {
        "python_map": lambda: sim.run(**scenario("map")),
        "core_call_map": lambda: _core.run_scenario(cfg, raw_map, spec_json),
        "python_sdm": lambda: sdm.run(**scenario("sdm")),
        "python_linear": lambda: lin.run(**scenario({"linear": 600.0})),
        "numpy_fill": lambda: np.empty(shape).fill(1.0),
    }
    for f in cases.values():  # warm-up
        f()
    rows = []
    for _ in range(rounds):
        rows.append({name: timed(f) for name, f in cases.items()})
    med = {name: statistics.median(r[name] for r in rows) for name in cases}
    per_round = lambda a, b: statistics.median(r[a] / r[b] for r in rows)  # noqa: E731
    out = {
        "simulated_s": SIMULATED,
        "control_dt_s": 1e-3,
        "substeps": 10,
        "map": "256 x 256 (built in %.0f ms, not timed)" % (1e3 * map_build),
        "rounds": rounds,
        "median_ms": {name: 1e3 * t for name, t in med.items()},
        "real_time_factor_python_map": SIMULATED / med["python_map"],
        "python_overhead_ms": 1e3 * statistics.median(r["python_map"] - r["core_call_map"] for r in rows),
        "ratio_map_vs_sdm": per_round("python_map", "python_sdm"),
        "ratio_map_vs_linear": per_round("python_map", "python_linear"),
        "ratio_map_vs_numpy_fill": per_round("python_map", "numpy_fill"),
        "target": "<= 10 ms per 10 s simulated (>= 1000x real time)",
        "target_met": med["python_map"] <= 0.010,
    }
    return out


if __name__ == "__main__":
    res = main(int(sys.argv[1]) if len(sys.argv) > 1 else 21)
    print(json.dumps(res, indent=2))
    m = res["median_ms"]
    print(
        f"\n10 s simulated from Python (map): {m['python_map']:.1f} ms median "
        f"= {res['real_time_factor_python_map']:.0f}x real time "
        f"(core call {m['core_call_map']:.1f} ms, Python layer {res['python_overhead_ms']:.2f} ms); "
        f"SDM {m['python_sdm']:.1f} ms, linear {m['python_linear']:.1f} ms, numpy fill {m['numpy_fill']:.2f} ms; "
        f"target <= 10 ms: {'met' if res['target_met'] else 'NOT met'}"
    )
