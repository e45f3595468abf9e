"""Devices: the real-time run manager of the core driving an actuator with the same controllers
and the same experiment descriptions as :class:`vssea.Simulator`, and the emulator of the
simulated actuator behind the wire protocol.

A :class:`Device` *is* a :class:`~vssea.Simulator` whose :meth:`~Device.run_spec` drives a
backend instead of simulating, so :meth:`~vssea.Simulator.run`, :meth:`~vssea.Simulator.experiment`
and ``vssea.experiments.run(..., simulator=device)`` run unchanged on a device::

    dev = vssea.device.connect("127.0.0.1:5005")          # or Device("sim"), Device(my_driver)
    dev.calibrate()                                       # guided; says why it fails
    r = dev.experiment("fig10_stiff", duration=10.0)      # same call as on a Simulator
    r["meas_q_l"], r["period"], r.timing["period"]["p99.9"], r.faults

Backends: ``"sim"`` (the simulated actuator of the scenario, in process), a UDP device
(:func:`connect`; ``vssea emulate`` or a real box, ``docs/protocol.md``) and a **user driver**:
any object with the methods of :class:`Driver`, called once per tick from the Rust loop on
preallocated numpy buffers.

Time is a dependency (``clock``): ``"wall"`` runs on absolute deadlines in real time (a bench);
``"stepped"`` runs in virtual time, where a period ends only when both sides have done their
part, so a run gives the same bits under any load of the machine (a UDP device must then run on
the stepped link clock too: ``vssea emulate --clock stepped``).

The loop runs in Rust in its own thread with the GIL released (``vssea_core::realtime::manager``);
the calling thread wakes every ``telemetry_interval`` s to hand blocks of rows to the telemetry
callback and to notice Ctrl-C. Every exit (completed, Ctrl-C, an exception in the callback or the
driver, a safety fault, a lost link) ends with the backend's safe stop (zero current, drivers
disabled) and keeps the log: a run that completes returns a :class:`DeviceResult`; one that ends
on a fault or a backend error raises :class:`RunFaulted`, Ctrl-C :class:`RunInterrupted`, an
exception :class:`RunAborted`, each carrying the result in ``.result`` after saving it
(``log_dir``; never over an earlier log).

SI units and radians; times in s unless a name ends in ``_us`` (µs) or ``_ms`` (ms).
"""

from ._device import (
    CalibrationError,
    CalibrationResult,
    Device,
    DeviceConfig,
    DeviceConfigError,
    RunStream,
    connect,
    default_homing,
    default_limits,
    experiment_spec,
)
from ._driver import Driver, simulated_driver
from ._emulator import Emulator, world_spec
from ._result import (
    RUN_CHANNELS,
    SAFETY_FAULTS,
    DeviceResult,
    FaultEvent,
    RunAborted,
    RunFaulted,
    RunInterrupted,
    TelemetryBlock,
)

__all__ = [
    "RUN_CHANNELS",
    "SAFETY_FAULTS",
    "CalibrationError",
    "CalibrationResult",
    "Device",
    "DeviceConfig",
    "DeviceConfigError",
    "DeviceResult",
    "Driver",
    "Emulator",
    "FaultEvent",
    "RunAborted",
    "RunFaulted",
    "RunInterrupted",
    "RunStream",
    "TelemetryBlock",
    "connect",
    "default_homing",
    "default_limits",
    "experiment_spec",
    "simulated_driver",
    "world_spec",
]
