"""The linear model with the stiffness channel and its 1 ms discrete form (analysis.linearize,
discretize, export_linear_model), against independent references: the matrix exponential and a
quadrature of it, the direct model's d tau / d x_r, and the nonlinear Eq. 1 with the map's
spring integrated by scipy (not the core's plant)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import quad_vec, solve_ivp
from scipy.linalg import expm

import vssea
from vssea import analysis as A

K0, Q0 = 200.0, 0.05  # an operating point off equilibrium: the stiffness channel is live there


@pytest.fixture(scope="module")
def plant(config, torque_map):
    return A.linearize(config, K0, Q0, torque_map)


def test_inputs_outputs_and_the_stiffness_channel(config, torque_map, plant):
    assert plant.input_labels == ["tau_m", "tau_l", "x_r"]
    op = A.operating_point(config, K0, Q0, torque_map)
    direct = vssea.Vsam(config).ldm(op["x_r"], Q0)
    # d tau_s / d x_r of the map against the direct model's analytic derivative.
    assert op["k_x"] == pytest.approx(direct.dtorque_dx, rel=1e-6)
    assert op["k"] == pytest.approx(direct.stiffness, rel=1e-6)
    assert op["tau_m"] == op["tau_l"] == pytest.approx(-direct.torque, rel=1e-7)
    jg = config["gear.ratio"] ** 2 * config["motor1.inertia"] + config["gear.inertia"]
    assert plant.B[1, 2] == pytest.approx(op["k_x"] / jg) and plant.B[3, 2] == pytest.approx(-op["k_x"] / config["link.inertia"])
    assert plant.D[3, 2] == op["k_x"]
    # At zero deflection the spring holds no torque whatever x_r: the channel is exactly zero.
    assert A.operating_point(config, K0, 0.0, torque_map)["k_x"] == 0.0


def test_discrete_model_is_the_matrix_exponential(plant):
    dt = 1e-3
    d = A.discretize(plant)
    assert d.dt == dt
    a, b = np.asarray(plant.A), np.asarray(plant.B)
    np.testing.assert_allclose(d.A, expm(a * dt), rtol=1e-12, atol=1e-15)
    # Bd = int_0^dt expm(A s) ds B by adaptive quadrature (not the block-exponential identity).
    bd, _ = quad_vec(lambda s: expm(a * s) @ b, 0.0, dt, epsrel=1e-13, epsabs=0.0)
    np.testing.assert_allclose(d.B, bd, rtol=1e-10, atol=1e-18)
    np.testing.assert_array_equal(d.C, plant.C)
    np.testing.assert_array_equal(d.D, plant.D)
    with pytest.raises(vssea.ScenarioError, match="dt"):
        A.discretize(plant, 0.0)


def _nonlinear(config, m, op, u_steps, t_end, dt):
    """Eq. 1 at the gear output with the map's spring, inputs piecewise constant on the samples
    (``u_steps``: list of ``(tick, tau_m, tau_l, x_r)`` from which each holds), by DOP853."""
    n = config["gear.ratio"]
    jg = n**2 * config["motor1.inertia"] + config["gear.inertia"]
    bg = n**2 * config["motor1.viscous"] + config["gear.viscous"]
    jl, bl, br = config["link.inertia"], config["link.viscous"], config["vsam.relative_damping"]
    ticks = round(t_end / dt)
    z = np.array([0.0, 0.0, Q0, 0.0])  # at rest at the operating point
    out = [z.copy()]
    inputs = []
    for k in range(ticks):
        tau_m, tau_l, x_r = next(u for t0, *u in reversed(u_steps) if k >= t0)
        inputs.append((tau_m, tau_l, x_r))

        def f(_t, z, tau_m=tau_m, tau_l=tau_l, x_r=x_r):
            qg, wg, ql, wl = z
            tau = float(m.torque(x_r, ql - qg))
            damp = br * (wl - wg)
            return [wg, (tau_m - bg * wg + tau + damp) / jg, wl, (-tau - damp - bl * wl - tau_l) / jl]

        z = solve_ivp(f, (k * dt, (k + 1) * dt), z, method="DOP853", rtol=1e-11, atol=1e-14).y[:, -1]
        out.append(z.copy())
    return np.array(out[:-1]), np.array(inputs)


def _compare(config, m, plant, amp):
    """Largest output error of the 1 ms linear model, over its largest output, per output, for
    steps of ``amp`` times (0.5 Nm of tau_m at t = 0, 0.1 mm of x_r at 0.1 s)."""
    op = A.operating_point(config, K0, Q0, m)
    dt, t_end = 1e-3, 0.4
    dm, dx = 0.5 * amp, 1e-4 * amp
    steps = [
        (0, op["tau_m"] + dm, op["tau_l"], op["x_r"]),
        (100, op["tau_m"] + dm, op["tau_l"], op["x_r"] + dx),
    ]
    z, u = _nonlinear(config, m, op, steps, t_end, dt)
    br = config["vsam.relative_damping"]
    tau = np.array([float(m.torque(x, ql - qg)) for (qg, _, ql, _), (_, _, x) in zip(z, u, strict=True)])
    y_nl = np.column_stack([z[:, 0], z[:, 2] - Q0, z[:, 2] - z[:, 0] - Q0, tau + br * (z[:, 3] - z[:, 1]) - op["tau_s"]])
    d = A.discretize(plant, dt)
    du = u - np.array([op["tau_m"], op["tau_l"], op["x_r"]])
    x = np.zeros(4)
    y_lin = []
    for k in range(len(du)):
        y_lin.append(d.C @ x + d.D @ du[k])
        x = d.A @ x + d.B @ du[k]
    y_lin = np.array(y_lin)
    return np.max(np.abs(y_nl - y_lin), axis=0) / np.max(np.abs(y_lin), axis=0)


def test_a_step_of_the_linear_model_matches_a_small_signal_nonlinear_simulation(config, torque_map, plant):
    err = _compare(config, torque_map, plant, 1.0)
    half = _compare(config, torque_map, plant, 0.5)
    # Small (measured: 2e-6 of q_g, 2e-4 of q_l, 5e-3 of the deflection and tau_s) ...
    assert np.all(err < 1e-2), err
    # ... and the error is second order in the step, as from the exact tangent: halving the steps
    # halves it relative to the (halved) response (measured ratio 1.998).
    ratio = err / half
    assert np.all((ratio > 1.8) & (ratio < 2.2)), ratio


def test_export_writes_both_models(config, torque_map, tmp_path):
    path = tmp_path / "model.json"
    out = A.export_linear_model(path, config, K0, Q0, torque_map)
    back = json.loads(path.read_text())
    assert back == json.loads(json.dumps(out))
    assert back["inputs"] == ["tau_m", "tau_l", "x_r"] and back["units"]["x_r"] == "m"
    assert back["discrete"]["dt"] == 1e-3 and back["discrete"]["hold"] == "zero-order"
    plant = A.linearize(config, K0, Q0, torque_map)
    np.testing.assert_array_equal(np.array(back["continuous"]["B"]), plant.B)
    np.testing.assert_array_equal(np.array(back["discrete"]["A"]), A.discretize(plant).A)
    assert back["operating_point"]["x_r"] == pytest.approx(A.operating_point(config, K0, Q0, torque_map)["x_r"])
    assert math.isfinite(back["operating_point"]["k_x"])
