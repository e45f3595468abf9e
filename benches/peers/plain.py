"""Eq. 1 written as a numpy / scipy user would: a right-hand side on numpy arrays, a hand-written
classical RK4 with the commands held over each 1 ms tick (10 steps of 0.1 ms), or ``solve_ivp``
between control ticks. The controller is :class:`peers.model.Controller` (vssea's, in Python)."""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from .model import DT, SUBSTEPS, Controller, Params, load


def make_rhs(p: Params, spring):
    """``f(y, u1, u2, tau_l)`` for ``y = [q_m1, w_m1, q_l, w_l, q_m2, w_m2]``; ``spring(x_r, q) ->
    (tau_s, f_ax)``."""
    inv_n = 1.0 / p.n

    def rhs(y, u1, u2, tau_l):
        q = y[2] - y[0] * inv_n
        qd = y[3] - y[1] * inv_n
        tau_s, f_ax = spring(p.eta * y[4], q)
        tau_c = tau_s + p.b_rel * qd
        m2 = u2 - p.b2 * y[5]
        if f_ax != 0.0:
            load2 = p.eta * f_ax
            s = y[5] / np.sqrt(y[5] ** 2 + 1e-4)  # regularised sign, v_eps = 0.01 rad/s
            m2 += load2 - load2 * (0.5 * (1 + s) * p.c_back + 0.5 * (1 - s) * p.c_fwd) * s
        return np.array(
            [
                y[1],
                (u1 - p.b1 * y[1] + tau_c * inv_n) / p.j1,
                y[3],
                (-tau_c - p.bl * y[3] - tau_l) / p.jl,
                y[5],
                m2 / p.j2,
            ]
        )

    return rhs


def linear_spring(k: float):
    return lambda x_r, q: (k * q, 0.0)


def map_spring(m, eta: float):
    """The exact nonlinear spring from vssea's torque map: ``(tau_s, F_ax)`` (``motor2_torque = -eta F_ax``)."""
    raw = m._raw if hasattr(m, "_raw") else m

    def spring(x_r, q):
        tau, _, m2, _ = raw.lookup(np.array([x_r]), np.array([q]))
        return float(tau[0]), -float(m2[0]) / eta

    return spring


def run_rk4(p: Params, ctl: Controller, spring, y0, ticks: int) -> np.ndarray:
    """Closed loop with a hand-written RK4; returns ``q_g, q_l, q_m2`` at every tick."""
    rhs = make_rhs(p, spring)
    y = np.array(y0, dtype=float)
    h = DT / SUBSTEPS
    out = np.empty((ticks, 3))
    for k in range(ticks):
        out[k] = y[0] / p.n, y[2], y[4]
        i1, i2 = ctl.step(k, y[0], y[2], y[4])
        u1, u2, tl = p.kt1 * i1, p.kt2 * i2, load(k * DT)
        for _ in range(SUBSTEPS):
            k1 = rhs(y, u1, u2, tl)
            k2 = rhs(y + 0.5 * h * k1, u1, u2, tl)
            k3 = rhs(y + 0.5 * h * k2, u1, u2, tl)
            k4 = rhs(y + h * k3, u1, u2, tl)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return out


def run_rk4_floats(p: Params, ctl: Controller, spring, y0, ticks: int) -> np.ndarray:
    """The same closed loop and RK4 as :func:`run_rk4`, written for CPython's speed rather than
    for numpy: the state is six Python floats, the right-hand side inlined into the substep, the
    parameters bound to locals (a 6-element numpy array costs more to create than to add). The
    arithmetic is :func:`make_rhs`'s, operation for operation, so the trajectory is the same to
    the last bit. The fastest pure-Python way this model can be written without a compiler."""
    inv_n, eta, b_rel, b1, bl, b2, j1, jl, j2 = 1.0 / p.n, p.eta, p.b_rel, p.b1, p.bl, p.b2, p.j1, p.jl, p.j2
    c_back, c_fwd, n = p.c_back, p.c_fwd, p.n
    sqrt = math.sqrt
    h = DT / SUBSTEPS
    h2, h6 = 0.5 * h, h / 6

    def f(q_m1, w_m1, q_l, w_l, q_m2, w_m2, u1, u2, tau_l):
        q = q_l - q_m1 * inv_n
        qd = w_l - w_m1 * inv_n
        tau_s, f_ax = spring(eta * q_m2, q)
        tau_c = tau_s + b_rel * qd
        m2 = u2 - b2 * w_m2
        if f_ax != 0.0:
            load2 = eta * f_ax
            s = w_m2 / sqrt(w_m2**2 + 1e-4)
            m2 += load2 - load2 * (0.5 * (1 + s) * c_back + 0.5 * (1 - s) * c_fwd) * s
        return w_m1, (u1 - b1 * w_m1 + tau_c * inv_n) / j1, w_l, (-tau_c - bl * w_l - tau_l) / jl, w_m2, m2 / j2

    y0_, y1, y2, y3, y4, y5 = (float(v) for v in y0)
    rows = [None] * ticks
    for k in range(ticks):
        rows[k] = [y0_ / n, y2, y4]
        i1, i2 = ctl.step(k, y0_, y2, y4)
        u1, u2, tl = p.kt1 * i1, p.kt2 * i2, load(k * DT)
        for _ in range(SUBSTEPS):
            a0, a1, a2, a3, a4, a5 = f(y0_, y1, y2, y3, y4, y5, u1, u2, tl)
            e0, e1, e2, e3, e4, e5 = f(
                y0_ + h2 * a0, y1 + h2 * a1, y2 + h2 * a2, y3 + h2 * a3, y4 + h2 * a4, y5 + h2 * a5, u1, u2, tl
            )
            c0, c1, c2, c3, c4, c5 = f(
                y0_ + h2 * e0, y1 + h2 * e1, y2 + h2 * e2, y3 + h2 * e3, y4 + h2 * e4, y5 + h2 * e5, u1, u2, tl
            )
            d0, d1, d2, d3, d4, d5 = f(y0_ + h * c0, y1 + h * c1, y2 + h * c2, y3 + h * c3, y4 + h * c4, y5 + h * c5, u1, u2, tl)
            y0_ = y0_ + h6 * (a0 + 2 * e0 + 2 * c0 + d0)
            y1 = y1 + h6 * (a1 + 2 * e1 + 2 * c1 + d1)
            y2 = y2 + h6 * (a2 + 2 * e2 + 2 * c2 + d2)
            y3 = y3 + h6 * (a3 + 2 * e3 + 2 * c3 + d3)
            y4 = y4 + h6 * (a4 + 2 * e4 + 2 * c4 + d4)
            y5 = y5 + h6 * (a5 + 2 * e5 + 2 * c5 + d5)
    return np.array(rows)


def run_solve_ivp(p: Params, ctl: Controller, spring, y0, ticks: int, rtol=1e-10, atol=1e-12, method="RK45") -> np.ndarray:
    """Closed loop with ``solve_ivp`` from each control tick to the next (commands held)."""
    rhs = make_rhs(p, spring)
    y = np.array(y0, dtype=float)
    out = np.empty((ticks, 3))
    for k in range(ticks):
        out[k] = y[0] / p.n, y[2], y[4]
        i1, i2 = ctl.step(k, y[0], y[2], y[4])
        args = (p.kt1 * i1, p.kt2 * i2, load(k * DT))
        sol = solve_ivp(lambda _t, yy, *a: rhs(yy, *a), (k * DT, (k + 1) * DT), y, method=method, rtol=rtol, atol=atol, args=args)
        y = sol.y[:, -1]
    return out
