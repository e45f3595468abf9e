"""vssea.experiments: the paper's Figs. 9-15 as named, parameterized experiments."""

import math

import pytest

import vssea
from vssea import experiments as E


@pytest.fixture(scope="module")
def sim(config, torque_map):
    return vssea.Simulator(config, torque_map)


def test_every_figure_is_an_experiment():
    assert E.names() == ["fig9", "fig10", "fig11", "fig12", "fig13", "fig14", "fig15"]
    assert [len(E.get(n).panels()) for n in E.names()] == [2, 2, 4, 4, 2, 2, 2]


def test_panel_names_are_the_panels_of_the_table(sim):
    """Every panel of Figs. 9-14 has one flat name; Simulator.experiment runs its scenario, with the
    parameters the table gives (the values checked against the paper below)."""
    assert set(E.PANELS) == set(vssea.EXPERIMENTS)
    shown = [(n, m, v) for n, e in E.EXPERIMENTS.items() if n != "fig15" for m, v in e.panels()]
    assert sorted(shown, key=str) == sorted(E.PANELS.values(), key=str)
    for flat, (name, mode, variant) in E.PANELS.items():
        exp = E.get(name)
        mine = sim.spec(**E.run_kwargs(sim, exp, exp.params(mode, variant), mode, variant))
        assert mine == sim.spec(**sim.experiment_kwargs(flat)), flat
        assert E.resolve(flat) == (exp, mode, variant)


def test_scenarios_follow_the_parameters(sim):
    """The spec of a panel is made of its parameters: the profiles carry the values the paper gives."""
    spec = sim.experiment_kwargs("fig9_stiff")
    assert spec["mode"] == "gear_position" and spec["duration"] == 4.5
    assert spec["load"] == {"kind": "step", "time": 2.0, "before": 0.0, "after": 15.0}
    assert spec["stiffness"] == {"kind": "constant", "value": 985.0}
    fast = sim.experiment_kwargs("fig11_soft_fast")["reference"]
    assert fast == {"kind": "one_minus_cos", "amplitude": math.pi / 2, "frequency": 1.0, "start": 1.0}
    track = sim.experiment_kwargs("fig12_stiff_tracking")["reference"]
    assert track["kind"] == "sine" and track["offset"] == -0.02 and track["amplitude"] == -0.01
    f13 = sim.experiment_kwargs("fig13_fast")
    lo, hi = sim.config["rollers.min"], sim.config["rollers.max"]
    assert f13["motor2_mode"] == "roller" and f13["duration"] == 3.0
    assert math.isclose(f13["stiffness"]["offset"] + 2 * f13["stiffness"]["amplitude"], lo + 2e-5)
    # Fig. 14: the deflection reference gives 5 Nm of spring torque at the loop's roller position,
    # plus Eq. 14's P offset 5 Nm / Kp (Kp = 2500, Fig. 12 caption).
    c = sim.config
    coef = 3 * c["leaf.count"] * c.leaf_rigidity * c["vsam.lever_radius"] ** 2
    for flat, k in (("fig14_soft", 21.0), ("fig14_stiff", 985.0)):
        dq = -sim.experiment_kwargs(flat)["reference"]["to"] - 5.0 / 2500.0
        # The stiffness loop's roller for k: Eq. 9 at q = 0 inverted, kept 10 um inside the travel.
        x = min(max((coef / k) ** (1 / 3), lo + 1e-5), hi - 1e-5)
        assert abs(float(sim.map.torque(x, dq)) - 5.0) < 1e-6, flat
        assert abs(dq - 5.0 / k) < 0.1 * 5.0 / k, flat


def test_paper_defaults():
    assert E.get("fig9").params("soft") == {
        "reference": math.pi / 2,
        "load_time": 2.0,
        "duration": 4.5,
        "stiffness": 21.0,
        "load": 5.0,
    }
    assert E.get("fig9").params("stiff")["load"] == 15.0
    assert E.get("fig10").params("stiff")["load"] == 10.0
    f11 = E.get("fig11")
    assert f11.params("stiff", "slow")["amplitude"] == 2 * math.pi and f11.params("soft", "fast")["frequency"] == 1.0
    assert E.get("fig14").params("soft")["modulation"] == 0.1
    assert E.get("fig15").defaults == E.get("fig14").defaults
    assert all(k in E.get(n).units for n in E.names() for k in E.get(n).params(*E.get(n).panels()[0]))


def test_overrides_and_errors(sim):
    # An amplitude motor 1 can follow at 1 Hz (its back-EMF caps the output at ~2.2 rad/s).
    r = E.run("fig11", "stiff", "fast", simulator=sim, amplitude=0.25, duration=1.5)
    assert r.params["amplitude"] == 0.25 and r.rows == 1500 and r.label == "fig11/stiff/fast"
    assert r.spec["reference"]["amplitude"] == 0.25 and r.faults == ()
    with pytest.raises(vssea.ScenarioError, match='unknown parameter "bogus"; one of .*, seed, spring, config'):
        E.run("fig9", simulator=sim, bogus=1)
    with pytest.raises(vssea.ScenarioError, match='mode "medium" is not one of soft, stiff'):
        E.run("fig9", "medium", simulator=sim)
    with pytest.raises(vssea.ScenarioError, match='fig13: has no modes \\(got "soft"\\)'):
        E.run("fig13", "soft", simulator=sim)
    with pytest.raises(vssea.ScenarioError, match='unknown experiment "fig16"; one of fig9, fig10'):
        E.get("fig16")
    with pytest.raises(vssea.ScenarioError, match="cannot take mode"):
        E.resolve("fig9_soft", "stiff")


def test_config_override_changes_the_plant(sim):
    """config.<field> keys run on a changed configuration (e.g. the relative damping of the VSAM)."""
    base = E.run("fig10", "soft", simulator=sim, duration=2.0)
    damped = E.run("fig10", "soft", simulator=sim, duration=2.0, **{"config.vsam.relative_damping": 3.0})
    assert damped.config["vsam.relative_damping"] == 3.0 and base.config["vsam.relative_damping"] == 1.5
    assert not (base["q_l"] == damped["q_l"]).all()
    with pytest.raises(vssea.ConfigError):
        E.run("fig10", "soft", simulator=sim, **{"config.vsam.relative_damping": -1.0})


def test_seed_recorded(sim):
    r = E.run("fig9", "stiff", simulator=sim, seed=7, duration=0.2)
    assert r.seed == 7 and r.spec["sensors"]["seed"] == 7
    assert E.run("fig9", "stiff", simulator=sim, duration=0.2).seed == 0
