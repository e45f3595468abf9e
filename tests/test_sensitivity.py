"""The relative (VSAM) damping: the spring mode's damping (closed forms), the closed loop of Eq. 13
(the negative damping Kd J_l / J_g its derivative term gives the spring mode, docs/dynamics.md
section 6), and the sensitivity rows of the report."""

import math

import control
import numpy as np
import pytest

from vssea import analysis as A
from vssea import report


def _inertias(config):
    n = config["gear.ratio"]
    jg = n**2 * config["motor1.inertia"] + config["gear.inertia"]
    bg = n**2 * config["motor1.viscous"] + config["gear.viscous"]
    return jg, config["link.inertia"], bg, config["link.viscous"]


@pytest.mark.parametrize("b_rel", [0.5, 1.5, 4.0])
@pytest.mark.parametrize("k0", [21.0, 985.0])
def test_spring_mode_against_two_mass_closed_form(config, torque_map, k0, b_rel):
    cfg = config.replace({"vsam.relative_damping": b_rel})
    jg, jl, bg, bl = _inertias(cfg)
    k = float(torque_map.stiffness(A._roller_for(cfg, k0), 0.0))
    jr = jg * jl / (jg + jl)
    # Relative coordinate of two masses: the absolute dampers add (b_l J_g^2 + b_g J_l^2) / (J_g + J_l)^2.
    c = b_rel + (bl * jg**2 + bg * jl**2) / (jg + jl) ** 2
    fn, zeta = A.spring_mode(A.linearize(cfg, k0, 0.0, torque_map))
    assert fn == pytest.approx(math.sqrt(k / jr) / (2 * math.pi), rel=5e-3)
    assert zeta == pytest.approx(c / (2 * math.sqrt(k * jr)), rel=0.02)


def test_loop_damping_of_known_systems():
    s = control.tf("s")
    r = A.loop_damping(1 / (s**2 + 2 * 0.3 * 10 * s + 100))
    assert r["damping_ratio"] == pytest.approx(0.3) and r["frequency"] == pytest.approx(10 / (2 * math.pi))
    assert r["stable"] and r["max_real_part"] == pytest.approx(-3.0)
    r = A.loop_damping(1 / ((s + 1) * (s - 2)))
    assert r["damping_ratio"] == -1.0 and not r["stable"]
    assert A.loop_damping(1 / ((s + 1) * (s + 2)))["damping_ratio"] == 1.0


@pytest.mark.parametrize("loop", ["gear_position", "link_position", "deflection"])
@pytest.mark.parametrize("k0", [21.0, 985.0])
def test_numpy_closed_loop_poles_equal_python_control(config, torque_map, loop, k0):
    plant = A.linearize(config, k0, 0.0, torque_map)
    ours = np.sort_complex(A.closed_loop_poles(plant.A, plant.B, plant.C, loop))
    ref = np.sort_complex(np.asarray(control.poles(A.closed_loop(plant, loop)), dtype=complex))
    np.testing.assert_allclose(ours, ref, rtol=1e-6, atol=1e-6)  # the deflection loop leaves a pole at ~0 (rigid body)
    assert A.loop_damping(ours) == pytest.approx(A.loop_damping(A.closed_loop(plant, loop)), rel=1e-6, abs=1e-6)


def test_eq13_negative_damping_is_kd_jl_over_jg(config, torque_map):
    rows = A.damping_sweep(config, (0.5, 1.0, 1.5, 2.0, 3.0), (21.0, 985.0), torque_map)
    for k0 in (21.0, 985.0):
        z = [r["closed_loop_damping"] for r in rows if r["stiffness"] == k0]
        assert np.all(np.diff(z) > 0), k0  # more relative damping, more damping of the loop
    # In the stiff mode the spring mode sits far above the loop, so the link feedback's derivative
    # acts on it as a negative relative damping Kd J_l / J_g: the loop turns stable where b_rel
    # (plus the absolute dampers' share) exceeds it.
    jg, jl, bg, bl = _inertias(config)
    kd = A.PAPER_GAINS["link_position"][2]
    lo, hi = 0.0, 4.0
    for _ in range(25):
        mid = 0.5 * (lo + hi)
        z = A.damping_sweep(config, (mid,), (985.0,), torque_map)[0]["closed_loop_damping"]
        lo, hi = (mid, hi) if z < 0 else (lo, mid)
    assert lo == pytest.approx(kd * jl / jg, rel=0.1)
    # The soft mode needs more: it stays unstable at the configured 1.5 Nm s/rad (Fig. 10b).
    soft = next(r for r in rows if r["stiffness"] == 21.0 and r["relative_damping"] == 1.5)
    assert not soft["stable"] and soft["closed_loop_damping"] < 0


def test_sensitivity_rows(config, torque_map):
    rows = report.relative_damping_sensitivity(config, (0.5, 1.5, 3.0), map=torque_map)
    by = {r["relative_damping"]: r for r in rows}
    # Too little damping for the linearised loop (which has no gear loss): its stiff mode is unstable.
    # The simulated gear's load-dependent loss, which below its regularisation speed damps the gear
    # heavily, holds the stiff loop even there (docs/report.md, the sensitivity).
    assert by[0.5]["stiff_closed_loop_damping"] < 0 and by[0.5]["stiff_rejects"]
    # The configured value: stiff rejects 10 Nm, soft keeps a limit cycle (Fig. 10b), as the paper shows.
    assert by[1.5]["as_paper"] and by[1.5]["soft_steady"] > 0.05 and by[1.5]["stiff_steady"] < 1e-3
    # Much more damping: the soft loop settles, unlike the paper's.
    assert by[3.0]["stiff_rejects"] and not by[3.0]["soft_limit_cycle"] and by[3.0]["soft_steady"] < 0.01
    # The simulated outcome follows the linearised sign at the ends of the sweep.
    assert (by[0.5]["soft_closed_loop_damping"] < 0) == by[0.5]["soft_limit_cycle"]
    assert (by[3.0]["soft_closed_loop_damping"] < 0) == by[3.0]["soft_limit_cycle"]
    # The soft transient vibrates exactly where the loop keeps its limit cycle (motor 1, voltage-limited
    # at ~2.2 rad/s, takes the pi/2 step without the saturated overshoot it had as a current source).
    assert all((r["soft_transient"] > 0.05) == r["soft_limit_cycle"] for r in rows)
    assert all(r["runs"]["soft"].params["load_time"] == 5.0 for r in rows)
