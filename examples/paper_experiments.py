"""The paper's Section IV experiments (Figs. 9-14) on the simulated prototype, one line each.

Every panel of :data:`vssea.EXPERIMENTS` runs with the paper's references, loads and gains (from
the core's table of the experiments); the line gives the run's faults and the peak motor-1
current. ``--plot DIR`` also draws each panel's link angle and reference into ``DIR``.

Run: ``python examples/paper_experiments.py [--only fig9] [--plot out/]``
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

import vssea
from vssea.types import PanelName

#: The channel each motor-1 mode drives (rad).
CONTROLLED = {"gear_position": "q_g", "link_position": "q_l", "deflection": "deflection"}


def run_panels(names: list[PanelName]) -> dict[PanelName, vssea.SimResult]:
    """Each named panel, simulated on one simulator (the torque map is built once, ~0.1 s)."""
    sim = vssea.Simulator()
    return {name: sim.experiment(name) for name in names}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", default="", help="panels whose name starts with this (e.g. fig9)")
    p.add_argument("--plot", type=pathlib.Path, default=None, help="draw each panel into this folder (PNG)")
    args = p.parse_args(argv)
    names = [n for n in vssea.EXPERIMENTS if n.startswith(args.only)]
    if not names:
        p.error(f"no panel starts with {args.only!r}; panels: {', '.join(vssea.EXPERIMENTS)}")
    results = run_panels(names)
    print(f"{'panel':24} {'s':>5} {'peak |i_m1| A':>14}  faults")
    for name, r in results.items():
        peak = float(np.max(np.abs(r["i_m1"])))
        print(f"{name:24} {r.spec['duration']:5.1f} {peak:14.2f}  {', '.join(r.faults) or '-'}")
    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        args.plot.mkdir(parents=True, exist_ok=True)
        for name, r in results.items():
            fig, ax = plt.subplots(figsize=(6, 3), layout="constrained")
            mode = r.spec["mode"]
            if mode in CONTROLLED:  # the reference and what it drives, in rad
                ax.plot(r.t, r["ref"], label=f"reference ({mode})")
                ax.plot(r.t, r[CONTROLLED[mode]], label=CONTROLLED[mode])
            ax.plot(r.t, r["q_l"], label="link angle q_l", alpha=0.6)
            ax.set(xlabel="t (s)", ylabel="rad", title=f"{name}: {vssea.EXPERIMENTS[name]}"[:70])
            ax.legend(loc="best", fontsize="small")
            fig.savefig(args.plot / f"{name}.png", dpi=120)
            plt.close(fig)
        print(f"plots in {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
