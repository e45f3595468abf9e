"""The device wire protocol (version 1) from Python, for tools: frames in and out as plain objects.

The Rust core (``vssea_core::link::protocol``) is the one implementation; :func:`encode` and :func:`decode`
call it, so a frame made here is byte for byte what the runner and the emulator send. The layout,
the sequencing rules, the watchdog and the timing are in ``docs/protocol.md``.

Units: currents in wire amperes (A; the calibration's ``current_scale`` maps them to motor A),
timestamps in µs on the sender's monotonic clock, encoder counts after x4 quadrature decoding.

Example::

    from vssea import protocol
    data = protocol.encode(protocol.CommandFrame(seq=1, currents=(0.5, 0.0), enable=True))
    protocol.decode(data)          # CommandFrame(seq=1, timestamp_us=0, currents=(0.5, 0.0), enable=True)

:class:`Link` is a small pure-Python UDP client of a device (or of ``vssea emulate``): enough to
query its status, send set-points or clear a latched watchdog by hand.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Mapping
from dataclasses import dataclass

from . import _core
from ._core import ProtocolError

__all__ = [
    "COMMAND_FLAG_BITS",
    "CURRENT_BOUND",
    "DEFAULT_WATCHDOG_US",
    "DEVICE_STATUS_BITS",
    "FRAME_TYPES",
    "MAX_FRAME_LEN",
    "VERSION",
    "CommandFrame",
    "Config",
    "Link",
    "ProtocolError",
    "Release",
    "SensorFrame",
    "Step",
    "WatchdogReset",
    "decode",
    "encode",
    "hexdump",
    "parse_address",
    "decode_dict",
    "status_names",
]

#: Protocol version spoken here.
VERSION: int = _core.PROTOCOL_VERSION
#: ``(name, type code, frame bytes)`` of every message type.
FRAME_TYPES: tuple[tuple[str, int, int], ...] = tuple(tuple(t) for t in _core.FRAME_TYPES)
#: ``(name, bit)`` of the device status bits of a sensor frame.
DEVICE_STATUS_BITS: tuple[tuple[str, int], ...] = tuple(tuple(b) for b in _core.DEVICE_STATUS_BITS)
#: ``(name, bit)`` of the command flags.
COMMAND_FLAG_BITS: tuple[tuple[str, int], ...] = tuple(tuple(b) for b in _core.COMMAND_FLAG_BITS)
#: Largest magnitude of a current on the wire, A (a sanity bound of the format, not a driver limit).
CURRENT_BOUND: float = _core.CURRENT_BOUND
#: Default device watchdog timeout, µs.
DEFAULT_WATCHDOG_US: int = _core.DEFAULT_WATCHDOG_US
#: Longest frame, bytes (a sensor frame).
MAX_FRAME_LEN: int = _core.MAX_FRAME_LEN

_ENABLE = dict(COMMAND_FLAG_BITS)["enable"]


def status_names(bits: int) -> tuple[str, ...]:
    """The names of the device status bits set in ``bits``."""
    return tuple(name for name, bit in DEVICE_STATUS_BITS if bits & bit)


@dataclass(frozen=True)
class SensorFrame:
    """One sensor sample, device -> host (type 1)."""

    seq: int
    """Device sequence number (u32, +1 per frame sent)."""
    counts: tuple[int, int, int]
    """Encoder counts ``(motor 1 shaft, link, motor 2 shaft)`` after x4 decoding (i64)."""
    currents: tuple[float, float] = (0.0, 0.0)
    """Measured currents ``(motor 1, motor 2)``, wire A (f32 on the wire)."""
    command_seq: int = 0
    """Sequence number of the last command the device applied (0: none yet)."""
    status: int = 0
    """Device status bits (:data:`DEVICE_STATUS_BITS`)."""
    timestamp_us: int = 0
    """Device clock, µs."""

    @property
    def status_names(self) -> tuple[str, ...]:
        """The names of the status bits set."""
        return status_names(self.status)


@dataclass(frozen=True)
class CommandFrame:
    """Current set-points for the next device tick, host -> device (type 2)."""

    seq: int
    """Host sequence number (u32; the device drops frames not newer than the last it took)."""
    currents: tuple[float, float] = (0.0, 0.0)
    """Set-points ``(motor 1, motor 2)``, wire A, finite, within +-:data:`CURRENT_BOUND`."""
    enable: bool = False
    """Enable the drivers and apply the set-points (False: zero current, drivers off)."""
    timestamp_us: int = 0
    """Host clock, µs."""


@dataclass(frozen=True)
class WatchdogReset:
    """Clear a latched device watchdog trip, host -> device (type 3, no payload)."""

    seq: int
    timestamp_us: int = 0


@dataclass(frozen=True)
class Step:
    """The stepped link clock, both directions (type 4): host -> device "run period ``period``"
    (everything it had to say before it was sent), device -> host "period ``period``'s sample
    phase is over". Carries the sender's next sequence number without taking it."""

    seq: int
    period: int
    timestamp_us: int = 0


@dataclass(frozen=True)
class Release:
    """The host ends its session, host -> device (type 5, no payload)."""

    seq: int
    timestamp_us: int = 0


@dataclass(frozen=True)
class Config:
    """The device watchdog's timeout, µs (type 6): host -> device asks for it (taken only while the
    drivers are disabled), device -> host answers with the timeout in force."""

    seq: int
    watchdog_timeout_us: int
    timestamp_us: int = 0


Frame = SensorFrame | CommandFrame | WatchdogReset | Step | Release | Config


def _to_dict(frame) -> dict:
    if isinstance(frame, Mapping):
        return dict(frame)
    if isinstance(frame, SensorFrame):
        return {
            "type": "sensors",
            "seq": frame.seq,
            "timestamp_us": frame.timestamp_us,
            "counts": list(frame.counts),
            "currents": list(frame.currents),
            "command_seq": frame.command_seq,
            "status": frame.status,
        }
    if isinstance(frame, CommandFrame):
        return {
            "type": "command",
            "seq": frame.seq,
            "timestamp_us": frame.timestamp_us,
            "currents": list(frame.currents),
            "flags": _ENABLE if frame.enable else 0,
        }
    if isinstance(frame, WatchdogReset):
        return {"type": "watchdog_reset", "seq": frame.seq, "timestamp_us": frame.timestamp_us}
    if isinstance(frame, Step):
        return {"type": "step", "seq": frame.seq, "timestamp_us": frame.timestamp_us, "period": frame.period}
    if isinstance(frame, Release):
        return {"type": "release", "seq": frame.seq, "timestamp_us": frame.timestamp_us}
    if isinstance(frame, Config):
        return {
            "type": "config",
            "seq": frame.seq,
            "timestamp_us": frame.timestamp_us,
            "watchdog_timeout_us": frame.watchdog_timeout_us,
        }
    raise TypeError(f"expected a SensorFrame, CommandFrame, WatchdogReset, Step, Release or dict, got {type(frame).__name__}")


def encode(frame: Frame | Mapping, key: str | None = None) -> bytes:
    """The wire bytes of ``frame`` (a frame object, or the dict form of :func:`decode_dict`),
    authenticated with ``key`` (the link's shared key, 64 hex digits) if one is given.

    Raises :class:`ProtocolError` naming the field (a non-finite or out-of-range current, a
    sequence number outside u32, reserved bits).
    """
    return _core.encode_frame(_to_dict(frame), key)


def decode_dict(data: bytes, key: str | None = None) -> dict:
    """One datagram -> the frame as a plain dict (``type``, ``seq``, ``timestamp_us``, payload fields)."""
    return _core.decode_frame(bytes(data), key)


def decode(data: bytes, key: str | None = None) -> Frame:
    """One datagram (exactly one frame) -> a frame object; with ``key``, its MAC must check.

    Raises :class:`ProtocolError` with the reason (bad magic, version, truncated, trailing bytes,
    bad CRC, unknown type, authentication, payload length, values), checked in that order.
    """
    d = decode_dict(data, key)
    kind = d["type"]
    if kind == "sensors":
        return SensorFrame(
            seq=d["seq"],
            timestamp_us=d["timestamp_us"],
            counts=tuple(d["counts"]),
            currents=tuple(d["currents"]),
            command_seq=d["command_seq"],
            status=d["status"],
        )
    if kind == "command":
        return CommandFrame(
            seq=d["seq"], timestamp_us=d["timestamp_us"], currents=tuple(d["currents"]), enable=bool(d["flags"] & _ENABLE)
        )
    if kind == "step":
        return Step(seq=d["seq"], period=d["period"], timestamp_us=d["timestamp_us"])
    if kind == "release":
        return Release(seq=d["seq"], timestamp_us=d["timestamp_us"])
    if kind == "config":
        return Config(seq=d["seq"], watchdog_timeout_us=d["watchdog_timeout_us"], timestamp_us=d["timestamp_us"])
    return WatchdogReset(seq=d["seq"], timestamp_us=d["timestamp_us"])


def parse_address(address: str, default_port: int = 5005) -> tuple[str, int]:
    """``"host:port"`` (or ``"host"``) -> ``(host, port)``; raises :class:`ProtocolError` on a bad port."""
    host, sep, port = address.rpartition(":")
    if not sep:
        return address, default_port
    try:
        p = int(port)
    except ValueError:
        raise ProtocolError(f"address {address!r}: port {port!r} is not a number") from None
    if not 0 <= p <= 65535:
        raise ProtocolError(f"address {address!r}: port {p} is outside [0, 65535]")
    return host.strip("[]"), p


class Link:
    """A pure-Python UDP client of a device: send frames, receive sensor frames.

    It keeps its own sequence counter, starting at 1 like every host: a frame from a new sender
    address starts a new host session on the device (its sequence check starts afresh) once no
    other host holds one: a session is the host's until it releases it (:meth:`release`) or falls
    silent for the device's session timeout (0.5 s for ``vssea emulate``; on the stepped clock
    until its peer timeout), and frames from other addresses meanwhile are dropped. Sending a
    disabling command (:meth:`query`) is how to read the status without enabling anything; a
    latched watchdog trip stays latched until :meth:`reset_watchdog`. ``key``: the link's shared
    key (64 hex digits) when the device authenticates its frames.

    Against a device on the stepped link clock (``vssea emulate --clock stepped``) the device runs
    a period only when asked: :meth:`step` asks for the next one and returns its sensor frame, and
    :meth:`release` ends the session (the device's virtual time then stands still).
    """

    def __init__(self, address: str, key: str | None = None) -> None:
        self.address = parse_address(address)
        self.key = key
        self._sock = socket.socket(socket.AF_INET6 if ":" in self.address[0] else socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.connect(self.address)
        self.seq = 1
        self.period = 0
        self._t0 = time.monotonic_ns()

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _now_us(self) -> int:
        return (time.monotonic_ns() - self._t0) // 1000

    def _next(self) -> int:
        s, self.seq = self.seq, (self.seq + 1) % (1 << 32)
        return s

    def send(self, frame: Frame | Mapping) -> None:
        """Send one frame as given (its own ``seq``)."""
        self._sock.send(encode(frame, self.key))

    def command(self, currents: tuple[float, float] = (0.0, 0.0), enable: bool = False) -> None:
        """Send set-points (wire A) with the next sequence number."""
        self.send(CommandFrame(seq=self._next(), currents=tuple(currents), enable=enable, timestamp_us=self._now_us()))

    def reset_watchdog(self) -> None:
        """Ask the device to clear a latched watchdog trip."""
        self.send(WatchdogReset(seq=self._next(), timestamp_us=self._now_us()))

    def step(self, timeout: float = 10.0) -> SensorFrame | None:
        """Stepped link clock: run the device's next period (``Step``) and return its sensor frame
        when the device says the period's sample phase is over (None: the link lost the frame).
        Raises :class:`ProtocolError` if the device does not answer within ``timeout`` s (it is not
        on the stepped clock, or gone)."""
        k = self.period
        self.send(Step(seq=self.seq, period=k, timestamp_us=self._now_us()))
        self.period += 1
        newest = None
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ProtocolError(f"no Step({k}) from the device within {timeout} s: is it on the stepped clock?")
            self._sock.settimeout(left)
            try:
                data = self._sock.recv(2048)
            except (TimeoutError, ConnectionRefusedError):
                continue
            try:
                f = decode(data, self.key)
            except ProtocolError:
                continue
            if isinstance(f, SensorFrame):
                newest = f
            elif isinstance(f, Step) and f.period == k:
                return newest

    def release(self) -> None:
        """End this host's session (a stepped device then waits for the next host)."""
        self.send(Release(seq=self._next(), timestamp_us=self._now_us()))

    def receive(self, timeout: float = 0.1) -> SensorFrame | None:
        """The next valid sensor frame within ``timeout`` s (None if none came); bad datagrams are skipped."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self._sock.settimeout(left)
            try:
                data = self._sock.recv(2048)
            except (TimeoutError, ConnectionRefusedError):
                continue
            try:
                f = decode(data, self.key)
            except ProtocolError:
                continue
            if isinstance(f, SensorFrame):
                return f

    def drain(self) -> SensorFrame | None:
        """Read every datagram already queued; returns the newest valid sensor frame among them (or None)."""
        newest = None
        self._sock.setblocking(False)
        try:
            while True:
                try:
                    data = self._sock.recv(2048)
                except (BlockingIOError, ConnectionRefusedError):
                    break
                try:
                    f = decode(data, self.key)
                except ProtocolError:
                    continue
                if isinstance(f, SensorFrame):
                    newest = f
        finally:
            self._sock.setblocking(True)
        return newest

    def query(self, timeout: float = 0.5, settle: float = 0.005) -> SensorFrame | None:
        """The device's present state: announce this host with a disabling zero-current command, wait
        ``settle`` s (a few device periods) and return the newest sensor frame (None if none within
        ``timeout`` s). The device streams a frame every period, so older queued frames are skipped."""
        self.drain()
        self.command((0.0, 0.0), enable=False)
        time.sleep(settle)
        return self.drain() or self.receive(timeout)


def hexdump(data: bytes) -> str:
    """``data`` as lines of 16 bytes, each ``OFFSET  b0 b1 ...`` (hex), as in ``docs/protocol.md``."""
    return "\n".join(f"{i:04x}  " + " ".join(f"{x:02x}" for x in data[i : i + 16]) for i in range(0, len(data), 16))
