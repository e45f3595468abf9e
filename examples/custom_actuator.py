"""A custom actuator from a TOML file: the prototype with thicker, wider leaves
(``custom_actuator.toml``; :meth:`vssea.ActuatorConfig.fields` lists every key with its unit and
range).

The file is validated as it is read (each bad key is named with its line, value and range); the
example prints what changed against the paper's prototype, the stiffness range of the new leaves
from the small and large deflection models, and runs a link-position move with a load on it.

Run: ``python examples/custom_actuator.py [FILE.toml]``
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

import vssea

HERE = pathlib.Path(__file__).resolve().parent


def changed(cfg: vssea.ActuatorConfig, base: vssea.ActuatorConfig) -> list[tuple[str, float, float, str]]:
    """``(key, base value, new value, unit)`` of every key of ``cfg`` that differs from ``base``."""
    return [
        (key, base[key], cfg[key], unit) for key, unit, _lo, _hi, _whole in vssea.ActuatorConfig.fields() if cfg[key] != base[key]
    ]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("file", nargs="?", type=pathlib.Path, default=HERE / "custom_actuator.toml", help="actuator TOML")
    args = p.parse_args(argv)
    cfg = vssea.ActuatorConfig.from_toml(args.file)  # ConfigError naming every bad key
    base = vssea.ActuatorConfig.paper_prototype()
    for key, old, new, unit in changed(cfg, base):
        print(f"{key:24s} {old:g} -> {new:g} {unit}")
    vsam = vssea.Vsam(cfg)
    lo, hi = vsam.stiffness_range()
    print(f"stiffness range {lo:.1f} .. {hi:.1f} Nm/rad (prototype {vssea.Vsam(base).stiffness_range()[1]:.1f} stiffest)")
    x = vsam.roller_for_stiffness(300.0)
    q_safe = vsam.safe_deflection(x)
    print(f"300 Nm/rad: rollers at {x * 1e3:.1f} mm, safe to {np.degrees(q_safe):.1f} deg ({vsam.safe_deflection_reason(x)})")
    sim = vssea.Simulator(cfg)
    r = sim.run(
        "link_position",
        3.0,
        reference=vssea.profiles.one_minus_cos(0.25, 0.25, cycles=0.5),  # 0 -> 0.5 rad in 2 s
        stiffness=300.0,
        load=vssea.profiles.ramp(2.5, 3.0, 0.0, 5.0),  # 5 Nm, ramped on (a step would saturate motor 1)
    )
    err = float(np.max(np.abs(r["q_l"][r.t < 2.5] - r["ref"][r.t < 2.5])))
    print(f"move to 0.5 rad: largest tracking error {err * 1e3:.2f} mrad; faults: {', '.join(r.faults) or '-'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
