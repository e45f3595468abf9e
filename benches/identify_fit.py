"""Identification on the built-in experiment: recovery of perturbed parameters and the fit's wall
time: the replays as one run_scenario call each (the way before the batch runner: the baseline)
against the core's batch runner on one thread and on ``--workers`` threads (ratios measured in
the same process; CPU time beside wall time, since the machine may be shared).

    python benches/identify_fit.py [--duration 6] [--workers 2]

Prints, per parameter, the truth, the fit, its error and its relative standard uncertainty, and
the wall times. The perturbation is the one of tests/test_identify.py."""

import argparse
import time

import vssea
from vssea import _core
from vssea import identification as I


def _one_call_each(jobs, workers=1):
    """The baseline: one ``run_scenario`` per replay, every channel kept, the three angles taken."""
    rows = [I._INDEX[n] for n in I._FITTED]
    return [_core.run_scenario(cfg, raw_map, text)[0][rows] for cfg, text, raw_map in jobs]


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
    times, fits = {}, {}
    batch = I._run_batch
    for label, workers, runner in (
        ("one call each", 1, _one_call_each),
        ("batch, 1 thread", 1, batch),
        (f"batch, {args.workers} threads", args.workers, batch),
    ):
        I._run_batch = runner
        t0, c0 = time.perf_counter(), time.process_time()
        fits[label] = fit = I.identify(runs, I.DEFAULT_PARAMS, config=base, workers=workers)
        times[label] = (time.perf_counter() - t0, time.process_time() - c0)
    I._run_batch = batch
    values = [tuple(f.values[p] for p in f.params) for f in fits.values()]
    assert all(v == values[0] for v in values), "the three ways must fit the same values bit for bit"
    print(fit.summary())
    print(f"{'parameter':<24} {'truth':>12} {'fitted':>12} {'error':>9} {'rel std':>9}")
    for p in fit.params:
        print(f"{p:<24} {truth[p]:>12.6g} {fit.values[p]:>12.6g} {fit.values[p] / truth[p] - 1:>9.2e} {fit.rel_std(p):>9.2e}")
    base_wall, base_cpu = times["one call each"]
    for label, (wall, cpu) in times.items():
        print(
            f"{label:<18} wall {wall:6.1f} s (x{base_wall / wall:4.2f} vs one call each), "
            f"CPU {cpu:6.1f} s (x{base_cpu / cpu:4.2f}); {fit.simulations} replays of {args.duration:g} s"
        )


if __name__ == "__main__":
    main()
