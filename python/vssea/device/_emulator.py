"""The emulator of the simulated actuator behind the wire protocol (``vssea emulate`` runs one as
its own process), and the scenario specs whose world it simulates.

SI units and radians; times in s unless a name ends in ``_ms`` (ms).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping

from .. import _core
from ..simulation import ScenarioError, Simulator, _encode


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
    kwargs = simulator.experiment_kwargs(name)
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
    - ``sensor_faults`` / ``command_faults``: faults injected into the sensor frames the device
      sends / the datagrams it receives: ``{"loss", "corrupt_crc", "duplicate", "reorder"}``
      (probabilities per frame, in that order), ``"delay"`` (s, added to every frame), ``"seed"``
      (the generator's, so a run's pattern is reproducible per frame).
    - ``encoder_offset``: counts ``(motor 1, link, motor 2)`` added to the raw counts the device
      sends (incremental encoders count from where they were powered up), so the host must
      calibrate (:meth:`Device.calibrate`) before the angles mean anything.
    - ``hold_until_enabled``: do not step the world (plant, load profile clock) until the first
      enabling command, so the host's first tick is the world's tick 0 and a time-dependent load
      (fig10's step) lines up with :meth:`Simulator.run_spec`; default: on when ``experiment`` or
      ``spec`` gives the world, off for the actuator at rest.
    - ``realtime_priority``: run the emulator's loop thread under ``SCHED_FIFO`` at this priority
      (1 .. 99), as a device's firmware loop would run; refused without the privilege
      (``CAP_SYS_NICE``), which :meth:`result` reports (``"realtime"``, ``"realtime_reason"``).
      Default None: normal scheduling.
    - ``clock``: ``"wall"`` (default: the device keeps real time on its own) or ``"stepped"``
      (virtual time in lockstep with its host: a period ends only when both sides have done their
      part; the world starts with the first host's first period). ``peer_timeout`` s: on the
      stepped clock, the silence after which a host counts as gone (the device then runs on at
      wall pace, so its watchdog trips).
    - ``session_timeout``: on the wall clock, how long a host's session stays locked to it after
      its last frame (s, default 0.5): until then frames from any other address are dropped and
      counted (``stats["foreign"]``).
    - ``key`` (64 hex digits): the link's shared key; every frame the device takes or sends is
      then authenticated (a frame with a bad or missing MAC is refused: ``stats["bad_mac"]``).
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
        sensor_faults: Mapping | None = None,
        command_faults: Mapping | None = None,
        encoder_offset: tuple[int, int, int] | None = None,
        hold_until_enabled: bool | None = None,
        realtime_priority: int | None = None,
        clock: str = "wall",
        peer_timeout: float = 10.0,
        session_timeout: float = 0.5,
        key: str | None = None,
    ) -> None:
        sim = simulator if simulator is not None else Simulator()
        if hold_until_enabled is None:
            hold_until_enabled = experiment is not None or spec is not None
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
            dict(sensor_faults) if sensor_faults else None,
            dict(command_faults) if command_faults else None,
            _offset(encoder_offset),
            bool(hold_until_enabled),
            realtime_priority,
            clock,
            peer_timeout,
            session_timeout,
            key,
        )
        self.world = world
        self.clock = clock
        self.hold_until_enabled = bool(hold_until_enabled)
        self.encoder_offset = tuple(encoder_offset) if encoder_offset is not None else (0, 0, 0)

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
        """After the end: ``periods``, ``period`` (s), ``world_ticks`` (periods the world was
        stepped), ``held_periods`` (held before the first enabling command), ``sessions`` (hosts
        heard in turn), link ``stats``, ``watchdog_tripped``,
        ``watchdog_trip`` (``last_command_period``, ``trip_period``, device µs of both), ``applied``
        currents (A), ``injected_sensors`` / ``injected_commands`` fault counts, ``error``."""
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


def _offset(offset) -> list[int] | None:
    if offset is None:
        return None
    try:
        out = [int(c) for c in offset]
    except (TypeError, ValueError):
        raise ScenarioError(f"encoder_offset = {offset!r}: expected three integer counts (motor 1, link, motor 2)") from None
    if len(out) != 3 or any(not (-(2**62) <= c <= 2**62) for c in out):
        raise ScenarioError(
            f"encoder_offset = {offset!r}: expected three integer counts in [-2^62, 2^62] (motor 1, link, motor 2)"
        )
    return out
