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
from ._tables import Table
from .simulation import SOFT, STIFF, Simulator

__all__ = ["Claim", "evaluate_claims", "relative_damping_sensitivity", "reproduce", "run_all", "side_runs"]

#: Extra runs the claims need: key -> (experiment, mode, variant, overrides).
SIDE_RUNS = {
    "fig10_soft_load0": ("fig10", "soft", None, {"load": 0.0, "duration": 6.0}),
    "fig10_soft_load0.5": ("fig10", "soft", None, {"load": 0.5, "duration": 6.0}),
    "fig10_soft_load2": ("fig10", "soft", None, {"load": 2.0, "duration": 6.0}),
    "fig10_soft_load5": ("fig10", "soft", None, {"load": 5.0, "duration": 6.0}),
    "fig11_stiff_fast_K0.5": ("fig11", "stiff", "fast", {"amplitude": 0.5}),
    "fig11_soft_fast_K0.5": ("fig11", "soft", "fast", {"amplitude": 0.5}),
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
    side = {}
    for key, (name, mode, variant, over) in SIDE_RUNS.items():
        side[key] = E.run(name, mode, variant, simulator=sim, **over)
        if progress:
            progress(key)
    return runs, side


def side_runs(simulator: Simulator | None = None) -> dict:
    sim = simulator or Simulator()
    return {k: E.run(n, m, v, simulator=sim, **o) for k, (n, m, v, o) in SIDE_RUNS.items()}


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


def evaluate_claims(runs, side, vsam=None) -> list[Claim]:
    """The claims table from :func:`run_all`'s runs (``vsam``: a :class:`~vssea.Vsam` for the ranges)."""
    from .mechanics import Vsam

    out: list[Claim] = []
    r9s, r9k = runs["fig9"][("soft", None)], runs["fig9"][("stiff", None)]
    for r, mode, load, k in ((r9s, "soft", 5.0, 21.0), (r9k, "stiff", 15.0, 985.0)):
        gear_err = abs(float(r.window("q_g", r.t[-1] - 0.5).mean()) - math.pi / 2)
        dq = -float(r.window("deflection", r.t[-1] - 0.5).mean())
        out.append(
            Claim(
                f"fig9-{mode}",
                "Fig. 9",
                f"gear PID holds q_g at pi/2; a {load:g} Nm load deflects the {mode} link ({k:g} Nm/rad)",
                f"gear error {gear_err * 1e3:.2f} mrad; link deflection {dq:.4f} rad vs load/k = {load / k:.4f}",
                gear_err < 2e-3 and abs(dq / (load / k) - 1) < 0.1,
                "the soft spring softens with deflection (map), so slightly more than load/k",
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
        )
    )
    osc_s, osc_k = f10["soft_oscillation"], f10["stiff_oscillation"]
    out.append(
        Claim(
            "fig10-soft-vibrates",
            "Fig. 10b",
            "link PID, soft mode: transient degraded by large vibrations",
            f"link oscillation 1.5 s to the load: soft {osc_s:.3f} rad p-p, stiff {osc_k:.3f} rad p-p",
            f10["soft_vibrates"],
            "a limit cycle of the soft spring mode (negative damping of Eq. 13's Kd across the spring)",
        )
    )
    loads = {k: side[k] for k in side if k.startswith("fig10_soft_load")}
    amps = {float(k.split("load")[1]): A.oscillation(r.t, r["q_l"], start=4.0, end=6.0) for k, r in loads.items()}
    out.append(
        Claim(
            "fig10-soft-threshold",
            "Fig. 10b",
            "soft mode tolerates only loads < 1 Nm (robust stability)",
            "oscillation 4-6 s (rad p-p) at loads " + ", ".join(f"{k:g} Nm: {v:.3f}" for k, v in sorted(amps.items())),
            bool(amps[min(amps)] < 0.01 and amps[max(amps)] > 0.05),
            "does not reproduce as a load threshold: in the model the soft loop's stability does not depend on the load "
            "(it oscillates at every load with b_rel = 1.5 Nm s/rad, settles at every load with b_rel >= 2.5); "
            "see docs/dynamics.md section 6",
        )
    )
    f11 = runs["fig11"]
    te = {key: A.tracking_error(r.t, r["q_l"], r["ref"], start=r.params["start"]) for key, r in f11.items()}
    out.append(
        Claim(
            "fig11-soft-fast",
            "Fig. 11b",
            "soft mode cannot follow the 1 Hz trajectory",
            f"K = pi/2, 1 Hz: RMS error {100 * te[('soft', 'fast')].relative_rms:.0f} % of the range",
            te[("soft", "fast")].relative_rms > 0.2,
        )
    )
    sat = "control_saturated" in f11[("stiff", "fast")].faults
    out.append(
        Claim(
            "fig11-stiff-fast",
            "Fig. 11d",
            "stiff mode follows the 1 Hz trajectory (K = pi/2)",
            f"K = pi/2, 1 Hz: RMS error {100 * te[('stiff', 'fast')].relative_rms:.0f} % of the range"
            + (", motor-1 driver saturated" if sat else ""),
            te[("stiff", "fast")].relative_rms < 0.05,
            "infeasible for the prototype's motor 1: it needs ~270 Nm peak, the drivers give 143 Nm (docs/dynamics.md)",
        )
    )
    k05s = A.tracking_error(
        side["fig11_stiff_fast_K0.5"].t, side["fig11_stiff_fast_K0.5"]["q_l"], side["fig11_stiff_fast_K0.5"]["ref"], start=1.0
    )
    k05f = A.tracking_error(
        side["fig11_soft_fast_K0.5"].t, side["fig11_soft_fast_K0.5"]["q_l"], side["fig11_soft_fast_K0.5"]["ref"], start=1.0
    )
    out.append(
        Claim(
            "fig11-bandwidth",
            "Fig. 11",
            "increasing the stiffness improves 1 Hz tracking (bandwidth)",
            f"K = 0.5 rad, 1 Hz (within the drivers): RMS error stiff {100 * k05s.relative_rms:.1f} %, "
            f"soft {100 * k05f.relative_rms:.0f} % of the range",
            k05s.relative_rms < 0.05 and k05f.relative_rms > 3 * k05s.relative_rms,
            "shown at an amplitude the prototype's drivers can deliver",
        )
    )
    rs = f11[("stiff", "slow")]
    out.append(
        Claim(
            "fig11-range",
            "Fig. 11c",
            "no limitation in motion range (2 pi (1 - cos) trajectories)",
            f"stiff, 0.1 Hz: link reaches {rs['q_l'].max() / math.pi:.2f} pi rad, "
            f"RMS error {te[('stiff', 'slow')].rms * 1e3:.2f} mrad",
            rs["q_l"].max() > 3.9 * math.pi and te[("stiff", "slow")].rms < 5e-3,
        )
    )
    out.append(
        Claim(
            "fig11-slow",
            "Fig. 11a, c",
            "at 0.1 Hz both modes follow; stiff better",
            f"RMS error soft {100 * te[('soft', 'slow')].relative_rms:.2f} %, "
            f"stiff {100 * te[('stiff', 'slow')].relative_rms:.3f} % of the range",
            te[("soft", "slow")].relative_rms < 0.05 and te[("stiff", "slow")].rms < te[("soft", "slow")].rms,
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
        )
    )
    errs = {key: A.tracking_error(r.t, r["deflection"], r["ref"], start=1.5) for key, r in f12.items()}
    worst = max(e.rms / abs(f12[key].params["deflection"]) for key, e in errs.items())
    out.append(
        Claim(
            "fig12-pid",
            "Fig. 12",
            "high-performance force control (regulation and tracking) with a conventional PID",
            "deflection RMS error over |reference|: "
            + ", ".join(f"{m} {v}: {100 * e.rms / abs(f12[(m, v)].params['deflection']):.0f} %" for (m, v), e in errs.items()),
            worst < 0.1,
            "stable and well damped in both modes, but the stiff loop keeps a P offset (it reaches Kp/(Kp+k) = 72 % of the "
            "reference; Ki = 15 removes it over ~170 s)",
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
            "the residual is the roller loop hunting one encoder count",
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
        )
    )
    k = fast["stiffness_zero"]
    t_change = float(fast.t[int(np.argmax(k))] - fast.params["start"])
    rate = np.abs(np.gradient(k, fast.t))
    out.append(
        Claim(
            "softest-to-stiffest",
            "Fig. 13, Sec. V",
            "softest -> stiffest within 1 s",
            f"{k.min():.1f} -> {k.max():.1f} Nm/rad in {t_change:.2f} s (1 Hz cycle)",
            t_change <= 1.0 and k.max() / k.min() > 40,
        )
    )
    avg = (k.max() - k.min()) / t_change
    out.append(
        Claim(
            "modulation-speed",
            "Table I",
            "stiffness modulation speed ~3000 Nm/rad/s",
            f"average {avg:.0f}, peak {rate.max():.0f} Nm/rad/s (1 Hz cycle)",
            rate.max() >= 3000,
            "the paper does not say how it measures speed; our average over the half cycle is lower, the peak higher",
        )
    )
    f14 = runs["fig14"]
    en = {m: A.modulation_energy(f14[(m, None)]) for m in ("soft", "stiff")}
    peak = f14[("soft", None)].config["motor2.current_peak"]
    out.append(
        Claim(
            "fig14-bounded",
            "Fig. 14",
            "10 % stiffness modulation off equilibrium with bounded motor-2 current, larger in soft mode",
            f"max |i_m2| soft {en['soft'].max_current:.2f} A, stiff {en['stiff'].max_current:.2f} A (limit {peak:g} A); "
            f"rms soft {en['soft'].rms_current:.2f} A, stiff {en['stiff'].rms_current:.2f} A",
            en["soft"].max_current < peak and en["stiff"].max_current < peak and en["soft"].rms_current > en["stiff"].rms_current,
            "at equal output torque (5 Nm), as in the paper; the soft mode deflects more",
        )
    )
    out.append(
        Claim(
            "fig15-energy",
            "Fig. 15",
            "energy cost of stiffness modulation is low and higher in soft mode (larger deflection)",
            f"motor-2 electrical energy over 2 s: soft {en['soft'].electrical:.3f} J vs {en['soft'].stored_mean:.3f} J stored; "
            f"stiff {en['stiff'].electrical:.4f} J vs {en['stiff'].stored_mean:.4f} J stored",
            en["soft"].electrical > en["stiff"].electrical and en["soft"].electrical < en["soft"].stored_mean,
            "stiff mode spends ~0.6x its (tiny) stored energy; in absolute terms it is 20x less than soft",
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
        )
    )
    lim = math.degrees(slow.config["vsam.deflection_limit"])
    x_stiff = slow.config["rollers.min"]
    safe = math.degrees(float(vs.safe_deflection(x_stiff)))
    out.append(
        Claim(
            "deflection-range",
            "Table I",
            "deflection range +-25 deg",
            f"hard stop at +-{lim:.1f} deg; safe deflection at the stiffest setting +-{safe:.1f} deg",
            abs(lim - 25) < 0.5,
            f"the full range is safe only in soft settings; at the stiffest the leaf stress reaches yield at {safe:.1f} deg "
            f"({vs.safe_deflection_reason(x_stiff)})",
        )
    )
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
    text = (
        "Eq. 13 feeds back the link, on the far side of the spring: its derivative term gives the spring mode a negative "
        "damping of about Kd J_l / J_g (95 x 0.03 / 3.25 = 0.88 Nm s/rad), whatever the stiffness. Only the relative "
        "damping between gear and link (`vsam.relative_damping`: roller and leaf friction, the harmonic drive; the "
        "paper gives no value) counters it, so this one number decides Fig. 10. The paper shows a stable stiff loop "
        "that rejects 10 Nm (Fig. 10a) and a soft loop whose transient is 'degraded by large vibrations' and which has "
        "'robust stability problems' (Fig. 10b, Sec. IV-A). The transient vibrates at every value of the sweep (the "
        "soft loop saturates motor 1 on the pi/2 step); what b_rel decides is whether the loops settle. In the model "
        f"the stiff loop is stable and the soft one does not settle for b_rel from {window}: below, the stiff loop is "
        "unstable too; above, the soft loop settles and would reject loads, unlike the paper's. The configured "
        f"{chosen:g} Nm s/rad lies {'inside' if chosen in ok else 'outside'} that window (MODEL_NOTES' estimate: 1-2 "
        "Nm s/rad). No value gives the paper's load threshold ('less than 1 Nm'): the soft loop's stability does not "
        "depend on the load in the model (claim fig10-soft-threshold)."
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
    return Table("Claims of Section IV", ["claim", "figure", "paper", "ours", "holds", "note"], rows, emphasis=bold)


def _table(claims: list[Claim]) -> str:
    return _claims_table(claims).markdown()


_FIGURE_CAPTIONS = {
    "fig5c_torque_components.png": "Fig. 5c: output torque and the part carried by the lateral force (model).",
    "fig7_torque_stiffness.png": "Fig. 7: torque and stiffness over deflection, LDM (solid) against the paper's SDM (dashed).",
    "fig8_motor2_load.png": "Fig. 8: disturbance torque on motor 2 and the static output torque.",
    "fig9.png": "Fig. 9: gear-position PID (Eq. 12) under load, a) stiff, b) soft.",
    "fig10.png": "Fig. 10: link-position PID (Eq. 13) under load, a) stiff, b) soft.",
    "fig11.png": "Fig. 11: (1 - cos) trajectory tracking, soft / stiff at 0.1 / 1 Hz.",
    "fig12.png": "Fig. 12: force control by the deflection PID (Eq. 14), regulation / tracking, soft / stiff.",
    "fig13.png": "Fig. 13: stiffness modulation at equilibrium, 0.1 / 1 Hz.",
    "fig14.png": "Fig. 14: 10 % stiffness modulation at a non-equilibrium position, stiff / soft.",
    "fig15.png": "Fig. 15: energy of the stiffness modulation against the energy stored in the springs.",
    "datasheet_families.png": "Datasheet: torque-deflection and stiffness-deflection families.",
    "datasheet_energy.png": "Datasheet: energy to change stiffness per step, and power to hold it over deflection.",
}


def _md(blocks) -> str:
    out = []
    for b in blocks:
        kind = b[0]
        if kind in ("h1", "h2", "h3"):
            out.append("#" * int(kind[1]) + " " + b[1])
        elif kind == "p":
            out.append(b[1])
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
figure{margin:1em 0 2em}figure img{max-width:100%;border:1px solid #ddd}figcaption{font-size:0.9em;color:#444}
.caption{font-size:0.85em;color:#444;margin-top:-1em}code{background:#f3f3f3;padding:0 3px}"""


def _html(blocks, title: str) -> str:
    import base64
    import html

    out = [
        "<!DOCTYPE html>",
        "<html lang='en'><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
    ]
    for b in blocks:
        kind = b[0]
        if kind in ("h1", "h2", "h3"):
            out.append(f"<{kind}>{_inline_html(b[1])}</{kind}>")
        elif kind == "p":
            out.append(f"<p>{_inline_html(b[1])}</p>")
        elif kind == "table":
            out.append(f"<h4>{html.escape(b[1].title)}</h4>\n{b[1].html()}")
        elif kind == "figure":
            name = os.path.basename(b[1])
            with open(b[1], "rb") as f:
                data = base64.b64encode(f.read()).decode("ascii")
            out.append(
                f"<figure><img src='data:image/png;base64,{data}' alt='{html.escape(name)}'>"
                f"<figcaption>{_inline_html(b[2])} (<a href='{html.escape(name)}'>{html.escape(name)}</a>)</figcaption></figure>"
            )
    out.append("</body></html>")
    return "\n".join(out) + "\n"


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


def reproduce(
    out: str | os.PathLike,
    *,
    progress: bool = True,
    simulator: Simulator | None = None,
    sensitivity=SENSITIVITY_DAMPING,
) -> dict:
    """Run everything and write it into ``out``: the runs (``runs/*.csv.gz`` + ``.json``), Figs. 9-15
    (``figN.png``), the mechanism figures (Figs. 5c, 7, 8), the datasheet (:func:`vssea.datasheet.write`),
    the relative-damping sensitivity (``sensitivity_relative_damping.csv`` / ``.png``; ``sensitivity``:
    the values, Nm s/rad, ``()`` to skip) and the report as ``report.md`` and ``report.html``
    (self-contained: figures embedded as PNG, each linked to its file).

    Returns ``{"claims", "report", "html", "figures", "runs", "datasheet", "sensitivity"}``.
    """
    from . import datasheet as D
    from .figures import relative_damping_figure, write_experiment_figures
    from .mechanics import Vsam
    from .plots import write_mechanics_figures

    out = os.fspath(out)
    os.makedirs(os.path.join(out, "runs"), exist_ok=True)
    sim = simulator or Simulator()
    cfg = sim.config
    total = sum(len(e.panels()) for n, e in E.EXPERIMENTS.items() if n != "fig15") + len(SIDE_RUNS) + len(sensitivity) + 1
    bar = _bar(total, progress)
    runs, side = run_all(sim, progress=lambda label: bar.update(1))
    saved = []
    for name, panels in runs.items():
        if name == "fig15":
            continue
        for r in panels.values():
            saved.append(r.save(os.path.join(out, "runs", r.label.replace("/", "_")), compress=True)[1])
    for key, r in side.items():
        saved.append(r.save(os.path.join(out, "runs", key), compress=True)[1])
    mechanism = write_mechanics_figures(Vsam(cfg), out, sim.map)
    experiments = write_experiment_figures(runs, out)
    claims = evaluate_claims(runs, side)
    sheet = D.datasheet(cfg, simulator=sim, runs=runs)
    sheet_files = D.write(sheet, out, map=sim.map)
    bar.update(1)
    sens = relative_damping_sensitivity(cfg, sensitivity, progress=lambda label: bar.update(1), map=sim.map)
    bar.close()
    sens_fig = None
    if sens:
        _write_csv(os.path.join(out, "sensitivity_relative_damping.csv"), sens, _SENSITIVITY_UNITS)
        sens_fig = relative_damping_figure(
            sens, os.path.join(out, "sensitivity_relative_damping.png"), cfg["vsam.relative_damping"]
        )
    held = sum(c.holds for c in claims)
    sheet_figs = [p for p in sheet_files if p.endswith(".png")]
    tables = D.tables(sheet)
    blocks = [
        ("h1", "vssea: reproduction of Sariyildiz et al., Section IV"),
        (
            "p",
            f"vssea {__version__}, the paper prototype configuration (`config show`), the paper's gains; every number below "
            "is computed from the runs in `runs/` (CSV + JSON sidecar, `vssea.results.Run.load`) and the model. "
            "The datasheet's data files are `datasheet_*.csv` (units in the column names) and `datasheet.json`.",
        ),
        (
            "p",
            f"**{held} of {len(claims)} claims hold in the model.** Those that do not are explained in the note column and in "
            "`docs/dynamics.md` section 6.",
        ),
        ("h2", "Claims"),
        ("table", _claims_table(claims)),
        ("h2", "Datasheet (Grioli et al. 2015) and the paper's Table I row"),
        *[("table", t) for t in tables],
        *[("figure", p, _FIGURE_CAPTIONS[os.path.basename(p)]) for p in sheet_figs],
    ]
    if sens:
        blocks += _sensitivity_blocks(sens, cfg["vsam.relative_damping"], sens_fig)
    blocks += [("h2", "Figures: the mechanism (Section III)")]
    blocks += [("figure", p, _FIGURE_CAPTIONS[os.path.basename(p)]) for p in mechanism]
    blocks += [("h2", "Figures: the experiments (Section IV)")]
    blocks += [("figure", p, _FIGURE_CAPTIONS[os.path.basename(p)]) for p in experiments]
    report = os.path.join(out, "report.md")
    with open(report, "w") as f:
        f.write(_md(blocks))
    page = os.path.join(out, "report.html")
    with open(page, "w") as f:
        f.write(_html(blocks, "vssea: reproduction of Sariyildiz et al."))
    figures = mechanism + experiments + sheet_figs + ([sens_fig] if sens_fig else [])
    return {
        "claims": claims,
        "report": report,
        "html": page,
        "figures": figures,
        "runs": saved,
        "datasheet": sheet_files,
        "sensitivity": sens,
    }


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def _bar(total: int, enabled: bool):
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoBar()
    return tqdm(total=total, desc="vssea reproduce", unit="run")
