"""Devices: the real-time runner that drives an actuator with the same controllers and the same
experiment descriptions as :class:`vssea.Simulator`, and the emulator of the simulated actuator
behind the wire protocol.

A :class:`Device` *is* a :class:`~vssea.Simulator` whose :meth:`~Device.run_spec` drives a
backend in real time instead of simulating, so :meth:`~vssea.Simulator.run`,
:meth:`~vssea.Simulator.experiment` and ``vssea.experiments.run(..., simulator=device)`` run
unchanged on a device::

    dev = vssea.device.connect("127.0.0.1:5005")          # or Device("sim"), Device(my_driver)
    dev.calibrate()                                       # guided; says why it fails
    r = dev.experiment("fig10_stiff", duration=10.0)      # same call as on a Simulator
    r["meas_q_l"], r["period"], r.timing["period"]["p99.9"], r.faults

Backends: ``"sim"`` (the simulated actuator of the scenario, in process, paced in real time
or free-running in virtual time), a UDP device (:func:`connect`; ``vssea emulate`` or a real
box, ``docs/protocol.md``) and a **user driver**: any object with the methods of
:class:`Driver`, called once per tick from the Rust loop on preallocated numpy buffers.

The loop runs in Rust in its own thread with the GIL released (``crates/vssea-py/src/device.rs``
binds ``vssea_core::realtime::runner``); the calling thread wakes every ``telemetry_interval`` s to hand
blocks of rows to the telemetry callback and to notice Ctrl-C. Every exit (completed, Ctrl-C,
an exception in the callback or the driver, a safety fault, a lost link) ends with the backend's
safe stop (zero current, drivers disabled) and keeps the log: a normal end returns a
:class:`DeviceResult`; Ctrl-C raises :class:`RunInterrupted` and an exception raises
:class:`RunAborted`, both carrying the result in ``.result`` after saving it (``log_dir``).

SI units and radians; times in s unless a name ends in ``_us`` (µs) or ``_ms`` (ms).
"""

from __future__ import annotations

import json
import math
import os
import queue
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from . import _core
from .simulation import ScenarioError, Simulator, _encode

__all__ = [
    "RUN_CHANNELS",
    "SAFETY_FAULTS",
    "Device",
    "DeviceResult",
    "Driver",
    "Emulator",
    "CalibrationError",
    "CalibrationResult",
    "DeviceConfig",
    "DeviceConfigError",
    "FaultEvent",
    "RunAborted",
    "RunInterrupted",
    "RunStream",
    "connect",
    "default_homing",
    "default_limits",
    "simulated_driver",
    "experiment_spec",
    "world_spec",
]

#: Every run-log channel, in row order: ``(name, unit, description)``. Names shared with
#: :data:`vssea.CHANNELS` mean the same thing (``meas_q_l``, ``ref``, ``error``, ``tau_m``, ...).
RUN_CHANNELS: tuple[tuple[str, str, str], ...] = tuple(tuple(c) for c in _core.RUN_CHANNELS)
#: Host safety faults: ``(code, name, description)``; the ``safety_fault`` channel holds the code.
SAFETY_FAULTS: tuple[tuple[int, str, str], ...] = tuple(tuple(f) for f in _core.SAFETY_FAULTS)
_UNITS = {n: u for n, u, _ in RUN_CHANNELS}
_DOCS = {n: d for n, _, d in RUN_CHANNELS}
_FAULT_NAME = {c: n for c, n, _ in SAFETY_FAULTS}
_FAULT_DOC = {c: d for c, _, d in SAFETY_FAULTS}
_INDEX = {n: i for i, (n, _, _) in enumerate(RUN_CHANNELS)}

#: A bench's device configuration file (``vssea_core::link::device::DeviceConfig``, TOML): the actuator
#: (``actuator_file`` or ``[actuator]``), ``[link]``, optional ``[calibration]``, ``[limits]``,
#: ``[homing]``. ``DeviceConfig.from_toml(path)``, ``.to_toml(path)``, ``.resolve()``, and the
#: sections as properties (dicts; assign a complete dict or None). See ``docs/runner.md``.
DeviceConfig = _core.DeviceConfig
#: A device configuration was rejected (a :class:`vssea.ConfigError`): names the field with its
#: value and range, or the line, column and key of a TOML error.
DeviceConfigError = _core.DeviceConfigError
#: The guided calibration failed (a :class:`vssea.VsseaError`): the message is the core's
#: plain-words reason, ``.name`` its stable name (``no_motion``, ``wrong_direction``,
#: ``travel_too_long``, ``not_at_rest``, ``not_enabled``, ``watchdog_tripped``, ``device_fault``,
#: ``no_readings``, ``timeout``, ``backend``).
CalibrationError = _core.CalibrationError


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
        )
        self.world = world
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


# ---------------------------------------------------------------------------------------------
# The runner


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


def default_limits(config: _core.ActuatorConfig | None = None, dt: float = 1e-3) -> dict:
    """The host safety limits of ``config`` at control period ``dt`` (s): ``max_deflection`` rad,
    ``max_link_speed`` rad/s, ``max_current`` [A, A], ``measured_current_tolerance`` (fraction),
    ``roller_min`` / ``roller_max`` m, ``max_encoder_jump`` [counts per tick x 3],
    ``max_missed_reads`` (consecutive stale readings before ``link_lost``)."""
    cfg = config if config is not None else _core.ActuatorConfig.paper_prototype()
    return json.loads(_core.default_limits(cfg, dt))


def default_homing() -> dict:
    """The core's default calibration settings (``vssea_core::control::calibrate::HomingOptions``):
    ``toward`` (``"max"``: the soft end stop ``rollers.max``, or ``"min"``), ``current`` A (motor 2
    while homing), ``stall_speed`` rad/s and ``stall_time`` s (the stop is reached), ``move_timeout``
    s (no motion -> back off once, then fail), ``min_motion`` m, ``backoff`` m, ``rest_time`` s and
    ``rest_speed`` rad/s (the at-rest check), ``timeout`` s (the whole procedure)."""
    return json.loads(_core.default_homing())


class CalibrationResult(NamedTuple):
    """What :meth:`Device.calibrate` found: ``cal, report = dev.calibrate()``."""

    calibration: dict
    """The complete calibration (``rad_per_count``, ``gear_ratio``, ``zero_counts``,
    ``current_scale``), as the ``[calibration]`` table of a device configuration file."""
    report: dict
    """``zero_counts``, ``stop_counts`` (motor 2 at the stop), ``stop`` (``"max"`` / ``"min"``),
    ``stop_position`` m, ``travel`` m (toward the stop), ``backed_off``, ``rest_speed`` (largest
    ``|w_g|``, ``|w_l|`` during the at-rest check, rad/s), ``ticks``, ``duration`` s."""
    saved: str | None = None
    """The device configuration file the calibration was written into, if any."""


@dataclass(frozen=True)
class FaultEvent:
    """One entry of a run's fault log."""

    tick: int
    """Control tick of the event (``t = tick * dt``)."""
    t: float
    """Its scheduled time, s."""
    kind: str
    """``"safety"`` (host limit -> safe stop), ``"control"`` (a controller or driver-limit flag;
    first tick of each run of ticks it was set), ``"backend"`` (the link or the driver failed),
    ``"stop"`` (Ctrl-C or an exception)."""
    name: str
    """Stable name (``deflection_limit``, ``link_lost``, ``current_limit_m1``, ``driver_error``, ...)."""
    reason: str
    """Plain-words reason with values and limits where known."""
    ticks: int = 1
    """For ``"control"`` events: ticks the flag stayed set from :attr:`tick` on."""


@dataclass(frozen=True, eq=False)
class DeviceResult:
    """One run on a backend: every executed or missed tick of the run log, the summary, the
    timing and the fault log. Channels are :data:`RUN_CHANNELS`, cut to the rows scheduled."""

    data: np.ndarray
    """Channel-major log, shape ``(len(RUN_CHANNELS), rows)``."""
    channels: dict[str, np.ndarray]
    """Channel name -> its row of :attr:`data`."""
    summary: dict
    """``rows`` (= ``executed + missed``), ``capacity`` (ticks of the scenario), ``executed``,
    ``missed``, ``overruns``, ``stale_reads``, ``stop`` (``completed``, ``stop_flag``, ``fault``,
    ``backend``, ``observer``), ``stop_reason``, ``fault``, ``fault_reason``, ``stop_tick``,
    ``elapsed`` (s), ``backend_error``, ``timing``."""
    spec: dict
    """The scenario spec that was run."""
    backend: str
    """``"sim"``, ``"udp:HOST:PORT"`` or ``"driver:<class name>"``."""
    faults: tuple[FaultEvent, ...] = ()
    """The fault log, in tick order."""
    error: BaseException | None = field(default=None, repr=False)
    """The exception that ended the run (Ctrl-C, the telemetry callback, the driver), if any."""
    link: dict | None = None
    """UDP link counters of the host side (sent, received, bad_crc, rejected, dropped, missed, send_errors)."""

    @property
    def units(self) -> dict[str, str]:
        return _UNITS

    @property
    def descriptions(self) -> dict[str, str]:
        return _DOCS

    @property
    def t(self) -> np.ndarray:
        """Scheduled time of each row, ``tick * dt``, s."""
        return self.channels["t"]

    @property
    def rows(self) -> int:
        return int(self.summary["rows"])

    @property
    def timing(self) -> dict:
        """Order statistics (s) of ``period``, ``lateness``, ``compute``, ``read_io``, ``write_io``:
        ``{"p50", "p99", "p99.9", "max", "count"}`` each; ``text``: the printed report."""
        return self.summary["timing"]

    @property
    def completed(self) -> bool:
        """Whether every tick of the scenario was scheduled without a fault or an error."""
        return self.summary["stop"] == "completed"

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.channels[name]
        except KeyError:
            raise KeyError(f"no channel {name!r}; channels: {', '.join(self.channels)}") from None

    def __repr__(self) -> str:
        s = self.summary
        return (
            f"DeviceResult(backend={self.backend!r}, rows={s['rows']}, executed={s['executed']}, missed={s['missed']}, "
            f"overruns={s['overruns']}, stop={s['stop']!r}, fault={s['fault']!r})"
        )

    def to_run(
        self,
        config: _core.ActuatorConfig | None = None,
        *,
        experiment: str | None = None,
        mode: str | None = None,
        variant: str | None = None,
        params: Mapping | None = None,
    ):
        """As a :class:`vssea.results.Run`: every :data:`RUN_CHANNELS` channel with its unit (the
        names shared with a simulated run mean the same thing; the timing channels ``period``,
        ``lateness``, ``compute``, ``read_io``, ``write_io``, ``overrun``, ``missed`` are added),
        ``source`` = ``device:<backend>``; ``params`` = the experiment's parameters plus
        ``params["device"]`` (the summary, timing and fault log) and ``params["link"]``."""
        from .results import Run

        meta = {k: v for k, v in self.summary.items() if k != "timing"}
        meta["timing"] = {k: v for k, v in self.timing.items() if k != "text"}
        meta["fault_log"] = [vars(f) for f in self.faults]
        if self.error is not None:
            meta["error"] = f"{type(self.error).__name__}: {self.error}"
        p = dict(params or {})
        p.update(device=meta, link=self.link or {})
        return Run(
            channels={n: np.array(a) for n, a in self.channels.items()},
            units=dict(_UNITS),
            descriptions=dict(_DOCS),
            experiment=experiment,
            mode=mode,
            variant=variant,
            params=p,
            spec=self.spec,
            config_toml=config.to_toml_string() if config is not None else "",
            seed=int((self.spec.get("sensors") or {}).get("seed", 0) or 0),
            faults=tuple(dict.fromkeys(f.name for f in self.faults)),
            source=f"device:{self.backend}",
        )

    def save(self, path: str | os.PathLike, config: _core.ActuatorConfig | None = None) -> tuple[str, str]:
        """Write the log as ``path.csv`` + ``path.json`` (:meth:`vssea.results.Run.save`)."""
        return self.to_run(config).save(path)


def _fault_log(ch: dict[str, np.ndarray], summary: dict, error: BaseException | None, driver_call: str | None, dt: float):
    events: list[FaultEvent] = []
    codes = ch["safety_fault"]
    hit = np.flatnonzero(np.nan_to_num(codes) > 0)
    if len(hit):
        k = int(hit[0])
        code = int(codes[k])
        reason = summary["fault_reason"] if summary["fault"] == _FAULT_NAME.get(code) else _FAULT_DOC.get(code, "")
        events.append(FaultEvent(k, k * dt, "safety", _FAULT_NAME.get(code, f"code_{code}"), reason or ""))
    bits = np.nan_to_num(ch["faults"]).astype(np.int64)
    for name, bit in _core.FAULT_NAMES:
        on = (bits & bit) != 0
        if not on.any():
            continue
        edges = np.flatnonzero(np.diff(np.concatenate(([0], on.astype(np.int8), [0]))))
        for start, end in zip(edges[::2], edges[1::2], strict=True):
            events.append(FaultEvent(int(start), float(start * dt), "control", name, f"controller flag {name}", int(end - start)))
    if summary["stop"] == "backend":
        k = summary["stop_tick"] if summary["stop_tick"] is not None else summary["rows"]
        if driver_call is not None:
            reason = f"the driver's {driver_call}() raised {type(error).__name__}: {error}"
            events.append(FaultEvent(int(k), k * dt, "backend", "driver_error", reason))
        else:
            events.append(FaultEvent(int(k), k * dt, "backend", "link_error", summary["backend_error"] or ""))
    elif error is not None:
        k = summary["rows"]
        name = "interrupted" if isinstance(error, KeyboardInterrupt) else "exception"
        events.append(FaultEvent(int(k), k * dt, "stop", name, f"{type(error).__name__}: {error}".rstrip(": ")))
    if summary["stop"] == "fault" and not len(hit) and summary["fault"]:
        k = summary["stop_tick"] or summary["rows"]
        events.append(FaultEvent(int(k), k * dt, "safety", summary["fault"], summary["fault_reason"] or ""))
    return tuple(sorted(events, key=lambda e: e.tick))


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run: the backend was stopped safely; ``.result`` holds the log (also saved to ``.path``)."""

    def __init__(self, result: DeviceResult, path: str | None):
        super().__init__(f"run interrupted at tick {result.rows}; zero current sent; log saved to {path}")
        self.result, self.path = result, path


class RunAborted(_core.VsseaError):
    """An exception (from the telemetry callback) ended a run: the backend was stopped safely;
    ``.result`` holds the log (also saved to ``.path``); the exception is the ``__cause__``."""

    def __init__(self, result: DeviceResult, path: str | None):
        super().__init__(
            f"run aborted at tick {result.rows} by {type(result.error).__name__}: {result.error}; "
            f"zero current sent; log saved to {path}"
        )
        self.result, self.path = result, path


class TelemetryBlock:
    """Rows of the run log delivered while the run goes on: ``block["meas_q_l"]`` (1-D arrays),
    ``block.data`` (``(len(RUN_CHANNELS), n)``), ``len(block)`` rows, ``block.ticks``."""

    __slots__ = ("data",)

    def __init__(self, data: np.ndarray):
        self.data = data

    def __len__(self) -> int:
        return self.data.shape[1]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[_INDEX[name]]

    @property
    def ticks(self) -> np.ndarray:
        return self.data[_INDEX["tick"]].astype(np.int64)

    def __repr__(self) -> str:
        t = self.ticks
        return f"TelemetryBlock(rows={len(self)}, ticks={t[0] if len(t) else '-'}..{t[-1] if len(t) else '-'})"


class Device(Simulator):
    """An actuator driven by the real-time runner: a :class:`~vssea.Simulator` whose runs go to a backend.

    - ``backend``: ``"sim"`` (the simulated actuator of each scenario, in process), a
      :class:`Driver` object, or use :func:`connect` for a UDP device.
    - ``config``, ``map``, ``spring``: as for :class:`~vssea.Simulator` (the controller's actuator;
      ``spring`` only matters for the ``"sim"`` backend's plant).
    - ``calibration``: changes to the nominal calibration (``zero_counts`` [counts x 3],
      ``current_scale`` [A per wire A x 2], ``rad_per_count`` [rad x 3], ``gear_ratio``);
      :meth:`calibrate` replaces it with the complete calibration it finds.
    - ``limits``: changes to :func:`default_limits` (host safety limits).
    - ``homing``: changes to :func:`default_homing` (what :meth:`calibrate` uses).
    - ``device_config``: a :class:`DeviceConfig` (or its TOML path): the actuator (when ``config``
      is not given), the calibration, limits and homing of the file (unless given here), and the
      file :meth:`calibrate` saves into (``save=True``).
    - ``real_time``: pace on absolute 1 ms deadlines (default); False: free-run (virtual time,
      ``"sim"`` backend only makes sense).
    - ``max_consecutive_overruns``: overrun-or-missed ticks in a row that fault (0: never; default 10).
    - ``realtime_priority``: run the loop's thread under ``SCHED_FIFO`` at this priority (1 .. 99)
      so the OS cannot delay it by whole periods for other work (see docs/runner.md); refused
      without the privilege (``CAP_SYS_NICE``), and then the run goes on at normal priority. The
      result's ``summary["realtime"]`` (``fifo``, ``refused``, ``not_requested``) and
      ``summary["realtime_reason"]`` say how it ran. Default None: normal scheduling.
    - ``telemetry``: default callback for :meth:`run_spec` (see there); ``telemetry_interval`` s.
    - ``log_dir``: where logs of interrupted or aborted runs are saved (default: a
      ``vssea-device-logs`` folder in the temp directory).
    """

    def __init__(
        self,
        backend="sim",
        config: _core.ActuatorConfig | None = None,
        map=None,
        spring="map",
        *,
        calibration: Mapping | None = None,
        limits: Mapping | None = None,
        homing: Mapping | None = None,
        device_config: DeviceConfig | str | os.PathLike | None = None,
        real_time: bool = True,
        spin_us: float = 100.0,
        max_consecutive_overruns: int = 10,
        realtime_priority: int | None = None,
        telemetry: Callable[[TelemetryBlock], object] | None = None,
        telemetry_interval: float = 0.05,
        log_dir: str | os.PathLike | None = None,
        _period: float | None = None,
    ) -> None:
        dc = _device_config(device_config)
        if dc is not None:
            r = dc.resolve()
            config = _same_actuator(config, r["actuator"])
            calibration = calibration if calibration is not None else r["calibration"]
            limits = limits if limits is not None else dc.limits
            homing = homing if homing is not None else r["homing"]
        super().__init__(config, map=map, spring=spring)
        self.device_config = dc
        self._period = _period
        if not (backend == "sim" or isinstance(backend, Driver) or isinstance(backend, _UdpBackend)):
            raise TypeError(
                f"backend must be 'sim', a Driver (read(counts, currents), write(currents, enable)) or "
                f"vssea.device.connect(address); got {type(backend).__name__}"
            )
        self.backend = backend
        self.calibration = dict(calibration or {})
        self.limits = dict(limits or {})
        self.homing = dict(homing or {})
        self.real_time = bool(real_time)
        self.spin_us = float(spin_us)
        self.max_consecutive_overruns = int(max_consecutive_overruns)
        self.realtime_priority = realtime_priority
        self.telemetry = telemetry
        self.telemetry_interval = float(telemetry_interval)
        self.log_dir = os.fspath(log_dir) if log_dir is not None else os.path.join(tempfile.gettempdir(), "vssea-device-logs")

    def __repr__(self) -> str:
        return f"Device(backend={self._backend_name()!r}, real_time={self.real_time})"

    def _backend_name(self) -> str:
        if self.backend == "sim":
            return "sim"
        if isinstance(self.backend, _UdpBackend):
            return f"udp:{self.backend.address}"
        return f"driver:{type(self.backend).__name__}"

    def _calibration_json(self) -> str:
        base = json.loads(_core.default_calibration(self.config))
        for k, v in self.calibration.items():
            if k not in base:
                raise ScenarioError(f"calibration.{k}: unknown field; one of {', '.join(base)}")
            base[k] = v
        return json.dumps(_encode(base, "calibration"))

    def _limits_json(self, dt: float) -> str | None:
        if not self.limits:
            return None
        base = default_limits(self.config, dt)
        for k, v in self.limits.items():
            if k not in base:
                raise ScenarioError(f"limits.{k}: unknown field; one of {', '.join(base)}")
            base[k] = v
        return json.dumps(_encode(base, "limits"))

    def _homing_json(self, changes: Mapping) -> str:
        base = default_homing()
        for k, v in changes.items():
            if k not in base:
                raise ScenarioError(f"homing.{k}: unknown field; one of {', '.join(base)}")
            base[k] = v
        if base["toward"] not in ("max", "min"):
            raise ScenarioError(f"homing.toward = {base['toward']!r}: expected 'max' (rollers.max, the soft end) or 'min'")
        return json.dumps(_encode(base, "homing"))

    def run_spec(self, spec: Mapping, *, telemetry: Callable[[TelemetryBlock], object] | None = None, _stop=None) -> DeviceResult:
        """Run a scenario spec on the backend in real time (the controller, references and
        stiffness schedule of the spec; its load, wall and initial state are the world's: the
        ``"sim"`` backend simulates them, a device is where it is).

        ``telemetry(block)`` (default: the device's ``telemetry``) is called in this thread every
        ``telemetry_interval`` s with a :class:`TelemetryBlock` of the rows logged since the last
        call (also missed ones); an exception in it stops the run. Returns a
        :class:`DeviceResult` whatever the stop reason (a fault, a lost link, a driver exception
        are in its fault log); Ctrl-C raises :class:`RunInterrupted`, a telemetry exception
        :class:`RunAborted`, both after the safe stop, with the result saved.
        """
        plain = _encode(spec, "")
        if not isinstance(plain, dict):
            raise ScenarioError(f"a scenario spec is a mapping, got {type(spec).__name__}")
        dt = float(plain.get("dt", 1e-3))
        if self._period is not None and not math.isclose(dt, self._period, rel_tol=1e-9):
            raise ScenarioError(
                f"the scenario's dt = {dt} s differs from the device's link.period_us = {self._period * 1e6:g} µs: "
                f"run it with dt={self._period} or change the device configuration"
            )
        sim_backend = self.backend == "sim"
        needs_map = sim_backend and plain.get("spring", "map") == "map"
        if isinstance(self.backend, _UdpBackend) and not self.real_time:
            raise ScenarioError("a UDP device keeps its own time: real_time=False is only for the 'sim' backend and drivers")
        callback = telemetry if telemetry is not None else self.telemetry
        observer = None
        if callback is not None:

            def observer(block, _cb=callback):
                _cb(TelemetryBlock(block))

        if isinstance(self.backend, _UdpBackend):
            backend = (self.backend.address, self.backend.timeout)
        else:
            backend = self.backend
        data, summary, error = _core.run_device(
            self.config,
            self.map._raw if needs_map else None,
            json.dumps(plain),
            backend,
            None if sim_backend else self._calibration_json(),
            self.real_time,
            self.spin_us,
            self._limits_json(dt),
            self.max_consecutive_overruns,
            observer,
            self.telemetry_interval,
            _stop,
            self.realtime_priority,
        )
        rows = summary["rows"]
        data = data[:, :rows]
        channels = {name: data[i] for i, (name, _, _) in enumerate(RUN_CHANNELS)}
        driver_call = summary.get("driver_call")
        result = DeviceResult(
            data=data,
            channels=channels,
            summary=summary,
            spec=plain,
            backend=self._backend_name(),
            faults=_fault_log(channels, summary, error, driver_call, dt),
            error=error,
            link=summary.get("link"),
        )
        if error is None or driver_call is not None:
            return result
        path = self._save_aborted(result)
        if isinstance(error, KeyboardInterrupt):
            raise RunInterrupted(result, path) from error
        raise RunAborted(result, path) from error

    def _save_aborted(self, result: DeviceResult) -> str | None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        base = os.path.join(self.log_dir, f"run-{stamp}-{os.getpid()}-{id(result) % 10000:04d}")
        try:
            result.save(base, self.config)
        except (OSError, _core.VsseaError) as e:  # the log is still in the exception's .result
            print(f"vssea: could not save the run log to {base}: {e}", file=sys.stderr)
            return None
        return base + ".json"

    def stream(self, spec: Mapping) -> RunStream:
        """Run ``spec`` in a background thread and iterate over its :class:`TelemetryBlock`\\ s as
        they come: ``for block in (s := dev.stream(spec)): ...``; then ``s.result``. Leaving the
        loop early (``break``, an exception) stops the run safely."""
        return RunStream(self, spec)

    def calibrate(
        self,
        *,
        homing: Mapping | None = None,
        save: bool | str | os.PathLike = False,
        out: Callable[[str], object] | None = print,
        world: str | Mapping | None = None,
        encoder_offset: tuple[int, int, int] | None = None,
    ) -> CalibrationResult:
        """Guided calibration by the core (``vssea_core::control::calibrate``), with the loop in Rust and the
        GIL released, on this device's backend:

        1. preconditions for ``homing["rest_time"]`` s with the drivers enabled at zero current:
           fresh readings, the device enabled, no watchdog trip, no driver, encoder or e-stop fault,
           gear and link at rest (no load on the link: the spring is relaxed);
        2. gear and link zero at their present counts;
        3. roller homing: motor 2 at ``homing["current"]`` A toward the ``homing["toward"]`` end stop
           (backing off first if it starts there) until it stalls;
        4. motor-2 zero, so that ``x_r`` reads the stop's configured position; motor 2 left at zero
           current, disabled (the backend's safe stop ends every exit).

        ``homing`` changes :attr:`homing` for this call (see :func:`default_homing`). Each step is
        printed through ``out`` (None: quiet). On success the complete calibration replaces
        :attr:`calibration` (used by the following runs) and is returned with the report; ``save``
        (True: this device's configuration file; or a path) writes it into the device
        configuration's ``[calibration]``. A failure raises :class:`CalibrationError` with the
        core's plain-words reason (``.name``: its stable name); Ctrl-C stops it safely and raises.

        The ``"sim"`` backend calibrates the simulated actuator of ``world`` (an experiment name or a
        scenario spec; default at rest with the rollers at the soft end stop) whose encoders count
        from ``encoder_offset``; its runs simulate exact sensors and do not use the calibration.
        """
        say = out if out is not None else (lambda line: None)
        changes = dict(self.homing)
        changes.update(homing or {})
        homing_json = self._homing_json(changes)
        h = json.loads(homing_json)
        dt = self._period if self._period is not None else 1e-3
        world_json = map_raw = None
        if self.backend == "sim":
            if isinstance(world, str):
                plain = world_spec(self, experiment=world)
            else:
                plain = world_spec(self, spec=world)
            dt = float(plain.get("dt", dt))
            world_json = json.dumps(plain)
            map_raw = self.map._raw if plain.get("spring", "map") == "map" else None
        elif world is not None or encoder_offset is not None:
            raise ScenarioError("world and encoder_offset describe the simulated actuator: only for the 'sim' backend")
        if isinstance(self.backend, _UdpBackend):
            backend = (self.backend.address, self.backend.timeout)
        else:
            backend = self.backend
        say(
            f"calibrating {self._backend_name()}: preconditions, gear and link zero, roller homing toward the "
            f"{h['toward']} end stop at {h['current']:g} A (at most {h['timeout']:g} s)"
        )
        try:
            cal_json, report = _core.calibrate_device(
                self.config,
                backend,
                self._calibration_json(),
                homing_json,
                dt,
                self.real_time,
                world_json,
                map_raw,
                _offset(encoder_offset),
            )
        except CalibrationError as e:
            say(f"  failed ({e.name}): {e}")
            raise
        cal = json.loads(cal_json)
        z = report["zero_counts"]
        g, l = report["rest_speed"]
        say(
            f"step 1/4: preconditions held for {h['rest_time']:g} s: readings fresh, drivers enabled, no fault; "
            f"at rest (|w_g| <= {g:.3g}, |w_l| <= {l:.3g} rad/s, limit {h['rest_speed']:g})"
        )
        say(f"step 2/4: gear and link zero: motor-1 count {z[0]}, link count {z[1]}")
        backed = f"backed off {h['backoff'] * 1e3:g} mm first (it started at the stop), then " if report["backed_off"] else ""
        say(
            f"step 3/4: roller homing: {backed}travelled {report['travel'] * 1e3:.2f} mm to the {report['stop']} end stop "
            f"(motor-2 count {report['stop_counts']})"
        )
        say(
            f"step 4/4: motor-2 zero: count {z[2]}, so x_r reads {report['stop_position'] * 1e3:g} mm at the stop; "
            f"done in {report['duration']:.3f} s, motor 2 at zero current, disabled"
        )
        self.calibration = dict(cal)
        saved = None
        if save:
            saved = self._save_calibration(cal, None if save is True else save)
            say(f"saved the calibration into {saved}")
        return CalibrationResult(cal, report, saved)

    def _save_calibration(self, cal: dict, path) -> str:
        dc = self.device_config
        if dc is None:
            if path is None:
                raise ScenarioError("save=True needs a device configuration file (device_config=...); or give save=PATH")
            if not isinstance(self.backend, _UdpBackend):
                raise ScenarioError("save=PATH writes a device configuration for a UDP device; this device has no address")
            dc = DeviceConfig(
                self.backend.address,
                actuator=self.config,
                read_timeout_us=max(1, round(self.backend.timeout * 1e6)),
            )
            self.device_config = dc
        dc.calibration = cal
        return os.fspath(dc.to_toml(None if path is None else os.fspath(path)))


class RunStream:
    """Iterator over the telemetry of a run in a background thread (see :meth:`Device.stream`)."""

    def __init__(self, device: Device, spec: Mapping):
        self._q: queue.Queue = queue.Queue()
        self._stop = _core.StopFlag()
        self.result: DeviceResult | None = None
        self.error: BaseException | None = None

        def work():
            try:
                self.result = device.run_spec(spec, telemetry=self._q.put, _stop=self._stop)
            except BaseException as e:  # delivered to the iterating thread
                self.error = e
            finally:
                self._q.put(None)

        self._thread = threading.Thread(target=work, name="vssea-run-stream", daemon=True)
        self._thread.start()

    def __iter__(self) -> Iterator[TelemetryBlock]:
        try:
            while True:
                block = self._q.get()
                if block is None:
                    break
                yield block
        finally:
            self.stop()
        if self.error is not None:
            raise self.error

    def stop(self) -> None:
        """Stop the run (safe stop) and wait for it to end."""
        self._stop.set()
        self._thread.join()


# ---------------------------------------------------------------------------------------------
# UDP devices and calibration


class _UdpBackend:
    """A UDP device: its address and the host's read timeout (each run opens a fresh host socket)."""

    def __init__(self, address: str, timeout: float) -> None:
        from .protocol import parse_address

        parse_address(address)  # a bad port is named before anything is sent
        self.address = address
        self.timeout = timeout

    def __repr__(self) -> str:
        return f"udp:{self.address}"


def _device_config(dc) -> DeviceConfig | None:
    if dc is None or isinstance(dc, DeviceConfig):
        return dc
    if isinstance(dc, str | os.PathLike):
        return DeviceConfig.from_toml(os.fspath(dc))
    raise TypeError(f"device_config must be a vssea.DeviceConfig or the path of its TOML file, got {type(dc).__name__}")


def _same_actuator(config, actuator: _core.ActuatorConfig) -> _core.ActuatorConfig:
    """The device configuration's actuator; ``config``, if given too, must be the same."""
    if config is None:
        return actuator
    if not isinstance(config, _core.ActuatorConfig):
        config = _core.ActuatorConfig.from_toml(os.fspath(config))
    if config != actuator:
        raise DeviceConfigError(
            "the actuator given (config) differs from the device configuration's (actuator_file / [actuator]): give one of them"
        )
    return config


def connect(
    address: str | None = None,
    config: _core.ActuatorConfig | str | os.PathLike | None = None,
    device_config: DeviceConfig | str | os.PathLike | Mapping | None = None,
    **options,
) -> Device:
    """A :class:`Device` on the UDP device at ``address`` (``"HOST:PORT"``; ``vssea emulate`` or a
    bench box speaking ``docs/protocol.md``).

    - ``device_config``: a :class:`DeviceConfig` or the path of its TOML file: the actuator, the
      link (``address`` when none is given here, ``period_us``, ``read_timeout_us``), the
      calibration, limits and homing; :meth:`Device.calibrate` with ``save=True`` writes the new
      calibration back into that file. Or a dict ``{"calibration": {...}, "limits": {...},
      "link": {"timeout_ms": ms}}``: changes to the nominal calibration, to :func:`default_limits`,
      and the host's read timeout per tick (default 0.8 ms: below the 1 ms period, so a lost frame
      costs one stale tick, not an overrun).
    - ``config``: the actuator (an :class:`~vssea.ActuatorConfig` or a TOML path; default the
      paper prototype, or the device configuration's, which it must then equal).
    - ``options``: the other :class:`Device` options (``telemetry``, ``log_dir``, ``homing``, ...).

    Nothing is sent until a run or a calibration starts; each then announces the host with a
    disabling zero-current command and waits (up to 2 s) for the device's first frame.
    """
    if device_config is not None and not isinstance(device_config, Mapping):
        dc = _device_config(device_config)
        link = dc.link
        return Device(
            _UdpBackend(address or link["address"], link["read_timeout_us"] * 1e-6),
            config,
            device_config=dc,
            _period=link["period_us"] * 1e-6,
            **options,
        )
    if address is None:
        raise ScenarioError("connect() needs the device's address, or a device configuration with [link] address")
    if config is not None and not isinstance(config, _core.ActuatorConfig):
        config = _core.ActuatorConfig.from_toml(os.fspath(config))
    dc = dict(device_config or {})
    unknown = set(dc) - {"calibration", "limits", "link"}
    if unknown:
        raise ScenarioError(f"device_config: unknown section(s) {sorted(unknown)}; allowed: calibration, limits, link")
    link = dict(dc.get("link") or {})
    timeout_ms = link.pop("timeout_ms", 0.8)
    if link:
        raise ScenarioError(f"device_config.link: unknown key(s) {sorted(link)}; allowed: timeout_ms")
    if not (isinstance(timeout_ms, int | float) and math.isfinite(timeout_ms) and 0 < timeout_ms <= 10_000):
        raise ScenarioError(f"device_config.link.timeout_ms = {timeout_ms!r} is outside the allowed range (0, 10000]")
    options.setdefault("calibration", dc.get("calibration"))
    options.setdefault("limits", dc.get("limits"))
    return Device(_UdpBackend(address, timeout_ms * 1e-3), config, **options)


def simulated_driver(simulator: Simulator | None = None, spec: Mapping | None = None, experiment: str | None = None, **overrides):
    """A driver-shaped object (:class:`Driver`) backed by the core's simulated actuator of ``spec``
    or ``experiment`` (its plant, spring, sensors, load, wall and initial state): for testing and
    timing the Python-driver path without hardware. Every ``read`` / ``write`` is a Python call
    from the loop, exactly as for a user's driver."""
    sim = simulator if simulator is not None else Simulator()
    world = world_spec(sim, experiment, spec, **overrides)
    needs_map = world.get("spring", "map") == "map"
    return _core.SimulatedActuator(sim.config, sim.map._raw if needs_map else None, json.dumps(world))
