"""The trajectory-agreement claims of ``benches/compare_peers.py``, on a short run: every
peer (a numpy RK4, the same RK4 on plain floats, scipy ``solve_ivp`` between control ticks, MuJoCo's RK4 when it is installed, the
map spring through MuJoCo's passive callback) drives the same plant with vssea's controller and
follows vssea's trajectory; simple-pid on vssea's measurements gives vssea's PID output."""

from __future__ import annotations

import pathlib
import sys

import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "benches"))
from peers import model, plain  # noqa: E402

import vssea  # noqa: E402

DURATION_MOVE = 1.0  # s: the reference moves from 0.5 s on


@pytest.fixture(scope="module")
def setup():
    cfg = model.config()
    sim = vssea.Simulator(cfg)
    return cfg, model.Params.of(cfg), sim


def reference_run(setup, k, nonlinear):
    cfg, p, sim = setup
    r = model.run_vssea(cfg, k, DURATION_MOVE, nonlinear, sim)
    assert not r.faults
    assert np.ptp(r["q_l"]) > 0.01  # the link moves
    y0 = [r["q_g"][0] * p.n, r["w_g"][0] * p.n, r["q_l"][0], r["w_l"][0], r["q_m2"][0], r["w_m2"][0]]
    return r, y0


@pytest.mark.parametrize("k", [model.SOFT, model.STIFF], ids=["soft", "stiff"])
def test_numpy_rk4_and_solve_ivp_follow_vssea_linear(setup, k):
    cfg, p, _ = setup
    r, y0 = reference_run(setup, k, False)
    a = model.trajectory(r)
    y = plain.run_rk4(p, model.Controller(cfg, k, False), plain.linear_spring(k), y0, r.ticks)
    assert model.max_diff(a, y) < 1e-12
    y = plain.run_solve_ivp(p, model.Controller(cfg, k, False), plain.linear_spring(k), y0, r.ticks)
    assert model.max_diff(a, y) < 1e-9
    # The plain-float RK4 does the numpy RK4's arithmetic operation for operation: the same bits.
    y = plain.run_rk4_floats(p, model.Controller(cfg, k, False), plain.linear_spring(k), y0, r.ticks)
    np.testing.assert_array_equal(y, plain.run_rk4(p, model.Controller(cfg, k, False), plain.linear_spring(k), y0, r.ticks))
    assert model.max_diff(a, y) < 1e-12
    # The check can fail: a 1 % different spring in the peer shows.
    y = plain.run_rk4(p, model.Controller(cfg, k, False), plain.linear_spring(1.01 * k), y0, r.ticks)
    assert model.max_diff(a, y) > 1e-7


@pytest.mark.parametrize("k", [model.SOFT, model.STIFF], ids=["soft", "stiff"])
def test_mujoco_rk4_follows_vssea(setup, k):
    pytest.importorskip("mujoco")
    from peers import mujoco_peer

    cfg, p, sim = setup
    r, y0 = reference_run(setup, k, False)
    y = mujoco_peer.run(p, model.Controller(cfg, k, False), y0, r.ticks, k=k)
    assert model.max_diff(model.trajectory(r), y) < 1e-12
    # Map spring through the passive callback, motor 2 holding the rollers against the axial force.
    r = model.run_vssea(cfg, k, DURATION_MOVE, True, sim)
    assert not r.faults and np.ptp(r["q_m2"]) > 0
    y0 = [r["q_g"][0] * p.n, r["w_g"][0] * p.n, r["q_l"][0], r["w_l"][0], r["q_m2"][0], r["w_m2"][0]]
    y = mujoco_peer.run(p, model.Controller(cfg, k, True), y0, r.ticks, torque_map=sim.map)
    a = model.trajectory(r)
    assert model.max_diff(a, y) < 1e-12
    assert np.max(np.abs(a[:, 2] - y[:, 2])) < 1e-9


def test_simple_pid_matches_vssea_pid(setup):
    pytest.importorskip("simple_pid")
    from simple_pid import PID

    cfg, _, sim = setup
    kw = model.vssea_kwargs(cfg, model.STIFF, DURATION_MOVE, False)
    kw.update(derivative="on_measurement", sensors={"velocity_cutoff": float("inf")})
    r = sim.run(**kw)
    lim = cfg["gear.ratio"] * cfg["motor1.torque_constant"] * cfg["motor1.current_peak"]
    pid = PID(*model.GAINS, setpoint=0.0, sample_time=None, output_limits=(-lim, lim))
    out = []
    for y, s in zip(r["meas_q_l"], r["ref"], strict=True):
        pid.setpoint = float(s)
        out.append(pid(float(y), dt=model.DT))
    assert np.max(np.abs(r["tau_m"])) > 1.0
    np.testing.assert_allclose(out, r["tau_m"], rtol=0, atol=1e-9)
