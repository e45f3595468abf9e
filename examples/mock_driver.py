"""A minimal hardware driver on the bench path: the shape of the class you write for your own
drivers, run by the core's run manager exactly as a real one would be.

The run manager (in Rust) calls ``read`` and ``write`` once per 1 ms tick, checks its safety
limits, and on every exit sends the safe stop (zero current, drivers disabled). This mock
actuator sits still at a fixed pose (link at zero, the rollers mid-travel) and records what it is
told; the run holds the gear at 0 on the virtual (stepped) clock, so it gives the same result
under any load of the machine. Replace the bodies of ``read`` and ``write`` with your encoder and
current-driver calls (and use ``clock="wall"`` on a real bench).

Run: ``python examples/mock_driver.py [--seconds 0.5]``
"""

from __future__ import annotations

import argparse

import numpy as np
from numpy.typing import NDArray

import vssea
from vssea import device


class StillActuator:
    """A :class:`vssea.device.Driver`: encoder counts of a fixed pose, zero measured current."""

    def __init__(self, roller_counts: int = 90_000) -> None:
        self.counts = (0, 0, roller_counts)  # motor-1 shaft, link, motor-2 shaft (x4 decoded)
        self.writes: list[tuple[float, float, bool]] = []

    def read(self, counts: NDArray[np.int64], currents: NDArray[np.float64]) -> int | None:
        counts[:] = self.counts  # fill the loop's buffers in place
        currents[:] = 0.0  # wire A
        return None  # no status word: the drivers count as following the enable flag

    def write(self, currents: NDArray[np.float64], enable: bool) -> None:
        self.writes.append((float(currents[0]), float(currents[1]), bool(enable)))


def run(seconds: float) -> tuple[device.DeviceResult, StillActuator]:
    """Hold the gear at 0 rad at 100 Nm/rad for ``seconds`` on the mock actuator."""
    driver = StillActuator()
    dev = device.Device(driver, spring="sdm", clock="stepped")
    # Device.run takes the arguments of Simulator.run; run_spec returns the DeviceResult typed as such.
    result = dev.run_spec(dev.spec("gear_position", seconds, reference=0.0, stiffness=100.0))
    return result, driver


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=0.5, help="run length, s")
    args = p.parse_args(argv)
    result, driver = run(args.seconds)
    period = result.timing["period"]
    print(f"{result.rows} ticks, completed: {result.completed}, stop: {result.summary['stop']}")
    print(f"{len(driver.writes)} writes; the last (the safe stop): {driver.writes[-1]}")
    print(f"period p50 {period['p50'] * 1e3:.3f} ms (virtual time), faults: {[str(f) for f in result.faults] or '-'}")
    print(f"vssea {vssea.__version__}")
    return 0 if result.completed else 1


if __name__ == "__main__":
    raise SystemExit(main())
