"""A stiffness sweep: the gear held in position under a 5 Nm load, at stiffness settings
from the softest to the stiffest.

For each setting the run's steady deflection ``q_g - q_l`` is compared with ``load / k``, what a
linear spring of the commanded zero-deflection stiffness would give, and with the small
deflection model's ``2 asin(load / 2k)`` (Eq. 8 is ``2 k sin(q/2)``): at the stiff end the
deflection is small and all three agree; at the soft end it is large, and the leaves (the large
deflection model of the torque map) give way more than either. The torque motor 2 needs to hold
the rollers there is printed beside it.

Run: ``python examples/stiffness_sweep.py [--points 6] [--load 5]``
"""

from __future__ import annotations

import argparse
import math

import numpy as np

import vssea


def sweep(stiffness: list[float], load: float) -> list[tuple[float, float, float, float, float]]:
    """``(k Nm/rad, deflection rad, load / k rad, Eq. 8's deflection rad, motor-2 torque Nm)`` per
    setting, the gear held
    at 0 by the gear-position loop (Eq. 12) and ``load`` Nm ramped on from 0.5 to 1 s."""
    sim = vssea.Simulator()
    rows = []
    for k in stiffness:
        r = sim.run("gear_position", 2.0, reference=0.0, stiffness=k, load=vssea.profiles.ramp(0.5, 1.0, 0.0, load))
        if r.faults:
            raise RuntimeError(f"k = {k} Nm/rad: the run faulted ({', '.join(r.faults)})")
        tail = r.t >= 1.5  # settled: the last 0.5 s
        q = float(np.mean(r["q_g"][tail] - r["q_l"][tail]))  # the load pushes the link back
        rows.append((k, q, load / k, 2.0 * math.asin(load / (2.0 * k)), float(np.mean(r["tau_m2"][tail]))))
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--points", type=int, default=6, help="stiffness settings, log-spaced over the range")
    p.add_argument("--load", type=float, default=5.0, help="load step at the link, Nm")
    args = p.parse_args(argv)
    lo, hi = vssea.Vsam(vssea.ActuatorConfig.paper_prototype()).stiffness_range()
    ks = [float(k) for k in np.geomspace(lo * 1.01, hi * 0.99, args.points)]
    print(f"{'k Nm/rad':>9} {'q rad':>9} {'load/k rad':>11} {'ratio':>6} {'Eq. 8 rad':>10} {'tau_m2 Nm':>10}")
    for k, q, linear, sdm, tau2 in sweep(ks, args.load):
        print(f"{k:9.1f} {q:9.5f} {linear:11.5f} {q / linear:6.3f} {sdm:10.5f} {tau2:10.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
