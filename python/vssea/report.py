"""``vssea reproduce``: every experiment of Section IV, the figures, and a Markdown report that checks
each of the paper's claims against the simulated runs.

:func:`run_all` runs every panel of Figs. 9-14 (Fig. 15 is computed from the Fig. 14 runs) plus the
side runs a claim needs (the soft link loop at several loads, the stiff 1 Hz tracking at a feasible
amplitude); :func:`evaluate_claims` turns them into :class:`Claim` rows;
:func:`relative_damping_sensitivity` repeats Fig. 10 over the relative (VSAM) damping, the one
modelling choice that decides it; :func:`reproduce` writes runs, figures (Figs. 5c, 7, 8, 9-15, the
datasheet's and the sensitivity's), the datasheet files and the report as ``report.md`` and a
self-contained ``report.html``. The verdicts are computed, not typed: a claim that does not
reproduce in the model says so, with the reason (``docs/dynamics.md`` section 6).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import analysis as A
from . import experiments as E
from ._core import __version__
from ._figstyle import DEFAULT_DPI
from ._tables import Table
from .simulation import SOFT, STIFF, Simulator, profiles

__all__ = [
    "CATALOGUE_LINES",
    "Claim",
    "evaluate_claims",
    "feasible_fig11",
    "fig7_modulation_runs",
    "motor_claims",
    "motor_curves",
    "motor1_reach",
    "motor_spin_ups",
    "relative_damping_sensitivity",
    "reproduce",
    "run_all",
    "side_runs",
    "side_specs",
]


def motor1_reach(config) -> float:
    """The output speed motor 1 can reach (rad/s): its driver's largest terminal voltage against the
    back-EMF, ``output_voltage_ratio * supply_voltage * speed_constant / N`` (no load)."""
    c = config
    return c["motor1.output_voltage_ratio"] * c["motor1.supply_voltage"] * c["motor1.speed_constant"] / c["gear.ratio"]


def feasible_fig11(config) -> dict:
    """Fig. 11's trajectories scaled to what motor 1 can reach (peak speed of ``K (1 - cos(2 pi f t))``
    is ``2 pi f K``): at 1 Hz the amplitude whose peak speed is 75 % of :func:`motor1_reach`, and for the
    2 pi amplitude the frequency whose peak speed is 90 % of it. Returns ``{"fast_amplitude": rad,
    "slow_frequency": Hz, "reach": rad/s}``."""
    w = motor1_reach(config)
    return {
        "reach": w,
        "fast_amplitude": round(0.75 * w / (2 * math.pi), 3),
        "slow_frequency": round(0.9 * w / (2 * math.pi) ** 2, 4),
    }


def side_specs(config) -> dict:
    """Extra runs the claims need: key -> (experiment, mode, variant, overrides). The Fig. 11 variants
    run the paper's trajectories at the amplitude / frequency motor 1 can reach (:func:`feasible_fig11`)."""
    f = feasible_fig11(config)
    slow = {"frequency": f["slow_frequency"], "duration": 1.0 + 1.0 / f["slow_frequency"]}
    return {
        "fig10_soft_load0": ("fig10", "soft", None, {"load": 0.0, "duration": 6.0}),
        "fig10_soft_load0.5": ("fig10", "soft", None, {"load": 0.5, "duration": 6.0}),
        "fig10_soft_load2": ("fig10", "soft", None, {"load": 2.0, "duration": 6.0}),
        "fig10_soft_load5": ("fig10", "soft", None, {"load": 5.0, "duration": 6.0}),
        "fig11_stiff_fast_reachable": ("fig11", "stiff", "fast", {"amplitude": f["fast_amplitude"]}),
        "fig11_soft_fast_reachable": ("fig11", "soft", "fast", {"amplitude": f["fast_amplitude"]}),
        "fig11_stiff_slow_reachable": ("fig11", "stiff", "slow", slow),
        "fig11_soft_slow_reachable": ("fig11", "soft", "slow", slow),
    }


def _jobs():
    jobs = []
    for name, exp in E.EXPERIMENTS.items():
        if name == "fig15":  # the Fig. 14 runs
            continue
        for mode, variant in exp.panels():
            jobs.append((name, mode, variant, {}))
    return jobs


def run_all(simulator: Simulator | None = None, progress: Callable[[str], None] | None = None):
    """Every panel of Figs. 9-14 and the side runs: ``({name: {(mode, variant): Run}}, {side key: Run})``."""
    sim = simulator or Simulator()
    runs: dict = {}
    for name, mode, variant, over in _jobs():
        runs.setdefault(name, {})[(mode, variant)] = E.run(name, mode, variant, simulator=sim, **over)
        if progress:
            progress(E.get(name).label(mode, variant))
    runs["fig15"] = runs["fig14"]
    side = side_runs(sim, progress)
    return runs, side


def side_runs(simulator: Simulator | None = None, progress: Callable[[str], None] | None = None) -> dict:
    sim = simulator or Simulator()
    out = {}
    for k, (n, m, v, o) in side_specs(sim.config).items():
        out[k] = E.run(n, m, v, simulator=sim, **o)
        if progress:
            progress(k)
    return out


@dataclass(frozen=True)
class Claim:
    """One claim of the paper's Section IV (and V, for the headline numbers) against our runs."""

    id: str
    figure: str
    paper: str
    ours: str
    holds: bool
    note: str = ""


def _fig10_checks(r10s, r10k) -> dict:
    """Fig. 10's two outcomes from a soft and a stiff link-PID run: the stiff loop rejects its load
    (back within 5 mrad of pi/2 and stays there) and the soft loop vibrates (link oscillation from
    1.5 s to the load > 0.05 rad p-p and twice the stiff one's). Used by the claims and the
    relative-damping sensitivity, so both judge alike."""
    d = A.disturbance_rejection(r10k.t, r10k["q_l"], t_dist=r10k.params["load_time"], nominal=math.pi / 2, tolerance=5e-3)
    osc_s = A.oscillation(r10s.t, r10s["q_l"], start=1.5, end=r10s.params["load_time"])
    osc_k = A.oscillation(r10k.t, r10k["q_l"], start=1.5, end=r10k.params["load_time"])
    return {
        "stiff_disturbance": d,
        "stiff_rejects": bool(math.isfinite(d.recovery_time) and abs(d.final_deviation) < 5e-3),
        "soft_oscillation": osc_s,
        "stiff_oscillation": osc_k,
        "soft_vibrates": bool(osc_s > 2 * osc_k and osc_s > 0.05),
    }


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


def _track(r, start=None):
    return A.tracking_error(r.t, r["q_l"], r["ref"], start=r.params["start"] if start is None else start)


def _voltage(r, m: int = 1) -> str:
    """How close a run came to motor ``m``'s voltage limit, in words with the numbers."""
    c = r.config
    v_max = c[f"motor{m}.output_voltage_ratio"] * c[f"motor{m}.supply_voltage"]
    emf = float(np.abs(r[f"emf_m{m}"]).max())
    hit = f"voltage_limit_m{m}" in r.faults
    return f"back-EMF up to {emf:.0f} V of the driver's {v_max:.0f} V" + (" (voltage-limited)" if hit else "")


def _safe_range(vs, config, lim: float) -> tuple[float, float]:
    """The stiffest zero-deflection setting whose safe deflection still reaches the hard stop, Nm/rad,
    and the safe deflection at the stiffest setting, rad."""
    xs = np.linspace(config["rollers.min"], config["rollers.max"], 400)
    safe = np.asarray(vs.safe_deflection(xs), dtype=float)
    ok = xs[safe >= lim - 1e-9]
    coef = 3 * config["leaf.count"] * config.leaf_rigidity * config["vsam.lever_radius"] ** 2
    k_ok = float(coef / ok.min() ** 3) if ok.size else 0.0
    return k_ok, float(safe[0])


def evaluate_claims(runs, side, vsam=None, sheet=None) -> list[Claim]:
    """The claims table from :func:`run_all`'s runs (``vsam``: a :class:`~vssea.Vsam` for the ranges;
    ``sheet``: :func:`vssea.datasheet.datasheet`'s result, whose stiffness-change step defines the
    change time and the modulation speed for the report and the datasheet alike; computed if not
    given). Every note is built from the numbers it describes."""
    from .mechanics import Vsam

    out: list[Claim] = []
    r9s, r9k = runs["fig9"][("soft", None)], runs["fig9"][("stiff", None)]
    cfg = r9s.config
    for r, mode, load, k in ((r9s, "soft", 5.0, 21.0), (r9k, "stiff", 15.0, 985.0)):
        gear_err = abs(float(r.window("q_g", r.t[-1] - 0.5).mean()) - math.pi / 2)
        dq = -float(r.window("deflection", r.t[-1] - 0.5).mean())
        k_loc = float(r.window("stiffness", r.t[-1] - 0.5).mean())
        ratio = dq / (load / k)
        shape = "softens" if ratio > 1.005 else ("stiffens" if ratio < 0.995 else "is linear to 0.5 %")
        out.append(
            Claim(
                f"fig9-{mode}",
                "Fig. 9",
                f"gear PID holds q_g at pi/2; a {load:g} Nm load deflects the {mode} link ({k:g} Nm/rad)",
                f"gear error {gear_err * 1e3:.2f} mrad; link deflection {dq:.4f} rad vs load/k = {load / k:.4f}",
                gear_err < 2e-3 and abs(ratio - 1) < 0.1,
                f"deflection {ratio:.3f} x load/k: the large-deflection spring {shape} at this setting "
                f"(local stiffness at the load {k_loc:.1f} Nm/rad, {k:g} at zero deflection)",
            )
        )
    per_nm_s, per_nm_k = -r9s.window("deflection", 4.0).mean() / 5.0, -r9k.window("deflection", 4.0).mean() / 15.0
    out.append(
        Claim(
            "fig9-sensitivity",
            "Fig. 9",
            "the link is very sensitive to loads with the gear loop, particularly in soft mode",
            f"link deviation per Nm: soft {per_nm_s:.4f}, stiff {per_nm_k:.5f} rad/Nm",
            per_nm_s > 10 * per_nm_k,
            f"soft is {per_nm_s / per_nm_k:.0f} times as sensitive: the gear loop does not see the link",
        )
    )
    r10k, r10s = runs["fig10"][("stiff", None)], runs["fig10"][("soft", None)]
    f10 = _fig10_checks(r10s, r10k)
    d = f10["stiff_disturbance"]
    out.append(
        Claim(
            "fig10-stiff",
            "Fig. 10a",
            "link PID, stiff mode: rejects external loads up to 10 Nm",
            f"10 Nm: peak deviation {d.peak_deviation * 1e3:.1f} mrad, back within 5 mrad after {d.recovery_time:.3f} s, "
            f"final {d.final_deviation * 1e3:.2f} mrad",
            f10["stiff_rejects"],
            "" if f10["stiff_rejects"] else "the link does not return within 5 mrad of pi/2",
        )
    )
    gear_dev = abs(float(r9k.window("q_l", 4.0).mean()) - math.pi / 2) / 15.0
    link_dev = abs(d.final_deviation) / 10.0
    out.append(
        Claim(
            "fig10-robustness",
            "Fig. 10",
            "feeding back q_l improves robustness against external loads",
            f"stiff: static link error per Nm {gear_dev * 1e3:.3f} mrad/Nm (gear PID) vs {link_dev * 1e3:.3f} mrad/Nm (link PID)",
            link_dev < gear_dev,
            f"{gear_dev / link_dev:.1f} times smaller with the link fed back" if link_dev > 0 else "",
        )
    )
    osc_s, osc_k = f10["soft_oscillation"], f10["stiff_oscillation"]
    out.append(
        Claim(
            "fig10-soft-vibrates",
            "Fig. 10b",
            "link PID, soft mode: transient degraded by large vibrations",
            f"link oscillation 1.5 s to the load: soft {osc_s:.3f} rad p-p, stiff {osc_k:.4f} rad p-p",
            f10["soft_vibrates"],
            (
                f"the soft loop vibrates ({osc_s:.3f} rad p-p); Eq. 13's Kd acts across the spring and undamps its mode "
                "(sensitivity section)"
                if f10["soft_vibrates"]
                else "the soft loop settles in the model"
            ),
        )
    )
    loads = {k: side[k] for k in side if k.startswith("fig10_soft_load")}
    amps = {float(k.split("load")[1]): A.oscillation(r.t, r["q_l"], start=4.0, end=6.0) for k, r in loads.items()}
    lo_amp, hi_amp = amps[min(amps)], amps[max(amps)]
    threshold = bool(lo_amp < 0.01 and hi_amp > 0.05)
    spread = (max(amps.values()) - min(amps.values())) / max(max(amps.values()), 1e-12)
    out.append(
        Claim(
            "fig10-soft-threshold",
            "Fig. 10b",
            "soft mode tolerates only loads < 1 Nm (robust stability)",
            "oscillation 4-6 s (rad p-p) at loads " + ", ".join(f"{k:g} Nm: {v:.3f}" for k, v in sorted(amps.items())),
            threshold,
            (
                "settles at small loads and oscillates at large ones"
                if threshold
                else f"no load threshold: the oscillation changes by {100 * spread:.0f} % between {min(amps):g} and "
                f"{max(amps):g} Nm (the soft loop's stability does not depend on the load in the model; b_rel decides it, "
                "see the sensitivity section)"
            ),
        )
    )
    f11 = runs["fig11"]
    feas = feasible_fig11(cfg)
    te = {key: _track(r) for key, r in f11.items()}
    te_r = {key: _track(side[f"fig11_{key[0]}_{key[1]}_reachable"]) for key in f11}
    k_fast, f_slow, reach = feas["fast_amplitude"], feas["slow_frequency"], feas["reach"]
    need_fast = 2 * math.pi * 1.0 * f11[("soft", "fast")].params["amplitude"]
    need_slow = 2 * math.pi * f11[("soft", "slow")].params["frequency"] * f11[("soft", "slow")].params["amplitude"]
    soft_r, stiff_r = te_r[("soft", "fast")].relative_rms, te_r[("stiff", "fast")].relative_rms
    out.append(
        Claim(
            "fig11-soft-fast",
            "Fig. 11b",
            "soft mode cannot follow the 1 Hz trajectory",
            f"1 Hz, K = {k_fast:g} rad (within motor 1's reach): RMS error soft {100 * soft_r:.1f} %, stiff "
            f"{100 * stiff_r:.2f} % "
            f"of the range; at the paper's K = pi/2: soft {100 * te[('soft', 'fast')].relative_rms:.0f} %, "
            f"stiff {100 * te[('stiff', 'fast')].relative_rms:.0f} %",
            soft_r > 0.2,
            (
                f"judged where motor 1 can follow: at the paper's K = pi/2 the trajectory needs {need_fast:.1f} rad/s and "
                "motor 1 "
                f"reaches {reach:.2f} rad/s ({_voltage(f11[('soft', 'fast')])}), so both modes fail there; "
                + (
                    "within reach the soft mode fails on its own"
                    if soft_r > 0.2
                    else f"within reach the soft mode follows, {soft_r / stiff_r:.0f} times worse than stiff (degraded, not "
                    "failed)"
                )
            ),
        )
    )
    stiff_paper = te[("stiff", "fast")].relative_rms
    out.append(
        Claim(
            "fig11-stiff-fast",
            "Fig. 11d",
            "stiff mode follows the 1 Hz trajectory (K = pi/2)",
            f"K = pi/2, 1 Hz: RMS error {100 * stiff_paper:.0f} % of the range; K = {k_fast:g} rad: {100 * stiff_r:.2f} %",
            stiff_paper < 0.05,
            (
                f"infeasible for the prototype's motor 1: the trajectory needs {need_fast:.1f} rad/s, motor 1 reaches "
                f"{reach:.2f} rad/s ({_voltage(f11[('stiff', 'fast')])}); at K = {k_fast:g} rad it follows"
                if stiff_paper >= 0.05
                else "follows"
            ),
        )
    )
    band = stiff_r < 0.05 and soft_r > 3 * stiff_r
    out.append(
        Claim(
            "fig11-bandwidth",
            "Fig. 11",
            "increasing the stiffness improves 1 Hz tracking (bandwidth)",
            f"K = {k_fast:g} rad, 1 Hz (within motor 1's reach): RMS error stiff {100 * stiff_r:.2f} %, soft "
            f"{100 * soft_r:.1f} % "
            "of the range",
            band,
            f"stiff tracks {soft_r / stiff_r:.1f} times better at an amplitude the prototype can deliver",
        )
    )
    rs = side["fig11_stiff_slow_reachable"]
    rng_ok = rs["q_l"].max() > 3.9 * math.pi and te_r[("stiff", "slow")].rms < 5e-3
    out.append(
        Claim(
            "fig11-range",
            "Fig. 11c",
            "no limitation in motion range (2 pi (1 - cos) trajectories)",
            f"stiff, 2 pi at {f_slow:g} Hz: link reaches {rs['q_l'].max() / math.pi:.2f} pi rad, "
            f"RMS error {te_r[('stiff', 'slow')].rms * 1e3:.2f} mrad",
            rng_ok,
            f"judged at {f_slow:g} Hz, within motor 1's reach; at the paper's 0.1 Hz the trajectory needs {need_slow:.2f} rad/s "
            f"(motor 1 reaches {reach:.2f}) and the link lags by up to "
            f"{te[('stiff', 'slow')].peak:.2f} rad, but it still turns without limit",
        )
    )
    slow_ok = te[("soft", "slow")].relative_rms < 0.05 and te[("stiff", "slow")].rms < te[("soft", "slow")].rms
    slow_ok_r = te_r[("soft", "slow")].relative_rms < 0.05 and te_r[("stiff", "slow")].rms < te_r[("soft", "slow")].rms
    out.append(
        Claim(
            "fig11-slow",
            "Fig. 11a, c",
            "at 0.1 Hz both modes follow; stiff better",
            f"0.1 Hz: RMS error soft {100 * te[('soft', 'slow')].relative_rms:.2f} %, stiff "
            f"{100 * te[('stiff', 'slow')].relative_rms:.2f} %; {f_slow:g} Hz: soft "
            f"{100 * te_r[('soft', 'slow')].relative_rms:.2f} %, "
            f"stiff {100 * te_r[('stiff', 'slow')].relative_rms:.3f} % of the range",
            slow_ok,
            (
                "holds"
                if slow_ok
                else f"at 0.1 Hz motor 1 is voltage-limited ({need_slow:.2f} rad/s needed, {reach:.2f} reached) and both modes "
                "lag "
                f"alike; at {f_slow:g} Hz " + ("both follow and stiff is better" if slow_ok_r else "they still do not")
            ),
        )
    )
    f12 = runs["fig12"]
    reg_s, reg_k = f12[("soft", "regulation")], f12[("stiff", "regulation")]
    dq_s, dq_k = float(reg_s.window("deflection", 3.5).mean()), float(reg_k.window("deflection", 3.5).mean())
    t_s, t_k = float(reg_s.window("tau_s", 3.5).mean()), float(reg_k.window("tau_s", 3.5).mean())
    out.append(
        Claim(
            "fig12-soft-safe",
            "Fig. 12a, c",
            "soft mode: large deflections for small output torques; stiff mode for higher torque",
            f"soft {dq_s:.3f} rad for {abs(t_s):.1f} Nm; stiff {dq_k:.4f} rad for {abs(t_k):.1f} Nm",
            abs(dq_s) > 5 * abs(dq_k) and abs(t_k) > 2 * abs(t_s),
            f"per Nm: soft {abs(dq_s / t_s):.3f}, stiff {abs(dq_k / t_k):.4f} rad",
        )
    )
    errs = {key: A.tracking_error(r.t, r["deflection"], r["ref"], start=1.5) for key, r in f12.items()}
    worst = max(e.rms / abs(f12[key].params["deflection"]) for key, e in errs.items())
    kp, ki, _ = A.PAPER_GAINS["deflection"]
    k_loc = float(reg_k.window("stiffness", 3.5).mean())
    reached = dq_k / reg_k.params["deflection"]
    out.append(
        Claim(
            "fig12-pid",
            "Fig. 12",
            "high-performance force control (regulation and tracking) with a conventional PID",
            "deflection RMS error over |reference|: "
            + ", ".join(f"{m} {v}: {100 * e.rms / abs(f12[(m, v)].params['deflection']):.0f} %" for (m, v), e in errs.items()),
            worst < 0.1,
            (
                "stable and well damped in both modes"
                + (
                    ""
                    if worst < 0.1
                    else f", but the stiff loop keeps a P offset: it reaches {100 * reached:.0f} % of its reference "
                    f"(Kp / (Kp + k) = {100 * kp / (kp + k_loc):.0f} % with the local stiffness {k_loc:.0f} Nm/rad); "
                    f"Ki = {ki:g} removes it with the time constant (Kp + k) / Ki = {(kp + k_loc) / ki:.0f} s"
                )
            ),
        )
    )
    f13 = runs["fig13"]
    slow, fast = f13[(None, "slow")], f13[(None, "fast")]
    hold = _rms(slow.window("i_m2", 0.2, slow.params["start"]))
    rating = slow.config["motor2.current_continuous"]
    out.append(
        Claim(
            "fig13-hold",
            "Fig. 13",
            "motor 2 draws no current to keep the stiffness fixed at equilibrium (zero energy, ZEC)",
            f"holding: {hold:.3f} A rms ({100 * hold / rating:.1f} % of the {rating:g} A rating); axial load at zero deflection "
            f"{float(np.abs(slow.window('axial_force', 0.2, 1.0)).max()):.2g} N",
            hold < 0.02 * rating,
            f"the leaves load the rollers with 0 N; the {1e3 * hold:.0f} mA are the roller loop hunting one encoder count",
        )
    )
    i_slow = _rms(slow.window("i_m2", 1.0, 11.0))
    i_fast = _rms(fast.window("i_m2", 1.0, 2.0))
    out.append(
        Claim(
            "fig13-speed",
            "Fig. 13a, b",
            "motor-2 current negligible at 0.1 Hz modulation, higher at 1 Hz",
            f"{i_slow:.3f} A rms at 0.1 Hz, {i_fast:.2f} A rms at 1 Hz",
            i_slow < 0.05 * rating and i_fast > 5 * i_slow,
            f"{i_fast / i_slow:.0f} times more at 1 Hz: motor 2's inertia and losses (the leaves do no work at equilibrium)",
        )
    )
    if sheet is None:
        from . import datasheet as D

        sheet = D.datasheet(cfg, runs=runs)
    k = fast["stiffness_zero"]
    t_half = float(fast.t[int(np.argmax(k))] - fast.params["start"])
    up, down = sheet["change_time_soft_to_stiff"], sheet["change_time_stiff_to_soft"]
    out.append(
        Claim(
            "softest-to-stiffest",
            "Fig. 13, Sec. V",
            "softest -> stiffest within 1 s",
            f"step (motor 2 at full current): {up:.3f} s softest -> stiffest, {down:.3f} s back; "
            f"Fig. 13b's 1 Hz schedule: {k.min():.1f} -> {k.max():.1f} Nm/rad in its half cycle, {t_half:.2f} s",
            up <= 1.0 and k.max() / k.min() > 40,
            f"the change time is the datasheet's step (until the stiffness stays within 2 % of the log-range); the Fig. 13b "
            f"half cycle ({t_half:.2f} s) is set by its 1 Hz schedule, not by the actuator",
        )
    )
    avg, peak_rate = sheet["modulation_speed_average"], sheet["modulation_speed_peak"]
    rate13 = float(np.max(np.abs(np.gradient(k, fast.t))))
    speed_ok = avg >= 0.7 * 3000
    out.append(
        Claim(
            "modulation-speed",
            "Table I",
            "stiffness modulation speed ~3000 Nm/rad/s",
            f"average {avg:.0f} Nm/rad/s (range / step time, the datasheet's); peak {peak_rate:.0f}; "
            f"Fig. 13b's schedule: average {(k.max() - k.min()) / t_half:.0f}, peak {rate13:.0f}",
            speed_ok,
            f"judged on the average rate (the range over the fastest softest -> stiffest change); its peak, "
            f"{peak_rate / avg:.1f} times the average, comes at the stiff end where dk/dx_r = -3 k / x_r is steepest",
        )
    )
    f14 = runs["fig14"]
    en = {m: A.modulation_energy(f14[(m, None)]) for m in ("soft", "stiff")}
    torque = {m: float(np.abs(f14[(m, None)].window("tau_s", 2.0, 4.0)).mean()) for m in ("soft", "stiff")}
    defl = {m: float(np.abs(f14[(m, None)].window("deflection", 2.0, 4.0)).mean()) for m in ("soft", "stiff")}
    equal = abs(torque["soft"] - torque["stiff"]) < 0.1 * max(torque.values())
    peak = f14[("soft", None)].config["motor2.current_peak"]
    bounded = en["soft"].max_current < peak and en["stiff"].max_current < peak
    out.append(
        Claim(
            "fig14-bounded",
            "Fig. 14",
            "10 % stiffness modulation off equilibrium with bounded motor-2 current, larger in soft mode",
            f"max |i_m2| soft {en['soft'].max_current:.2f} A, stiff {en['stiff'].max_current:.2f} A (limit {peak:g} A); "
            f"rms soft {en['soft'].rms_current:.2f} A, stiff {en['stiff'].rms_current:.2f} A",
            bounded and en["soft"].rms_current > en["stiff"].rms_current and equal,
            f"output torque soft {torque['soft']:.2f} Nm, stiff {torque['stiff']:.2f} Nm "
            + ("(equal within 10 %, as the paper compares)" if equal else "(NOT equal: the comparison is not the paper's)")
            + f"; the same torque needs {defl['soft'] / defl['stiff']:.0f} times the deflection in soft mode "
            f"({defl['soft']:.3f} vs {defl['stiff']:.4f} rad), and the axial roller force grows with it",
        )
    )
    ratio = {m: en[m].electrical / en[m].stored_mean for m in en}
    out.append(
        Claim(
            "fig15-energy",
            "Fig. 15",
            "energy cost of stiffness modulation is low and higher in soft mode (larger deflection)",
            f"motor-2 electrical energy over 2 s: soft {en['soft'].electrical:.3f} J vs {en['soft'].stored_mean:.3f} J stored; "
            f"stiff {en['stiff'].electrical:.4f} J vs {en['stiff'].stored_mean:.4f} J stored",
            en["soft"].electrical > en["stiff"].electrical and en["soft"].electrical < en["soft"].stored_mean and equal,
            f"at equal output torque ({torque['soft']:.2f} / {torque['stiff']:.2f} Nm): soft spends "
            f"{en['soft'].electrical / max(en['stiff'].electrical, 1e-12):.0f} times the stiff mode's energy; relative to the "
            f"stored energy: soft {ratio['soft']:.2f}, stiff {ratio['stiff']:.2f}",
        )
    )
    vs = vsam or Vsam(slow.config)
    lo, hi = vs.stiffness_range()
    out.append(
        Claim(
            "stiffness-range",
            "Table I, Fig. 9",
            "stiffness 21 (soft) to 985 Nm/rad (stiff), ~20 to ~1000",
            f"{lo:.1f} to {hi:.1f} Nm/rad at zero deflection",
            abs(lo - 21) < 1 and abs(hi - 985) < 10,
            f"a {hi / lo:.0f}x range from the roller travel",
        )
    )
    lim = slow.config["vsam.deflection_limit"]
    k_ok, safe_stiff = _safe_range(vs, slow.config, lim)
    x_stiff = slow.config["rollers.min"]
    full = math.degrees(safe_stiff) >= math.degrees(lim) - 0.5
    out.append(
        Claim(
            "deflection-range",
            "Table I",
            "deflection range +-25 deg",
            f"hard stop at +-{math.degrees(lim):.1f} deg; safe deflection (leaves below yield) +-{math.degrees(lim):.1f} deg "
            "up to "
            f"{k_ok:.0f} Nm/rad, +-{math.degrees(safe_stiff):.1f} deg at the stiffest setting",
            full,
            (
                "every setting deflects to the stop safely"
                if full
                else f"judged on the safe deflection: the full +-{math.degrees(lim):.0f} deg holds only up to {k_ok:.0f} "
                "Nm/rad; at "
                f"the stiffest setting the leaves reach their limit at {math.degrees(safe_stiff):.1f} deg "
                f"({vs.safe_deflection_reason(x_stiff)}); the hard stop alone would say it holds"
            ),
        )
    )
    return out


#: The catalogue's speed-torque lines at the nominal voltage (docs/catalogue.md sections 1 and 2):
#: no-load speed (rpm), stall torque (Nm), nominal voltage (V), part.
CATALOGUE_LINES = {
    1: {"name": "maxon EC 90 flat 90 W, 48 V", "part": "244879", "no_load_rpm": 2080.0, "stall_torque": 4.53, "voltage": 48.0},
    2: {"name": "maxon EC 60 flat 150 W, 24 V", "part": "625858", "no_load_rpm": 4300.0, "stall_torque": 4.3, "voltage": 24.0},
}


def motor_spin_ups(simulator: Simulator) -> dict:
    """Each motor driven at its driver's peak current from rest, so that it runs up its speed-torque
    line: motor 1 in torque mode (the set-point above the peak current) turning gear and link freely
    for 0.4 s (the rollers held at the stiffest setting); motor 2 driving the rollers from the soft
    to the stiff end at zero deflection (a roller step, the PID saturated until it brakes). Returns
    ``{1: SimResult, 2: SimResult}``."""
    sim = simulator
    c = sim.config
    big = 2.0 * c["gear.ratio"] * c["motor1.torque_constant"] * c["motor1.current_peak"]
    r1 = sim.run("torque", 0.4, reference=big, stiffness=985.0)
    x_soft, x_stiff = c["rollers.max"] - 2e-5, c["rollers.min"] + 2e-5
    r2 = sim.run("gear_position", 0.4, motor2_mode="roller", stiffness=profiles.step(0.05, x_stiff, x_soft))
    return {1: r1, 2: r2}


def motor_curves(simulator: Simulator, runs: dict, spin: dict | None = None) -> dict:
    """The data of :func:`vssea.figures.speed_torque` and of the motor claims, per motor: the
    catalogue line (:data:`CATALOGUE_LINES`), the model's line ``kt min(I, (V - w / k_n) / R)`` at the
    nominal voltage and at the driver's largest output voltage (``output_voltage_ratio *
    supply_voltage``), the simulated spin-up (:func:`motor_spin_ups`; motor speed and ``kt i`` of the
    tick's mean current) and operating points of paper experiments (Fig. 11 for motor 1, Fig. 13 for
    motor 2)."""
    c = simulator.config
    spin = spin or motor_spin_ups(simulator)
    out = {}
    for m in (1, 2):
        kt, res = c[f"motor{m}.torque_constant"], c[f"motor{m}.resistance"]
        kn = c[f"motor{m}.speed_constant"]
        peak, cont = c[f"motor{m}.current_peak"], c[f"motor{m}.current_continuous"]
        v_max = c[f"motor{m}.output_voltage_ratio"] * c[f"motor{m}.supply_voltage"]
        cat = dict(CATALOGUE_LINES[m])
        cat["no_load_speed"] = cat["no_load_rpm"] * 2 * math.pi / 60
        u_n = cat["voltage"]

        def line(w, v=u_n, i_max=math.inf, kt=kt, res=res, kn=kn):
            return kt * np.clip(np.minimum((v - np.asarray(w) / kn) / res, i_max), 0.0, None)

        def envelope(w, v=v_max, i_max=peak, line=line):
            return line(w, v, i_max)

        r = spin[m]
        n = c["gear.ratio"] if m == 1 else 1.0
        w_run = (r["w_g"] * n) if m == 1 else r["w_m2"]
        i_run = r[f"i_m{m}"]
        # The tick's mean current against the tick's mean speed (the speed changes over the tick),
        # motoring (current and speed alike), once the current loop has reached its set-point (5 ms
        # after the set-point jumped to the peak).
        w_mid = 0.5 * (w_run[:-1] + w_run[1:])
        started = np.flatnonzero(np.abs(r[f"i_m{m}_ref"]) >= 0.999 * peak)
        t0 = r.t[started[0]] + 5e-3 if started.size else math.inf
        saturated = np.abs(r[f"i_m{m}_ref"][:-1]) >= 0.999 * peak
        motoring = (i_run[:-1] * w_mid > 0) & (r.t[:-1] >= t0) & saturated
        w_mid, i_run = np.abs(w_mid), np.abs(i_run)
        op = {}

        def motoring_points(w, i, kt=kt):
            # Motoring only (current with the speed): braking currents may exceed the line (the
            # back-EMF then helps the driver), which the figure does not show.
            sel = w * i >= 0
            return np.abs(w[sel]), np.abs(kt * i[sel])

        if m == 1:
            for key in (("stiff", "fast"), ("stiff", "slow")):
                rr = runs["fig11"][key]
                op[f"Fig. 11 {key[0]} {key[1]}"] = motoring_points(rr["w_g"] * n, rr["i_m1"])
        else:
            rr = runs["fig13"][(None, "fast")]
            op["Fig. 13b"] = motoring_points(rr["w_m2"], rr["i_m2"])
        out[m] = {
            "catalogue": cat,
            "model": {
                "kt": kt,
                "peak": peak,
                "continuous": cont,
                "v_max": v_max,
                "stall_torque_nominal": kt * u_n / res,
                "no_load_speed_nominal": u_n * kn,
                "no_load_speed_supply": v_max * kn,
                "gradient": res / kt**2,
                "line_nominal": line,
                "envelope": envelope,
            },
            "spin_up": {
                "speed": w_mid[motoring],
                "torque": kt * i_run[:-1][motoring],
                "model": envelope(w_mid[motoring]),
                "run": r,
            },
            "operating": op,
        }
    return out


def fig7_modulation_runs(simulator: Simulator, modulations=(0.9, 0.7), deflections=(0.02, 0.05, 0.08), k0: float = 300.0) -> dict:
    """Fig. 7b, c as runs: the link held against a rigid wall at 0 and the gear by Eq. 12 at ``-q`` (so
    the deflection is ``q``, rad), and motor 2 in stiffness control at the deflection: the local
    stiffness at the measured deflection goes from ``k0`` (Nm/rad) to ``(1 - m) k0`` and back as one
    (1 - cos) cycle of 2 s from 0.5 s. Each result also carries ``sdm_stiffness``: the small deflection
    model's Eq. 9 at the run's roller position and deflection. Returns ``{(m, q): SimResult}``."""
    from .mechanics import Vsam

    vs = Vsam(simulator.config)
    out = {}
    for m in modulations:
        for q in deflections:
            r = simulator.run(
                "gear_position",
                3.0,
                reference=-q,
                initial={"gear": -q},
                motor2_mode="stiffness_at_deflection",
                stiffness=profiles.one_minus_cos(-0.5 * m * k0, 0.5, offset=k0, start=0.5, cycles=1.0),
                wall={"angle": 0.0, "stiffness": 1e5, "damping": 100.0, "side": "below"},
            )
            r.channels["sdm_stiffness"] = np.asarray(vs.sdm_stiffness(r["x_r"], r["deflection"]), dtype=float)
            out[(m, q)] = r
    return out


#: The relative (VSAM) damping values of the sensitivity section, Nm s/rad.
SENSITIVITY_DAMPING = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0)


def relative_damping_sensitivity(
    config=None, values=SENSITIVITY_DAMPING, *, progress: Callable[[str], None] | None = None, map=None
) -> list[dict]:
    """Fig. 10 and the linearised spring mode against the relative (VSAM) damping ``b_rel``.

    For each value (Nm s/rad) of ``vsam.relative_damping``: the paper's Fig. 10 stiff run (10 Nm
    at 2.5 s) and the soft run held 5 s before its 0.5 Nm load (so the loop's steady state shows),
    and :func:`vssea.analysis.damping_sweep` at 21 and 985 Nm/rad. Row keys (rad p-p of ``q_l``
    with the linear trend removed): ``soft_transient`` (1.5 to 3 s, the claims' window),
    ``soft_steady`` (4 to 5 s), ``stiff_steady`` (4 to 5 s, after the load),
    ``stiff_final_deviation`` (rad), ``stiff_rejects`` (as in the claims: back within 5 mrad),
    ``soft_limit_cycle`` (``soft_steady`` > 0.05 rad: the soft loop does not settle, the paper's
    "robust stability problems", Sec. IV-A), ``as_paper`` (both), ``{soft,stiff}_open_loop_damping``
    and ``{soft,stiff}_closed_loop_damping`` (1, Eq. 13, continuous), ``runs`` (``{"soft", "stiff"}``).
    """
    from ._core import ActuatorConfig

    base = config if config is not None else ActuatorConfig.paper_prototype()
    lin = A.damping_sweep(base, values, (SOFT, STIFF), map)
    rows = []
    for b in values:
        sim = Simulator(base.replace({"vsam.relative_damping": float(b)}))
        rs = E.run("fig10", "soft", simulator=sim, load_time=5.0, duration=6.0)
        rk = E.run("fig10", "stiff", simulator=sim)
        c = _fig10_checks(rs, rk)
        soft_steady = A.oscillation(rs.t, rs["q_l"], start=4.0, end=5.0)
        ls = next(r for r in lin if r["relative_damping"] == b and r["stiffness"] == SOFT)
        lk = next(r for r in lin if r["relative_damping"] == b and r["stiffness"] == STIFF)
        rows.append(
            {
                "relative_damping": float(b),
                "soft_transient": A.oscillation(rs.t, rs["q_l"], start=1.5, end=3.0),
                "soft_steady": soft_steady,
                "stiff_steady": A.oscillation(rk.t, rk["q_l"], start=4.0, end=5.0),
                "stiff_final_deviation": c["stiff_disturbance"].final_deviation,
                "stiff_rejects": c["stiff_rejects"],
                "soft_limit_cycle": bool(soft_steady > 0.05),
                "as_paper": bool(c["stiff_rejects"] and soft_steady > 0.05),
                "soft_open_loop_damping": ls["open_loop_damping"],
                "stiff_open_loop_damping": lk["open_loop_damping"],
                "soft_closed_loop_damping": ls["closed_loop_damping"],
                "stiff_closed_loop_damping": lk["closed_loop_damping"],
                "runs": {"soft": rs, "stiff": rk},
            }
        )
        if progress:
            progress(f"b_rel {b:g}")
    return rows


def _sensitivity_blocks(rows: list[dict], chosen: float, figure: str | None) -> list:
    ok = [r["relative_damping"] for r in rows if r["as_paper"]]
    window = f"{min(ok):g} to {max(ok):g} Nm s/rad" if ok else "no value of the sweep"
    yn = {True: "yes", False: "no"}
    table = Table(
        "Relative damping b_rel: the linearised spring mode and Fig. 10's outcome",
        [
            "b_rel [Nm s/rad]",
            "spring-mode damping ratio open loop, soft / stiff",
            "least damping ratio under Eq. 13, soft / stiff",
            "soft link oscillation, transient 1.5-3 s / steady 4-5 s [rad p-p]",
            "stiff link oscillation after the load, 4-5 s [rad p-p]",
            "Fig. 10a: stiff rejects 10 Nm",
            "Fig. 10b: soft loop does not settle",
        ],
        [
            [
                f"{r['relative_damping']:g}" + (" (configured)" if r["relative_damping"] == chosen else ""),
                f"{r['soft_open_loop_damping']:.2f} / {r['stiff_open_loop_damping']:.3f}",
                f"{r['soft_closed_loop_damping']:+.3f} / {r['stiff_closed_loop_damping']:+.3f}",
                f"{r['soft_transient']:.3f} / {r['soft_steady']:.4f}",
                f"{r['stiff_steady']:.5f}",
                yn[r["stiff_rejects"]],
                yn[r["soft_limit_cycle"]],
            ]
            for r in rows
        ],
        "Damping ratios from vssea.analysis.damping_sweep (continuous linearisation at zero deflection; a negative value "
        "is an unstable mode, -1 an unstable real pole); oscillations from simulated Fig. 10 runs (the soft one held 5 s "
        "before its load), linear trend removed; 'rejects' as in claim fig10-stiff, 'does not settle' = steady "
        "oscillation above 0.05 rad p-p.",
    )
    lo_rows = [r for r in rows if ok and r["relative_damping"] < min(ok)]
    hi_rows = [r for r in rows if ok and r["relative_damping"] > max(ok)]
    below = (
        "below it the stiff loop does not hold its load either"
        if any(not r["stiff_rejects"] for r in lo_rows)
        else ("below it the soft loop still cycles and the stiff loop still holds" if lo_rows else "")
    )
    above = "above it the soft loop settles and would reject loads, unlike the paper's" if hi_rows else ""
    vib = [r["relative_damping"] for r in rows if r["soft_transient"] > 0.05]
    lin_stiff = [r["relative_damping"] for r in rows if r["stiff_closed_loop_damping"] < 0 and r["stiff_rejects"]]
    text = (
        "Eq. 13 feeds back the link, on the far side of the spring: its derivative term gives the spring mode a negative "
        "damping of about Kd J_l / J_g (95 x 0.03 / 3.25 = 0.88 Nm s/rad), whatever the stiffness. The relative "
        "damping between gear and link (`vsam.relative_damping`: roller and leaf friction, the harmonic drive; the "
        "paper gives no value) counters it, so this one number decides Fig. 10. The paper shows a stable stiff loop "
        "that rejects 10 Nm (Fig. 10a) and a soft loop whose transient is 'degraded by large vibrations' and which has "
        "'robust stability problems' (Fig. 10b, Sec. IV-A). "
        + (
            f"The soft transient vibrates (above 0.05 rad p-p from 1.5 to 3 s) for b_rel in {', '.join(f'{v:g}' for v in vib)} "
            "Nm s/rad. "
            if vib
            else "The soft transient does not vibrate at any value of the sweep. "
        )
        + f"In the model the stiff loop rejects its load and the soft one does not settle for b_rel from {window}"
        + (f"; {below}" if below else "")
        + (f"; {above}" if above else "")
        + ". "
        + (
            f"The linearised loop (continuous, no gear loss) calls the stiff mode unstable at "
            f"{', '.join(f'{v:g}' for v in lin_stiff)} Nm s/rad where the simulated one holds: the gear's load-dependent "
            "loss, which the linearisation leaves out, damps the gear heavily at the small speeds of these oscillations. "
            if lin_stiff
            else ""
        )
        + f"The configured {chosen:g} Nm s/rad lies {'inside' if chosen in ok else 'outside'} that window. No value gives "
        "the paper's load threshold ('less than 1 Nm'): the soft loop's stability does not depend on the load in the "
        "model (claim fig10-soft-threshold)."
    )
    blocks = [("h2", "Sensitivity: the relative (VSAM) damping"), ("p", text), ("table", table)]
    if figure:
        blocks.append(
            (
                "figure",
                figure,
                "Relative damping: a) least damping ratio under Eq. 13 (solid) and open-loop spring-mode damping "
                "(dashed); b) simulated steady link oscillation in Fig. 10; c) the soft Fig. 10 runs.",
            )
        )
    return blocks


def _claims_table(claims: list[Claim]) -> Table:
    rows = [[c.id, c.figure, c.paper, c.ours, "yes" if c.holds else "no", c.note] for c in claims]
    bold = {(i, 4) for i, c in enumerate(claims) if not c.holds}
    verdicts = {(i, 4): "verdict-yes" if c.holds else "verdict-no" for i, c in enumerate(claims)}
    return Table(
        "Claims of Section IV", ["claim", "figure", "paper", "ours", "holds", "note"], rows, emphasis=bold, classes=verdicts
    )


def _table(claims: list[Claim]) -> str:
    return _claims_table(claims).markdown()


#: Figure file stem -> caption in the report.
_FIGURE_CAPTIONS = {
    "fig5c_torque_components": "Fig. 5c: output torque and the part carried by the lateral force (model); each setting "
    "solid inside its safe deflection, dotted past it, a bar where its safe range ends.",
    "fig7_torque_stiffness": "Fig. 7a: torque and stiffness over deflection, LDM (solid inside the safe deflection, dotted "
    "past it) against the paper's SDM (dashed).",
    "fig8_motor2_load": "Fig. 8: disturbance torque on motor 2 and the static output torque (dotted: past the safe deflection).",
    "fig9": "Fig. 9: gear-position PID (Eq. 12) under load, a) stiff, b) soft: angles and torques.",
    "fig10": "Fig. 10: link-position PID (Eq. 13) under load, a) stiff, b) soft: angles and torques.",
    "fig11": "Fig. 11: (1 - cos) trajectory tracking, soft / stiff at 0.1 / 1 Hz.",
    "fig12": "Fig. 12: force control by the deflection PID (Eq. 14), regulation / tracking, soft / stiff; the deflection "
    "against its reference and the spring torque in their own panels.",
    "fig13": "Fig. 13: stiffness modulation at equilibrium, 0.1 / 1 Hz; the motor-2 current raw (it hunts by one encoder "
    "count) and filtered.",
    "fig14": "Fig. 14: 10 % stiffness modulation at a non-equilibrium position, stiff / soft; the motor-2 current raw and "
    "filtered.",
    "fig15": "Fig. 15: energy of the stiffness modulation against the energy stored in the springs.",
    "motors_speed_torque": "The motors' speed-torque lines: the catalogue's at the nominal voltage, the model's at the "
    "nominal voltage and at the driver's output voltage with its current limits, the simulated spin-up at the peak current, "
    "and where the paper's experiments run.",
    "fig11_reachable": "Fig. 11 within motor 1's reach (the runs the Fig. 11 claims are judged on): 2 pi at the "
    "frequency, and 1 Hz at the amplitude, whose peak speed motor 1 can give.",
    "fig7bc_stiffness_modulation": "Fig. 7b, c: 90 % and 70 % stiffness modulation at three deflections, by stiffness "
    "control at the deflection (the map's inverse in both arguments).",
    "datasheet_families": "Datasheet: torque-deflection and stiffness-deflection families.",
    "datasheet_energy": "Datasheet: energy to change stiffness per step, and power to hold it over deflection.",
}


def _caption(path: str) -> str:
    return _FIGURE_CAPTIONS[os.path.splitext(os.path.basename(path))[0]]


def _md(blocks) -> str:
    out = []
    for b in blocks:
        kind = b[0]
        if kind in ("h1", "h2", "h3"):
            out.append("#" * int(kind[1]) + " " + b[1])
        elif kind == "p":
            out.append(b[1])
        elif kind == "meta":
            out.append("\n".join(f"- {k}: {v}" for k, v in b[1].items()))
        elif kind == "table":
            out.append(f"**{b[1].title}**\n\n{b[1].markdown()}")
        elif kind == "figure":
            name = os.path.basename(b[1])
            out.append(f"![{name}]({name})\n\n*{b[2]}*")
    return "\n\n".join(out) + "\n"


def _inline_html(text: str) -> str:
    import html
    import re

    t = html.escape(text)
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", t)


_CSS = """body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;line-height:1.4;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em;font-size:0.85em}th,td{border:1px solid #bbb;padding:3px 6px;
vertical-align:top;text-align:left}th{background:#eee}tr:nth-child(even) td{background:#fafafa}
caption{text-align:left;font-weight:bold;font-size:1.1em;padding:0.3em 0}
td.verdict-yes{background:#dcefdc;color:#1b5e20}td.verdict-no{background:#f9d6d5;color:#8b1a1a;font-weight:bold}
figure{margin:1em 0 2em}figure img{max-width:100%;border:1px solid #ddd}figcaption{font-size:0.9em;color:#444}
.caption{font-size:0.85em;color:#444;margin-top:-1em}code{background:#f3f3f3;padding:0 3px}
dl.meta{display:grid;grid-template-columns:max-content auto;gap:0 1em;font-size:0.9em}dl.meta dt{font-weight:bold}
dl.meta dd{margin:0}nav.contents{background:#f6f6f6;padding:0.5em 1.5em;border:1px solid #ddd}nav.contents ol{margin:0.2em 0}"""

#: The image type a browser is given for each figure format (a PDF is shown by its PNG preview).
_MIME = {".png": "image/png", ".svg": "image/svg+xml"}


def _slug(text: str, used: set[str]) -> str:
    import re

    base = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"
    slug, n = base, 1
    while slug in used:
        n += 1
        slug = f"{base}-{n}"
    used.add(slug)
    return slug


def _html(blocks, title: str, previews: dict | None = None) -> str:
    """The self-contained page: a contents list of every section (h2) with its subsections, tables
    and figures after the title and the run's facts, each figure embedded (a PDF by its PNG preview
    from ``previews``) and linked to its file, table titles as captions (so the heading levels run
    h1, h2, h3 without a gap)."""
    import base64
    import html

    previews = previews or {}
    used: set[str] = set()

    def entry(b) -> str | None:
        """What the contents call a block: a heading's text, a table's title, a figure's name."""
        if b[0] in ("h2", "h3"):
            return b[1]
        if b[0] == "table":
            return b[1].title
        if b[0] == "figure":
            cap, head = b[2].rstrip("."), b[2].split(":", 1)[0]
            if head.startswith("Fig.") and len(head) < 20:
                return head
            return cap if len(cap) <= 80 else cap[:70].rsplit(" ", 1)[0] + " ..."
        return None

    names = [entry(b) for b in blocks]
    ids = [_slug(n, used) if n else None for n in names]
    # Sections (h2) and, under each, its subsections, tables and figures.
    toc, open_sub = [], False
    for b, name, slug in zip(blocks, names, ids, strict=True):
        if b[0] == "h2":
            if open_sub:
                toc.append("</ol></li>")
                open_sub = False
            elif toc:
                toc.append("</li>")
            toc.append(f"<li><a href='#{slug}'>{_inline_html(name)}</a>")
        elif name and toc:
            if not open_sub:
                toc.append("<ol>")
                open_sub = True
            toc.append(f"<li><a href='#{slug}'>{_inline_html(name)}</a></li>")
    if toc:
        toc.append("</ol></li>" if open_sub else "</li>")
    out = [
        "<!DOCTYPE html>",
        "<html lang='en'><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
    ]
    contents = "<nav class='contents'><h2 id='contents'>Contents</h2><ol>" + "".join(toc) + "</ol></nav>"
    placed = False
    for b, slug in zip(blocks, ids, strict=True):
        kind = b[0]
        if kind in ("h2", "h3") and not placed:
            out.append(contents)
            placed = True
        if kind == "h1":
            out.append(f"<h1>{_inline_html(b[1])}</h1>")
        elif kind in ("h2", "h3"):
            out.append(f"<{kind} id='{slug}'>{_inline_html(b[1])}</{kind}>")
        elif kind == "p":
            out.append(f"<p>{_inline_html(b[1])}</p>")
        elif kind == "meta":
            items = "".join(f"<dt>{html.escape(k)}</dt><dd>{_inline_html(str(v))}</dd>" for k, v in b[1].items())
            out.append(f"<dl class='meta'>{items}</dl>")
        elif kind == "table":
            out.append(f"<div id='{slug}'>{b[1].html()}</div>")
        elif kind == "figure":
            path, name = b[1], os.path.basename(b[1])
            ext = os.path.splitext(path)[1]
            if ext in _MIME:
                with open(path, "rb") as f:
                    mime, data = _MIME[ext], f.read()
            else:
                mime, data = "image/png", previews[path]
            src = base64.b64encode(data).decode("ascii")
            out.append(
                f"<figure id='{slug}'><img src='data:{mime};base64,{src}' alt='{html.escape(name)}'>"
                f"<figcaption>{_inline_html(b[2])} (<a href='{html.escape(name)}'>{html.escape(name)}</a>)</figcaption></figure>"
            )
    if not placed:
        out.append(contents)
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def _commit() -> str:
    """The git commit this vssea runs from, when it runs from a checkout of its own repository (an
    installed wheel has none); ``(with uncommitted changes)`` when the tracked files differ from it."""
    import subprocess

    here = os.path.dirname(os.path.abspath(__file__))

    def git(*args):
        return subprocess.run(["git", "-C", here, *args], capture_output=True, text=True, timeout=30)

    try:
        top = git("rev-parse", "--show-toplevel")
        # Only our own checkout counts: a wheel installed in some other project's folder is not it.
        if top.returncode or os.path.realpath(os.path.join(top.stdout.strip(), "python", "vssea")) != os.path.realpath(here):
            return "not recorded (vssea is not running from its git checkout)"
        head = git("rev-parse", "HEAD").stdout.strip()
        dirty = git("status", "--porcelain", "--untracked-files=no").stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "not recorded (git is not available)"
    return head + (" (with uncommitted changes)" if dirty else "")


def _write_csv(path: str, rows: list[dict], units: dict) -> str:
    import csv

    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([f"{k} [{u}]" if u else k for k, u in units.items()])
        for r in rows:
            w.writerow([repr(r[k]) if isinstance(r[k], float) else r[k] for k in units])
    return path


_SENSITIVITY_UNITS = {
    "relative_damping": "Nm s/rad",
    "soft_open_loop_damping": "1",
    "stiff_open_loop_damping": "1",
    "soft_closed_loop_damping": "1",
    "stiff_closed_loop_damping": "1",
    "soft_transient": "rad",
    "soft_steady": "rad",
    "stiff_steady": "rad",
    "stiff_final_deviation": "rad",
    "stiff_rejects": "",
    "soft_limit_cycle": "",
    "as_paper": "",
}


def motor_claims(curves: dict, config) -> list[Claim]:
    """The motors against their catalogues and the paper's Sec. II-A output figures, from the spin-up
    runs (:func:`motor_curves`)."""
    out = []
    for m in (1, 2):
        c = curves[m]
        cat, mod, spin = c["catalogue"], c["model"], c["spin_up"]
        grad_cat = cat["stall_torque"] / cat["no_load_speed"]
        stall_dev = mod["stall_torque_nominal"] / cat["stall_torque"] - 1
        slope_dev = (1 / mod["gradient"]) / grad_cat - 1
        n0_dev = mod["no_load_speed_nominal"] / cat["no_load_speed"] - 1
        fit = float(np.max(np.abs(spin["torque"] - spin["model"]))) / (mod["kt"] * mod["peak"])
        ok = abs(stall_dev) < 0.01 and abs(n0_dev) < 0.03 and fit < 0.02
        out.append(
            Claim(
                f"motor{m}-line",
                f"catalogue ({cat['name']}, {cat['part']})",
                f"speed-torque line at {cat['voltage']:g} V: stall {cat['stall_torque']:g} Nm, no load "
                f"{cat['no_load_rpm']:.0f} rpm",
                f"model at {cat['voltage']:g} V: stall {mod['stall_torque_nominal']:.3f} Nm ({100 * stall_dev:+.2f} %), no load "
                f"{mod['no_load_speed_nominal'] * 60 / (2 * math.pi):.0f} rpm ({100 * n0_dev:+.1f} %), slope "
                f"{100 * slope_dev:+.1f} %; "
                f"simulated spin-up within {100 * fit:.2f} % of the model's envelope",
                ok,
                f"the catalogue's no-load speed includes the no-load friction and its rounded speed constant; the driver's "
                f"{mod['v_max']:.2f} V and {mod['peak']:g} A bound the motor below that line",
            )
        )
    r1 = curves[1]["spin_up"]["run"]
    peak = config["motor1.current_peak"]
    i, w = r1["i_m1"], r1["w_g"]
    # The knee: the first tick after the current reached the peak where the back-EMF cuts it.
    at_peak = np.flatnonzero(i >= 0.99 * peak)
    after = np.flatnonzero((np.arange(len(i)) > (at_peak[0] if at_peak.size else 0)) & (i < 0.99 * peak))
    knee = int(after[0]) if after.size else len(i) - 1
    w_knee, w_top = float(w[knee]), float(np.max(w))
    torque = config.peak_output_torque
    ok = abs(torque / 100.0 - 1) < 0.1 and abs(w_knee / (math.pi / 2) - 1) < 0.25
    out.append(
        Claim(
            "output-torque-speed",
            "Sec. II-A",
            "~100 Nm output torque and ~pi/2 rad/s output speed (EC 90 flat, 1:100 harmonic drive)",
            f"driving torque at the peak current N kt I eta = {torque:.1f} Nm up to {w_knee:.2f} rad/s at the output "
            f"(where the back-EMF starts to cut the current); {w_top:.2f} rad/s at no load",
            ok,
            f"motor 1 at {config['motor1.supply_voltage']:g} V supply ({config['motor1.output_voltage_ratio'] * 100:.0f} % "
            "usable) and "
            f"{peak:g} A; the gear loses {100 * (1 - config['gear.efficiency']):.0f} % of the torque it transmits while driving",
        )
    )
    return out


def fig7_summary(runs7: dict) -> str:
    """The text under Fig. 7b, c, from its runs."""
    parts = []
    for (m, q), r in sorted(runs7.items()):
        sel = r.t > 0.3
        err = float(np.max(np.abs(r["stiffness"][sel] / r["ref_stiffness"][sel] - 1)))
        zero = float(np.max(np.abs(r["stiffness_zero"][sel] / r["stiffness"][sel] - 1)))
        sdm = float(np.max(np.abs(r["sdm_stiffness"][sel] / r["stiffness"][sel] - 1)))
        parts.append(
            f"{100 * m:.0f} % at {q:g} rad: local stiffness within {100 * err:.2f} % of its reference; the zero-deflection "
            f"stiffness of the same roller differs by up to {100 * zero:.1f} %, the SDM (Eq. 9) by {100 * sdm:.1f} %"
        )
    return (
        "Stiffness control at the deflection (motor 2 targets the local stiffness d tau_s / dq at the measured deflection "
        "through the map's inverse in both arguments): the link is held against a rigid wall and the gear by Eq. 12, the "
        "stiffness modulated by 90 % and 70 % as one (1 - cos) cycle. " + "; ".join(parts) + ". A loop targeting the "
        "zero-deflection stiffness would miss the local stiffness by that difference, and one built on the small deflection "
        "model by the SDM's."
    )


def reproduce(
    out: str | os.PathLike,
    *,
    progress: bool = True,
    simulator: Simulator | None = None,
    sensitivity=SENSITIVITY_DAMPING,
    fmt: str = "png",
    dpi: float | None = None,
    runs_format: str = "csv",
) -> dict:
    """Run everything and write it into ``out``: the runs (``runs/*.csv.gz`` or, with
    ``runs_format="parquet"``, ``runs/*.parquet``, each with its ``.json``), Figs. 9-15 (``figN``),
    the mechanism figures (Figs. 5c, 7, 8), Fig. 7b, c as stiffness-control runs
    (``fig7bc_stiffness_modulation``), the motors' speed-torque lines (``motors_speed_torque``),
    the datasheet (:func:`vssea.datasheet.write`), the relative-damping sensitivity
    (``sensitivity_relative_damping.csv`` and its figure; ``sensitivity``: the values, Nm s/rad,
    ``()`` to skip) and the report as ``report.md`` and ``report.html`` (self-contained: contents,
    the run's date, vssea version, commit and run time, verdicts coloured, figures embedded and each
    linked to its file). Figures as ``fmt`` (``png``, ``svg`` or ``pdf``; a PDF is shown in the
    page by a PNG at the same ``dpi``). ``progress``: a bar that counts every run, saved run, figure
    and file written (one step each).

    Returns ``{"claims", "report", "html", "figures", "runs", "datasheet", "sensitivity"}``.
    """
    import datetime as _dt
    import time

    from . import datasheet as D
    from .figures import FIGURES, fig7_modulation, relative_damping_figure, save_figure, speed_torque, write_experiment_figures
    from .figures import fig11 as fig11_figure
    from .mechanics import Vsam
    from .plots import write_mechanics_figures
    from .results import DATA_FORMATS, Run

    if runs_format not in DATA_FORMATS:
        raise ValueError(f"runs_format = {runs_format!r}: expected one of {', '.join(DATA_FORMATS)}")
    if fmt not in ("png", "svg", "pdf"):
        raise ValueError(f"fmt = {fmt!r}: expected one of png, svg, pdf")
    started = time.monotonic()
    commit = _commit()  # at the start: the code that runs, not what the checkout holds when it ends
    out = os.fspath(out)
    os.makedirs(os.path.join(out, "runs"), exist_ok=True)
    sim = simulator or Simulator()
    cfg = sim.config
    previews: dict = {}
    n_runs = sum(len(e.panels()) for n, e in E.EXPERIMENTS.items() if n != "fig15") + len(side_specs(cfg))
    total = (
        2 * n_runs  # each run, then each saved
        + 3  # the mechanism figures
        + len(FIGURES)  # the experiment figures
        + 1  # the datasheet computed
        + 2  # its two figures (its data files with the first)
        + 1  # the motor spin-ups
        + 2  # ... saved
        + 1  # the speed-torque figure
        + 1  # Fig. 11 within reach
        + 1  # the Fig. 7b, c runs
        + 1  # ... their figure
        + 1  # ... saved
        + 1  # the claims evaluated
        + len(sensitivity)  # the sensitivity's values
        + (1 if len(sensitivity) else 0)  # its figure
        + 1  # the report written
    )
    step = _bar(total, progress)

    def save(r: Run, name: str) -> str:
        return r.save(os.path.join(out, "runs", name), compress=True, format=runs_format)[1]

    saved = []
    try:
        runs, side = run_all(sim, progress=lambda label: step(f"ran {label}"))
        for name, panels in runs.items():
            if name == "fig15":
                continue
            for r in panels.values():
                saved.append(save(r, r.label.replace("/", "_")))
                step(f"saved {r.label}")
        for key, r in side.items():
            saved.append(save(r, key))
            step(f"saved {key}")
        figure_step = lambda name: step(f"drew {name}")  # noqa: E731
        kw = {"fmt": fmt, "dpi": dpi, "previews": previews}
        mechanism = write_mechanics_figures(Vsam(cfg), out, sim.map, progress=figure_step, **kw)
        experiments = write_experiment_figures(runs, out, progress=figure_step, **kw)
        sheet = D.datasheet(cfg, simulator=sim, runs=runs)
        step("computed the datasheet")
        sheet_files = D.write(sheet, out, map=sim.map, progress=figure_step, **kw)
        spin = motor_spin_ups(sim)
        step("ran the motor spin-ups")
        curves = motor_curves(sim, runs, spin)
        for m, r in spin.items():
            saved.append(save(Run.from_sim(r, cfg, experiment=f"motor{m}_spin_up"), f"motor{m}_spin_up"))
            step(f"saved motor{m}_spin_up")
        motors_fig = save_figure(speed_torque(curves), os.path.join(out, "motors_speed_torque"), fmt, dpi, previews)
        figure_step("motors_speed_torque")
        reach = fig11_figure(
            {(m, v): side[f"fig11_{m}_{v}_reachable"] for m in ("soft", "stiff") for v in ("slow", "fast")},
            "Fig. 11 within motor 1's reach: the paper's trajectories at the amplitude / frequency its back-EMF allows",
        )
        reach_fig = save_figure(reach, os.path.join(out, "fig11_reachable"), fmt, dpi, previews)
        figure_step("fig11_reachable")
        runs7 = fig7_modulation_runs(sim)
        step("ran Fig. 7b, c")
        fig7_fig = save_figure(fig7_modulation(runs7), os.path.join(out, "fig7bc_stiffness_modulation"), fmt, dpi, previews)
        figure_step("fig7bc_stiffness_modulation")
        for (m, q), r in runs7.items():
            key = f"fig7_modulation_{round(100 * m)}_{q:g}"
            saved.append(save(Run.from_sim(r, cfg, experiment=key), key))
        step("saved the Fig. 7b, c runs")
        claims = evaluate_claims(runs, side, sheet=sheet) + motor_claims(curves, cfg)
        step("evaluated the claims")
        sens = relative_damping_sensitivity(cfg, sensitivity, progress=lambda label: step(f"sensitivity {label}"), map=sim.map)
        sens_fig = None
        if sens:
            _write_csv(os.path.join(out, "sensitivity_relative_damping.csv"), sens, _SENSITIVITY_UNITS)
            sens_fig = relative_damping_figure(
                sens, os.path.join(out, "sensitivity_relative_damping"), cfg["vsam.relative_damping"], fmt, dpi, previews
            )
            figure_step("sensitivity_relative_damping")
        held = sum(c.holds for c in claims)
        not_held = [c.id for c in claims if not c.holds]
        sheet_figs = [p for p in sheet_files if p.endswith("." + fmt)]
        tables = D.tables(sheet)
        feas = feasible_fig11(cfg)
        meta = {
            "generated": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "vssea version": __version__,
            "commit": commit,
            "run time": f"{time.monotonic() - started:.0f} s (every run, figure and file of this report)",
            "runs": f"{len(saved)} in `runs/` ({runs_format}, each with its JSON sidecar)",
            "figures": f"{fmt.upper()}"
            + (f" at {dpi or DEFAULT_DPI:g} dpi" if fmt == "png" else f", images inside at {dpi or DEFAULT_DPI:g} dpi"),
        }
        blocks = [
            ("h1", "vssea: reproduction of Sariyildiz et al., Section IV"),
            ("meta", meta),
            (
                "p",
                f"vssea {__version__}, the paper prototype configuration (`config show`), the paper's gains; every number "
                "below is computed from the runs in `runs/` (data file + JSON sidecar, `vssea.results.Run.load`) and the "
                "model. The datasheet's data files are `datasheet_*.csv` (units in the column names) and `datasheet.json`.",
            ),
            (
                "p",
                "The motors are electrical machines behind their drivers: motor 1 (EC 90 flat, 48 V supply) reaches "
                f"{feas['reach']:.2f} rad/s at the output before its back-EMF uses the driver's voltage, and the harmonic "
                f"drive loses {100 * (1 - cfg['gear.efficiency']):.0f} % of the torque it transmits while driving. Where a "
                "paper trajectory is beyond that reach, the claim is judged where motor 1 can follow (1 Hz with "
                f"K = {feas['fast_amplitude']:g} rad; 2 pi at {feas['slow_frequency']:g} Hz) and the paper's case is shown "
                "beside it.",
            ),
            (
                "p",
                f"**{held} of {len(claims)} claims hold in the model.**"
                + (f" Those that do not ({', '.join(not_held)}) are explained in the note column." if not_held else ""),
            ),
            ("h2", "Claims"),
            ("table", _claims_table(claims)),
            ("h2", "Datasheet (Grioli et al. 2015) and the paper's Table I row"),
            *[("table", t) for t in tables],
            *[("figure", p, _caption(p)) for p in sheet_figs],
            ("h2", "The motors: speed-torque lines"),
            ("figure", motors_fig, _caption(motors_fig)),
        ]
        if sens:
            blocks += _sensitivity_blocks(sens, cfg["vsam.relative_damping"], sens_fig)
        blocks += [("h2", "Figures: the mechanism (Section III)")]
        blocks += [("figure", p, _caption(p)) for p in mechanism]
        blocks += [("figure", fig7_fig, _caption(fig7_fig)), ("p", fig7_summary(runs7))]
        blocks += [("h2", "Figures: the experiments (Section IV)")]
        blocks += [("figure", p, _caption(p)) for p in experiments]
        blocks += [("figure", reach_fig, _caption(reach_fig))]
        report = os.path.join(out, "report.md")
        with open(report, "w") as f:
            f.write(_md(blocks))
        page = os.path.join(out, "report.html")
        with open(page, "w") as f:
            f.write(_html(blocks, "vssea: reproduction of Sariyildiz et al.", previews))
        step("wrote the report")
    finally:
        step.close()
    figures = mechanism + [fig7_fig, motors_fig] + experiments + [reach_fig] + sheet_figs + ([sens_fig] if sens_fig else [])
    return {
        "claims": claims,
        "report": report,
        "html": page,
        "figures": figures,
        "runs": saved,
        "datasheet": sheet_files,
        "sensitivity": sens,
    }


class _Steps:
    """The progress of :func:`reproduce`: one step per run, saved run, figure and file, the last
    finished step's name beside the bar (tqdm on stderr; silent without tqdm or when disabled)."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.done, self._bar = total, 0, None
        if enabled:
            try:
                from tqdm import tqdm
            except ImportError:
                tqdm = None
            if tqdm is not None:
                self._bar = tqdm(total=total, desc="vssea reproduce", unit="step")

    def __call__(self, label: str) -> None:
        self.done += 1
        if self._bar is not None:
            self._bar.set_postfix_str(label, refresh=False)
            self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _bar(total: int, enabled: bool) -> _Steps:
    return _Steps(total, enabled)
