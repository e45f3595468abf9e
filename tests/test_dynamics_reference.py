"""The plant against an independent reference: Eq. 1 as written in docs/dynamics.md, integrated by
scipy's ``solve_ivp`` (DOP853, rtol = atol = 1e-12), driven by the same zero-order-hold inputs.

The reference model below is written from the documentation only (it calls nothing of vssea's but
the configuration's values and, for the map spring, the map's lookups): three bodies; the spring
(linear, or Eq. 8 in closed form with the conservative axial force ``F_ax = 3 U / x_r``); viscous and
regularised Coulomb friction ``c s(v)``, ``s(v) = v / sqrt(v^2 + v_eps^2)`` (``v_eps`` on the motor
shafts, another on the link and the deflection rate); the gear's and the ball screw's load-dependent
losses; relative damping and friction between gear and link; the external load and Eq. 1's motor
disturbances; and the drivers: each motor's current follows its set-point (after the driver's
limits) as a first-order lag of the driver's bandwidth, ``i = i_set + (i_0 - i_set) exp(-t / tau)``
over the tick from the current ``i_0`` the reference itself reached at the end of the last tick, and
never beyond what the driver's voltage can push against the back-EMF, ``|R i + w / k_n| <= V_max``.

The hard stops and the wall are kept out of reach, and so are the drivers' voltage limits (asserted);
the inputs are either computed here (open loop) or the set-points the simulator's drivers received,
replayed tick by tick (closed loop): the comparison is of the integrator and the equations, not of
the controllers.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import vssea
from vssea import profiles

DT = 1e-3
TOL = 1e-8  # rad, over the whole run


class Reference:
    """Eq. 1 (docs/dynamics.md, section 1) for ``solve_ivp``: ``y = [q_m1, w_m1, q_l, w_l, q_m2, w_m2]``
    (motor 1 on the motor side, ``q_g = q_m1 / N``). ``spring`` is a stiffness in Nm/rad (linear),
    ``"sdm"`` (Eq. 8) or a :class:`vssea.TorqueMap` (its lookups give the torque and the axial force).

    ``transform``: integrate the motor coordinates without the current loops' known transient,
    ``z = w - G(t)``, ``rho = q - P(t)`` with ``G' = g = kt (i_0 - i_set) exp(-t / tau) / J`` and
    ``P' = G`` in closed form (the same system exactly; the 53 us transient would otherwise set
    DOP853's steps). Only exact while no voltage limit acts, which every caller asserts.
    """

    def __init__(self, cfg, spring, v_eps, v_eps_link, *, electrical=True, link_inertia_scale=1.0, transform=False):
        c = cfg
        n = self.n = c["gear.ratio"]
        self.j = [c["motor1.inertia"] + c["gear.inertia"] / n**2, c["motor2.inertia"]]  # J~_m1, J_m2
        self.b1 = c["motor1.viscous"] + c["gear.viscous"] / n**2
        self.c1 = c["motor1.coulomb"]
        self.jl, self.bl, self.cl = c["link.inertia"] * link_inertia_scale, c["link.viscous"], c["link.coulomb"]
        self.b2, self.c2 = c["motor2.viscous"], c["motor2.coulomb"]
        self.kt = [c["motor1.torque_constant"], c["motor2.torque_constant"]]
        self.res = [c["motor1.resistance"], c["motor2.resistance"]]
        self.ke = [1 / c["motor1.speed_constant"], 1 / c["motor2.speed_constant"]]
        self.v_max = [c[f"motor{m}.output_voltage_ratio"] * c[f"motor{m}.supply_voltage"] for m in (1, 2)]
        self.tau = [1 / (2 * math.pi * c[f"motor{m}.current_bandwidth"]) for m in (1, 2)]
        self.b_rel, self.c_rel = c["vsam.relative_damping"], c["vsam.relative_friction"]
        self.eta = c["ball_screw.lead"] / (2 * math.pi)
        # Loss per unit load when driving (1/eff - 1) and when back-driven (1 - eff_b).
        self.screw = (1 / c["ball_screw.efficiency"] - 1, 1 - c["ball_screw.backdrive_efficiency"])
        self.gear = (1 / c["gear.efficiency"] - 1, 1 - c["gear.backdrive_efficiency"])
        second_moment = c["leaf.width"] * c["leaf.thickness"] ** 3 / 12
        self.a = c["leaf.count"] * c["leaf.youngs_modulus"] * second_moment * c["vsam.lever_radius"] ** 2  # n E I r^2
        self.spring, self.eps, self.eps_l, self.delta = spring, v_eps, v_eps_link, 1.0
        self.electrical, self.transform = electrical, transform
        self.voltage_limited = False

    @staticmethod
    def sgn(v, eps):
        return v / math.sqrt(v * v + eps * eps)

    def spring_at(self, x, q):
        if isinstance(self.spring, str):  # "sdm": Eq. 8 and its conservative axial force
            u = 12 * self.a * (1 - math.cos(q / 2)) / x**3
            return 6 * self.a * math.sin(q / 2) / x**3, 3 * u / x
        if isinstance(self.spring, int | float):
            return self.spring * q, 0.0
        lk = self.spring.lookup(x, q)
        return float(lk.torque), -float(lk.motor2_torque) / self.eta

    def current(self, m, t_rel, w, i_set, i0):
        """The current loop's response at ``t_rel`` after its set-point was applied, within the voltage limit."""
        if not self.electrical:
            return i_set
        i = i_set + (i0 - i_set) * math.exp(-t_rel / self.tau[m])
        lo = (-self.v_max[m] - self.ke[m] * w) / self.res[m]
        hi = (self.v_max[m] - self.ke[m] * w) / self.res[m]
        if not lo <= i <= hi:
            self.voltage_limited = True
        return min(max(i, lo), hi)

    def transient(self, m, t_rel, i_set, i0):
        """``(g, G, P)`` of motor ``m``'s current transient over its inertia (see the class docs)."""
        if not (self.electrical and self.transform):
            return 0.0, 0.0, 0.0
        tau, amp = self.tau[m], self.kt[m] * (i0 - i_set) / self.j[m]
        e = math.exp(-t_rel / tau)
        return amp * e, amp * tau * (1 - e), amp * tau * (t_rel - tau * (1 - e))

    def rhs(self, t, y, inp):
        """``inp = (t_start, i_set1, i_set2, i0_1, i0_2, tau_l, tau_m1_dis, tau_m2_dis)``."""
        t0, is1, is2, i01, i02, tau_l, d1, d2 = inp
        t_rel = t - t0
        g1, gv1, gp1 = self.transient(0, t_rel, is1, i01)
        g2, gv2, gp2 = self.transient(1, t_rel, is2, i02)
        q_m1, w_m1, q_l, w_l, q_m2, w_m2 = y
        q_m1, w_m1, q_m2, w_m2 = q_m1 + gp1, w_m1 + gv1, q_m2 + gp2, w_m2 + gv2  # the true state
        n, eta = self.n, self.eta
        q = q_l - q_m1 / n
        qd = w_l - w_m1 / n
        x = eta * q_m2
        tau_s, f_ax = self.spring_at(x, q)
        t_c = tau_s + self.b_rel * qd + self.c_rel * self.sgn(qd, self.eps_l)  # transmitted torque
        s1, s2 = self.sgn(w_m1, self.eps), self.sgn(w_m2, self.eps)
        # The gear is back-driven when the transmitted torque pushes it the way it moves (T s1 > 0):
        # |T| (c_b (1 + sgn(T) s1) / 2 + c_f (1 - sgn(T) s1) / 2) s1, with |T| smoothed to
        # m = sqrt(T^2 + delta^2) and |T| sgn(T) = T (docs/dynamics.md).
        c_f, c_b = self.gear
        mag = math.sqrt(t_c * t_c + self.delta**2)
        gear_loss = (c_b + c_f) / 2 * mag * s1 + (c_b - c_f) / 2 * t_c * s1 * s1
        # The screw is back-driven when the rollers move with the leaves' push (+x_r, w_m2 > 0).
        screw = eta * f_ax * (self.screw[1] * (1 + s2) / 2 + self.screw[0] * (1 - s2) / 2) * s2
        i1 = self.current(0, t_rel, w_m1, is1, i01)
        i2 = self.current(1, t_rel, w_m2, is2, i02)
        a1 = (self.kt[0] * i1 - self.b1 * w_m1 - self.c1 * s1 + (t_c - gear_loss) / n - d1) / self.j[0]
        al = (-t_c - self.bl * w_l - self.cl * self.sgn(w_l, self.eps_l) - tau_l) / self.jl
        a2 = (self.kt[1] * i2 - self.b2 * w_m2 - self.c2 * s2 + eta * f_ax - screw - d2) / self.j[1]
        return [w_m1 - gv1, a1 - g1, w_l, al, w_m2 - gv2, a2 - g2]

    def integrate(self, y0, i_set1, i_set2, tau_l, d1=None, d2=None):
        """Zero-order hold: each run of equal inputs in one piece (the current loop's response to a
        held set-point is the same exponential across ticks); returns the true ``y`` at every tick."""
        ticks = len(i_set1)
        d1 = np.zeros(ticks) if d1 is None else d1
        d2 = np.zeros(ticks) if d2 is None else d2
        out = np.empty((ticks, 6))
        y = np.asarray(y0, dtype=float)
        i0 = [0.0, 0.0]
        k = 0
        while k < ticks:
            inputs = (i_set1[k], i_set2[k], tau_l[k], d1[k], d2[k])
            end = k + 1
            while end < ticks and (i_set1[end], i_set2[end], tau_l[end], d1[end], d2[end]) == inputs:
                end += 1
            arg = (k * DT, i_set1[k], i_set2[k], i0[0], i0[1], tau_l[k], d1[k], d2[k])
            sol = solve_ivp(
                self.rhs,
                (k * DT, end * DT),
                y,
                method="DOP853",
                rtol=1e-12,
                atol=1e-12,
                t_eval=np.arange(k, end + 1) * DT,
                args=(arg,),
            )
            assert sol.success, sol.message
            # Back to the true state (the transform's shifts at each tick).
            for col, tk in enumerate(np.arange(k, end + 1) * DT):
                t_rel = tk - k * DT
                for m, (iq, iw) in enumerate(((0, 1), (4, 5))):
                    _, gv, gp = self.transient(m, t_rel, arg[1 + m], arg[3 + m])
                    sol.y[iq, col] += gp
                    sol.y[iw, col] += gv
            out[k:end] = sol.y[:, :-1].T
            y_true = sol.y[:, -1]
            t_rel = (end - k) * DT
            i0 = [self.current(0, t_rel, y_true[1], arg[1], arg[3]), self.current(1, t_rel, y_true[5], arg[2], arg[4])]
            # Continue in the transformed variables from the true state (no transient yet).
            y = y_true.copy()
            k = end
        return out


def initial_state(r: vssea.SimResult, n: float) -> list[float]:
    return [r["q_g"][0] * n, r["w_g"][0] * n, r["q_l"][0], r["w_l"][0], r["q_m2"][0], r["w_m2"][0]]


def max_differences(r: vssea.SimResult, y: np.ndarray, n: float) -> dict[str, float]:
    return {
        "q_g": float(np.max(np.abs(y[:, 0] / n - r["q_g"]))),
        "q_l": float(np.max(np.abs(y[:, 2] - r["q_l"]))),
        "q_m2": float(np.max(np.abs(y[:, 4] - r["q_m2"]))),
    }


def assert_no_contact(r: vssea.SimResult, ref: Reference | None = None):
    """The reference model has no hard stops or wall; the voltage limits must not act either."""
    for fault in ("deflection_stop", "roller_stop", "wall_contact", "voltage_limit_m1", "voltage_limit_m2"):
        assert fault not in r.faults, r.faults
    assert not np.any(r["tau_stop"])
    if ref is not None:
        assert not ref.voltage_limited


def lossy(cfg: vssea.ActuatorConfig, **extra) -> vssea.ActuatorConfig:
    """The prototype with every friction term of docs/dynamics.md switched on."""
    return cfg.replace(
        {
            "link.coulomb": 0.05,
            "vsam.relative_friction": 0.1,
            "gear.viscous": 0.5,
            "ball_screw.efficiency": 0.9,
            "ball_screw.backdrive_efficiency": 0.8,
            **extra,
        }
    )


def test_linear_spring_open_loop_matches_solve_ivp(config):
    """Torque mode (open loop: ``i_m1 = tau / (N kt1)``, computed here) with a piecewise-constant torque
    that reverses the motion several times (every Coulomb term and the gear's loss cross zero), a load
    step, Eq. 1's motor disturbances, a linear spring, the drivers' current loops."""
    cfg = lossy(config, **{"motor1.coulomb": 0.002})
    n, kt1 = cfg["gear.ratio"], cfg["motor1.torque_constant"]
    t = np.arange(10_000) * DT
    # Output speeds stay below the voltage-limited 2.2 rad/s.
    tau = np.select([t < 1, t < 3, t < 4.5, t < 6, t < 8], [3.0, -4.0, 1.5, -1.0, 2.5], -2.0)
    load = np.where(t < 5.0, 0.0, 1.5)
    d1 = np.where(t < 2.0, 0.0, 0.01)
    d2 = np.select([t < 7.0, t < 7.2, t < 7.4], [0.0, 5e-4, -5e-4], 0.0)
    sim = vssea.Simulator(cfg, spring={"linear": 300.0})
    r = sim.run(
        "torque",
        10.0,
        reference=tau,
        load=profiles.step(5.0, 1.5),
        motor1_disturbance=profiles.step(2.0, 0.01),
        motor2_disturbance=d2,
        motor2_mode="off",
        initial={"link": 0.05, "roller": 0.05},
        plant={"current_limit": "none"},
    )
    assert_no_contact(r)
    i1 = tau / (n * kt1)
    np.testing.assert_allclose(r["i_m1_ref"], i1, rtol=1e-15, atol=0)
    np.testing.assert_array_equal(r["tau_l"], load)
    np.testing.assert_array_equal(r["tau_m1_dis"], d1)
    np.testing.assert_array_equal(r["tau_m2_dis"], d2)
    assert np.all(r["i_m2_ref"] == 0)
    # The motion reverses, and the link turns through several radians.
    assert np.ptp(r["q_l"]) > 2.0 and np.any(np.diff(np.sign(r["w_l"])) != 0)

    ref = Reference(cfg, 300.0, v_eps=1.0, v_eps_link=0.1)
    y = ref.integrate(initial_state(r, n), i1, np.zeros_like(i1), load, d1, d2)
    assert_no_contact(r, ref)
    diff = max_differences(r, y, n)
    print("linear spring, open loop, max |vssea - solve_ivp| (rad):", diff)
    assert max(diff.values()) < TOL, diff

    # The comparison can fail: 0.1 % more link inertia in the reference shows (by ~1000x the tolerance).
    g = Reference(cfg, 300.0, v_eps=1.0, v_eps_link=0.1, link_inertia_scale=1.001)
    assert max(max_differences(r, g.integrate(initial_state(r, n), i1, np.zeros_like(i1), load, d1, d2), n).values()) > 100 * TOL
    # And so does a reference without the current loop's lag (an ideal current source).
    h = Reference(cfg, 300.0, v_eps=1.0, v_eps_link=0.1, electrical=False)
    assert max(max_differences(r, h.integrate(initial_state(r, n), i1, np.zeros_like(i1), load, d1, d2), n).values()) > 100 * TOL


@pytest.mark.parametrize("transform", [False, True], ids=["direct", "transformed"])
def test_sdm_closed_loop_replay_matches_solve_ivp(config, transform):
    """Eq. 12 on motor 1 following a (1 - cos), the stiffness loop moving the rollers (so the axial force
    and the ball screw's efficiency law act, both directions), a sinusoidal load, Eq. 8's spring, every
    friction term; the drivers' recorded set-points and the load are replayed tick by tick. The
    reference integrates the current loops' transients directly (DOP853 resolves them) or through
    the change of variables: both agree with the simulator (and with each other to ~1e-12)."""
    cfg = lossy(config, **{"motor1.coulomb": 0.002, "motor2.coulomb": 0.001})
    n = cfg["gear.ratio"]
    sim = vssea.Simulator(cfg, spring="sdm")
    r = sim.run(
        "gear_position",
        2.0,
        reference=profiles.one_minus_cos(0.25, 0.5),
        stiffness=profiles.sine(100.0, 0.3, offset=200.0),
        load=profiles.sine(6.0, 1.3),
        initial={"roller": 0.0425},
        plant={"current_limit": "none"},
    )
    assert_no_contact(r)
    # The rollers travel and the leaves load them: the screw is driven and back-driven.
    assert np.ptp(r["x_r"]) > 0.005 and np.max(r["axial_force"]) > 1.0
    assert np.any(r["w_m2"] > 1.0) and np.any(r["w_m2"] < -1.0)

    ref = Reference(cfg, "sdm", v_eps=1.0, v_eps_link=0.1, transform=transform)
    y = ref.integrate(initial_state(r, n), r["i_m1_ref"], r["i_m2_ref"], r["tau_l"])
    assert_no_contact(r, ref)
    diff = max_differences(r, y, n)
    print(f"SDM, closed-loop replay ({transform=}), max |vssea - solve_ivp| (rad):", diff)
    assert diff["q_g"] < TOL and diff["q_l"] < TOL, diff
    # Motor 2 with a Coulomb friction of its own: RK4's error is larger there (fourth order, but the
    # roller loop's current swings the motor through the friction's regularised knee within a few
    # substeps: 20 substeps divide it by ~13, docs/dynamics.md's error table).
    assert diff["q_m2"] < 1e-6, diff


def test_stiffness_sweep_matches_solve_ivp_over_10_s(config):
    """The stiffness sweep of docs/dynamics.md's error table: the prototype as configured (gear loss,
    ball-screw efficiency law, electrical motors), Eq. 12 holding the gear, the stiffness swept as a
    sine from 100 to 400 Nm/rad at 0.5 Hz, a 5 Nm load, Eq. 8's spring, 10 s at the default step.
    The link and the gear agree with the tight-tolerance solve to 1e-8 rad. Motor 2's angle, replayed
    open loop, drifts apart further: the rollers under a held output torque are unstable on their
    own (a softer setting deflects more, which pushes the rollers out harder, ``dF/dx > 0`` at constant
    torque: growth ~0.7 1/s here), so any local difference (RK4's, fourth order; the solver's own)
    grows as ``exp(0.7 t)``; it stays below 1e-6 rad of motor 2 (6e-10 m of roller)."""
    n = config["gear.ratio"]
    sim = vssea.Simulator(config, spring="sdm")
    r = sim.run("gear_position", 10.0, reference=0.0, stiffness=profiles.sine(150.0, 0.5, offset=250.0), load=5.0)
    assert_no_contact(r)
    assert np.min(r["stiffness_zero"]) < 110 and np.max(r["stiffness_zero"]) > 390
    # Motor 2 reverses under load (the case the ball screw's law was not resolved in).
    assert np.sum(np.diff(np.sign(r["w_m2"])) != 0) >= 10 and np.min(r.window("axial_force", 1.0, 10.0)) > 1.0
    ref = Reference(config, "sdm", v_eps=1.0, v_eps_link=0.1, transform=True)
    y = ref.integrate(initial_state(r, n), r["i_m1_ref"], r["i_m2_ref"], r["tau_l"])
    assert_no_contact(r, ref)
    diff = max_differences(r, y, n)
    print("stiffness sweep, 10 s, max |vssea - solve_ivp| (rad):", diff)
    assert diff["q_l"] < TOL and diff["q_g"] < TOL, diff
    assert diff["q_m2"] < 1e-6, diff
