"""The interface of a user's hardware driver (:class:`Driver`) and a driver-shaped simulated
actuator for tests and timing (:func:`simulated_driver`)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Protocol, runtime_checkable

import numpy as np

from .. import _core
from ..simulation import Simulator
from ._emulator import world_spec


@runtime_checkable
class Driver(Protocol):
    """A user's hardware driver, called once per control tick from the Rust loop.

    The buffers are preallocated numpy arrays, the same objects every tick; fill or read them in
    place and do not keep references to them past the call. The GIL is held during each call
    only; the loop's timing includes the call (the ``read_io`` and ``write_io`` channels).
    """

    def read(self, counts: np.ndarray, currents: np.ndarray) -> int | None:
        """Sample the sensors: write the raw encoder counts (int64[3]: motor-1 shaft after x4
        decoding, link, motor-2 shaft) into ``counts`` and the measured currents (float64[2], wire
        A; taken at f32 precision, as on the wire) into ``currents``. Return the device status
        bits (:data:`vssea.protocol.DEVICE_STATUS_BITS`: ``enabled`` must be set while the drivers
        apply set-points) or None when the hardware has no status (the drivers then count as
        following the enable flag). An exception stops the run safely with the ``driver_error``
        fault."""
        ...

    def write(self, currents: np.ndarray, enable: bool) -> None:
        """Apply current set-points (float64[2], wire A, motors 1 and 2) with the drivers enabled,
        or zero current with the drivers disabled (``enable`` False; ``currents`` then zero).
        Optional methods: ``prepare()`` (once, before the clock starts) and ``safe_stop()``
        (zero current, disabled; default: ``write([0, 0], False)``)."""
        ...


def simulated_driver(simulator: Simulator | None = None, spec: Mapping | None = None, experiment: str | None = None, **overrides):
    """A driver-shaped object (:class:`Driver`) backed by the core's simulated actuator of ``spec``
    or ``experiment`` (its plant, spring, sensors, load, wall and initial state): for testing and
    timing the Python-driver path without hardware. Every ``read`` / ``write`` is a Python call
    from the loop, exactly as for a user's driver."""
    sim = simulator if simulator is not None else Simulator()
    world = world_spec(sim, experiment, spec, **overrides)
    needs_map = world.get("spring", "map") == "map"
    return _core.SimulatedActuator(sim.config, sim.map._raw if needs_map else None, json.dumps(world))
