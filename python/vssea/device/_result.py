"""Results of device runs: the log (:class:`DeviceResult`), its fault log (built by the core's
run manager, :class:`FaultEvent`), telemetry blocks and the exceptions that carry a partial
result (:class:`RunInterrupted`, :class:`RunAborted`, :class:`RunFaulted`).

SI units and radians; times in s.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .. import _core
from ..results import unique_base  # noqa: F401  (the one naming helper; re-exported for the device code)

#: Every run-log channel, in row order: ``(name, unit, description)``. Names shared with
#: :data:`vssea.CHANNELS` mean the same thing (``meas_q_l``, ``ref``, ``error``, ``tau_m``, ...).
RUN_CHANNELS: tuple[tuple[str, str, str], ...] = tuple(tuple(c) for c in _core.RUN_CHANNELS)
#: Host safety faults: ``(code, name, description)``; the ``safety_fault`` channel holds the code.
SAFETY_FAULTS: tuple[tuple[int, str, str], ...] = tuple(tuple(f) for f in _core.SAFETY_FAULTS)
_UNITS = {n: u for n, u, _ in RUN_CHANNELS}
_DOCS = {n: d for n, _, d in RUN_CHANNELS}
_INDEX = {n: i for i, (n, _, _) in enumerate(RUN_CHANNELS)}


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
    ``"stop"`` (the stop flag: Ctrl-C, or an exception)."""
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
    ``missed``, ``overruns``, ``stale_reads``, ``stop`` (``completed``, ``done``,
    ``controller_failed``, ``stop_flag``, ``fault``, ``backend``, ``observer``), ``stop_reason``,
    ``fault``, ``fault_reason``, ``stop_tick``, ``elapsed`` (s, on the run's clock), ``clock``
    (``wall``, ``stepped``), ``virtual_time``, ``stop_confirmed`` (whether the device reported its
    drivers disabled after the safe stop; None when the backend cannot say), ``realtime``,
    ``realtime_reason``, ``backend_error``, ``fault_log`` (the core's events), ``timing``."""
    spec: dict
    """The scenario spec that was run."""
    backend: str
    """``"sim"``, ``"udp:HOST:PORT"`` or ``"driver:<class name>"``."""
    faults: tuple[FaultEvent, ...] = ()
    """The fault log, in tick order."""
    error: BaseException | None = field(default=None, repr=False)
    """The exception that ended the run (Ctrl-C, the telemetry callback, the driver), if any."""
    link: dict | None = None
    """The host side's UDP link counters (``vssea_core::link::LinkStats``: ``sent``, ``received``,
    ``bad_crc``, ``rejected``, ``dropped``, ``missed``, ``superseded``, ``send_errors``, ``refused``,
    ``steps_sent``, ``steps_received``, ``peer_timeouts``, ``bad_mac``, ``jumped``, ...), with
    ``device_status`` and ``device_watchdog_us`` (the device's answer to a watchdog request)."""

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
        from ..results import Run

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


def fault_log(summary: dict, error: BaseException | None, driver_call: str | None, dt: float) -> tuple[FaultEvent, ...]:
    """The run's fault log: the core's events (safety, control flags, backend, stop flag) with
    the Python side's words added where it knows more (the driver's exception, Ctrl-C)."""
    events = []
    for e in summary.get("fault_log", ()):
        reason = e["reason"]
        if e["name"] == "driver_error" and error is not None and driver_call is not None:
            reason = f"the driver's {driver_call}() raised {type(error).__name__}: {error}"
        events.append(FaultEvent(e["tick"], e["t"], e["kind"], e["name"], reason, e["ticks"]))
    if error is not None and driver_call is None:
        k = int(summary["rows"])
        name = "interrupted" if isinstance(error, KeyboardInterrupt) else "exception"
        events.append(FaultEvent(k, k * dt, "stop", name, f"{type(error).__name__}: {error}".rstrip(": ")))
    if summary.get("fault_log_dropped"):
        k = int(summary["rows"])
        events.append(
            FaultEvent(k, k * dt, "stop", "fault_log_full", f"{summary['fault_log_dropped']} later events were not kept")
        )
    return tuple(sorted(events, key=lambda e: e.tick))


class RunFaulted(_core.VsseaError):
    """A run ended on a safety fault, a backend error (a lost link, a driver that raised) or a
    failed controller: the backend was stopped safely; ``.result`` holds the partial log (also
    saved to ``.path``), ``.result.faults`` says what happened. Pass ``raise_on_fault=False`` to
    :class:`Device` to get the result back instead."""

    def __init__(self, result: DeviceResult, path: str | None):
        s = result.summary
        at = f"at tick {s['stop_tick']}" if s.get("stop_tick") is not None else "before its first tick"
        super().__init__(
            f"run stopped {at} ({s['stop']}): {s['stop_reason']}; zero current sent"
            f"{'' if s.get('stop_confirmed') is not False else ' (the device did not confirm it)'}; log saved to {path}"
        )
        self.result, self.path = result, path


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
