"""vssea.results.Run: CSV + JSON sidecar, bit-identical reload, damaged files fail clearly."""

import hashlib
import json
import os
import pathlib

import numpy as np
import pytest

import vssea
from vssea import experiments as E
from vssea.results import ResultFileError, Run


@pytest.fixture(scope="module")
def run(config, torque_map):
    r = E.run("fig14", "soft", simulator=vssea.Simulator(config, torque_map), duration=1.0)
    r.channels["t"] = r.channels["t"].copy()
    r.channels["tau_wall"] = r["tau_wall"].copy()
    r.channels["tau_wall"][:3] = [np.nan, np.inf, -np.inf]  # non-finite values survive the round trip
    r.channels["tau_wall"][3] = 5e-324  # so does the smallest subnormal
    return r


def _bits(a):
    return np.asarray(a).view(np.uint64)


@pytest.mark.parametrize("compress", [False, True])
def test_bit_identical_reload(run, tmp_path, compress):
    data, side = run.save(tmp_path / "r", compress=compress)
    assert data.endswith(".csv.gz" if compress else ".csv")
    back = Run.load(side)
    assert list(back.channels) == list(run.channels) and back.units == run.units
    for name in run.channels:
        assert np.array_equal(_bits(back[name]), _bits(run[name])), name
    assert back.params == json.loads(json.dumps(run.params))
    assert back.spec == run.spec and back.config_toml == run.config_toml
    assert back.version == vssea.__version__ and back.seed == run.seed
    assert back.faults == run.faults and back.experiment == "fig14" and back.mode == "soft"
    assert back.config["leaf.count"] == 8


def test_pandas_reads_it(run, tmp_path):
    pd = pytest.importorskip("pandas")
    data, side = run.save(tmp_path / "r")
    # pandas >= 3 parses round-trip by default (and deprecates float_precision); older needs it.
    kw = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}
    df = pd.read_csv(data, **kw)
    assert list(df.columns) == list(run.channels) and len(df) == run.rows
    assert np.array_equal(_bits(df["q_l"].to_numpy()), _bits(run["q_l"]))
    units = {c["name"]: c["unit"] for c in json.loads(pathlib.Path(side).read_text())["columns"]}
    assert units["q_l"] == "rad" and units["i_m2"] == "A"
    assert run.to_dataframe().attrs["units"]["tau_s"] == "Nm"


def test_truncated_file_fails_clearly(run, tmp_path):
    data, side = run.save(tmp_path / "r")
    raw = pathlib.Path(data).read_bytes()
    pathlib.Path(data).write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ResultFileError, match="truncated"):
        Run.load(side)


def test_damaged_files_fail_clearly(run, tmp_path):
    data, side = run.save(tmp_path / "r")
    raw = bytearray(pathlib.Path(data).read_bytes())
    raw[-10] = ord("7") if raw[-10] != ord("7") else ord("8")
    pathlib.Path(data).write_bytes(bytes(raw))
    with pytest.raises(ResultFileError, match="SHA-256"):
        Run.load(tmp_path / "r")
    assert issubclass(ResultFileError, vssea.VsseaError)
    data, side = run.save(tmp_path / "s")
    text = pathlib.Path(side).read_text()
    pathlib.Path(side).write_text(text[: len(text) // 2])
    with pytest.raises(ResultFileError, match="not valid JSON"):
        Run.load(side)
    with pytest.raises(ResultFileError, match="no such run"):
        Run.load(tmp_path / "absent")
    data, side = run.save(tmp_path / "u", compress=True)
    os.remove(data)
    with pytest.raises(ResultFileError, match="data file missing"):
        Run.load(side)


def test_consistent_but_edited_rows_are_caught(run, tmp_path):
    """Even with a matching checksum, a dropped row or column is an error, not silently lost."""
    data, side = run.save(tmp_path / "r")
    lines = pathlib.Path(data).read_text().split("\n")
    for edited, match in (("\n".join(lines[:-2]) + "\n", "rows"), ("\n".join([lines[0] + ",extra"] + lines[1:]), "header")):
        payload = edited.encode()
        meta = json.loads(pathlib.Path(side).read_text())
        meta.update(bytes=len(payload), sha256=hashlib.sha256(payload).hexdigest())
        pathlib.Path(data).write_bytes(payload)
        pathlib.Path(side).write_text(json.dumps(meta))
        with pytest.raises(ResultFileError, match=match):
            Run.load(side)


def test_run_validates_channels():
    with pytest.raises(ResultFileError, match="samples"):
        Run(channels={"t": np.zeros(3), "x": np.zeros(2)}, units={"t": "s", "x": "m"}, descriptions={})
    with pytest.raises(ResultFileError, match="no unit"):
        Run(channels={"t": np.zeros(3)}, units={}, descriptions={})
    r = Run(channels={"t": np.zeros(3)}, units={"t": "s"}, descriptions={}, params={"f": object()})
    with pytest.raises(ResultFileError, match="cannot be saved"):
        r.save("/nonexistent-dir-never/r")


def test_csv_is_what_the_csv_module_reads(run, tmp_path):
    """The CSV is plain CSV: the standard library's reader gives the header and, per cell, the
    shortest text that reads back to the same float (so the file is the same as any writer of
    ``repr`` would make)."""
    import csv

    data, _ = run.save(tmp_path / "r")
    with open(data, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == list(run.channels) and len(rows) == run.rows + 1
    col = list(run.channels).index("tau_wall")
    assert [rows[k + 1][col] for k in range(4)] == ["nan", "inf", "-inf", "5e-324"]
    q = list(run.channels).index("q_l")
    assert all(r[q] == repr(float(v)) for r, v in zip(rows[1:], run["q_l"], strict=True))


def test_parquet_bit_identical_with_units_in_the_schema(run, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    data, side = run.save(tmp_path / "r", format="parquet")
    assert data.endswith(".parquet") and json.loads(pathlib.Path(side).read_text())["data_file"] == "r.parquet"
    back = Run.load(tmp_path / "r.parquet")
    assert list(back.channels) == list(run.channels) and back.units == run.units
    for name in run.channels:
        assert np.array_equal(_bits(back[name]), _bits(run[name])), name
    assert back.params == json.loads(json.dumps(run.params)) and back.config_toml == run.config_toml
    schema = pq.read_schema(data)
    assert schema.field("q_l").metadata[b"unit"] == b"rad" and schema.field("i_m2").metadata[b"unit"] == b"A"
    pd = pytest.importorskip("pandas")
    df = pd.read_parquet(data)
    assert list(df.columns) == list(run.channels) and np.array_equal(_bits(df["tau_wall"].to_numpy()), _bits(run["tau_wall"]))
    # Smaller than the gzip CSV of the same run.
    gz, _ = run.save(tmp_path / "g", compress=True)
    assert os.path.getsize(data) < os.path.getsize(gz)


def test_parquet_damage_and_edits_fail_clearly(run, tmp_path):
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    data, side = run.save(tmp_path / "r", format="parquet")
    raw = bytearray(pathlib.Path(data).read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    pathlib.Path(data).write_bytes(bytes(raw))
    with pytest.raises(ResultFileError, match="SHA-256"):
        Run.load(side)
    # A consistent file (checksum updated) with a column dropped, or not a Parquet file at all.
    table = pq.read_table(run.save(tmp_path / "s", format="parquet")[0]).drop_columns(["q_l"])
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    for payload, match in ((sink.getvalue().to_pybytes(), "columns do not match"), (b"not parquet at all", "unreadable Parquet")):
        meta = json.loads(pathlib.Path(side).read_text())
        meta.update(bytes=len(payload), sha256=hashlib.sha256(payload).hexdigest())
        pathlib.Path(data).write_bytes(payload)
        pathlib.Path(side).write_text(json.dumps(meta))
        with pytest.raises(ResultFileError, match=match):
            Run.load(side)
    with pytest.raises(ResultFileError, match="expected one of csv, parquet"):
        run.save(tmp_path / "x", format="hdf5")


def test_unique_base_never_reuses_a_name(run, tmp_path):
    from vssea.results import unique_base

    seen = set()
    for fmt in ("csv", "parquet", "csv"):
        if fmt == "parquet":
            pytest.importorskip("pyarrow")
        base = unique_base(tmp_path / "runs", "fig9_soft")
        assert base not in seen and os.path.dirname(base) == str(tmp_path / "runs")
        seen.add(base)
        run.save(base, format=fmt, compress=True)
    assert len(list((tmp_path / "runs").glob("*.json"))) == 3
