"""vssea.experiments: the paper's Figs. 9-15 as named, parameterized experiments."""

import math

import pytest

import vssea
from vssea import experiments as E
from vssea.simulation import _EXPERIMENTS


@pytest.fixture(scope="module")
def sim(config, torque_map):
    return vssea.Simulator(config, torque_map)


def test_every_figure_is_an_experiment():
    assert E.names() == ["fig9", "fig10", "fig11", "fig12", "fig13", "fig14", "fig15"]
    assert [len(E.get(n).panels()) for n in E.names()] == [2, 2, 4, 4, 2, 2, 2]


def test_defaults_are_the_simulator_scenarios(sim):
    """With the paper's defaults every panel runs exactly the Simulator.experiment scenario."""
    assert set(E._LEGACY.values()) == set(_EXPERIMENTS)
    for (name, mode, variant), legacy in E._LEGACY.items():
        exp = E.get(name)
        mine = sim.spec(**E.run_kwargs(sim, exp, exp.params(mode, variant)))
        assert mine == sim.spec(**_EXPERIMENTS[legacy][1](sim)), legacy
        assert E.resolve(legacy) == (exp, mode, variant)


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
    assert E.get("fig15").defaults is E.get("fig14").defaults
    assert all(k in E.get(n).units for n in E.names() for k in E.get(n).params(*E.get(n).panels()[0]))


def test_overrides_and_errors(sim):
    # An amplitude motor 1 can follow at 1 Hz (its back-EMF caps the output at ~2.2 rad/s).
    r = E.run("fig11", "stiff", "fast", simulator=sim, amplitude=0.25, duration=1.5)
    assert r.params["amplitude"] == 0.25 and r.rows == 1500 and r.label == "fig11/stiff/fast"
    assert r.spec["reference"]["amplitude"] == 0.25 and r.faults == ()
    with pytest.raises(vssea.ScenarioError, match="unknown parameter 'bogus'"):
        E.run("fig9", simulator=sim, bogus=1)
    with pytest.raises(vssea.ScenarioError, match="mode 'medium'"):
        E.run("fig9", "medium", simulator=sim)
    with pytest.raises(vssea.ScenarioError, match="takes no mode"):
        E.run("fig13", "soft", simulator=sim)
    with pytest.raises(vssea.ScenarioError, match="unknown experiment"):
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
