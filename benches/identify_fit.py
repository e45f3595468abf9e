"""Identification on the built-in experiment: recovery of perturbed parameters and the fit's wall
time, serial against a thread pool of two (a ratio measured in the same process).

    python benches/identify_fit.py [--duration 6] [--workers 2]

Prints, per parameter, the truth, the fit, its error and its relative standard uncertainty, and
the wall times. The perturbation is the one of tests/test_identify.py."""

import argparse
import time

import vssea
from vssea import identification as I


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    base = vssea.ActuatorConfig.paper_prototype()
    truth = {
        "motor1.inertia": base["motor1.inertia"] * 1.2,
        "motor1.viscous": base["motor1.viscous"] * 0.8,
        "motor1.coulomb": 2e-3,
        "link.inertia": base["link.inertia"] * 0.9,
        "vsam.relative_damping": 2.0,
        "motor2.inertia": base["motor2.inertia"] * 1.15,
        "motor2.viscous": base["motor2.viscous"] * 1.1,
        "motor2.coulomb": 1e-3,
    }
    cfg = base.replace(truth)
    runs = I.experiment(vssea.Simulator(cfg), cfg, sensors={"angle_noise": 0.3, "seed": 3}, duration=args.duration)
    times = {}
    for workers in (1, args.workers):
        t0 = time.perf_counter()
        fit = I.identify(runs, I.DEFAULT_PARAMS, config=base, workers=workers)
        times[workers] = time.perf_counter() - t0
    print(fit.summary())
    print(f"{'parameter':<24} {'truth':>12} {'fitted':>12} {'error':>9} {'rel std':>9}")
    for p in fit.params:
        print(f"{p:<24} {truth[p]:>12.6g} {fit.values[p]:>12.6g} {fit.values[p] / truth[p] - 1:>9.2e} {fit.rel_std(p):>9.2e}")
    print(
        f"wall time: serial {times[1]:.1f} s, {args.workers} threads {times[args.workers]:.1f} s "
        f"(ratio {times[1] / times[args.workers]:.2f}); {fit.simulations} replays of {args.duration:g} s"
    )


if __name__ == "__main__":
    main()
