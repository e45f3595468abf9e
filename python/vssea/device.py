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
binds ``vssea_core::runner``); the calling thread wakes every ``telemetry_interval`` s to hand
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
from typing import Protocol, runtime_checkable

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
    "FaultEvent",
    "RunAborted",
    "RunInterrupted",
    "RunStream",
    "connect",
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
            dict(sensor_faults) if sensor_faults else None,
            dict(command_faults) if command_faults else None,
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
        """After the end: ``periods``, ``period`` (s), link ``stats``, ``watchdog_tripped``,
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

    def to_run(self, config: _core.ActuatorConfig | None = None):
        """As a :class:`vssea.results.Run` (``source`` = the backend; the summary in ``params["device"]``)."""
        from .results import Run

        meta = {k: v for k, v in self.summary.items() if k != "timing"}
        meta["timing"] = {k: v for k, v in self.timing.items() if k != "text"}
        meta["fault_log"] = [vars(f) for f in self.faults]
        if self.error is not None:
            meta["error"] = f"{type(self.error).__name__}: {self.error}"
        return Run(
            channels={n: np.array(a) for n, a in self.channels.items()},
            units=dict(_UNITS),
            descriptions=dict(_DOCS),
            params={"device": meta, "link": self.link or {}},
            spec=self.spec,
            config_toml=config.to_toml_string() if config is not None else "",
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
      :meth:`calibrate` sets ``zero_counts``.
    - ``limits``: changes to :func:`default_limits` (host safety limits).
    - ``real_time``: pace on absolute 1 ms deadlines (default); False: free-run (virtual time,
      ``"sim"`` backend only makes sense).
    - ``max_consecutive_overruns``: overrun-or-missed ticks in a row that fault (0: never; default 10).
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
        real_time: bool = True,
        spin_us: float = 100.0,
        max_consecutive_overruns: int = 10,
        telemetry: Callable[[TelemetryBlock], object] | None = None,
        telemetry_interval: float = 0.05,
        log_dir: str | os.PathLike | None = None,
    ) -> None:
        super().__init__(config, map=map, spring=spring)
        if not (backend == "sim" or isinstance(backend, Driver) or isinstance(backend, _UdpBackend)):
            raise TypeError(
                f"backend must be 'sim', a Driver (read(counts, currents), write(currents, enable)) or "
                f"vssea.device.connect(address); got {type(backend).__name__}"
            )
        self.backend = backend
        self.calibration = dict(calibration or {})
        self.limits = dict(limits or {})
        self.real_time = bool(real_time)
        self.spin_us = float(spin_us)
        self.max_consecutive_overruns = int(max_consecutive_overruns)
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

    def calibrate(self, **options):
        """Guided calibration of the encoder zeros (see :func:`calibrate`)."""
        return calibrate(self, **options)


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


def connect(
    address: str,
    config: _core.ActuatorConfig | str | os.PathLike | None = None,
    device_config: Mapping | None = None,
    **options,
) -> Device:
    """A :class:`Device` on the UDP device at ``address`` (``"HOST:PORT"``; ``vssea emulate`` or a
    bench box speaking ``docs/protocol.md``).

    - ``config``: the actuator (an :class:`~vssea.ActuatorConfig` or a TOML path; default the
      paper prototype): gains, encoder scales, limits.
    - ``device_config``: ``{"calibration": {...}, "limits": {...}, "link": {"timeout_ms": ms}}``:
      changes to the nominal calibration (``zero_counts``, ``current_scale``, ...), to
      :func:`default_limits`, and the host's read timeout per tick (default 0.8 ms: below the
      1 ms period, so a lost frame costs one stale tick, not an overrun).
    - ``options``: the other :class:`Device` options (``telemetry``, ``log_dir``, ...).

    Nothing is sent until a run or a calibration starts; each then announces the host with a
    disabling zero-current command and waits (up to 2 s) for the device's first frame.
    """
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


class CalibrationError(_core.VsseaError):
    """A calibration precondition does not hold; the message says which, in plain words."""


def _raw_samples(device: Device, seconds: float, out):
    """``(counts (n, 3) int64, status bits of the last sample)`` read from the backend with the drivers disabled."""
    from . import protocol as P

    if isinstance(device.backend, _UdpBackend):
        with P.Link(device.backend.address) as link:
            first = link.query(timeout=0.5)
            if first is None:
                raise CalibrationError(
                    f"no answer from the device at {device.backend.address} within 0.5 s: is it (or vssea emulate) "
                    "running at that address, and is no other host driving it?"
                )
            out(f"  the device answers: status {', '.join(first.status_names) or 'idle'}")
            frames = [first]
            deadline = time.monotonic() + seconds
            while time.monotonic() < deadline:
                f = link.receive(0.05)
                if f is not None:
                    frames.append(f)
        return np.array([f.counts for f in frames], dtype=np.int64), frames[-1].status
    counts, currents = np.zeros(3, np.int64), np.zeros(2)
    rows, status = [], 0
    n = max(1, round(seconds / 1e-3))
    for _ in range(n):
        s = device.backend.read(counts, currents)
        device.backend.write(np.zeros(2), False)
        status = 0 if s is None else int(s)
        rows.append(counts.copy())
    return np.array(rows), status


def calibrate(device: Device, *, seconds: float = 0.2, tolerance_counts: int = 2, out=print) -> dict:
    """Guided calibration of the encoder zeros, with the drivers disabled throughout.

    Steps (each printed through ``out`` in plain words; a failed precondition raises
    :class:`CalibrationError` saying why and what to do):

    1. contact the backend (UDP: a status query; a driver: one read);
    2. check it is safe: no e-stop, no driver or encoder fault, the watchdog not latched;
    3. check the actuator is at rest: over ``seconds`` s no encoder moves more than
       ``tolerance_counts`` counts (a moving or loaded link would give a wrong zero);
    4. take the present motor-1 and link counts as zero (gear and link at 0 rad) into
       ``device.calibration["zero_counts"]``; the motor-2 zero is kept as configured.

    Roller homing against an end stop (driving motor 2 slowly until the stop) needs the core's
    calibration routine (``vssea_core::calibrate``), which is not available yet; until then the
    motor-2 zero comes from ``calibration={"zero_counts": [.., .., c]}``. Returns a report dict.
    The ``"sim"`` backend needs no calibration (the simulation counts from zero).
    """
    from . import protocol as P

    if device.backend == "sim":
        out("simulated actuator: the nominal calibration is exact; nothing to do")
        return {"zero_counts": [0, 0, 0], "changed": False}
    out(f"calibrating {device._backend_name()} (drivers disabled throughout)")
    out("step 1/4: contacting the device")
    try:
        counts, status = _raw_samples(device, seconds, out)
    except CalibrationError:
        raise
    except Exception as e:
        raise CalibrationError(f"the driver failed while reading: {type(e).__name__}: {e}") from e
    out("step 2/4: checking it is safe to calibrate")
    names = P.status_names(status)
    for bad, why in (
        ("estop", "the emergency stop is engaged: release it once the actuator is clear"),
        ("driver_fault_m1", "driver 1 reports a fault: check its supply and error LED"),
        ("driver_fault_m2", "driver 2 reports a fault: check its supply and error LED"),
        ("encoder_fault", "an encoder reports an error: check its cable"),
        (
            "watchdog_tripped",
            "the device watchdog is latched from an earlier run: check the actuator, then clear it "
            "(vssea.protocol.Link(address).reset_watchdog())",
        ),
    ):
        if bad in names:
            out(f"  failed: {why}")
            raise CalibrationError(why)
    out("step 3/4: checking the actuator is at rest")
    spread = counts.max(axis=0) - counts.min(axis=0)
    for i, name in enumerate(("motor-1", "link", "motor-2")):
        if spread[i] > tolerance_counts:
            why = (
                f"the {name} encoder moved by {int(spread[i])} counts in {seconds:g} s (allowed {tolerance_counts}): "
                "hold the link still and remove any load, then calibrate again"
            )
            out(f"  failed: {why}")
            raise CalibrationError(why)
    zero = list(json.loads(_core.default_calibration(device.config))["zero_counts"])
    zero = list(device.calibration.get("zero_counts", zero))
    now = counts[-1]
    zero[0], zero[1] = int(now[0]), int(now[1])
    device.calibration["zero_counts"] = zero
    out(
        f"step 4/4: gear and link at 0 rad: zero counts motor 1 {zero[0]}, link {zero[1]}; motor 2 kept at "
        f"{zero[2]} (roller homing needs the core's calibration, not available yet)"
    )
    return {"zero_counts": zero, "changed": True, "samples": len(counts), "spread_counts": spread.tolist()}


def simulated_driver(simulator: Simulator | None = None, spec: Mapping | None = None, experiment: str | None = None, **overrides):
    """A driver-shaped object (:class:`Driver`) backed by the core's simulated actuator of ``spec``
    or ``experiment`` (its plant, spring, sensors, load, wall and initial state): for testing and
    timing the Python-driver path without hardware. Every ``read`` / ``write`` is a Python call
    from the loop, exactly as for a user's driver."""
    sim = simulator if simulator is not None else Simulator()
    world = world_spec(sim, experiment, spec, **overrides)
    needs_map = world.get("spring", "map") == "map"
    return _core.SimulatedActuator(sim.config, sim.map._raw if needs_map else None, json.dumps(world))
