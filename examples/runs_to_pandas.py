"""Runs into pandas: simulate two panels of the paper's Fig. 9, save them as vssea runs (gzip CSV
with a JSON sidecar of units, parameters and configuration), load them back and compare them in
one DataFrame.

A saved run is read by :meth:`vssea.Run.load` (which checks the file against its sidecar) and
turned into a DataFrame by :meth:`vssea.Run.to_dataframe` (units in ``df.attrs["units"]``);
``pandas.read_csv`` reads the same ``.csv.gz`` file directly.

Run: ``python examples/runs_to_pandas.py [--out DIR]`` (default: a temporary folder)
"""

from __future__ import annotations

import argparse
import pathlib
import tempfile

import pandas as pd

import vssea


def save_runs(out: pathlib.Path) -> list[pathlib.Path]:
    """Fig. 9 soft and stiff, saved under ``out``; returns the data files."""
    sim = vssea.Simulator()
    paths = []
    for mode in ("soft", "stiff"):
        run = vssea.experiments.run("fig9", mode, simulator=sim)
        data, _sidecar = run.save(out / f"fig9_{mode}", compress=True)
        paths.append(pathlib.Path(data))
    return paths


def table(paths: list[pathlib.Path]) -> pd.DataFrame:
    """One DataFrame of every run (a ``run`` column tells them apart), with the steady link
    deflection under the load per run."""
    frames = []
    for path in paths:
        run = vssea.Run.load(path)
        df = run.to_dataframe()
        df["run"] = run.label
        df["deflection"] = df["q_l"] - df["q_g"]
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=pathlib.Path, default=None, help="folder for the runs (default: a temporary one)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out if args.out is not None else pathlib.Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        df = table(save_runs(out))
        last = df[df["t"] >= df["t"].max() - 0.5]  # the last 0.5 s of each run
        summary = last.groupby("run")[["tau_l", "deflection", "q_l"]].mean()
        print(summary.to_string(float_format=lambda v: f"{v:.5f}"))
        print(f"{len(df)} rows, {df.shape[1]} columns; units: q_l {vssea.Run.load(next(out.glob('*.csv.gz'))).units['q_l']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
