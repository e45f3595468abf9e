"""What a run keeps and many runs at once, from Python: sample arrays cross as arrays and run like
the same values sent as JSON; chosen channels are the full run's columns bit for bit; metrics computed in the core
agree with numpy on the full run; every run of a batch equals its scenario run alone bit for bit."""

import json
import math

import numpy as np
import pytest

import vssea
from vssea import _core, profiles

DUR = 0.3


@pytest.fixture(scope="module")
def sim(config):
    return vssea.Simulator(config, spring="sdm")


def busy(seed=3, kp=None):
    """A closed-loop run that moves: a one-minus-cos reference under a load step, with sensor noise."""
    kw = dict(
        mode="gear_position",
        duration=DUR,
        reference=profiles.one_minus_cos(0.3, 2.0),
        stiffness=300.0,
        load=profiles.step(0.1, 2.0),
        seed=seed,
        sensors={"angle_noise": 0.3},
    )
    if kp is not None:
        kw["gains"] = (kp, 0.0, 0.6)
    return kw


def test_sample_arrays_cross_as_arrays_and_run_like_json(sim, config):
    n = round(DUR / 1e-3)
    ref = 0.2 * np.sin(np.arange(n) * 0.02)
    got = sim.run("gear_position", DUR, reference=ref, stiffness=300.0)
    assert isinstance(got.spec["reference"]["values"], np.ndarray)
    assert np.array_equal(got.spec["reference"]["values"], ref)
    # The same samples written into the JSON text, through the core call directly.
    spec = {k: v for k, v in got.spec.items() if k != "reference"}
    spec["reference"] = {"kind": "samples", "values": ref.tolist()}
    data, _, _ = _core.run_scenario(config, None, json.dumps(spec))
    assert np.array_equal(got.data, data)
    assert np.array_equal(got["ref"], ref)
    # A list and a strided view cross the same way.
    assert np.array_equal(sim.run("gear_position", DUR, reference=list(ref), stiffness=300.0).data, data)
    twice = np.repeat(ref, 2)[::2]
    assert np.array_equal(sim.run("gear_position", DUR, reference=twice, stiffness=300.0).data, data)
    with pytest.raises(vssea.ScenarioError, match="reference"):
        sim.run("gear_position", DUR, reference=[0.0, None])
    with pytest.raises(vssea.ScenarioError, match="at most one sample per tick"):
        sim.run("gear_position", DUR, reference=np.zeros(n + 1))


def test_chosen_channels_are_the_full_runs_columns_bit_for_bit(sim):
    full = sim.run(**busy())
    for decimate in (None, 1, 7, 1000):
        r = sim.run(**busy(), channels=["error", "tau_m", "q_l"], decimate=decimate)
        d = decimate or 1
        assert list(r.channels) == ["error", "tau_m", "q_l"]
        for name in r.channels:
            assert np.array_equal(r[name], full[name][::d]), (name, d)
        assert np.array_equal(r.t, full.t[::d])
        assert r.ticks == full.ticks and r.fault_bits == full.fault_bits and r.final_state == full.final_state
    with pytest.raises(vssea.ScenarioError, match=r"channels\[1\].*unknown channel"):
        sim.run(**busy(), channels=["error", "nope"])
    with pytest.raises(vssea.ScenarioError, match="record.decimate"):
        sim.run(**busy(), decimate=0)


def test_metrics_agree_with_numpy_on_the_full_run(sim):
    full = sim.run(**busy())
    e, t = full["error"], full.t
    band = float(np.median(np.abs(e)))
    metrics = {
        "rms_error": "rms(error)",
        "peak_torque": "max_abs(tau_m)",
        "mean_link": {"channel": "q_l", "statistic": "mean", "start": 0.1, "end": 0.2},
        "energy": "change(m1_elec_energy)",
        "settling": {"channel": "error", "statistic": "settling_time", "band": band},
        "charge": {"channel": "i_m1", "statistic": "integral", "start": 0.05},
    }
    r = sim.run(**busy(), channels=[], metrics=metrics)
    assert r.data.shape == (0, full.ticks)
    outside = np.nonzero(np.abs(e) > band)[0]
    want = {
        "rms_error": np.sqrt(np.mean(e**2)),
        "peak_torque": np.max(np.abs(full["tau_m"])),
        "mean_link": np.mean(full["q_l"][(t >= 0.1) & (t < 0.2)]),
        "energy": full["m1_elec_energy"][-1] - full["m1_elec_energy"][0],
        # Inside for good after the last tick outside; infinite if outside at the last tick.
        "settling": 0.0 if len(outside) == 0 else (math.inf if outside[-1] == len(e) - 1 else (outside[-1] + 1) * 1e-3),
        "charge": np.sum(full["i_m1"][t >= 0.05]) * 1e-3,
    }
    assert want["settling"] > 0 and want["rms_error"] > 0 and len(outside) > 0
    for k, w in want.items():
        assert r.metrics[k] == pytest.approx(w, rel=1e-12, abs=1e-15), k
    with pytest.raises(vssea.ScenarioError, match=r"metrics\[0\].statistic"):
        sim.run(**busy(), metrics=["median(error)"])
    with pytest.raises(vssea.ScenarioError, match=r"record.metrics\[0\].start"):
        sim.run(**busy(), metrics=[{"channel": "error", "statistic": "rms", "start": 5.0}])


def test_each_run_of_a_batch_equals_it_alone_bit_for_bit(config):
    soft = vssea.Simulator(config, spring="sdm")
    other = vssea.ActuatorConfig.paper_prototype()
    heavy = vssea.Simulator(other, spring={"linear": 200.0})
    n = round(DUR / 1e-3)
    scenarios = [busy(seed=s, kp=kp) for s in (1, 2) for kp in (30.0, 60.0)]
    scenarios.append({**busy(), "reference": 0.1 * np.cos(np.arange(n) * 0.01), "simulator": heavy})
    scenarios.append({"mode": "torque", "duration": 0.2, "reference": 2.0, "simulator": heavy})
    metrics = ["rms(error)", "max_abs(tau_m)"]
    for threads, lanes, chunk in ((1, 1, None), (2, 3, None), (2, 2, 2)):
        b = vssea.batch(
            scenarios, simulator=soft, channels=["q_l", "error"], decimate=3, metrics=metrics,
            threads=threads, lanes=lanes, progress=chunk is not None, chunk=chunk,
        )  # fmt: skip
        assert len(b) == len(scenarios) and b.values.shape == (len(scenarios), 2)
        for i, kw in enumerate(scenarios):
            kw = dict(kw)
            s = kw.pop("simulator", soft)
            alone = s.run(**kw, channels=["q_l", "error"], decimate=3, metrics=metrics)
            assert np.array_equal(b.runs[i].data, alone.data), i
            assert np.array_equal(b.values[i], [alone.metrics[m] for m in metrics]), i
            assert b.runs[i].final_state == alone.final_state and b.runs[i].fault_bits == alone.fault_bits
    same = soft.run_many(scenarios[:4], metrics=metrics, progress=False)
    assert np.array_equal(same.values, b.values[:4])
    assert same.runs[0].data.shape == (0, n)


def test_grids_and_tables(sim):
    b = sim.run_many(grid={"base": busy(), "seed": [1, 2, 3], "gains": [(30.0, 0.0, 0.6), (60.0, 0.0, 0.6)]},
                     metrics={"rms": "rms(error)"}, progress=False)  # fmt: skip
    assert [s["seed"] for s in b.scenarios] == [1, 1, 2, 2, 3, 3]
    df = b.to_pandas()
    assert list(df.columns) == ["seed", "gains", "rms", "faults"]
    assert np.array_equal(df["rms"].to_numpy(), b.metrics["rms"])
    one = sim.run(**{**busy(seed=2), "gains": (60.0, 0.0, 0.6)}, metrics=["rms(error)"])
    assert b.metrics["rms"][3] == one.metrics["rms(error)"]


def test_a_bad_scenario_of_a_batch_is_named_by_its_index(sim):
    scenarios = [busy(), busy(), {**busy(), "stiffness": -5.0}, busy()]
    with pytest.raises(vssea.ScenarioError, match=r"scenario 2 of the batch: scenario.stiffness"):
        vssea.batch(scenarios, simulator=sim, metrics=["rms(error)"], progress=False)
    with pytest.raises(vssea.ScenarioError, match=r"scenario 2 of the batch: scenario.stiffness"):
        vssea.batch(scenarios, simulator=sim, metrics=["rms(error)"], chunk=1)
    with pytest.raises(vssea.ScenarioError, match=r"scenario 1 of the batch"):
        vssea.batch([busy(), {**busy(), "mode": "sideways"}], simulator=sim, progress=False)
