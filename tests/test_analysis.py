"""vssea.analysis on known signals and the linearised plant; every Section IV claim against the runs."""

import math

import control
import numpy as np
import pytest

import vssea
from vssea import analysis as A
from vssea import report


def test_step_metrics_of_a_second_order_response():
    zeta, wn = 0.5, 10.0
    t = np.arange(0, 5, 1e-4)
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    m = A.step_metrics(t, y, target=1.0)
    assert m.overshoot == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), rel=1e-3)
    assert m.settling_time == pytest.approx(0.81, abs=0.05)  # 2 % band, ~4 / (zeta wn)
    assert m.rise_time == pytest.approx(0.164, abs=0.01)
    assert abs(m.steady_state_error) < 1e-6
    assert A.step_metrics(t, 2 * y, target=2.0, t0=0.0).overshoot == pytest.approx(m.overshoot)
    with pytest.raises(vssea.ScenarioError):
        A.step_metrics(t, y, target=0.0)


def test_tracking_and_disturbance_metrics():
    t = np.linspace(0, 10, 10001)
    ref = np.sin(t)
    te = A.tracking_error(t, ref + 0.1, ref, start=1.0)
    assert te.rms == pytest.approx(0.1) and te.peak == pytest.approx(0.1) and te.relative_rms == pytest.approx(0.05, rel=1e-3)
    y = np.where(t < 2, 0.0, 0.3 * np.exp(-(t - 2)))
    d = A.disturbance_rejection(t, y, t_dist=2.0, nominal=0.0, tolerance=0.01)
    assert d.peak_deviation == pytest.approx(0.3) and d.recovery_time == pytest.approx(math.log(30), abs=2e-3)
    assert A.disturbance_rejection(t, 0.3 + 0 * t, t_dist=2.0, nominal=0.0, tolerance=0.01).recovery_time == math.inf
    assert A.oscillation(t, 0.5 * t + 0.2 * np.sin(20 * t), start=1, end=9) == pytest.approx(0.4, rel=1e-2)


def test_linearisation_matches_eq1(config, torque_map):
    plant = A.linearize(config, 985.0, 0.0, torque_map)
    assert isinstance(plant, control.StateSpace)
    assert plant.input_labels == ["tau_m", "tau_l", "x_r"] and plant.output_labels == ["q_g", "q_l", "deflection", "tau_s"]
    n = config["gear.ratio"]
    jg = n**2 * config["motor1.inertia"] + config["gear.inertia"]
    jl = config["link.inertia"]
    k = float(torque_map.stiffness(config["rollers.min"], 0.0))
    wn = math.sqrt(k * (1 / jg + 1 / jl))
    poles = np.linalg.eigvals(plant.A)
    assert np.max(np.abs(poles)) == pytest.approx(wn, rel=1e-3)
    # Static: a load tau_l held by the gear (clamped) deflects the link by -tau_l / k.
    clamped = A.linearize(config, 21.0, 0.0, torque_map)
    k_soft = -clamped.C[3, 0]
    assert k_soft == pytest.approx(21.0, rel=1e-3)
    # The spring torque tracks the deflection: tau_s = k (q_l - q_g) at rest.
    x = np.array([0.1, 0.0, 0.15, 0.0])
    assert (clamped.C @ x)[3] == pytest.approx(k_soft * 0.05)


def test_linearisation_against_the_simulator(config, torque_map):
    """Open loop (torque mode, linear spring, no sensors in the loop): the linear model's response equals Eq. 1's."""
    # The linear model has no gear loss (a load-dependent friction): the simulator runs without it.
    sim = vssea.Simulator(config.replace({"gear.efficiency": 1.0, "gear.backdrive_efficiency": 1.0}), spring={"linear": 300.0})
    k = 300.0
    r = sim.run("torque", 0.5, reference=vssea.profiles.step(0.1, 2.0), stiffness=985.0, motor2_mode="off")
    plant = A.linearize(config, 985.0, 0.0, torque_map)
    a = plant.A.copy()  # the same plant with the linear spring k in place of the map's tangent
    n = config["gear.ratio"]
    jg = n**2 * config["motor1.inertia"] + config["gear.inertia"]
    jl = config["link.inertia"]
    a[1, 0], a[1, 2], a[3, 0], a[3, 2] = -k / jg, k / jg, k / jl, -k / jl
    lin = control.ss(a, plant.B[:, :2], plant.C, plant.D[:, :2])
    u = np.vstack([r["tau_m"], r["tau_l"]])
    resp = control.forced_response(lin, T=r.t, U=u)
    # ZOH held torque vs linear interpolation: agree to ~1e-4 rad on the link.
    assert np.max(np.abs(resp.outputs[1] - r["q_l"])) < 2e-4 * max(1.0, np.max(np.abs(r["q_l"])))


def test_stiffness_sweep(config, torque_map):
    rows = A.stiffness_sweep(config, [21.0, 985.0], torque_map)
    assert rows[0]["natural_frequency"] < rows[1]["natural_frequency"]
    assert rows[1]["natural_frequency"] == pytest.approx(29.0, abs=0.5)  # docs/dynamics.md: the stiff 29 Hz spring mode
    assert rows[1]["stable"] and not rows[0]["stable"]  # Eq. 13 across the soft spring: unstable (docs/dynamics.md)
    assert rows[1]["bandwidth"] > 5.0
    gear = A.stiffness_sweep(config, [21.0, 985.0], torque_map, loop="gear_position")
    assert all(r["stable"] for r in gear)


@pytest.fixture(scope="module")
def runs(config, torque_map):
    return report.run_all(vssea.Simulator(config, torque_map))


# Every claim of Section IV and its verdict in the model; a change in the physics that flips one fails here.
EXPECTED = {
    "fig9-soft": True,
    "fig9-stiff": True,
    "fig9-sensitivity": True,
    "fig10-stiff": True,
    "fig10-robustness": True,
    "fig10-soft-vibrates": True,
    "fig10-soft-threshold": False,  # no load threshold in the model (docs/dynamics.md section 6)
    # Within motor 1's reach (1 Hz, K = 0.26 rad) the soft mode follows, 5x worse than stiff: degraded, not failed.
    "fig11-soft-fast": False,
    "fig11-stiff-fast": False,  # K = pi/2 at 1 Hz needs 9.9 rad/s; motor 1 reaches 2.17 rad/s (back-EMF)
    "fig11-bandwidth": True,
    "fig11-range": True,
    "fig11-slow": False,  # 2 pi at 0.1 Hz needs 3.95 rad/s: both modes are voltage-limited alike
    "fig12-soft-safe": True,
    "fig12-pid": False,  # stiff deflection loop keeps a P offset (72 % of the reference)
    "fig13-hold": True,
    "fig13-speed": True,
    "softest-to-stiffest": True,
    "modulation-speed": True,
    "fig14-bounded": True,
    "fig15-energy": True,
    "stiffness-range": True,
    "deflection-range": False,  # judged on the safe deflection: +-25 deg only up to ~38 Nm/rad (2.7 deg stiffest)
}


def test_every_claim_against_the_runs(runs, vsam):
    claims = report.evaluate_claims(*runs, vsam=vsam)
    assert {c.id: c.holds for c in claims} == EXPECTED
    for c in claims:
        assert c.paper and c.ours
        if not c.holds:
            assert c.note, c.id  # every claim that does not hold says why


def test_fig15_energy_and_force_tracking(runs):
    r14 = runs[0]["fig14"]
    soft, stiff = A.modulation_energy(r14[("soft", None)]), A.modulation_energy(r14[("stiff", None)])
    assert 0 < stiff.electrical < soft.electrical < soft.stored_mean
    assert soft.max_current < 15.0
    ft = A.force_tracking_error(runs[0]["fig12"][("soft", "tracking")], start=1.5)
    assert ft.rms < 0.1  # Nm
    with pytest.raises(vssea.ScenarioError):
        A.force_tracking_error(runs[0]["fig9"][("soft", None)])
