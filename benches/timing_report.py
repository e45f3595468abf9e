"""How well the 1 kHz loop keeps time on this machine: period jitter p50 / p99 / p99.9 / max and the
overrun, missed and stale counts of a run (default 60 s of fig11_stiff_slow, the link following
2 pi (1 - cos) at 0.1 Hz on the stiff spring) on each path:

- ``sim``: Rust-driven, the runner against the simulated actuator in process (no I/O);
- ``udp``: Rust-driven, the runner against ``vssea emulate`` in a second process over UDP loopback;
- ``driver``: the Python-driver path, the runner calling a Python driver object once per tick
  (``vssea.device.simulated_driver``: the simulation behind ``read`` / ``write``);
- ``py-udp``: the Python-driver path with a pure-Python UDP client driver (``vssea.protocol.Link``)
  talking to ``vssea emulate``: every frame encoded, sent, received and decoded from Python.

``period`` is the time between the starts of consecutive executed ticks (ideal 1 ms); ``lateness``
the start after the deadline. Overrun: a tick that ended after the next deadline; missed: a
deadline skipped (never caught up); stale: an executed tick without a new sample. The runner's
overrun fault is off (``max_consecutive_overruns=0``) so every run lasts its whole duration,
``link_lost`` needs 50 stale readings in a row (the emulator's watchdog is 50 ms, as in
``tests/test_device_udp.py``), and the link-speed and encoder-jump limits are loosened beyond the
defaults the tests keep, so that a stall is measured here rather than stopped.

``--rt-priority N`` runs the runner's loop (and ``vssea emulate``'s, at N + 1) under SCHED_FIFO
(docs/runner.md, "Scheduling"); each row says how it ran.

    python benches/timing_report.py [--seconds 60] [--paths sim,udp,driver,py-udp] [--rt-priority N] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time

import numpy as np

import vssea
from vssea import device as D
from vssea import protocol as P

EXPERIMENT = "fig11_stiff_slow"
SPRING = "sdm"
# Loosened so that a loaded machine's stalls are measured, not stopped: speed and encoder-jump
# limits beyond the defaults (which the tests keep), and 50 stale readings in a row (50 ms; the
# emulator's watchdog is 50 ms too) before link_lost, as in the tests.
LIMITS = {"max_link_speed": 100.0, "max_encoder_jump": [10**7] * 3, "max_missed_reads": 50}


class LinkDriver:
    """A user's driver written in pure Python over the wire protocol (what a DAQ bridge driver looks like)."""

    def __init__(self, address: str, timeout: float = 0.8e-3):
        self.link = P.Link(address)
        self.timeout = timeout
        self.last = None
        self.stale = 0

    def prepare(self):
        self.link.command((0.0, 0.0), enable=False)  # announce this host
        self.last = self.link.receive(2.0)
        if self.last is None:
            raise TimeoutError("no sensor frame from the device within 2 s")

    def read(self, counts, currents):
        f = self.link.drain() or self.link.receive(self.timeout)
        if f is None or f.seq == self.last.seq:
            self.stale += 1  # repeat the last sample (a Python driver has no stale flag)
        else:
            self.last = f
        counts[:] = self.last.counts
        currents[:] = self.last.currents
        return self.last.status

    def write(self, currents, enable):
        self.link.command((float(currents[0]), float(currents[1])), enable=bool(enable))


def _emulator(rt_priority: int | None):
    rt = [] if rt_priority is None else ["--rt-priority", str(min(99, rt_priority + 1))]
    p = subprocess.Popen(
        [sys.executable, "-m", "vssea.cli", "emulate", "--addr", "127.0.0.1:0", "--spring", SPRING]
        + ["--experiment", EXPERIMENT, "--watchdog-ms", "50"]
        + rt,
        stdout=subprocess.PIPE,
        text=True,
    )
    return p, p.stdout.readline().removeprefix("vssea emulator on ").split()[0]


def _run(path: str, seconds: float, rt_priority: int | None = None) -> dict:
    sim = vssea.Simulator(spring=SPRING)
    opts = {
        "spring": SPRING,
        "limits": LIMITS,
        "max_consecutive_overruns": 0,
        "realtime_priority": rt_priority,
        "raise_on_fault": False,
    }
    emu = None
    extra = {}
    try:
        if path == "sim":
            dev = D.Device("sim", **opts)
        elif path == "driver":
            dev = D.Device(D.simulated_driver(sim, experiment=EXPERIMENT), **opts)
        elif path in ("udp", "py-udp"):
            emu, addr = _emulator(rt_priority)
            if path == "udp":
                dev = D.connect(
                    addr, limits=LIMITS, max_consecutive_overruns=0, realtime_priority=rt_priority, raise_on_fault=False
                )
            else:
                drv = LinkDriver(addr)
                dev = D.Device(drv, **opts)
        else:
            raise SystemExit(f"unknown path {path!r}")
        t0 = time.perf_counter()
        r = dev.experiment(EXPERIMENT, duration=seconds)
        wall = time.perf_counter() - t0
        if path == "py-udp":
            extra["driver_stale"] = drv.stale
    finally:
        if emu is not None:
            emu.send_signal(signal.SIGTERM)
            extra["emulator"] = emu.communicate(timeout=30)[0].strip().splitlines()[-1]
    s = r.summary
    out = {
        "path": path,
        "seconds": seconds,
        "wall_s": wall,
        "stop": s["stop"],
        "fault": s["fault"],
        "rows": s["rows"],
        "executed": s["executed"],
        "missed": s["missed"],
        "overruns": s["overruns"],
        "stale_reads": s["stale_reads"],
        "realtime": s["realtime"],
        "timing_s": {k: v for k, v in r.timing.items() if k != "text"},
        "link": r.link,
    }
    out.update(extra)
    return out


def _row(res: dict) -> str:
    p = res["timing_s"]["period"]
    late = res["timing_s"]["lateness"]
    us = lambda v: f"{v * 1e6:9.1f}"  # noqa: E731
    return (
        f"| {res['path']:7s} | {us(p['p50'])} | {us(p['p99'])} | {us(p['p99.9'])} | {us(p['max'])} | "
        f"{us(late['p99.9'])} | {res['overruns']:5d} | {res['missed']:5d} | {res['stale_reads']:5d} | "
        f"{res['executed']:6d} | {res['stop']} | {res['realtime']} |"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="duration of each run, s (default 60)")
    ap.add_argument("--paths", default="sim,udp,driver,py-udp", help="comma-separated: sim, udp, driver, py-udp")
    ap.add_argument("--rt-priority", type=int, default=None, help="SCHED_FIFO priority of the loops (1..98; default: normal)")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args()
    results = []
    for path in args.paths.split(","):
        print(f"running {path} for {args.seconds:g} s ...", file=sys.stderr, flush=True)
        results.append(_run(path.strip(), args.seconds, args.rt_priority))
    print(f"{EXPERIMENT}, {args.seconds:g} s per path, 1 ms period; times in us")
    print(
        "| path    | period p50 | p99 | p99.9 | max | lateness p99.9 | overruns | missed | stale | executed | stop | scheduling |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for res in results:
        print(_row(res))
    for res in results:
        if "emulator" in res:
            print(f"- {res['path']} emulator: {res['emulator']}")
        if "driver_stale" in res:
            print(f"- {res['path']}: the Python driver repeated the last sample {res['driver_stale']} times")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"experiment": EXPERIMENT, "results": results}, f, indent=1, default=float)
            f.write("\n")
    bad = [r for r in results if np.isnan(r["timing_s"]["period"]["p50"])]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
