"""The comparison scenario and what every peer shares: the plant's parameters, the controller.

The scenario: Eq. 13's link-position PID at 1 kHz with the paper's gains (Kp 5000 Nm/rad,
Ki 35 Nm/(rad s), Kd 95 Nm s/rad, referred to the gear output), 10 RK4 substeps of 0.1 ms per tick,
10 s, soft (21 Nm/rad) and stiff (985 Nm/rad). The reference is a smooth ``1 - cos`` move of the link
(0.25 rad at 0.5 Hz from 0.5 s) and a 2 Nm load steps on at 5 s: the drivers never saturate, the
deflection stays far from the hard stops, so the options below make the comparison exact:

- ``current_limit = "none"`` (the command is never above the peak anyway; asserted);
- the drivers are ideal current sources (``motor_model = "current_source"``) and the gear is
  lossless (``gear.efficiency = gear.backdrive_efficiency = 1``): the peers implement neither the
  current loop with its voltage limit nor the gear's load-dependent loss;
- the prototype's friction is viscous only (no Coulomb term on any body), so the regularised sign
  never enters;
- sensors: vssea's own model (encoder quantization ``floor(angle * counts_per_rad)``, backward
  difference, 50 Hz low-pass), re-implemented here bit for bit (:class:`Controller`); no noise.
- soft: the prototype's ``vsam.relative_damping`` of 1.5 Nm s/rad leaves the soft link loop unstable
  (``docs/dynamics.md`` section 6: a saturated limit cycle); without saturation it would diverge, so
  both modes use 2.5 Nm s/rad, the value at which the soft loop settles. Nothing else is changed.

Linear comparison: the spring is ``{"linear": k}`` and motor 2 is off (no axial force, so the
rollers never move: a two-body plant, as in a MuJoCo model of a series elastic joint). Nonlinear
comparison: vssea's map spring (the large deflection model) with the stiffness loop on motor 2
(the rollers held at the stiffness's position by the motor-2 PID): a three-body plant, the spring
torque and axial force from :meth:`vssea.TorqueMap.lookup`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import vssea
from vssea import profiles

DT = 1e-3
SUBSTEPS = 10
SOFT, STIFF = 21.0, 985.0
GAINS = (5000.0, 35.0, 95.0)  # Eq. 13: kp, ki, kd (output-referred)
REF = dict(amplitude=0.25, frequency=0.5, start=0.5)
LOAD = dict(time=5.0, after=2.0)
RELATIVE_DAMPING = 2.5


def config() -> vssea.ActuatorConfig:
    return vssea.ActuatorConfig.paper_prototype().replace(
        {"vsam.relative_damping": RELATIVE_DAMPING, "gear.efficiency": 1.0, "gear.backdrive_efficiency": 1.0}
    )


def roller_for(cfg: vssea.ActuatorConfig, k: float) -> float:
    """The stiffness loop's roller target for zero-deflection stiffness ``k`` (control.rs: clamped to
    the travel less ``ROLLER_MARGIN`` = 10 um)."""
    x = float(np.cbrt(3 * cfg["leaf.count"] * cfg.leaf_rigidity * cfg["vsam.lever_radius"] ** 2 / k))
    return min(max(x, cfg["rollers.min"] + 1e-5), cfg["rollers.max"] - 1e-5)


def vssea_kwargs(cfg: vssea.ActuatorConfig, k: float, duration: float, nonlinear: bool) -> dict:
    """Arguments of :meth:`vssea.Simulator.run` for the scenario."""
    kw = dict(
        mode="link_position",
        duration=duration,
        reference=profiles.one_minus_cos(REF["amplitude"], REF["frequency"], start=REF["start"]),
        load=profiles.step(LOAD["time"], LOAD["after"]),
        gains=GAINS,
        substeps=SUBSTEPS,
        dt=DT,
        plant={"current_limit": "none", "motor_model": "current_source"},
        initial={"roller": roller_for(cfg, k)},
    )
    if nonlinear:
        kw.update(spring="map", stiffness=k, motor2_mode="stiffness")
    else:
        kw.update(spring={"linear": k}, motor2_mode="off")
    return kw


def reference(t: float) -> tuple[float, float]:
    """Value and rate of the link reference at ``t`` (profile.rs, ``OneMinusCos``)."""
    if t < REF["start"]:
        return 0.0, 0.0
    a = math.tau * REF["frequency"] * (t - REF["start"])
    return REF["amplitude"] * (1.0 - math.cos(a)), REF["amplitude"] * math.tau * REF["frequency"] * math.sin(a)


def load(t: float) -> float:
    return LOAD["after"] if t >= LOAD["time"] else 0.0


@dataclass(frozen=True)
class Params:
    """Eq. 1's constants (dynamics.rs ``Params``), motor 1 on the motor side."""

    n: float
    j1: float
    b1: float
    kt1: float
    jl: float
    bl: float
    b_rel: float
    j2: float
    b2: float
    kt2: float
    eta: float
    c_fwd: float
    c_back: float

    @classmethod
    def of(cls, cfg: vssea.ActuatorConfig) -> Params:
        n = cfg["gear.ratio"]
        for key in ("motor1.coulomb", "link.coulomb", "motor2.coulomb", "vsam.relative_friction"):
            assert cfg[key] == 0.0, f"{key}: the peers model viscous friction only"
        return cls(
            n=n,
            j1=cfg["motor1.inertia"] + cfg["gear.inertia"] / n**2,
            b1=cfg["motor1.viscous"] + cfg["gear.viscous"] / n**2,
            kt1=cfg["motor1.torque_constant"],
            jl=cfg["link.inertia"],
            bl=cfg["link.viscous"],
            b_rel=cfg["vsam.relative_damping"],
            j2=cfg["motor2.inertia"],
            b2=cfg["motor2.viscous"],
            kt2=cfg["motor2.torque_constant"],
            eta=cfg["ball_screw.lead"] / math.tau,
            c_fwd=1.0 / cfg["ball_screw.efficiency"] - 1.0,
            c_back=1.0 - cfg["ball_screw.backdrive_efficiency"],
        )


class Pid:
    """control.rs ``Pid::update``: derivative on error, clamped integral with conditional integration."""

    def __init__(self, kp: float, ki: float, kd: float, limit: float) -> None:
        self.kp, self.ki, self.kd, self.limit = kp, ki, kd, limit
        self.integral = 0.0

    def update(self, r: float, r_rate: float, y: float, y_rate: float, dt: float) -> float:
        p = self.kp * (r - y)
        d = self.kd * (r_rate - y_rate)
        lim = self.limit
        cand = min(max(self.integral + self.ki * (r - y) * dt, -lim), lim)
        u = p + cand + d
        if not (abs(u) > lim and (cand - self.integral) * u > 0.0):
            self.integral = cand
        return min(max(p + self.integral + d, -lim), lim)


class Controller:
    """vssea's sensors (sensors.rs) and controller (control.rs) for the scenario, in plain Python.

    ``step(tick, q_m1, q_l, q_m2)`` takes the true angles at ``t_k`` (motor side for motor 1) and
    returns the driver currents ``(i_m1, i_m2)`` held over the next tick.
    """

    def __init__(self, cfg: vssea.ActuatorConfig, k: float, nonlinear: bool, dt: float = DT) -> None:
        e = cfg["encoders.quadrature"]
        self.cpr = [
            ppr * e / math.tau for ppr in (cfg["encoders.motor1_ppr"], cfg["encoders.link_ppr"], cfg["encoders.motor2_ppr"])
        ]
        self.rpc = [1.0 / c for c in self.cpr]
        self.inv_n = 1.0 / cfg["gear.ratio"]
        self.alpha = 1.0 - math.exp(-math.tau * 50.0 * dt)
        self.inv_dt = 1.0 / dt
        self.dt = dt
        self.prev = [0.0, 0.0, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.started = False
        u1 = cfg["gear.ratio"] * cfg["motor1.torque_constant"] * cfg["motor1.current_peak"]
        u2 = cfg["motor2.torque_constant"] * cfg["motor2.current_peak"]
        self.pid1 = Pid(*GAINS, limit=u1)
        self.inv_nkt1 = 1.0 / (cfg["gear.ratio"] * cfg["motor1.torque_constant"])
        self.nonlinear = nonlinear
        if nonlinear:
            self.pid2 = Pid(1.2, 10.0, 0.016, limit=u2)  # control.rs ROLLER_GAINS
            self.inv_kt2 = 1.0 / cfg["motor2.torque_constant"]
            eta = cfg["ball_screw.lead"] / math.tau
            self.q2_ref = roller_for(cfg, k) * (1.0 / eta)

    def step(self, tick: int, q_m1: float, q_l: float, q_m2: float) -> tuple[float, float]:
        angle = [math.floor(x * c) * r for x, c, r in zip((q_m1, q_l, q_m2), self.cpr, self.rpc, strict=True)]
        if self.started:
            for j in range(3):
                self.vel[j] += self.alpha * ((angle[j] - self.prev[j]) * self.inv_dt - self.vel[j])
        else:
            self.started = True
        self.prev = angle
        r, r_rate = reference(tick * self.dt)
        tau_m = self.pid1.update(r, r_rate, angle[1], self.vel[1], self.dt)
        i2 = 0.0
        if self.nonlinear:
            i2 = self.pid2.update(self.q2_ref, 0.0, angle[2], self.vel[2], self.dt) * self.inv_kt2
        return tau_m * self.inv_nkt1, i2


def run_vssea(cfg: vssea.ActuatorConfig, k: float, duration: float, nonlinear: bool, sim: vssea.Simulator | None = None):
    sim = sim or vssea.Simulator(cfg)
    return sim.run(**vssea_kwargs(cfg, k, duration, nonlinear))


def trajectory(r: vssea.SimResult) -> np.ndarray:
    """``(ticks, 3)``: ``q_g, q_l, q_m2`` at every tick of a vssea recording."""
    return np.stack([r["q_g"], r["q_l"], r["q_m2"]], axis=1)


def max_diff(a: np.ndarray, b: np.ndarray) -> float:
    """Largest difference of the gear and link angles (rad) over the run."""
    return float(np.max(np.abs(a[:, :2] - b[:, :2])))
