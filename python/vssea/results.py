"""A run: named channels with units, the parameters, the configuration, the software version and
the seed; saved as CSV (or Parquet) with a JSON sidecar.

Why CSV + JSON: every tool reads it (``pandas.read_csv``, PlotJuggler, spreadsheets, ``numpy``)
without a binary dependency, and the sidecar carries what CSV cannot (units, descriptions, the
configuration TOML, the scenario spec, the experiment parameters, version, seed, faults). The CSV
is written by the standard library's :mod:`csv` writer, which writes each float as Python's
shortest round-trip ``repr``, so a reload is bit-identical (NaN and infinities as ``nan`` /
``inf``, which pandas reads). The sidecar records the data file's SHA-256, byte count, row count
and column names; :meth:`Run.load` checks all of them, so a truncated, damaged or edited data
file, a missing or extra column, or a damaged sidecar raises :class:`ResultFileError` naming the
file and what is wrong: nothing is silently dropped.

``run.save("out/fig9_soft")`` writes ``out/fig9_soft.csv`` and ``out/fig9_soft.json``;
``pandas.read_csv("out/fig9_soft.csv", float_precision="round_trip")`` reads it bit-exactly.
A ``.csv.gz`` data file (``save(path, compress=True)``) is gzip-compressed; pandas reads it too.

Parquet (``save(path, format="parquet")``, needs the optional ``pyarrow``: ``pip install
"vssea[parquet]"``) stores the same float64 columns in binary, zstd-compressed with the byte
stream split encoding (the bytes of each float grouped by significance, which compresses
measured and simulated signals far better than their decimal text): about 0.6 times the bytes of
the gzip CSV and written 10 to 20 times faster. The units and descriptions are also in the
Parquet schema's field metadata, so ``pandas.read_parquet`` users have them without the sidecar.

:func:`unique_base` names a new run under a folder so that it never overwrites an earlier one.
"""

from __future__ import annotations

import csv
import datetime as _dt
import gzip
import hashlib
import io
import json
import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ._core import ActuatorConfig, VsseaError
from ._core import __version__ as _version
from .simulation import CHANNELS, SimResult

__all__ = ["DATA_FORMATS", "FORMAT", "FORMAT_VERSION", "ResultFileError", "Run", "unique_base"]

FORMAT = "vssea-run"
FORMAT_VERSION = 1
#: The data file formats of :meth:`Run.save`: ``"csv"`` (``.csv`` or, compressed, ``.csv.gz``) and
#: ``"parquet"`` (``.parquet``; needs pyarrow).
DATA_FORMATS = ("csv", "parquet")
_SUFFIXES = (".json", ".csv.gz", ".csv", ".parquet")
_UNITS = {n: u for n, u, _ in CHANNELS}
_DOCS = {n: d for n, _, d in CHANNELS}


class ResultFileError(VsseaError):
    """A saved run that cannot be read back exactly (truncated, damaged, edited or incomplete)."""


def _plain(value, path: str):
    """JSON data with non-finite floats as strings; anything else that is not plain data is an error."""
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{path}.{k}") for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_plain(v, f"{path}[{i}]") for i, v in enumerate(list(value))]
    raise ResultFileError(f"{path}: a {type(value).__name__} cannot be saved in a run's metadata")


@dataclass(eq=False)
class Run:
    """One recorded run: simulated (:meth:`from_sim` of a :class:`~vssea.SimResult`) or on a device
    (of a :class:`vssea.device.DeviceResult`; ``source`` ``"device:..."``).

    ``channels`` maps names to 1-D float64 arrays of equal length, in column order; ``units`` and
    ``descriptions`` hold every channel's unit and meaning.
    """

    channels: dict[str, np.ndarray]
    units: dict[str, str]
    descriptions: dict[str, str]
    experiment: str | None = None
    mode: str | None = None
    variant: str | None = None
    params: dict = field(default_factory=dict)
    spec: dict = field(default_factory=dict)
    config_toml: str = ""
    version: str = _version
    seed: int = 0
    faults: tuple[str, ...] = ()
    fault_bits: int = 0
    final_state: dict = field(default_factory=dict)
    source: str = "simulation"
    created: str = ""

    def __post_init__(self) -> None:
        n = None
        for name, a in self.channels.items():
            a = np.asarray(a, dtype=np.float64)
            if a.ndim != 1:
                raise ResultFileError(f"channel {name!r}: expected a 1-D array, got shape {a.shape}")
            if n is not None and len(a) != n:
                raise ResultFileError(f"channel {name!r} has {len(a)} samples, the others {n}")
            n = len(a)
            self.channels[name] = a
            if name not in self.units:
                raise ResultFileError(f"channel {name!r} has no unit")
        if not self.created:
            self.created = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")

    @classmethod
    def from_sim(cls, result, config: ActuatorConfig, *, experiment=None, mode=None, variant=None, params=None) -> Run:
        """A run from a :class:`~vssea.SimResult` or a :class:`vssea.device.DeviceResult` (the
        channels are copied). A device run keeps its run-log channels (:data:`vssea.device.RUN_CHANNELS`:
        the names shared with :data:`vssea.CHANNELS` mean the same, with the same units) and adds the
        timing channels; its summary is in ``params["device"]`` (:meth:`DeviceResult.to_run`)."""
        if not isinstance(result, SimResult):
            # A device result converts itself (the device package builds on this module, not
            # the other way round).
            to_run = getattr(result, "to_run", None)
            if callable(to_run):
                return to_run(config, experiment=experiment, mode=mode, variant=variant, params=params)
            raise TypeError(f"Run.from_sim takes a SimResult or a DeviceResult, got {type(result).__name__}")
        return cls(
            channels={name: np.array(result.channels[name]) for name, _, _ in CHANNELS},
            units=dict(_UNITS),
            descriptions=dict(_DOCS),
            experiment=experiment,
            mode=mode,
            variant=variant,
            params=dict(params or {}),
            spec=result.spec,
            config_toml=config.to_toml_string(),
            seed=int(result.spec.get("sensors", {}).get("seed", 0)),
            faults=result.faults,
            fault_bits=result.fault_bits,
            final_state=dict(result.final_state),
        )

    # -- access --------------------------------------------------------------------------------
    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.channels[name]
        except KeyError:
            raise KeyError(f"no channel {name!r}; channels: {', '.join(self.channels)}") from None

    @property
    def t(self) -> np.ndarray:
        """Time of each row, s."""
        return self.channels["t"]

    @property
    def rows(self) -> int:
        return len(next(iter(self.channels.values()))) if self.channels else 0

    @property
    def config(self) -> ActuatorConfig:
        """The actuator configuration of the run."""
        return ActuatorConfig.from_toml_string(self.config_toml)

    @property
    def label(self) -> str:
        return "/".join(x for x in (self.experiment, self.mode, self.variant) if x) or "run"

    def window(self, name: str, start: float, end: float = math.inf) -> np.ndarray:
        """Samples of channel ``name`` with ``start <= t < end``."""
        t = self.t
        return self[name][(t >= start) & (t < end)]

    def to_dataframe(self):
        """A ``pandas.DataFrame`` of the channels (pandas is optional); units in ``df.attrs["units"]``."""
        import pandas as pd

        df = pd.DataFrame(self.channels)
        df.attrs["units"] = dict(self.units)
        return df

    def __repr__(self) -> str:
        return f"Run({self.label!r}, rows={self.rows}, channels={len(self.channels)}, faults={self.faults!r})"

    # -- files ---------------------------------------------------------------------------------
    def metadata(self) -> dict:
        """The sidecar's content without the data file's checksum fields."""
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "source": self.source,
            "experiment": self.experiment,
            "mode": self.mode,
            "variant": self.variant,
            "params": _plain(self.params, "params"),
            "vssea_version": self.version,
            "seed": self.seed,
            "created": self.created,
            "faults": list(self.faults),
            "fault_bits": self.fault_bits,
            "final_state": _plain(self.final_state, "final_state"),
            "columns": [{"name": n, "unit": self.units[n], "description": self.descriptions.get(n, "")} for n in self.channels],
            "spec": _plain(self.spec, "spec"),
            "config_toml": self.config_toml,
        }

    def save(self, path: str | os.PathLike, *, compress: bool = False, format: str = "csv") -> tuple[str, str]:
        """Write the data file and ``path.json``; returns both paths. ``format="csv"``: ``path.csv``,
        or with ``compress`` ``path.csv.gz`` (gzip level 1); ``format="parquet"``: ``path.parquet``
        (always compressed; needs pyarrow, ``ImportError`` naming the extra otherwise)."""
        if format not in DATA_FORMATS:
            raise ResultFileError(f"format = {format!r}: expected one of {', '.join(DATA_FORMATS)}")
        base = _base(path)
        if format == "parquet":
            payload = self._parquet_bytes()
            data_path = base + ".parquet"
        else:
            payload = self._csv_bytes()
            if compress:
                # Level 1: ~5x faster than 6 for ~10 % more bytes (vssea reproduce writes 32 runs).
                payload = gzip.compress(payload, compresslevel=1, mtime=0)
            data_path = base + (".csv.gz" if compress else ".csv")
        meta = self.metadata()
        meta.update(
            data_file=os.path.basename(data_path),
            rows=self.rows,
            bytes=len(payload),
            sha256=hashlib.sha256(payload).hexdigest(),
        )
        os.makedirs(os.path.dirname(os.path.abspath(base)), exist_ok=True)
        with open(data_path, "wb") as f:
            f.write(payload)
        with open(base + ".json", "w") as f:
            json.dump(meta, f, indent=1, allow_nan=False)
            f.write("\n")
        return data_path, base + ".json"

    def _csv_bytes(self) -> bytes:
        names = list(self.channels)
        for n in names:
            # A name the reader could not split back (the header is checked against the sidecar).
            if "," in n or "\n" in n or '"' in n:
                raise ResultFileError(f"channel name {n!r} cannot be a CSV column")
        buf = io.StringIO()
        # csv writes a float as its repr: the shortest text that reads back to the same bits.
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(names)
        w.writerows(zip(*(self.channels[n].tolist() for n in names), strict=True))
        return buf.getvalue().encode("ascii")

    def _parquet_bytes(self) -> bytes:
        pa, pq = _pyarrow()
        fields = [
            pa.field(n, pa.float64(), metadata={"unit": self.units[n], "description": self.descriptions.get(n, "")})
            for n in self.channels
        ]
        schema = pa.schema(fields, metadata={"vssea.format": FORMAT, "vssea.run": self.label})
        table = pa.Table.from_arrays([pa.array(a) for a in self.channels.values()], schema=schema)
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink, compression="zstd", use_dictionary=False, use_byte_stream_split=True)
        return sink.getvalue().to_pybytes()

    @classmethod
    def load(cls, path: str | os.PathLike) -> Run:
        """Read a run saved by :meth:`save` (``path`` with or without ``.json`` / ``.csv``).

        Raises :class:`ResultFileError` if the sidecar or the data file is missing, damaged,
        truncated or does not match (checksum, size, rows, columns).
        """
        base = _base(path)
        side = base + ".json"
        try:
            with open(side) as f:
                meta = json.load(f)
        except FileNotFoundError:
            raise ResultFileError(f"{side}: no such run sidecar") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise ResultFileError(f"{side}: damaged sidecar, not valid JSON ({e})") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise ResultFileError(f"{side}: not a {FORMAT} sidecar")
        if meta.get("format_version") != FORMAT_VERSION:
            raise ResultFileError(f"{side}: format version {meta.get('format_version')!r}, this vssea reads {FORMAT_VERSION}")
        need = ("data_file", "rows", "bytes", "sha256", "columns", "config_toml")
        missing = [k for k in need if k not in meta]
        if missing:
            raise ResultFileError(f"{side}: damaged sidecar, missing {', '.join(missing)}")
        data_path = os.path.join(os.path.dirname(side), meta["data_file"])
        try:
            with open(data_path, "rb") as f:
                payload = f.read()
        except FileNotFoundError:
            raise ResultFileError(f"{data_path}: data file missing (named by {side})") from None
        if len(payload) != meta["bytes"]:
            raise ResultFileError(
                f"{data_path}: {len(payload)} bytes, the sidecar says {meta['bytes']}: the file is truncated or was changed"
            )
        if hashlib.sha256(payload).hexdigest() != meta["sha256"]:
            raise ResultFileError(f"{data_path}: SHA-256 does not match the sidecar: the file is damaged or was changed")
        names = [c["name"] for c in meta["columns"]]
        if data_path.endswith(".parquet"):
            arr = _read_parquet(payload, data_path, names, meta["rows"])
        else:
            arr = _read_csv(payload, data_path, names, meta["rows"])
        return cls(
            channels={n: np.ascontiguousarray(arr[:, i]) for i, n in enumerate(names)},
            units={c["name"]: c["unit"] for c in meta["columns"]},
            descriptions={c["name"]: c.get("description", "") for c in meta["columns"]},
            experiment=meta.get("experiment"),
            mode=meta.get("mode"),
            variant=meta.get("variant"),
            params=meta.get("params", {}),
            spec=meta.get("spec", {}),
            config_toml=meta["config_toml"],
            version=meta.get("vssea_version", ""),
            seed=meta.get("seed", 0),
            faults=tuple(meta.get("faults", ())),
            fault_bits=meta.get("fault_bits", 0),
            final_state=meta.get("final_state", {}),
            source=meta.get("source", "simulation"),
            created=meta.get("created", ""),
        )


def _read_csv(payload: bytes, data_path: str, names: list[str], rows: int) -> np.ndarray:
    if data_path.endswith(".gz"):
        payload = gzip.decompress(payload)
    lines = payload.decode("ascii").split("\n")
    if lines[0].split(",") != names:
        raise ResultFileError(f"{data_path}: header does not match the sidecar's columns")
    body = lines[1:-1] if lines[-1] == "" else lines[1:]
    if len(body) != rows:
        raise ResultFileError(f"{data_path}: {len(body)} rows, the sidecar says {rows}")
    if not body:
        return np.zeros((0, len(names)))
    try:
        arr = np.loadtxt(body, delimiter=",", dtype=np.float64, ndmin=2)
    except ValueError as e:
        raise ResultFileError(f"{data_path}: unreadable row ({e})") from None
    if arr.shape != (len(body), len(names)):
        raise ResultFileError(f"{data_path}: {arr.shape[1]} columns, the sidecar names {len(names)}")
    return arr


def _read_parquet(payload: bytes, data_path: str, names: list[str], rows: int) -> np.ndarray:
    pa, pq = _pyarrow()
    try:
        table = pq.read_table(pa.BufferReader(payload))
    except (pa.ArrowException, OSError) as e:
        raise ResultFileError(f"{data_path}: unreadable Parquet file ({e})") from None
    if table.column_names != names:
        raise ResultFileError(f"{data_path}: columns do not match the sidecar's")
    if table.num_rows != rows:
        raise ResultFileError(f"{data_path}: {table.num_rows} rows, the sidecar says {rows}")
    arr = np.empty((rows, len(names)))
    for i, col in enumerate(table.columns):
        if not pa.types.is_float64(col.type):
            raise ResultFileError(f"{data_path}: column {names[i]!r} is {col.type}, expected double")
        arr[:, i] = col.to_numpy()
    return arr


def _pyarrow():
    """pyarrow and its Parquet module, or an ImportError that says how to get them."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ImportError('runs in Parquet need pyarrow: pip install "vssea[parquet]" (or pyarrow)') from None
    return pa, pq


def _base(path) -> str:
    p = os.fspath(path)
    for suffix in _SUFFIXES:
        if p.endswith(suffix):
            return p[: -len(suffix)]
    return p


def unique_base(folder: str | os.PathLike, stem: str) -> str:
    """A path base under ``folder`` (created) for ``stem`` that no earlier run or log uses: a run
    never overwrites another (``stem-YYYYmmdd-HHMMSS-PID`` and a counter if needed)."""
    os.makedirs(folder, exist_ok=True)
    base = os.path.join(os.fspath(folder), f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}")
    candidate, n = base, 1
    while any(os.path.exists(candidate + ext) for ext in _SUFFIXES):
        n += 1
        candidate = f"{base}-{n}"
    return candidate
