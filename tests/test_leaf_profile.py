"""Leaves of any profile: the core's shooting solver against an independent solve written here.

The reference integrates the leaf in absolute coordinates from the clamp (``x' = cos phi``,
``y' = sin phi``, ``EI(s) phi' = M(s)`` with the moment of the roller's force about the point,
``M = F_y (x_c - x) + F_x (y_c - y)``), with scipy's DOP853 at rtol 1e-13, and finds the contact
force and arc length with scipy's ``root`` (MINPACK hybrd) so that the leaf passes through the
roller's position with the force normal to it. Nothing of the core's method is shared: not its
variables (the core integrates the contact seen from each point, with the slope as a cosine and
sine pair), its integrator (extrapolated midpoint), its Newton or its Jacobian (sensitivities).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import minimize_scalar, root

import vssea
from vssea.elastica import roller_contact

PROTO = vssea.ActuatorConfig.paper_prototype()
E, W, T, L = (PROTO[k] for k in ("leaf.youngs_modulus", "leaf.width", "leaf.thickness", "leaf.length"))
N, R = PROTO["leaf.count"], PROTO["vsam.lever_radius"]
W_TIP, T_TIP = 0.006, 0.001


def tapered_config():
    return PROTO.with_leaf_profile("tapered", width_tip=W_TIP, thickness_tip=T_TIP)


def ei_tapered(s):
    s = np.minimum(s, L)  # the core continues the end section beyond the leaf end
    w = W + (W_TIP - W) * s / L
    t = T + (T_TIP - T) * s / L
    return E * w * t**3 / 12.0, t


def reference_contact(x_c, y_c, ei_t, breaks=()):
    """Independent solve: ``(F_y, F_x, s_c, phi_c, U, peak stress)`` per leaf (N, N, m, rad, J, Pa)."""

    def shoot(fy, fx, s_c, dense=False):
        def f(s, z):
            x, y, phi, _ = z
            m = fy * (x_c - x) + fx * (y_c - y)
            ei, _ = ei_t(s)
            return [math.cos(phi), math.sin(phi), m / ei, 0.5 * m * m / ei]

        # Integrate piece by piece so that no step straddles a break of EI(s).
        edges = [0.0, *[b for b in breaks if b < s_c], s_c]
        z = [0.0, 0.0, 0.0, 0.0]
        sols = []
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            sol = solve_ivp(f, (a, b), z, method="DOP853", rtol=1e-13, atol=1e-16, dense_output=dense)
            z = sol.y[:, -1]
            sols.append(sol)
        return z, sols

    def residual(p):
        fy, fx, s_c = p[0] * scale, p[1] * scale, p[2] * x_c
        z, _ = shoot(fy, fx, s_c)
        # Through the contact point; the force (fy, fx) normal to the leaf there.
        return [(z[0] - x_c) / x_c, (z[1] - y_c) / x_c, math.atan2(fx, fy) - z[2]]

    ei0, _ = ei_t(0.0)
    scale = ei0 / x_c**2
    # Start: the uniform closed form with the clamp's rigidity.
    c = roller_contact(y_c / x_c)
    start = [c.force * math.cos(c.angle), c.force * math.sin(c.angle), c.arc_length]
    sol = root(residual, start, method="hybr", options={"xtol": 1e-13})
    # MINPACK may stop with "xtol too small" at the round-off floor: judge by the residual.
    assert np.max(np.abs(sol.fun)) < 1e-13, sol
    fy, fx, s_c = sol.x[0] * scale, sol.x[1] * scale, sol.x[2] * x_c
    z, sols = shoot(fy, fx, s_c, dense=True)
    # Peak stress E t kappa / 2 on a fine grid of each piece, refined by a bounded search.
    peak = 0.0
    for sl in sols:
        a, b = sl.t[0], sl.t[-1]

        def stress(s, sl=sl):
            x, y, _, _ = sl.sol(s)
            ei, t = ei_t(s)
            return E * t * (fy * (x_c - x) + fx * (y_c - y)) / ei / 2.0

        grid = np.linspace(a, b, 801)
        vals = np.array([stress(s) for s in grid])
        i = int(np.argmax(vals))
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        best = minimize_scalar(lambda s: -stress(s), bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
        peak = max(peak, vals[i], -best.fun)
    return fy, fx, s_c, z[2], z[3], peak


@pytest.fixture(scope="module")
def tapered():
    return vssea.Vsam(tapered_config())


@pytest.mark.parametrize("x_c, q", [(0.03, 0.05), (0.05, 0.15), (0.07, 0.3), (0.089, 0.43)])
def test_tapered_leaf_matches_an_independent_solve(tapered, x_c, q):
    y_c = R * math.sin(q)
    fy, fx, s_c, phi_c, u, peak = reference_contact(x_c, y_c, ei_tapered)
    p = tapered.ldm(x_c, q)
    # Measured: within 3e-14 of each other.
    assert abs(p.lateral_force / fy - 1) < 1e-12
    assert abs(p.axial_force / (N * fx) - 1) < 1e-12
    assert abs(p.arc_length / s_c - 1) < 1e-12
    assert abs(p.contact_angle / phi_c - 1) < 1e-12
    assert abs(p.energy / (N * u) - 1) < 1e-12
    assert abs(p.torque / (N * fy * R * math.cos(q)) - 1) < 1e-12
    # The peak stress (at the clamp here) too.
    assert abs(p.stress / peak - 1) < 1e-12


def test_peak_stress_away_from_the_clamp():
    """A leaf thinning to 0.5 mm: in a soft setting the stress peaks inside the leaf, where the
    core finds it between its integration nodes (a root of the stress slope, bracketed by the
    nodes)."""
    t_tip = 0.0005
    v = vssea.Vsam(PROTO.with_leaf_profile("tapered", width_tip=W, thickness_tip=t_tip))

    def ei_t(s):
        t = T + (t_tip - T) * min(s, L) / L
        return E * W * t**3 / 12.0, t

    x_c, q = 0.089, 0.43
    fy, fx, s_c, _, _, peak = reference_contact(x_c, R * math.sin(q), ei_t)
    p = v.ldm(x_c, q)
    assert abs(p.lateral_force / fy - 1) < 1e-12
    clamp = E * T * (fy * x_c + fx * R * math.sin(q)) / (E * W * T**3 / 12.0) / 2.0
    assert peak > 1.05 * clamp  # the peak is not at the clamp
    assert abs(p.stress / peak - 1) < 1e-9


def test_tapered_stiffness_matches_differences_of_the_independent_solve(tapered):
    x_c, q, h = 0.06, 0.2, 1e-5

    def tau(q):
        return N * reference_contact(x_c, R * math.sin(q), ei_tapered)[0] * R * math.cos(q)

    k = (tau(q + h) - tau(q - h)) / (2 * h)
    assert abs(tapered.ldm(x_c, q).stiffness / k - 1) < 1e-7


def test_stepped_leaf_matches_an_independent_solve():
    ends, thick = [0.03, 0.055], [0.0019, 0.0017]
    cfg = PROTO.with_leaf_profile("stepped", end=ends, width=[W, W], thickness=thick)

    def ei_t(s):
        t = thick[0] if s < ends[0] else thick[1] if s < ends[1] else T
        return E * W * t**3 / 12.0, t

    v = vssea.Vsam(cfg)
    for x_c, q in [(0.04, 0.1), (0.08, 0.35)]:
        fy, fx, s_c, phi_c, u, peak = reference_contact(x_c, R * math.sin(q), ei_t, breaks=ends)
        p = v.ldm(x_c, q)
        assert abs(p.lateral_force / fy - 1) < 1e-12
        assert abs(p.axial_force / (N * fx) - 1) < 1e-12
        assert abs(p.arc_length / s_c - 1) < 1e-12
        assert abs(p.energy / (N * u) - 1) < 1e-12
        # The stress jumps up where the leaf gets thinner; the peak may sit just past a step.
        assert abs(p.stress / peak - 1) < 1e-9


def test_zero_deflection_stiffness_is_the_compliance_integral(tapered):
    for x in [0.025, 0.05, 0.0899]:
        c, _ = quad(lambda s, x=x: (x - s) ** 2 / ei_tapered(s)[0], 0.0, x, epsabs=0, epsrel=1e-13)
        assert abs(tapered.zero_deflection_stiffness(x) / (N * R**2 / c) - 1) < 1e-12
        assert abs(tapered.roller_for_stiffness(N * R**2 / c) / x - 1) < 1e-12
    # The linear limit of the large deflection model.
    assert abs(tapered.ldm(0.05, 1e-6).stiffness / tapered.zero_deflection_stiffness(0.05) - 1) < 1e-9


def test_profile_api_round_trips_and_names_errors():
    cfg = tapered_config()
    assert cfg.leaf_profile == {"kind": "tapered", "width_tip": W_TIP, "thickness_tip": T_TIP}
    assert vssea.ActuatorConfig.from_toml_string(cfg.to_toml_string()) == cfg
    assert PROTO.leaf_profile == {"kind": "uniform"}
    assert abs(cfg.leaf_volume / (L * (W + W_TIP) / 2 * (T + T_TIP) / 2 + L * (W_TIP - W) * (T_TIP - T) / 12) - 1) < 1e-13
    s = [0.0, 0.05, L]
    t = cfg.with_leaf_profile("table", s=s, rigidity=[0.6, 0.4, 0.2], thickness=[T, T, T])
    assert t.leaf_profile == {"kind": "table", "s": s, "rigidity": [0.6, 0.4, 0.2], "thickness": [T, T, T]}
    with pytest.raises(vssea.ConfigError, match="not one of uniform, tapered, stepped, table"):
        PROTO.with_leaf_profile("conical")
    with pytest.raises(vssea.ConfigError, match="needs leaf.profile.thickness_tip"):
        PROTO.with_leaf_profile("tapered", width_tip=0.009)
    with pytest.raises(vssea.ConfigError, match=r"leaf.profile.s \(last node\) = 0.05 must be = leaf.length"):
        PROTO.with_leaf_profile("table", s=[0.0, 0.05], rigidity=[0.6, 0.2], thickness=[T, T])
    with pytest.raises(vssea.ScenarioError, match="uniform leaves"):
        vssea.Simulator(cfg, spring="sdm").run("gear_position", 0.01)


def test_map_of_a_tapered_leaf_from_python(tapered):
    m = vssea.TorqueMap.build(tapered.config, nx=48, nq=48)
    x = np.linspace(0.03, 0.085, 7)
    q = np.linspace(0.01, 0.08, 7)
    got, want = m.lookup(x, q), tapered.ldm(x, q)
    np.testing.assert_allclose(got.torque, want.torque, rtol=1e-4)
    np.testing.assert_allclose(m.zero_deflection_stiffness(x), tapered.zero_deflection_stiffness(x), rtol=1e-4)
