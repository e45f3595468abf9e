"""The device: a :class:`~vssea.Simulator` whose runs go through the core's run manager to a
backend (the simulated actuator, a UDP device, a user driver), and the guided calibration.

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
from collections.abc import Callable, Iterator, Mapping
from typing import NamedTuple

from .. import _core
from ..simulation import ScenarioError, Simulator, _encode
from ._driver import Driver
from ._emulator import _offset, world_spec
from ._result import RUN_CHANNELS, DeviceResult, RunAborted, RunFaulted, RunInterrupted, TelemetryBlock, fault_log, unique_base

DeviceConfig = _core.DeviceConfig
DeviceConfigError = _core.DeviceConfigError
CalibrationError = _core.CalibrationError


def default_limits(config: _core.ActuatorConfig | None = None, dt: float = 1e-3) -> dict:
    """The host safety limits of ``config`` at control period ``dt`` (s): ``max_deflection`` rad,
    ``max_link_speed`` rad/s, ``max_current`` [A, A], ``measured_current_tolerance`` (fraction),
    ``roller_min`` / ``roller_max`` m, ``max_encoder_jump`` [counts per tick x 3],
    ``max_missed_reads`` (consecutive stale readings before ``link_lost``)."""
    cfg = config if config is not None else _core.ActuatorConfig.paper_prototype()
    return _core.default_limits(cfg, dt)


def default_homing() -> dict:
    """The core's default calibration settings (``vssea_core::control::calibrate::HomingOptions``):
    ``toward`` (``"max"``: the soft end stop ``rollers.max``, or ``"min"``), ``current`` A (motor 2
    while homing), ``stall_speed`` rad/s and ``stall_time`` s (the stop is reached), ``move_timeout``
    s (no motion -> back off once, then fail), ``min_motion`` m, ``backoff`` m, ``rest_time`` s and
    ``rest_speed`` rad/s (the at-rest check), ``timeout`` s (the whole procedure)."""
    return _core.default_homing()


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
    summary: dict | None = None
    """The calibration run's summary (the run manager's: counts, stop, fault log, timing)."""


def experiment_spec(simulator: Simulator, name: str, **overrides) -> dict:
    """The scenario spec :meth:`Simulator.experiment` runs for ``name`` (nothing is run)."""
    from ._emulator import experiment_spec as spec

    return spec(simulator, name, **overrides)


_CLOCKS = ("wall", "stepped")


def _clock(clock: str) -> str:
    if clock not in _CLOCKS:
        raise ScenarioError(f"clock = {clock!r}: expected 'wall' (real time, absolute deadlines) or 'stepped' (virtual time)")
    return clock


class Device(Simulator):
    """An actuator driven by the core's run manager: a :class:`~vssea.Simulator` whose runs go to a backend.

    - ``backend``: ``"sim"`` (the simulated actuator of each scenario, in process), a
      :class:`Driver` object, or use :func:`connect` for a UDP device.
    - ``config``, ``map``, ``spring``: as for :class:`~vssea.Simulator` (the controller's actuator;
      ``spring`` only matters for the ``"sim"`` backend's plant).
    - ``calibration``: changes to the nominal calibration (``zero_counts`` [counts x 3],
      ``current_scale`` [A per wire A x 2], ``rad_per_count`` [rad x 3], ``gear_ratio``);
      :meth:`calibrate` replaces it with the complete calibration it finds.
    - ``limits``: changes to :func:`default_limits` (host safety limits; the core overlays them).
    - ``homing``: changes to :func:`default_homing` (what :meth:`calibrate` uses).
    - ``device_config``: a :class:`DeviceConfig` (or its TOML path): the actuator (when ``config``
      is not given), the calibration, limits and homing of the file (unless given here), and the
      file :meth:`calibrate` saves into (``save=True``).
    - ``clock``: ``"wall"`` (default: absolute deadlines in real time) or ``"stepped"`` (virtual
      time: the same bits under any load; a UDP device must run on the stepped link clock too).
      ``peer_timeout`` s: on the stepped clock, how long a silent device is waited for before it
      counts as gone (a liveness bound, never a result).
    - ``max_consecutive_overruns``: overrun-or-missed ticks in a row that fault (0: never; default
      the limits', 10); the same as ``limits={"max_consecutive_overruns": n}``.
    - ``realtime_priority``: run the loop's thread under ``SCHED_FIFO`` at this priority (1 .. 99)
      so the OS cannot delay it by whole periods for other work (see docs/runner.md); refused
      without the privilege (``CAP_SYS_NICE``), and then the run goes on at normal priority. The
      result's ``summary["realtime"]`` (``fifo``, ``refused``, ``not_requested``) and
      ``summary["realtime_reason"]`` say how it ran. Default None: normal scheduling.
    - ``telemetry``: default callback for :meth:`run_spec` (see there); ``telemetry_interval`` s.
    - ``log_dir``: where the logs of runs that did not complete are saved (default: a
      ``vssea-device-logs`` folder in the temp directory); never over an earlier log.
    - ``raise_on_fault``: a run that ends on a fault raises :class:`RunFaulted` carrying the
      partial result (default); False returns the :class:`DeviceResult`.
    - ``wire_precision``: the ``"sim"`` backend rounds the currents to the wire protocol's f32 each
      way, as the same simulated actuator behind ``vssea emulate`` sees them (so the two runs give
      the same bits on the stepped clock). Default False.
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
        clock: str = "wall",
        peer_timeout: float = 10.0,
        spin_us: float = 100.0,
        max_consecutive_overruns: int | None = None,
        realtime_priority: int | None = None,
        telemetry: Callable[[TelemetryBlock], object] | None = None,
        telemetry_interval: float = 0.05,
        log_dir: str | os.PathLike | None = None,
        raise_on_fault: bool = True,
        wire_precision: bool = False,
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
        self.clock = _clock(clock)
        self.peer_timeout = float(peer_timeout)
        self.spin_us = float(spin_us)
        self.max_consecutive_overruns = None if max_consecutive_overruns is None else int(max_consecutive_overruns)
        self.realtime_priority = realtime_priority
        self.telemetry = telemetry
        self.telemetry_interval = float(telemetry_interval)
        self.log_dir = os.fspath(log_dir) if log_dir is not None else os.path.join(tempfile.gettempdir(), "vssea-device-logs")
        self.raise_on_fault = bool(raise_on_fault)
        self.wire_precision = bool(wire_precision)

    def __repr__(self) -> str:
        return f"Device(backend={self._backend_name()!r}, clock={self.clock!r})"

    def _backend_name(self) -> str:
        if self.backend == "sim":
            return "sim"
        if isinstance(self.backend, _UdpBackend):
            return f"udp:{self.backend.address}"
        return f"driver:{type(self.backend).__name__}"

    def _backend_arg(self):
        if isinstance(self.backend, _UdpBackend):
            b = self.backend
            return {"address": b.address, "read_timeout": b.timeout, "key": b.key, "watchdog_timeout_us": b.watchdog_timeout_us}
        return self.backend

    def run_spec(self, spec: Mapping, *, telemetry: Callable[[TelemetryBlock], object] | None = None, _stop=None) -> DeviceResult:
        """Run a scenario spec on the backend (the controller, references and stiffness schedule of
        the spec; its load, wall and initial state are the world's: the ``"sim"`` backend
        simulates them, a device is where it is).

        ``telemetry(block)`` (default: the device's ``telemetry``) is called in this thread every
        ``telemetry_interval`` s with a :class:`TelemetryBlock` of the rows logged since the last
        call (also missed ones); an exception in it stops the run. Returns a
        :class:`DeviceResult` when the run completes; a safety fault, a lost link, a driver
        exception raise :class:`RunFaulted` (unless ``raise_on_fault=False``), Ctrl-C
        :class:`RunInterrupted`, a telemetry exception :class:`RunAborted`: each after the safe
        stop, with the partial result saved and in ``.result``.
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
        callback = telemetry if telemetry is not None else self.telemetry
        observer = None
        if callback is not None:

            def observer(block, _cb=callback):
                _cb(TelemetryBlock(block))

        data, summary, error = _core.run_device(
            self.config,
            self.map._raw if needs_map else None,
            json.dumps(plain),
            self._backend_arg(),
            None if sim_backend else self.calibration,
            self.clock,
            self.spin_us,
            self.limits or None,
            self.max_consecutive_overruns,
            observer,
            self.telemetry_interval,
            _stop,
            self.realtime_priority,
            self.peer_timeout,
            self.wire_precision,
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
            faults=fault_log(summary, error, driver_call, dt),
            error=error,
            link=summary.get("link"),
        )
        if error is not None and driver_call is None:
            path = self._save(result, "interrupted" if isinstance(error, KeyboardInterrupt) else "aborted")
            if isinstance(error, KeyboardInterrupt):
                raise RunInterrupted(result, path) from error
            raise RunAborted(result, path) from error
        if self.raise_on_fault and summary["stop"] in ("fault", "backend", "controller_failed"):
            path = self._save(result, "faulted")
            raise RunFaulted(result, path) from error
        return result

    def _save(self, result: DeviceResult, why: str) -> str | None:
        base = unique_base(self.log_dir, f"run-{why}")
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
        """Guided calibration by the core (``vssea_core::control::calibrate``), hosted by the run
        manager with the loop in Rust and the GIL released, on this device's backend and clock:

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
        core's plain-words reason (``.name``: its stable name; a watchdog trip says whether it was
        there before or happened during the calibration); Ctrl-C stops it safely and raises.

        The ``"sim"`` backend calibrates the simulated actuator of ``world`` (an experiment name or a
        scenario spec; default at rest with the rollers at the soft end stop) whose encoders count
        from ``encoder_offset``; its runs simulate exact sensors and do not use the calibration.
        """
        say = out if out is not None else (lambda line: None)
        changes = dict(self.homing)
        changes.update(homing or {})
        h = _core.homing_settings(changes or None)  # the core's merge, checked, as the run uses it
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
        say(
            f"calibrating {self._backend_name()}: preconditions, gear and link zero, roller homing toward the "
            f"{h['toward']} end stop at {h['current']:g} A (at most {h['timeout']:g} s)"
        )
        try:
            cal, report, summary = _core.calibrate_device(
                self.config,
                self._backend_arg(),
                self.calibration or None,
                changes or None,
                dt,
                self.clock,
                world_json,
                map_raw,
                _offset(encoder_offset),
                None,
                0.05,
                self.limits or None,
                self.peer_timeout,
            )
        except CalibrationError as e:
            say(f"  failed ({e.name}): {e}")
            raise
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
        return CalibrationResult(cal, report, saved, summary)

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
    """A UDP device: its address, the host's read timeout (s), the link key (64 hex digits or
    None) and the watchdog timeout to ask the device for (µs or None). Each run opens a fresh
    host socket."""

    def __init__(self, address: str, timeout: float, key: str | None = None, watchdog_timeout_us: int | None = None) -> None:
        from ..protocol import parse_address

        parse_address(address)  # a bad port is named before anything is sent
        self.address = address
        self.timeout = timeout
        self.key = key
        self.watchdog_timeout_us = watchdog_timeout_us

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


def _read_key(key: str | None, key_file: str | os.PathLike | None) -> str | None:
    if key is not None and key_file is not None:
        raise ScenarioError("give key or key_file, not both")
    if key_file is not None:
        with open(key_file) as f:
            key = f.read().strip()
    return key


def connect(
    address: str | None = None,
    config: _core.ActuatorConfig | str | os.PathLike | None = None,
    device_config: DeviceConfig | str | os.PathLike | Mapping | None = None,
    *,
    key: str | None = None,
    key_file: str | os.PathLike | None = None,
    watchdog_timeout_us: int | None = None,
    **options,
) -> Device:
    """A :class:`Device` on the UDP device at ``address`` (``"HOST:PORT"``; ``vssea emulate`` or a
    bench box speaking ``docs/protocol.md``).

    - ``device_config``: a :class:`DeviceConfig` or the path of its TOML file: the actuator, the
      link (``address`` when none is given here, ``period_us``, ``read_timeout_us``), the
      calibration, limits and homing; :meth:`Device.calibrate` with ``save=True`` writes the new
      calibration back into that file. Or a dict ``{"calibration": {...}, "limits": {...},
      "link": {"read_timeout_us": µs}}``: changes to the nominal calibration, to
      :func:`default_limits`, and the link (the file's ``[link]`` keys; ``read_timeout_us``: how
      long a read waits for the device's frame on the wall clock, default 800 µs: below the 1 ms
      period, so a lost frame costs one stale tick, not an overrun).
    - ``clock``: ``"wall"`` (default) or ``"stepped"`` (the device must run on the stepped link
      clock: ``vssea emulate --clock stepped``); see :class:`Device`.
    - ``key`` (64 hex digits) or ``key_file``: the link's shared key; every frame is then
      authenticated and only authenticated frames are taken (default: the device
      configuration's ``link.key`` / ``link.key_file``, or none).
    - ``watchdog_timeout_us``: ask the device for this watchdog timeout at the start of each
      session (a busy PC stalls its host for tens of ms; the device's 5 ms default then trips);
      the run does not start if the device keeps another. Default: the device configuration's
      ``link.watchdog_timeout_us``, or leave the device's.
    - ``config``: the actuator (an :class:`~vssea.ActuatorConfig` or a TOML path; default the
      paper prototype, or the device configuration's, which it must then equal).
    - ``options``: the other :class:`Device` options (``telemetry``, ``log_dir``, ``homing``, ...).

    Nothing is sent until a run or a calibration starts; each then announces the host with a
    disabling zero-current command: on the wall clock it waits for the device's first frame (up
    to 2 s, resending the announce every 50 ms), on the stepped clock it runs period 0 (up to
    ``peer_timeout`` s).
    """
    key = _read_key(key, key_file)
    if device_config is not None and not isinstance(device_config, Mapping):
        dc = _device_config(device_config)
        link = dc.link
        resolved = dc.resolve()
        wd = watchdog_timeout_us if watchdog_timeout_us is not None else link.get("watchdog_timeout_us")
        return Device(
            _UdpBackend(address or link["address"], link["read_timeout_us"] * 1e-6, key or resolved["key"], wd),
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
    timeout_us = link.pop("read_timeout_us", 800)
    if link:
        raise ScenarioError(f"device_config.link: unknown key(s) {sorted(link)}; allowed: read_timeout_us")
    if not (isinstance(timeout_us, int | float) and math.isfinite(timeout_us) and 1 <= timeout_us <= 1e6):
        raise ScenarioError(f"device_config.link.read_timeout_us = {timeout_us!r} is outside the allowed range [1, 1e6]")
    options.setdefault("calibration", dc.get("calibration"))
    options.setdefault("limits", dc.get("limits"))
    return Device(_UdpBackend(address, timeout_us * 1e-6, key, watchdog_timeout_us), config, **options)
