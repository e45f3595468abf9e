"""The error table of docs/dynamics.md ("Friction the integrator resolves"): the simulator against the
independent tight-tolerance solve of tests/test_dynamics_reference.py (scipy DOP853, rtol = atol =
1e-12, the drivers' set-points replayed tick by tick), over a stiffness sweep that exercises the
friction terms: the prototype as configured, Eq. 12 holding the gear at 0, the zero-deflection
stiffness swept as a sine from 100 to 400 Nm/rad at 0.5 Hz, a 5 Nm load, Eq. 8's spring.

For each regularisation speed of the motor shafts' Coulomb-like terms (``plant.friction_speed``) and
number of RK4 substeps per 1 ms tick: the largest difference in link, gear and motor-2 angle. Rows
with the losses switched off show what the friction terms cost. A run takes ~30-60 s of the reference
solve on the project's machine.

    python benches/friction_error_table.py [--duration 10] [--map]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "tests"))
from test_dynamics_reference import Reference, initial_state, max_differences  # noqa: E402

import vssea  # noqa: E402
from vssea import profiles  # noqa: E402


def case(cfg, duration, eps, substeps, spring, sim):
    n = cfg["gear.ratio"]
    r = sim.run(
        "gear_position",
        duration,
        reference=0.0,
        stiffness=profiles.sine(150.0, 0.5, offset=250.0),
        load=5.0,
        substeps=substeps,
        plant={"friction_speed": eps},
    )
    ref = Reference(cfg, spring if spring == "sdm" else sim.map, v_eps=eps, v_eps_link=0.1, transform=True)
    t0 = time.perf_counter()
    y = ref.integrate(initial_state(r, n), r["i_m1_ref"], r["i_m2_ref"], r["tau_l"])
    return max_differences(r, y, n), r.faults, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=10.0, help="s (default 10)")
    ap.add_argument("--map", action="store_true", help="also the map spring (slow: Python lookups in the reference)")
    a = ap.parse_args()
    base = vssea.ActuatorConfig.paper_prototype()
    lossless = ("gear.efficiency", "gear.backdrive_efficiency", "ball_screw.efficiency", "ball_screw.backdrive_efficiency")
    ideal = base.replace(dict.fromkeys(lossless, 1.0))
    rows = [("configured", base, "sdm", eps, sub) for eps in (0.01, 0.1, 1.0) for sub in (10, 20)]
    rows += [("lossless gear and screw", ideal, "sdm", 1.0, 10)]
    if a.map:
        rows += [("configured, map spring", base, "map", 1.0, 10)]
    print(f"stiffness sweep, {a.duration:g} s: max |vssea - solve_ivp| (rad)\n")
    print("| losses | spring | friction_speed [rad/s] | substeps | link q_l | gear q_g | motor 2 q_m2 |")
    print("|---|---|---|---|---|---|---|")
    for name, cfg, spring, eps, sub in rows:
        sim = vssea.Simulator(cfg, spring=spring)
        d, faults, dt = case(cfg, a.duration, eps, sub, spring, sim)
        assert not faults, faults
        print(f"| {name} | {spring} | {eps:g} | {sub} | {d['q_l']:.1e} | {d['q_g']:.1e} | {d['q_m2']:.1e} |", flush=True)
        print(f"<!-- reference solve {dt:.0f} s -->", file=sys.stderr)


if __name__ == "__main__":
    main()
