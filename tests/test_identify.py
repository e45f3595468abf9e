"""Parameter identification: the replay of a recorded run, the fit on runs simulated with known,
perturbed parameters and encoder noise, what the built-in excitation cannot tell apart, bad input,
and ``vssea identify`` on the command line."""

import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vssea
from vssea import identification as I

BASE = vssea.ActuatorConfig.paper_prototype()

#: The "bench": the prototype with its dynamics perturbed by 10-20 % and Coulomb friction where
#: the defaults have none. The gear's efficiency stays at the default (not identifiable from this
#: excitation, see test_what_the_excitation_cannot_tell_apart).
TRUE = {
    "motor1.inertia": BASE["motor1.inertia"] * 1.2,
    "motor1.viscous": BASE["motor1.viscous"] * 0.8,
    "motor1.coulomb": 2e-3,
    "link.inertia": BASE["link.inertia"] * 0.9,
    "vsam.relative_damping": 2.0,
    "motor2.inertia": BASE["motor2.inertia"] * 1.15,
    "motor2.viscous": BASE["motor2.viscous"] * 1.1,
    "motor2.coulomb": 1e-3,
}
MOTOR1 = ("motor1.inertia", "motor1.viscous", "motor1.coulomb", "link.inertia", "vsam.relative_damping")
MOTOR2 = ("motor2.inertia", "motor2.viscous", "motor2.coulomb")


@pytest.fixture(scope="module")
def truth():
    return BASE.replace(TRUE)


@pytest.fixture(scope="module")
def runs(truth):
    # 0.3 counts rms of encoder noise on top of the quantization; 3 s per motor keeps the test short.
    out = I.experiment(vssea.Simulator(truth), truth, sensors={"angle_noise": 0.3, "seed": 3}, duration=3.0)
    assert [r.experiment for r in out] == ["identify_motor1", "identify_motor2"]
    return out


def test_replay_of_a_run_is_the_run_bit_for_bit(runs, truth):
    for run in runs:
        rep = I.replay(run, truth)
        for ch in ("q_g", "q_l", "q_m2", "x_r", "i_m1", "i_m2"):
            np.testing.assert_array_equal(rep[ch].view(np.uint64), run[ch].view(np.uint64), err_msg=f"{run.experiment} {ch}")


def test_the_experiment_stays_within_the_limits(runs, truth):
    m1, m2 = runs
    assert np.max(np.abs(m1["i_m1_cmd"])) <= truth["motor1.current_continuous"]
    assert np.max(np.abs(m2["i_m2_cmd"])) <= truth["motor2.current_continuous"]
    assert np.max(np.abs(m1["deflection"])) < truth["vsam.deflection_limit"]
    lo, hi = truth["rollers.min"], truth["rollers.max"]
    assert lo <= m2["x_r"].min() and m2["x_r"].max() <= hi
    # It moved: thousands of counts on the gear's and motor 2's encoders.
    count_g = 2 * np.pi / (truth["encoders.motor1_ppr"] * truth["encoders.quadrature"] * truth["gear.ratio"])
    count_m2 = 2 * np.pi / (truth["encoders.motor2_ppr"] * truth["encoders.quadrature"])
    assert np.ptp(m1["meas_q_g"]) / count_g > 1000 and np.ptp(m2["meas_q_m2"]) / count_m2 > 1000


def test_motor2_and_its_screw_recovered_within_one_percent(runs, truth):
    # Motor 2's encoder only: the gear and the link stand still in this run (their readings are a
    # constant less the noise's flicker across one count edge, which no parameter changes).
    fit = vssea.identify(runs[1], params=MOTOR2, config=BASE, channels=("meas_q_m2",))
    for p in MOTOR2:
        assert fit.identifiable[p], (p, fit.reasons[p])
        assert abs(fit.values[p] / truth[p] - 1) < 0.01, (p, fit.values[p], truth[p])
        # The start was 10-100 % away: the fit moved.
        assert abs(fit.start[p] / truth[p] - 1) > 0.05
    # At the fit the residual is the quantization and the noise: 1/12 + 0.3^2 counts^2.
    assert 0.8 * (1 / 12 + 0.09) < fit.s2 < 1.25 * (1 / 12 + 0.09)
    assert fit.rms["identify_motor2"]["meas_q_m2"]["start"] > 100 * fit.rms["identify_motor2"]["meas_q_m2"]["fit"]


def test_motor1_link_and_damping_recovered(runs, truth):
    fit = I.identify(runs[0], MOTOR1, config=BASE, channels=("meas_q_g", "meas_q_l"))
    print(fit.summary())
    for p in ("motor1.inertia", "motor1.viscous", "motor1.coulomb"):
        assert fit.identifiable[p], (p, fit.reasons[p])
    for p in MOTOR1:
        if fit.identifiable[p]:
            assert abs(fit.values[p] / truth[p] - 1) < 0.01, (p, fit.values[p], truth[p])
    # The link and the relative damping are seen through the deflection, a few link-encoder counts
    # at this excitation: recovered to a few percent (docs/identification.md says why not better).
    assert abs(fit.values["link.inertia"] / truth["link.inertia"] - 1) < 0.05
    assert abs(fit.values["vsam.relative_damping"] / truth["vsam.relative_damping"] - 1) < 0.03
    assert 0.8 * (1 / 12 + 0.09) < fit.s2 < 1.25 * (1 / 12 + 0.09)


def test_what_the_excitation_cannot_tell_apart(runs, truth):
    """At the true values (the fit starts there): the motor's and the gear's inertias enter only as
    J_m1 + J_g / N^2; the screw's efficiency acts on the axial force, which no deflection of these
    runs makes; the gear's efficiency acts on the torque the gear transmits, with the link free only
    the link's inertial torque."""
    params = ("motor1.inertia", "gear.inertia", "ball_screw.efficiency", "gear.efficiency", "motor1.coulomb")
    fit = I.identify(runs, params, config=truth, max_nfev=3)
    assert not fit.identifiable["gear.inertia"] and not fit.identifiable["motor1.inertia"]
    assert "gear.inertia" in fit.reasons["motor1.inertia"]
    assert any({"motor1.inertia", "gear.inertia"} <= set(c) for c in fit.combinations)
    assert not fit.identifiable["ball_screw.efficiency"]
    assert not fit.identifiable["gear.efficiency"]
    assert abs(fit.correlation[params.index("gear.efficiency"), params.index("motor1.coulomb")]) > 0.9


def test_identified_config_and_report_written(runs, tmp_path):
    fit = I.identify(runs[1], MOTOR2, config=BASE)
    paths = fit.save(tmp_path, figure=False)
    cfg = vssea.ActuatorConfig.from_toml(paths["config"])
    for p in MOTOR2:
        assert cfg[p] == fit.values[p]
    # Everything not fitted is the start configuration's.
    assert cfg.replace({p: BASE[p] for p in MOTOR2}).to_toml_string() == BASE.to_toml_string()
    rep = json.loads(Path(paths["report"]).read_text())
    assert [p["name"] for p in rep["params"]] == list(MOTOR2)


def test_identification_figure_follows_the_figure_rules(runs, tmp_path):
    """One legend below the axes (none over data), the panels lettered a, b, c row by row, and the
    figure written in the format and at the dpi asked for (default: PNG at 150 dpi)."""
    import matplotlib.pyplot as plt
    from test_figures import _reading_order, check_rules

    fit = I.identify(runs[1], MOTOR2, config=BASE, channels=("meas_q_m2",))
    fig = fit.figure()
    try:
        check_rules(fig)
        shown = [ax for ax in _reading_order(fig.axes) if ax.get_visible()]
        assert [ax.get_title()[:3] for ax in shown] == ["a) ", "b) "]  # q_m2, then the residuals
    finally:
        plt.close(fig)
    png = fit.save(tmp_path, stem="a")["figure"]
    assert png == str(tmp_path / "a.png")
    assert struct.unpack(">II", Path(png).read_bytes()[16:24]) == (975, 1500)  # 6.5 in x 10 in at 150 dpi
    png = fit.save(tmp_path, stem="b", dpi=72)["figure"]
    assert struct.unpack(">II", Path(png).read_bytes()[16:24]) == (468, 720)
    svg = fit.save(tmp_path, stem="c", fmt="svg")["figure"]
    assert svg == str(tmp_path / "c.svg") and Path(svg).read_bytes().startswith(b"<?xml")


def test_cli_identify_writes_the_updated_config(runs, tmp_path):
    data, side = runs[1].save(tmp_path / "m2")
    out = tmp_path / "out"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "vssea.cli",
            "identify",
            side,
            "--params",
            ",".join(MOTOR2),
            "--out",
            str(out),
            "--format",
            "svg",
            "--dpi",
            "72",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    # --format reaches the figure: an SVG (its size in points, whatever the dpi; --dpi below).
    assert sorted(p.name for p in out.iterdir()) == ["identified.json", "identified.svg", "identified.toml"]
    head = (out / "identified.svg").read_text()[:2000]
    assert head.startswith("<?xml") and 'width="468pt" height="720pt"' in head
    cfg = vssea.ActuatorConfig.from_toml(out / "identified.toml")
    for p in MOTOR2:
        assert abs(cfg[p] / TRUE[p] - 1) < 0.01, (p, cfg[p])
    assert "motor2.inertia" in r.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "vssea.cli", "identify", side, "--params", "motor2.inertia,leaf.nope", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert bad.returncode != 0 and "leaf.nope" in bad.stderr and "Traceback" not in bad.stderr


def test_bad_input_names_the_problem(runs):
    with pytest.raises(I.IdentificationError, match="unknown parameter 'link.mass'"):
        I.identify(runs[1], ["link.mass"], config=BASE)
    with pytest.raises(I.IdentificationError, match="changes the spring"):
        I.identify(runs[1], ["leaf.thickness"], config=BASE)
    with pytest.raises(I.IdentificationError, match="encoders.link_ppr"):
        I.identify(runs[1], ["encoders.link_ppr"], config=BASE)
    with pytest.raises(I.IdentificationError, match="more than once"):
        I.identify(runs[1], ["motor2.inertia", "motor2.inertia"], config=BASE)
    cut = vssea.Run(
        channels={"t": runs[1]["t"], "q_g": runs[1]["q_g"]},
        units={"t": "s", "q_g": "rad"},
        descriptions={"t": "", "q_g": ""},
        config_toml=BASE.to_toml_string(),
    )
    with pytest.raises(I.IdentificationError, match="i_m1_cmd"):
        I.identify(cut, ["motor2.inertia"])
    with pytest.raises(I.IdentificationError, match=r"motor1_amplitude = 5.0 A is outside the allowed range"):
        I.experiment_specs(BASE, motor1_amplitude=5.0)
    with pytest.raises(I.IdentificationError, match="band"):
        I.multisine(1.0, 1e-3, (10.0, 600.0), 1.0)
    with pytest.raises(I.IdentificationError, match="ramp"):
        I.multisine(1.0, 1e-3, (1.0, 20.0), 1.0, ramp=0.0)


def test_multisine_ends_at_rest():
    """A free inertia driven by the excitation ends where it started, at rest: the signal's integral
    and its first moment vanish; it starts and ends at zero and peaks at the amplitude."""
    dt = 1e-3
    for ramp in (1.0, 0.25):
        u = I.multisine(3.0, dt, (0.5, 40.0), 0.7, start=0.1, ramp=ramp)
        assert len(u) == 3000 and np.max(np.abs(u)) == pytest.approx(0.7, rel=1e-12)
        assert u[0] == 0.0 and abs(u[-1]) < 1e-3
        speed = np.cumsum(u) * dt
        angle = np.cumsum(speed) * dt
        assert abs(speed[-1]) < 1e-9 * 0.7 * 3 and abs(angle[-1]) < 1e-6
    # The ramp: the second half carries more than the first.
    u = I.multisine(3.0, dt, (0.5, 40.0), 1.0, start=0.1, ramp=0.25)
    assert np.sqrt(np.mean(u[1500:] ** 2)) > 1.5 * np.sqrt(np.mean(u[100:1500] ** 2))


def test_report_reruns_the_claims_with_an_identified_config(tmp_path):
    """The report's section for an identified configuration: the same claims, judged with it. At a
    relative damping of 3 Nm s/rad the soft link loop settles (at the prototype's 1.5 it keeps a
    limit cycle, as in Fig. 10b), so that verdict changes, and the section says so."""
    from vssea import report as R

    sim = vssea.Simulator()
    runs, side = R.run_all(sim)
    claims = R.evaluate_claims(runs, side)
    ident = BASE.replace({"vsam.relative_damping": 3.0, "link.inertia": 0.027})
    res = R.identified_claims(ident, sim)
    assert [c.id for c in res["claims"]] == [c.id for c in claims]
    before = {c.id: c.holds for c in claims}
    after = {c.id: c.holds for c in res["claims"]}
    assert before["fig10-soft-vibrates"] and not after["fig10-soft-vibrates"]
    blocks = R.identified_blocks(ident, BASE, claims, runs, res, str(tmp_path))
    text = blocks[1][1]
    assert "fig10-soft-vibrates" in text
    values = blocks[2][1]
    assert [r[0] for r in values.rows] == ["vsam.relative_damping", "link.inertia"]
    assert values.rows[1][4] == "-10.0 %"
    assert (tmp_path / "identified_fig10.png").stat().st_size > 10_000


@pytest.fixture(scope="module")
def emulator_runs(tmp_path_factory):
    """The built-in experiment on `vssea emulate` (a second process, the perturbed configuration as
    its plant, the stepped link clock: virtual time), recorded by the host with the prototype's
    configuration. Each run is preceded by a settling run (not fitted): a device starts where it
    stands, so its replays start at the first readings."""
    from test_emulator import EmulatorProcess

    from vssea import device as D

    bench = tmp_path_factory.mktemp("emu") / "bench.toml"
    bench.write_text(BASE.replace(TRUE).to_toml_string())
    with EmulatorProcess("--spring", "sdm", "--clock", "stepped", "--config", str(bench)) as emu:
        dev = D.connect(emu.address, clock="stepped")
        runs = I.experiment(dev, BASE, duration=2.0, spring="sdm")
        emu.stop()
    assert [r.source for r in runs] == [f"device:udp:{emu.address}"] * 2
    return runs


def test_an_emulator_run_identifies_motor1_the_same(emulator_runs):
    fit = I.identify(emulator_runs[0], MOTOR1, config=BASE, channels=("meas_q_g", "meas_q_l"), initial="measured")
    print(fit.summary())
    for p in MOTOR1[:3]:
        assert abs(fit.values[p] / TRUE[p] - 1) < 0.01, (p, fit.values[p], TRUE[p])
    for p in ("motor1.inertia", "motor1.coulomb"):
        assert fit.identifiable[p], (p, fit.reasons[p])
    for p in MOTOR1:
        if fit.identifiable[p]:
            assert abs(fit.values[p] / TRUE[p] - 1) < 0.01, (p, fit.values[p], TRUE[p])
    assert fit.s2 < 0.15  # quantization alone: the emulator adds no noise


def test_an_emulator_run_identifies_motor2_the_same(emulator_runs):
    fit = I.identify(emulator_runs[1], MOTOR2, config=BASE, channels=("meas_q_m2",), initial="measured")
    print(fit.summary())
    for p in MOTOR2:
        assert fit.identifiable[p], (p, fit.reasons[p])
        assert abs(fit.values[p] / TRUE[p] - 1) < 0.01, (p, fit.values[p], TRUE[p])
    # Not asserted: the rms residual, 0.67 counts against 0.29 for the quantization alone (0.42 on the
    # same experiment in simulation): something on the device path moves motor 2 by a few counts
    # that the replay does not (docs/identification.md, "Not done").


def test_cli_identify_experiment_records_and_fits(tmp_path):
    """`vssea identify --experiment`: the built-in experiment in simulation (with encoder noise), its
    runs saved, the fit of the default parameters written. On the prototype itself the fit finds
    the prototype."""
    out = tmp_path / "exp"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "vssea.cli",
            "identify",
            "--experiment",
            "--duration",
            "1.5",
            "--noise",
            "0.3",
            "--out",
            str(out),
            "--dpi",
            "100",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    for name in ("identify_motor1", "identify_motor2"):
        assert vssea.Run.load(out / "runs" / f"{name}.json").experiment == name
    cfg = vssea.ActuatorConfig.from_toml(out / "identified.toml")
    rep = json.loads((out / "identified.json").read_text())
    assert [p["name"] for p in rep["params"]] == list(I.DEFAULT_PARAMS)
    for p in rep["params"]:
        if p["identifiable"] and BASE[p["name"]] != 0:
            assert abs(cfg[p["name"]] / BASE[p["name"]] - 1) < 0.01, p
    png = (out / "identified.png").read_bytes()
    assert len(png) > 10_000
    assert struct.unpack(">II", png[16:24]) == (1300, 1000)  # --dpi 100: two runs, 6.5 in x 10 in each
