"""vssea.sweep: points (grid, Latin hypercube, Sobol'), named errors, the same table locally and on
a Dask LocalCluster bit for bit, a point equal to the same run by hand, save / load, the Pareto
front (hypothesis against a brute-force definition)."""

import json
import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import vssea
import vssea.sweep as S
from vssea import analysis as A
from vssea import experiments as E

BASE = vssea.ActuatorConfig.paper_prototype()

# -- points ------------------------------------------------------------------------------------


def test_grid_counts_order_and_ranges():
    pts = S.grid({"leaf.count": [6, 8], "leaf.thickness": [1e-3, 1.5e-3, 2e-3]})
    assert len(pts) == 6
    assert pts[0] == {"leaf.count": 6, "leaf.thickness": 1e-3} and pts[1] == {"leaf.count": 6, "leaf.thickness": 1.5e-3}
    assert pts[-1] == {"leaf.count": 8, "leaf.thickness": 2e-3}  # the last name varies fastest
    lin = S.grid({"leaf.width": {"min": 6e-3, "max": 12e-3, "num": 4}})
    np.testing.assert_allclose([p["leaf.width"] for p in lin], [6e-3, 8e-3, 10e-3, 12e-3], rtol=1e-15)
    log = S.grid({"leaf.width": {"min": 1e-3, "max": 1e-1, "num": 3, "scale": "log"}})
    np.testing.assert_allclose([p["leaf.width"] for p in log], [1e-3, 1e-2, 1e-1], rtol=1e-14)
    # A whole-number field rounds, and a repeated value is kept once.
    counts = [p["leaf.count"] for p in S.grid({"leaf.count": {"min": 4, "max": 5, "num": 4}})]
    assert counts == [4, 5] and all(isinstance(c, int) for c in counts)


BOUNDS = {"leaf.thickness": (1e-3, 2e-3), "leaf.width": {"min": 6e-3, "max": 12e-3, "scale": "log"}, "leaf.count": (4, 12)}


@pytest.mark.parametrize("method, n", [("lhs", 90), ("sobol", 128)])
def test_samples_are_in_bounds_reproducible_and_seeded(method, n):
    a = S.sample(BOUNDS, n, method=method, seed=7)
    assert len(a) == n
    assert a == S.sample(BOUNDS, n, method=method, seed=7)
    assert a != S.sample(BOUNDS, n, method=method, seed=8)
    t = np.array([p["leaf.thickness"] for p in a])
    w = np.array([p["leaf.width"] for p in a])
    c = [p["leaf.count"] for p in a]
    assert ((t >= 1e-3) & (t <= 2e-3)).all() and ((w >= 6e-3) & (w <= 12e-3)).all()
    assert all(isinstance(x, int) and 4 <= x <= 12 for x in c)
    assert set(c) == set(range(4, 13))


def test_latin_hypercube_puts_one_point_in_each_stratum():
    n = 90
    a = S.sample(BOUNDS, n, method="lhs", seed=3)
    t = np.array([p["leaf.thickness"] for p in a])
    strata = np.floor((t - 1e-3) / 1e-3 * n).astype(int)
    assert sorted(strata) == list(range(n))
    # Log scale: the strata are even in log(width).
    w = np.array([p["leaf.width"] for p in a])
    strata = np.floor(np.log(w / 6e-3) / math.log(2.0) * n).astype(int)
    assert sorted(strata) == list(range(n))
    # Whole numbers: 90 strata over the 9 counts 4..12 give each count 10 times.
    counts = np.bincount([p["leaf.count"] for p in a])[4:]
    assert counts.tolist() == [10] * 9


def test_sobol_needs_a_power_of_two_and_lhs_names_bad_arguments():
    with pytest.raises(
        S.StudyError, match=r"sample.n = 100: Sobol' points keep their balance only for a power of 2 \(e.g. 64 or 128\)"
    ):
        S.sample(BOUNDS, 100, method="sobol")
    with pytest.raises(S.StudyError, match=r"sample.method = 'random': expected one of lhs, sobol"):
        S.sample(BOUNDS, 10, method="random")
    with pytest.raises(S.StudyError, match=r"sample.bounds.leaf.thickness = \[0.002, 0.001\]: expected low < high"):
        S.sample({"leaf.thickness": (2e-3, 1e-3)}, 10)
    with pytest.raises(S.StudyError, match=r"sample.n = 0: expected a whole number of points in \[1, 10000000\]"):
        S.sample(BOUNDS, 0)


# -- names and values --------------------------------------------------------------------------


def test_config_names_and_values_give_the_cores_named_errors():
    with pytest.raises(vssea.ConfigError, match='no configuration field "leaf.thicknes"; the fields are leaf.count'):
        vssea.sweep(grid={"leaf.thicknes": [1e-3]})
    with pytest.raises(
        vssea.ConfigError,
        match=r"grid.leaf.thickness\[1\]: leaf.thickness = 1.0 is outside the allowed range: in \[1e-06, 0.1\] m",
    ):
        vssea.sweep(grid={"leaf.thickness": [1e-3, 1.0]})
    with pytest.raises(
        vssea.ConfigError, match=r"sample.bounds.leaf.count\[1\]: leaf.count = 80.0 is outside .* whole number in \[1, 64\]"
    ):
        vssea.sweep(sample={"n": 4, "bounds": {"leaf.count": (4, 80)}})
    # A cross-field rule is the core's, per point, before anything runs.
    with pytest.raises(
        vssea.ConfigError, match=r"sweep, point 1 \(leaf.length = 0.05\): rollers.max = 0.08989 must be < leaf.length = 0.05"
    ):
        vssea.sweep(grid={"leaf.length": [0.1, 0.05]})
    # errors = "record": the point gets a row with the core's message, the others run.
    r = vssea.sweep(grid={"leaf.length": [0.1, 0.05]}, errors="record", workers=1)
    assert r.table["ok"].tolist() == [True, False]
    assert r.table["error"][1] == "ConfigError: rollers.max = 0.08989 must be < leaf.length = 0.05"
    assert math.isnan(r.table["stiffness_max"][1]) and r.metadata["failed"] == 1
    # config.<field> is the same name.
    a = vssea.sweep(grid={"config.leaf.thickness": [1.2e-3]}, workers=1).table
    b = vssea.sweep(grid={"leaf.thickness": [1.2e-3]}, workers=1).table
    assert a["stiffness_max"][0] == b["stiffness_max"][0] and a["config_changes"][0] == b["config_changes"][0]


def test_design_studies_vary_configuration_fields_only_and_experiment_parameters_are_checked():
    with pytest.raises(S.StudyError, match=r"grid.stiffness: a design study varies configuration fields only"):
        vssea.sweep(grid={"stiffness": [21.0]})
    with pytest.raises(vssea.ScenarioError, match=r"point 0 \(stifness = 21.0\): .*unknown parameter"):
        vssea.sweep(experiment="fig10", mode="soft", grid={"stifness": [21.0]})
    with pytest.raises(S.StudyError, match=r"gains.kq: unknown gain; one of gains.kp, gains.ki, gains.kd"):
        vssea.sweep(experiment="fig10", grid={"gains.kq": [1.0]})
    with pytest.raises(S.StudyError, match=r"motor-2 gains are set all three together .* add motor2_gains.kd, motor2_gains.ki"):
        vssea.sweep(experiment="fig10", grid={"motor2_gains.kp": [1.0]})


# -- a point against the same run by hand ------------------------------------------------------

FIG10 = dict(experiment="fig10", mode="stiff")
F10_METRICS = {
    "dist": {"kind": "disturbance", "channel": "q_l", "t_dist": "$load_time", "tolerance": 5e-3, "field": "peak_deviation"},
    "err_rms": {"kind": "rms", "channel": "error", "start": 1.0},
    "settle": {"kind": "step", "channel": "q_l", "target": "$reference", "field": "settling_time"},
}


def _short_fig10(**extra):
    return vssea.sweep(
        **FIG10,
        fixed={"duration": 3.0, "load_time": 2.0},
        grid={"gains.kp": [4000.0, 5000.0], "vsam.relative_damping": [1.0, 1.5], **extra},
        metrics=F10_METRICS,
        workers=1,
    )


def test_an_experiment_point_equals_the_run_by_hand():
    r = _short_fig10()
    row = r.table.iloc[3]  # kp 5000 (the paper's), damping 1.5: the prototype's fig10 stiff, shortened
    assert row["gains.kp"] == 5000.0 and row["vsam.relative_damping"] == 1.5
    run = E.run("fig10", "stiff", duration=3.0, load_time=2.0)
    assert json.loads(row["spec"]) == {**run.spec, "gains": {"kp": 5000.0, "ki": 35.0, "kd": 95.0}}
    d = A.disturbance_rejection(run.t, run["q_l"], t_dist=2.0, tolerance=5e-3)
    assert row["dist"] == d.peak_deviation
    assert row["err_rms"] == float(np.sqrt(np.mean(run.window("error", 1.0) ** 2)))
    assert row["settle"] == A.step_metrics(run.t, run["q_l"], target=math.pi / 2).settling_time
    assert row["faults"] == " ".join(run.faults) and row["seed"] == run.seed
    # Another gain and damping: by hand through the simulator, with the gains given whole.
    row = r.table.iloc[0]
    cfg = BASE.replace({"vsam.relative_damping": 1.0})
    sim = vssea.Simulator(cfg)
    exp = E.get("fig10")
    params = exp.params("stiff", duration=3.0, load_time=2.0)
    kw = E.run_kwargs(sim, exp, params, "stiff")
    res = sim.run(**{**kw, "gains": {"kp": 4000.0, "ki": 35.0, "kd": 95.0}})
    d = A.disturbance_rejection(res.t, res["q_l"], t_dist=2.0, tolerance=5e-3)
    assert row["dist"] == d.peak_deviation
    assert json.loads(row["params"]) == params and json.loads(row["config_changes"]) == {"vsam.relative_damping": 1.0}
    # rerun(i) is the same run again.
    again = r.rerun(0)
    np.testing.assert_array_equal(again["q_l"], res["q_l"])
    # The reference row is the unchanged experiment.
    assert r.reference["dist"] == A.disturbance_rejection(run.t, run["q_l"], t_dist=2.0, tolerance=5e-3).peak_deviation


def test_a_scenario_point_equals_the_run_by_hand():
    scenario = {
        "mode": "link_position",
        "duration": 1.5,
        "reference": {"kind": "step", "time": 0.2, "after": 0.5},
        "stiffness": 300.0,
    }
    r = vssea.sweep(
        scenario=scenario,
        grid={"reference.after": [0.25, 0.5], "seed": [3]},
        fixed={"sensors.angle_noise": 1.0},
        metrics={"final": {"kind": "final", "channel": "q_l"}, "imax": {"kind": "max_abs", "channel": "i_m1"}},
        workers=2,
    )
    sim = vssea.Simulator()
    for i, after in enumerate([0.25, 0.5]):
        res = sim.run(
            "link_position",
            1.5,
            reference={"kind": "step", "time": 0.2, "after": after},
            stiffness=300.0,
            seed=3,
            sensors={"angle_noise": 1.0},
        )
        assert r.table["final"][i] == res["q_l"][-1] and r.table["imax"][i] == np.abs(res["i_m1"]).max()
        assert r.table["seed"][i] == 3
    assert r.table["final"][0] != r.table["final"][1]


def test_a_rejected_point_is_its_own_error_and_its_chunk_still_runs(monkeypatch):
    """A chunk runs as one batch; a point the core rejects (a negative duration) is recorded as
    that point's error, and the other points of the same chunk still equal the runs by hand."""
    import vssea.simulation

    calls = []
    real = vssea.simulation.batch
    monkeypatch.setattr(vssea.simulation, "batch", lambda scenarios, **kw: calls.append(len(scenarios)) or real(scenarios, **kw))
    scenario = {"mode": "gear_position", "duration": 0.3, "reference": 0.1, "stiffness": 985.0}
    r = vssea.sweep(
        scenario=scenario,
        grid={"duration": [0.3, -1.0, 0.4]},
        metrics={"final": {"kind": "final", "channel": "q_g"}},
        errors="record",
        workers=1,
        chunk_size=3,
    )
    assert r.table["ok"].tolist() == [True, False, True]
    # The chunk in one batch call, again without the point the batch named as rejected; then the
    # study's reference run (the base configuration, the scenario's defaults).
    assert calls == [3, 2, 1]
    assert "duration" in r.table["error"][1] and "-1" in r.table["error"][1]
    sim = vssea.Simulator()
    for i, duration in ((0, 0.3), (2, 0.4)):
        assert r.table["final"][i] == sim.run("gear_position", duration, reference=0.1, stiffness=985.0)["q_g"][-1]


def test_local_results_do_not_depend_on_threads_or_chunks():
    kw = dict(sample={"n": 12, "seed": 5, "bounds": {"leaf.thickness": (1e-3, 2e-3), "rollers.min": (0.015, 0.035)}})
    one = vssea.sweep(**kw, workers=1).table
    pd.testing.assert_frame_equal(one, vssea.sweep(**kw, workers=2, chunk_size=1).table, check_exact=True)
    pd.testing.assert_frame_equal(one, vssea.sweep(**kw, workers=2, chunk_size=5).table, check_exact=True)


# -- Dask --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def dask_client():
    """Two worker processes of one thread: the tasks cross a process boundary (pickled, as on a
    real cluster, each worker importing vssea and building its own maps); the tests compare
    results only, never timing."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    client = distributed.Client(cluster)
    yield client
    client.close()
    cluster.close()


def test_dask_local_cluster_gives_the_local_table_bit_for_bit(dask_client):
    kw = dict(sample={"method": "sobol", "n": 16, "seed": 2, "bounds": {"leaf.thickness": (1e-3, 2e-3), "leaf.count": (4, 12)}})
    local = vssea.sweep(**kw, workers=2)
    cluster = vssea.sweep(**kw, client=dask_client, chunk_size=3)
    pd.testing.assert_frame_equal(local.table, cluster.table, check_exact=True)
    assert cluster.metadata["execution"]["engine"] == "dask" and cluster.metadata["execution"]["chunks"] == 6
    assert len(cluster.metadata["dask_workers"]) == 2
    assert {w["vssea"] for w in cluster.metadata["dask_workers"].values()} == {vssea.__version__}
    # Simulations with a map per configuration, built on the workers.
    local = _short_fig10()
    cluster = vssea.sweep(
        **FIG10,
        fixed={"duration": 3.0, "load_time": 2.0},
        grid={"gains.kp": [4000.0, 5000.0], "vsam.relative_damping": [1.0, 1.5]},
        metrics=F10_METRICS,
        client=dask_client,
        chunk_size=1,
    )
    pd.testing.assert_frame_equal(local.table, cluster.table, check_exact=True)


def test_dask_errors_come_back_named_and_in_point_order(dask_client):
    grid = {"leaf.length": [0.1, 0.05, 0.04]}
    r = vssea.sweep(grid=grid, errors="record", client=dask_client, chunk_size=1)
    assert r.table["ok"].tolist() == [True, False, False]
    assert r.table["error"][2] == "ConfigError: rollers.max = 0.08989 must be < leaf.length = 0.04"
    bad = {"mode": "link_position", "duration": 0.1, "plant": {"bogus": 1}}
    with pytest.raises(vssea.ScenarioError, match=r"sweep, point 0 \(duration = 0.1\): plant.bogus: unknown field `bogus`"):
        vssea.sweep(scenario=bad, grid={"duration": [0.1, 0.2]}, client=dask_client, chunk_size=1)


# -- results -----------------------------------------------------------------------------------


def test_save_and_load_are_exact_and_damage_is_detected(tmp_path):
    r = _short_fig10()
    paths = r.save(tmp_path, parquet=False)
    assert [p.split("/")[-1] for p in paths] == ["sweep.csv", "sweep.json"]
    back = S.SweepResult.load(tmp_path / "sweep.json")
    pd.testing.assert_frame_equal(back.table, r.table, check_exact=True)
    meta = json.loads((tmp_path / "sweep.json").read_text())
    assert meta["vssea_version"] == vssea.__version__ and meta["format"] == "vssea-sweep" and meta["created"]
    assert meta["study"]["experiment"] == {"name": "fig10", "mode": "stiff", "variant": None}
    assert meta["study"]["grid"] == {"gains.kp": [4000.0, 5000.0], "vsam.relative_damping": [1.0, 1.5]}
    assert vssea.ActuatorConfig.from_toml_string(meta["study"]["study"]["config_toml"]) == BASE
    units = {c["name"]: c["unit"] for c in meta["columns"]}
    assert (
        units["gains.kp"] == "Nm/rad"
        and units["dist"] == "rad"
        and units["settle"] == "s"
        and units["vsam.relative_damping"] == "N m s/rad"
    )
    # The saved study runs again to the same table.
    again = S.run_study(S.Study.from_dict(meta["study"]), workers=1)
    pd.testing.assert_frame_equal(again.table, r.table, check_exact=True)
    csv = tmp_path / "sweep.csv"
    csv.write_bytes(csv.read_bytes()[:-20])
    with pytest.raises(S.StudyError, match="size or SHA-256 does not match"):
        S.SweepResult.load(tmp_path / "sweep.json")


def test_parquet_copy_when_pyarrow_is_installed(tmp_path):
    pytest.importorskip("pyarrow")
    r = vssea.sweep(grid={"leaf.count": [6, 8]}, workers=1)
    r.save(tmp_path, parquet=True)
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "sweep.parquet"), r.table, check_exact=True)


# -- Pareto ------------------------------------------------------------------------------------


def _dominated_by(a, b, signs):
    """Brute force: ``b`` is at least as good as ``a`` everywhere and better somewhere."""
    ca, cb = a * signs, b * signs
    return bool(np.all(cb <= ca) and np.any(cb < ca))


@settings(max_examples=200, deadline=None)
@given(
    arrays(
        np.float64, st.tuples(st.integers(1, 30), st.integers(1, 3)), elements=st.sampled_from([0.0, 1.0, 2.0, 3.0, 2.5, np.nan])
    ),
    st.lists(st.sampled_from(["min", "max"]), min_size=3, max_size=3),
)
def test_pareto_front_is_exactly_the_non_dominated_rows(values, senses):
    senses = senses[: values.shape[1]]
    front = S.pareto_front(values, senses)
    signs = np.array([1.0 if s == "min" else -1.0 for s in senses])
    ok = ~np.isnan(values).any(axis=1)
    for i in range(len(values)):
        if not ok[i]:
            assert not front[i]
            continue
        dominated = any(_dominated_by(values[i], values[j], signs) for j in range(len(values)) if ok[j] and j != i)
        assert front[i] == (not dominated)
    # Every feasible row off the front is dominated by a row on it.
    for i in np.flatnonzero(ok & ~front):
        assert any(_dominated_by(values[i], values[j], signs) for j in np.flatnonzero(front))


def test_pareto_figure_marks_the_front_and_the_paper_prototype():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pareto = {"objectives": {"peak_safe_torque": "max", "mass": "min"}, "constraints": ["stress_margin >= 1"]}
    r = vssea.sweep(grid={"leaf.thickness": [1.2e-3, 1.5e-3, 1.8e-3], "leaf.count": [6, 10]}, pareto=pareto, workers=1)
    fig = r.plot_pareto()
    try:
        (ax,) = fig.axes[:1]
        series = {c.get_label(): np.asarray(c.get_offsets()) for c in ax.collections}
        # The reference is the unchanged base configuration: the paper's prototype (Sec. V range).
        assert r.reference["stiffness_max"] == pytest.approx(984.6, abs=0.1)
        np.testing.assert_array_equal(series["paper prototype"], [[r.reference["peak_safe_torque"], r.reference["mass"]]])
        front = r.pareto()
        label = f"Pareto front ({int(front.sum())})"
        t = r.table
        np.testing.assert_array_equal(series[label], np.column_stack([t["peak_safe_torque"][front], t["mass"][front]]))
        # Every point is drawn once: infeasible, feasible off the front, or on it.
        assert sum(len(v) for k, v in series.items() if k != "paper prototype") == len(t)
        assert front.any() and not (front & ~r.feasible()).any()
    finally:
        plt.close(fig)


def test_a_map_is_built_once_per_configuration_in_a_process(monkeypatch):
    """Six map-spring runs over two configurations on two threads, one point per chunk: threads
    that need the same configuration's map wait for its one build."""
    import types
    from collections import OrderedDict

    builds = []
    real = S._core.TorqueMap

    class Counting:
        @staticmethod
        def build(config, *args):
            builds.append(config.to_toml_string())
            return real.build(config, *args)

    monkeypatch.setattr(S, "_core", types.SimpleNamespace(TorqueMap=Counting, __file__=S._core.__file__))
    monkeypatch.setattr(S, "_MAPS", OrderedDict())
    grid = {"vsam.relative_damping": [1.0, 1.5], "gains.kp": [4000.0, 5000.0, 6000.0]}
    kw = dict(**FIG10, fixed={"duration": 0.5, "load_time": 0.3}, grid=grid, metrics={"q": {"kind": "final", "channel": "q_l"}})
    r = vssea.sweep(**kw, workers=2, chunk_size=1)
    assert r.table["ok"].all() and r.metadata["execution"]["chunks"] == 6
    # Two configurations; the reference (the prototype, relative damping 1.5) reuses the second's map.
    assert len(builds) == 2 and len(set(builds)) == 2
    assert vssea.ActuatorConfig.paper_prototype().to_toml_string() in builds
    # A second sweep of the same configurations in this process builds nothing.
    vssea.sweep(**kw, workers=2)
    assert len(builds) == 2
