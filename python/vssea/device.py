"""Devices: the emulator of the simulated actuator behind the wire protocol, and (below) the
real-time runner that drives a backend with the same controllers and experiment descriptions
as :class:`vssea.Simulator`.

The loops run in Rust with the GIL released (``crates/vssea-py/src/device.rs`` binds
``vssea_core::udp`` and ``vssea_core::runner``). The protocol is in ``docs/protocol.md``.
SI units and radians; times in s unless a name ends in ``_us`` (µs) or ``_ms`` (ms).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping

from . import _core
from .simulation import ScenarioError, Simulator, _encode

__all__ = ["Emulator", "world_spec"]


def world_spec(simulator: Simulator, experiment: str | None = None, spec: Mapping | None = None, **overrides) -> dict:
    """The scenario spec whose *world* an emulator simulates: the plant options, spring, sensors,
    load, wall and initial state of ``experiment`` (a :data:`vssea.EXPERIMENTS` name) or ``spec``
    (a scenario spec); with neither, the actuator at rest with the rollers at the soft end and no
    load. The controller part (mode, references, gains) is the host's business and unused."""
    if experiment is not None and spec is not None:
        raise ScenarioError("give an experiment name or a spec, not both")
    if experiment is not None:
        spec = experiment_spec(simulator, experiment, **overrides)
    elif spec is None:
        spec = simulator.spec("off", 0.0, motor2_mode="off", **overrides)
    plain = _encode(spec, "")
    if not isinstance(plain, dict):
        raise ScenarioError(f"a scenario spec is a mapping, got {type(spec).__name__}")
    plain.setdefault("spring", _encode(simulator.spec("off", 0.0)["spring"], ""))
    return plain


def experiment_spec(simulator: Simulator, name: str, **overrides) -> dict:
    """The scenario spec :meth:`Simulator.experiment` runs for ``name`` (nothing is run)."""
    from .simulation import _EXPERIMENTS

    if name not in _EXPERIMENTS:
        raise ScenarioError(f"unknown experiment {name!r}; one of {', '.join(_EXPERIMENTS)}")
    kwargs = _EXPERIMENTS[name][1](simulator)
    kwargs.update(overrides)
    return simulator.spec(**kwargs)


class Emulator:
    """The simulated actuator behind the wire protocol on UDP, in real time, in a background thread
    of this process (``vssea emulate`` runs one as its own process).

    - ``address``: where to bind (``"127.0.0.1:0"`` picks a free port; see :attr:`address`).
    - ``simulator``: configuration and torque map (default: the paper prototype, map spring).
    - ``experiment`` / ``spec``: whose world to simulate (see :func:`world_spec`).
    - ``watchdog_ms``: device watchdog timeout, ms (default 5; range 0.001 .. 10000).
    - ``command_window_ms``: how long the device waits for the command answering its sample, ms
      (default 0.5; shorter than the period).
    - ``seconds``: stop after this long (the device "dies"); None runs until :meth:`stop`.
    """

    def __init__(
        self,
        address: str = "127.0.0.1:0",
        *,
        simulator: Simulator | None = None,
        experiment: str | None = None,
        spec: Mapping | None = None,
        watchdog_ms: float = 5.0,
        command_window_ms: float = 0.5,
        seconds: float | None = None,
    ) -> None:
        sim = simulator if simulator is not None else Simulator()
        world = world_spec(sim, experiment, spec)
        for name, v, lo, hi in (("watchdog_ms", watchdog_ms, 1e-3, 1e4), ("command_window_ms", command_window_ms, 0.0, 1e3)):
            if not (isinstance(v, int | float) and math.isfinite(v) and lo <= v <= hi):
                raise ScenarioError(f"{name} = {v!r} is outside the allowed range [{lo}, {hi}]")
        needs_map = world.get("spring", "map") == "map"
        self._h = _core.EmulatorHandle(
            sim.config,
            sim.map._raw if needs_map else None,
            json.dumps(world),
            address,
            max(1, round(watchdog_ms * 1e3)),
            round(command_window_ms * 1e3),
            seconds,
        )
        self.world = world

    @property
    def address(self) -> str:
        """The bound address, ``"host:port"``."""
        return self._h.address

    def stop(self) -> None:
        """Stop at the end of the current period."""
        self._h.stop()

    def wait(self, timeout: float = 0.0) -> bool:
        """Wait up to ``timeout`` s for the end; returns whether it has ended."""
        return self._h.wait(timeout)

    def result(self) -> dict | None:
        """After the end: ``periods``, link ``stats``, ``watchdog_tripped``, ``applied`` currents (A)."""
        return self._h.result()

    def close(self) -> dict | None:
        """Stop, wait for the end and return :meth:`result`."""
        self.stop()
        while not self.wait(0.1):
            pass
        return self.result()

    def __enter__(self) -> Emulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
