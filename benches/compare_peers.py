"""vssea's simulator against what a user would pick instead, in one process.

The scenario (``benches/peers/model.py``): Eq. 13's link-position PID at 1 kHz with the paper's gains
(Kp 5000, Kd 95, Ki 35, output-referred), RK4 at 0.1 ms, 10 s, soft (21 Nm/rad) and stiff
(985 Nm/rad), a 0.25 rad ``1 - cos`` move and a 2 Nm load step. Peers, each with vssea's sensors and
PID re-implemented in Python (``peers.model.Controller``) and the same options:

- ``numpy_rk4``: Eq. 1 on numpy arrays with a hand-written RK4 (10 steps of 0.1 ms per tick);
- ``solve_ivp``: scipy's RK45 (rtol 1e-10, atol 1e-12) from each control tick to the next;
- ``mujoco_rk4``: MuJoCo, RK4 at 0.1 ms, gear hinge with armature, link as a child hinge whose joint
  stiffness is the (linear) spring, link damping through a tendon;
- ``mujoco_callback``: the same with vssea's map spring (the large deflection model) and motor 2
  holding the rollers, the spring added by ``mujoco.set_mjcb_passive`` from TorqueMap lookups,
  against vssea with its map spring.

First every peer's trajectory is checked against vssea's (max |difference| of the gear and link
angles over the run, printed). Then interleaved rounds time every case once per round; the
ratios are per-round (peer time / vssea time on the same spring), medians over the rounds.
Then the PID update alone (simple-pid against vssea), checked for the same output first, and the
elastica against scipy (``bench_mechanics.bench_elastica``).

Run: ``python benches/compare_peers.py [--rounds 3] [--duration 10]``
(``pip install ".[bench]"``: scipy, mujoco, simple-pid).
"""

from __future__ import annotations

import argparse
import pathlib
import platform
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from peers import model, plain  # noqa: E402

import vssea  # noqa: E402

try:
    from peers import mujoco_peer
except ImportError:  # pragma: no cover - mujoco is a bench extra
    mujoco_peer = None


def initial(r: vssea.SimResult, p: model.Params) -> list[float]:
    return [r["q_g"][0] * p.n, r["w_g"][0] * p.n, r["q_l"][0], r["w_l"][0], r["q_m2"][0], r["w_m2"][0]]


def cases(cfg, k: float, duration: float) -> dict:
    """``name -> (spring family, run())``; each ``run()`` returns ``(ticks, 3)`` angles."""
    p = model.Params.of(cfg)
    sim = vssea.Simulator(cfg)
    tmap = sim.map  # built here, outside the timings
    ref_lin = model.run_vssea(cfg, k, duration, False, sim)
    ref_map = model.run_vssea(cfg, k, duration, True, sim)
    for r in (ref_lin, ref_map):
        assert not r.faults, r.faults  # no stop, no saturation, no map excursion: the comparison is exact
        assert np.max(np.abs(r["tau_m"])) < cfg["gear.ratio"] * cfg["motor1.torque_constant"] * cfg["motor1.current_peak"]
    y_lin, y_map = initial(ref_lin, p), initial(ref_map, p)
    ticks = ref_lin.ticks
    lin = plain.linear_spring(k)
    out = {
        "vssea_linear": ("linear", lambda: model.trajectory(model.run_vssea(cfg, k, duration, False, sim))),
        "numpy_rk4": ("linear", lambda: plain.run_rk4(p, model.Controller(cfg, k, False), lin, y_lin, ticks)),
        "float_rk4": ("linear", lambda: plain.run_rk4_floats(p, model.Controller(cfg, k, False), lin, y_lin, ticks)),
        "solve_ivp": ("linear", lambda: plain.run_solve_ivp(p, model.Controller(cfg, k, False), lin, y_lin, ticks)),
        "vssea_map": ("map", lambda: model.trajectory(model.run_vssea(cfg, k, duration, True, sim))),
    }
    if mujoco_peer is not None:
        out["mujoco_rk4"] = ("linear", lambda: mujoco_peer.run(p, model.Controller(cfg, k, False), y_lin, ticks, k=k))
        out["mujoco_callback"] = (
            "map",
            lambda: mujoco_peer.run(p, model.Controller(cfg, k, True), y_map, ticks, torque_map=tmap),
        )
    return out, {"linear": model.trajectory(ref_lin), "map": model.trajectory(ref_map)}


def timed(f):
    t = time.perf_counter()
    y = f()
    return time.perf_counter() - t, y


def compare(duration: float, rounds: int) -> dict:
    cfg = model.config()
    res = {}
    for label, k in (("soft", model.SOFT), ("stiff", model.STIFF)):
        cs, refs = cases(cfg, k, duration)
        # Agreement first (this run also warms every case up).
        diffs = {}
        for name, (family, f) in cs.items():
            y = f()
            diffs[name] = model.max_diff(refs[family], y)
            diffs[name + "_q_m2"] = float(np.max(np.abs(refs[family][:, 2] - y[:, 2])))
        rows = []
        for _ in range(rounds):
            rows.append({name: timed(f)[0] for name, (_, f) in cs.items()})
        med = {name: statistics.median(r[name] for r in rows) for name in cs}
        base = {"linear": "vssea_linear", "map": "vssea_map"}
        ratio = {name: statistics.median(r[name] / r[base[fam]] for r in rows) for name, (fam, _) in cs.items()}
        res[label] = {"k": k, "max_diff_rad": diffs, "median_s": med, "ratio_vs_vssea": ratio}
    return res


def profile_parts(duration: float) -> dict:
    """Where a peer's time goes: the Python controller alone, MuJoCo's plant alone, one numpy rhs."""
    cfg = model.config()
    p = model.Params.of(cfg)
    ticks = int(round(duration / model.DT))
    ctl = model.Controller(cfg, model.STIFF, False)
    t_ctl, _ = timed(lambda: [ctl.step(i, 0.1 * i, 1e-3 * i, 0.0) for i in range(ticks)])
    out = {"python_controller_s": t_ctl}
    rhs = plain.make_rhs(p, plain.linear_spring(model.STIFF))
    y = np.zeros(6)
    n = 20000
    t_rhs, _ = timed(lambda: [rhs(y, 0.1, 0.0, 0.0) for _ in range(n)])
    out["numpy_rhs_call_us"] = 1e6 * t_rhs / n
    out["numpy_rk4_rhs_share_s"] = t_rhs / n * 4 * model.SUBSTEPS * ticks
    if mujoco_peer is not None:
        import mujoco

        m = mujoco.MjModel.from_xml_string(mujoco_peer.model_xml(p, model.STIFF, False))
        d = mujoco.MjData(m)
        d.ctrl[0] = 0.1
        t_mj, _ = timed(lambda: [mujoco.mj_step(m, d, model.SUBSTEPS) for _ in range(ticks)])
        out["mujoco_plant_only_s"] = t_mj
        d = mujoco.MjData(m)
        t_mj1, _ = timed(lambda: mujoco.mj_step(m, d, model.SUBSTEPS * ticks))
        out["mujoco_plant_one_call_s"] = t_mj1
    return out


def bench_pid(rounds: int, duration: float) -> dict:
    """The PID update alone, called from Python one update at a time as a user scripting a loop
    would: ``vssea.Pid.update`` (the core's PID through PyO3) against simple-pid's ``__call__``.
    Both are first checked to give the same output as the PID inside vssea's loop on vssea's own
    recorded measurements, in the configuration both can express (derivative on the measurement,
    raw backward difference: ``velocity_cutoff = inf``). The whole closed-loop tick (PID, sensors,
    10 RK4 substeps, recording) is reported beside them."""
    from simple_pid import PID

    cfg = model.config()
    sim = vssea.Simulator(cfg)
    kw = model.vssea_kwargs(cfg, model.STIFF, duration, False)
    kw.update(derivative="on_measurement", sensors={"velocity_cutoff": float("inf")})
    r = sim.run(**kw)
    lim = cfg["gear.ratio"] * cfg["motor1.torque_constant"] * cfg["motor1.current_peak"]
    kp, ki, kd = model.GAINS
    meas, ref = r["meas_q_l"].tolist(), r["ref"].tolist()

    def run_simple_pid():
        pid = PID(kp, ki, kd, setpoint=0.0, sample_time=None, output_limits=(-lim, lim))
        out = []
        for y, s in zip(meas, ref, strict=True):
            pid.setpoint = s
            out.append(pid(y, dt=model.DT))
        return out

    rates = r["est_w_l"].tolist()

    def run_vssea_pid():
        pid = vssea.Pid(kp, ki, kd, output_limit=lim, integral_limit=lim, derivative="on_measurement")
        dt = model.DT
        return [pid.update(s, y, v, dt) for y, s, v in zip(meas, ref, rates, strict=True)]

    got = np.array(run_simple_pid())
    diff = float(np.max(np.abs(got - r["tau_m"])))
    got_v = np.array(run_vssea_pid())
    diff_v = float(np.max(np.abs(got_v - r["tau_m"])))
    kw_loop = model.vssea_kwargs(cfg, model.STIFF, duration, False)
    rows = []
    for _ in range(rounds):
        t_sp, _ = timed(run_simple_pid)
        t_vp, _ = timed(run_vssea_pid)
        t_vs, _ = timed(lambda: sim.run(**kw_loop))
        rows.append((t_sp / r.ticks, t_vp / r.ticks, t_vs / r.ticks))
    return {
        "max_diff_tau_m_Nm": diff,
        "max_diff_vssea_pid_Nm": diff_v,
        "max_tau_m_Nm": float(np.max(np.abs(r["tau_m"]))),
        "simple_pid_update_us": 1e6 * statistics.median(a for a, _, _ in rows),
        "vssea_pid_update_us": 1e6 * statistics.median(b for _, b, _ in rows),
        "vssea_closed_loop_tick_us": 1e6 * statistics.median(c for _, _, c in rows),
        "ratio": statistics.median(a / b for a, b, _ in rows),
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--no-elastica", action="store_true")
    a = ap.parse_args(argv)
    print(
        f"machine: {platform.machine()} {platform.processor() or ''} {platform.python_implementation()} "
        f"{platform.python_version()}, numpy {np.__version__}",
        flush=True,
    )
    res = {
        "peers": compare(a.duration, a.rounds),
        "parts": profile_parts(a.duration),
        "pid": bench_pid(max(a.rounds, 5), a.duration),
    }
    if not a.no_elastica:
        import bench_mechanics

        res["elastica"] = bench_mechanics.bench_elastica()
    print(f"\n{a.duration:g} s simulated, {a.rounds} interleaved rounds (median; ratio = peer / vssea, per round)\n")
    print("| mode | peer | spring | median time | ratio vs vssea | max traj. diff (rad) |")
    print("|---|---|---|---|---|---|")
    for label, r in res["peers"].items():
        for name, t in r["median_s"].items():
            fam = "map (LDM)" if name.endswith(("map", "callback")) else "linear"
            ratio, diff = r["ratio_vs_vssea"][name], r["max_diff_rad"][name]
            print(f"| {label} | {name} | {fam} | {t * 1e3:.1f} ms | {ratio:.0f}x | {diff:.1e} |")
    pid = res["pid"]
    print(
        f"\nPID update from Python: simple-pid {pid['simple_pid_update_us']:.2f} us vs vssea.Pid "
        f"{pid['vssea_pid_update_us']:.2f} us per update: {pid['ratio']:.1f}x (whole vssea closed-loop tick: "
        f"{pid['vssea_closed_loop_tick_us']:.2f} us); same output as vssea's loop to "
        f"{pid['max_diff_tau_m_Nm']:.1e} (simple-pid) / {pid['max_diff_vssea_pid_Nm']:.1e} (vssea.Pid) Nm "
        f"of {pid['max_tau_m_Nm']:.1f} Nm"
    )
    print("\nwhere peer time goes:", {k: round(v, 4) for k, v in res["parts"].items()})
    if "elastica" in res:
        e = res["elastica"]
        print(
            f"elastica: roller_contact {e['roller_contact_ratio_batched']:.0f}x (batched) / "
            f"{e['roller_contact_ratio_scalar']:.0f}x (scalar calls) faster than scipy, error "
            f"{e['roller_contact_max_err_vssea']:.0e} vs {e['roller_contact_max_err_scipy']:.0e}; tip_load "
            f"{e['tip_load_ratio_batched']:.0f}x, error {e['tip_load_max_err_vssea']:.0e} vs {e['tip_load_max_err_scipy']:.0e}"
        )
    return res


if __name__ == "__main__":
    main()
