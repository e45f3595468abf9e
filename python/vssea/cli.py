"""The ``vssea`` command line. Every command has ``--help``; a bad argument or configuration
gives a one-line reason on stderr and exit code 2, never a traceback."""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

from . import __version__
from ._core import ActuatorConfig, VsseaError

__all__ = ["main"]


def _config(path: str | None) -> ActuatorConfig:
    if not path:
        return ActuatorConfig.paper_prototype()
    try:
        return ActuatorConfig.from_toml(path)
    except OSError as e:  # the core's message does not name the file
        raise OSError(f"{path}: {e.strerror or e}") from None


class _Parser(argparse.ArgumentParser):
    """Argument errors in one line (with where to look), not a usage block."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _write_map(
    cfg: ActuatorConfig, out: str, nx: int = 256, nq: int = 256, plots: bool = True, fmt: str = "png", dpi=None
) -> str:
    """Build and save the torque map of ``cfg`` into ``out`` with a summary (and Figs. 5c, 7, 8)."""
    from .mechanics import TorqueMap, Vsam

    os.makedirs(out, exist_ok=True)
    t0 = time.perf_counter()
    m = TorqueMap.build(cfg, nx=nx, nq=nq)
    dt = time.perf_counter() - t0
    path = os.path.join(out, "torque_map.vsmap")
    m.save(path)
    vsam = Vsam(cfg)
    soft, stiff = vsam.stiffness_range()
    lo, hi = vsam.roller_limits
    lines = [
        "# vssea torque map",
        "",
        f"- map: `{path}` ({nx} x {nq} nodes, built in {dt:.3f} s)",
        f"- stiffness at zero deflection: {soft:.2f} Nm/rad (softest, x_r = {1e3 * hi:.2f} mm) to "
        f"{stiff:.1f} Nm/rad (stiffest, x_r = {1e3 * lo:.2f} mm); paper: 21 / 985 Nm/rad",
        f"- safe deflection: {float(vsam.safe_deflection(hi)):.4f} rad at the softest setting "
        f"({vsam.safe_deflection_reason(hi)}), {float(vsam.safe_deflection(lo)):.4f} rad at the stiffest "
        f"({vsam.safe_deflection_reason(lo)}); hard stop {cfg['vsam.deflection_limit']:.4f} rad",
        f"- peak output torque {cfg.peak_output_torque:.1f} Nm, max output speed {cfg.max_output_speed:.3f} rad/s "
        "(paper: ~100 Nm, ~pi/2 rad/s)",
    ]
    if plots:
        from .plots import write_mechanics_figures

        for p in write_mechanics_figures(vsam, out, m, fmt=fmt, dpi=dpi):
            lines.append(f"- figure: `{p}`")
    text = "\n".join(lines) + "\n"
    with open(os.path.join(out, "summary.md"), "w") as f:
        f.write(text)
    return text


def _cmd_map_build(args: argparse.Namespace) -> int:
    print(_write_map(_config(args.config), args.out, args.nx, args.nq, args.plots, args.format, args.dpi), end="")
    return 0


def _cmd_config_show(args: argparse.Namespace) -> int:
    # Any supported layout version in, the current one out (with units and ranges as comments).
    print(_config(args.file).to_toml_string(comments=not args.bare), end="")
    return 0


def _cmd_config_validate(args: argparse.Namespace) -> int:
    ActuatorConfig.from_toml(args.file)
    print(f"{args.file}: valid")
    return 0


def _cmd_plots(args: argparse.Namespace) -> int:
    from .mechanics import Vsam
    from .plots import write_mechanics_figures

    for p in write_mechanics_figures(Vsam(_config(args.config)), args.out, fmt=args.format, dpi=args.dpi):
        print(p)
    return 0


def _value(text: str):
    """A ``--set`` value: ``true``/``false``, a number, a multiple of pi (``pi/2``, ``2pi``, ``-0.5*pi``) or a string."""
    import math
    import re

    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    m = re.fullmatch(r"([+-]?(?:\d+\.?\d*|\.\d+)?)\*?pi(?:/(\d+\.?\d*))?", low)
    if m:
        a = {"": 1.0, "+": 1.0, "-": -1.0}.get(m.group(1))
        a = float(m.group(1)) if a is None else a
        return a * math.pi / (float(m.group(2)) if m.group(2) else 1.0)
    try:
        return int(low) if low.lstrip("+-").isdigit() else float(low)
    except ValueError:
        return text


def _settings(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or not key:
            raise VsseaError(f"--set {item!r}: expected key=value")
        try:
            out[key.strip()] = _value(val)
        except ValueError:
            raise VsseaError(f"--set {item!r}: bad value {val!r}") from None
    return out


def _print_headline(run) -> None:
    """The run's headline metrics (:func:`vssea.analysis.headline`), one per line."""
    from .analysis import headline

    for what, value, unit in headline(run):
        if isinstance(value, str):
            print(f"- {what}: {value}")
        elif value == float("inf"):
            print(f"- {what}: never (still outside at the end)")
        else:
            print(f"- {what}: {value:.4g} {unit}".rstrip())


def _save_run(run, folder: str, stem: str, args: argparse.Namespace) -> tuple[str, str]:
    """Save ``run`` compressed under ``folder`` (``OUT/runs``) with a name no earlier run uses."""
    from .results import unique_base

    return run.save(unique_base(folder, stem), compress=True, format=args.runs_format)


def _cmd_run_device(args: argparse.Namespace, exp, mode, variant) -> int:
    """``vssea run EXPERIMENT --device ADDR|sim``: the experiment through the real-time runner."""
    import signal

    from . import device as D
    from . import experiments as E

    params = exp.params(mode, variant, **_settings(args.set))
    if args.device_config:
        if any(k.startswith("config.") for k in params):
            raise VsseaError("--set config.*: the actuator of a device configuration file is what it is; edit the file instead")
        cfg = _config(args.config) if args.config else None
    else:
        cfg = E.simulator_for(params, _config(args.config)).config
    shown = [0.0]

    def progress(block):
        t = block["t"]
        if len(t) and t[-1] >= shown[0]:
            shown[0] = t[-1] + 1.0
            print(
                f"  t {t[-1]:6.2f} s  q_l {block['meas_q_l'][-1]: .4f} rad  i_m1 {block['i_m1_cmd'][-1]: .3f} A  "
                f"missed {int(block['missed_total'][-1])}",
                flush=True,
            )

    runs = os.path.join(args.out, "runs")
    options = {"log_dir": runs, "telemetry": None if args.quiet else progress, "realtime_priority": args.rt_priority}
    dev = _device(args, cfg, raise_on_fault=False, **options)
    kwargs = E.run_kwargs(dev, exp, params, mode, variant)
    live = _live_view(args, exp.label(mode, variant), kwargs, options["telemetry"])
    if live is not None:
        dev.telemetry = live[1]

    def term(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, term)
    try:
        r = dev.run(**kwargs)
    except D.RunInterrupted as e:
        print(f"vssea: {e}", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    # Under runs/, never over an earlier run's log.
    run = r.to_run(dev.config, experiment=exp.name, mode=mode, variant=variant, params=params)
    data, side = _save_run(run, runs, exp.label(mode, variant).replace("/", "_") + "_device", args)
    print(f"{r!r}\n- stop: {r.summary['stop_reason']}")
    _print_headline(run)
    print(f"- data: {data}\n- metadata: {side}")
    if r.summary.get("realtime") != "not_requested":
        print(f"- scheduling: {r.summary['realtime_reason']}")
    for f in r.faults:
        if f.kind != "control":
            print(f"- fault at tick {f.tick} ({f.t:.3f} s): {f.name}: {f.reason}")
    if r.link:
        print("- host link: " + ", ".join(f"{k} {v}" for k, v in r.link.items()))
    print(r.timing["text"], end="")
    if live is not None:
        print(f"- {live[0].summary()}")
        if live[0].png is None and not _headless():
            import matplotlib.pyplot as plt

            print("(close the live view's window to exit)", flush=True)
            plt.show()
    return 0 if r.completed else 1


def _headless() -> bool:
    from .live import headless

    return headless()


def _live_view(args: argparse.Namespace, label: str, kwargs: dict, progress):
    """``--live``: the view and the telemetry callback feeding it (and the progress lines); without a
    display each frame goes to ``OUT/live.png``."""
    if not args.live:
        return None
    from .live import LiveView

    png = None
    if _headless():
        os.makedirs(args.out, exist_ok=True)
        png = os.path.join(args.out, "live.png")
        print(f"live view: no display (matplotlib backend is headless): each frame is written to {png}", flush=True)
    view = LiveView(dt=float(kwargs.get("dt", 1e-3)), png=png, title=label)

    def telemetry(block):
        if progress is not None:
            progress(block)
        view.update(block)

    return view, telemetry


def _device(args: argparse.Namespace, cfg, **options):
    """The device of ``--device ADDR|sim`` and ``--device-config FILE`` on ``--clock`` (``--read-timeout-us``
    overrides the file's read timeout)."""
    from . import device as D

    options.update(clock=args.clock, peer_timeout=args.peer_timeout)
    limits = {}
    if args.max_missed_reads is not None:
        limits["max_missed_reads"] = args.max_missed_reads
    if args.max_overruns is not None:
        limits["max_consecutive_overruns"] = args.max_overruns
    link_opts = {"key_file": args.key_file}
    if args.watchdog_ms is not None:
        link_opts["watchdog_timeout_us"] = max(1, round(args.watchdog_ms * 1e3))
    if args.device_config:
        dc = D.DeviceConfig.from_toml(args.device_config)
        if args.read_timeout_us is not None:
            link = dc.link
            link["read_timeout_us"] = max(1, round(args.read_timeout_us))
            dc.link = link
        if limits:
            dc.limits = {**(dc.limits or {}), **limits}
        if args.device == "sim":
            return D.Device("sim", cfg, device_config=dc, **options)
        return D.connect(args.device, cfg, dc, **link_opts, **options)
    if args.device == "sim":
        return D.Device("sim", cfg, limits=limits or None, **options)
    timeout_us = 800 if args.read_timeout_us is None else args.read_timeout_us
    return D.connect(args.device, cfg, {"link": {"read_timeout_us": timeout_us}, "limits": limits}, **link_opts, **options)


def _cmd_calibrate(args: argparse.Namespace) -> int:
    """``vssea calibrate --device ADDR|sim [--device-config FILE] [--save]``: the core's guided calibration."""
    from . import device as D

    if not (args.device or args.device_config):
        raise VsseaError("give --device HOST:PORT (or sim) and/or --device-config FILE")
    if args.save and not args.device_config:
        raise VsseaError("--save writes into the --device-config FILE: give one")
    cfg = _config(args.config) if (args.config or not args.device_config) else None
    homing = _settings(args.homing)
    dev = _device(args, cfg)
    try:
        cal, report = dev.calibrate(homing=homing, save=bool(args.save))[:2]
    except D.CalibrationError as e:
        print(f"vssea: calibration failed ({e.name}): {e}", file=sys.stderr)
        return 1
    print("calibration: " + ", ".join(f"{k} {v}" for k, v in cal.items()))
    if not args.save:
        print("(not saved: --save writes it into the --device-config file)")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from . import experiments as E

    exp, mode, variant = E.resolve(args.experiment, args.mode, args.variant)
    if args.device or args.device_config:
        return _cmd_run_device(args, exp, mode, variant)
    if args.live:
        raise VsseaError("--live shows a device run: give --device ADDR|sim (or --device-config FILE)")
    run = E.run(exp.name, mode, variant, config=_config(args.config), **_settings(args.set))
    # Under OUT/runs/, compressed, never over an earlier run (as reproduce and the device path write).
    data, side = _save_run(run, os.path.join(args.out, "runs"), exp.label(mode, variant).replace("/", "_"), args)
    print(repr(run))
    _print_headline(run)
    print(f"- data: {data}\n- metadata: {side}")
    if args.plot:
        from .figures import run_overview, save_figure

        path = save_figure(run_overview(run), _base_of(data), args.format, args.dpi)
        print(f"- figure: {path}")
    return 0


def _base_of(data_path: str) -> str:
    from .results import _base

    return _base(data_path)


def _cmd_docs(args: argparse.Namespace) -> int:
    from . import _docs

    if args.name is None:
        folder = _docs.folder()
        if folder is None:
            print("vssea: error: no documentation files are installed with this vssea", file=sys.stderr)
            return 2
        for name in _docs.names():
            print(f"{name:12s} {folder / (name + '.md')}")
        return 0
    path = _docs.path(args.name)
    print(path if args.path else path.read_text(encoding="utf-8"), end="\n" if args.path else "")
    return 0


def _cmd_experiments(args: argparse.Namespace) -> int:
    from . import experiments as E

    for exp in E.EXPERIMENTS.values():
        print(f"{exp.name:6s} {exp.figure:8s} {exp.title}")
        print(f"       modes: {', '.join(exp.modes) or '-'}; variants: {', '.join(exp.variants) or '-'}")
        for mode, variant in exp.panels():
            p = exp.params(mode, variant)
            print(
                f"       {exp.label(mode, variant)}: " + ", ".join(_with_unit(k, v, exp.units.get(k, "")) for k, v in p.items())
            )
    return 0


def _with_unit(key: str, value, unit: str) -> str:
    """``stiffness=985 Nm/rad``: a parameter with its unit (none for flags, counts and ratios)."""
    text = f"{value:g}" if isinstance(value, float) else str(value)
    return f"{key}={text} {unit}" if unit and unit not in ("1", "bool") else f"{key}={text}"


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from . import report
    from .simulation import Simulator

    cfg = _config(args.config)
    identified = _config(args.identified) if args.identified else None
    res = report.reproduce(
        args.out,
        progress=not args.quiet,
        simulator=Simulator(cfg),
        fmt=args.format,
        dpi=args.dpi,
        runs_format=args.runs_format,
        identified=identified,
    )
    # The torque map and its summary (the report already holds Figs. 5c, 7, 8).
    _write_map(cfg, args.out, plots=False)
    held = sum(c.holds for c in res["claims"])
    print(f"{held} of {len(res['claims'])} claims hold; report: {res['report']} and {res['html']}")
    for c in res["claims"]:
        if not c.holds:
            print(f"- does not hold: {c.id} ({c.figure}): {c.ours}")
    return 0


def _cmd_identify(args: argparse.Namespace) -> int:
    """``vssea identify RUN... --params ... --out DIR`` (or ``--experiment``: record the built-in
    identification experiment first, in simulation or with ``--device`` on a device)."""
    from . import identification as I
    from .results import Run
    from .simulation import Simulator

    if bool(args.runs) == bool(args.experiment):
        raise VsseaError("identify: give the recorded runs to fit, or --experiment to record the built-in experiment first")
    cfg = _config(args.config) if args.config else None
    os.makedirs(args.out, exist_ok=True)
    if args.experiment:
        cfg = cfg or ActuatorConfig.paper_prototype()
        if args.device or args.device_config:
            target = _device(args, cfg, raise_on_fault=True, log_dir=os.path.join(args.out, "runs"))
        else:
            target = Simulator(cfg)
        opts = {"duration": args.duration, "stiffness": args.stiffness}
        if args.noise and not (args.device or args.device_config):
            opts["sensors"] = {"angle_noise": args.noise, "seed": args.seed}
        runs = I.experiment(target, cfg, **opts)
        for r in runs:
            data, side = r.save(os.path.join(args.out, "runs", r.experiment), compress=True)
            print(f"- recorded {r.label}: {side}")
    else:
        runs = [Run.load(p) for p in args.runs]
    params = args.params if args.params else I.DEFAULT_PARAMS
    fit = I.identify(runs, params, config=cfg, workers=args.workers, initial=args.initial)
    paths = fit.save(args.out, figure=not args.no_figure, fmt=args.format, dpi=args.dpi)
    print(fit.summary())
    for k, v in paths.items():
        print(f"- {k}: {v}")
    return 0


def _cmd_datasheet(args: argparse.Namespace) -> int:
    from . import datasheet as D
    from .simulation import Simulator

    sim = Simulator(_config(args.config))
    sheet = D.datasheet(simulator=sim)
    print(D.to_markdown(sheet))
    if args.out:
        for p in D.write(sheet, args.out, plots=not args.no_plots, map=sim.map, fmt=args.format, dpi=args.dpi):
            print(f"- wrote {p}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from . import sweep as S

    study = S.Study.from_file(args.study)
    client = cluster = None
    try:
        if args.scheduler or args.local_cluster:
            try:
                from distributed import Client, LocalCluster
            except ImportError:
                raise S.StudyError("--scheduler / --local-cluster need Dask: pip install 'vssea[cluster]'") from None
            if args.local_cluster:
                cluster = LocalCluster(n_workers=args.local_cluster, threads_per_worker=1, dashboard_address=None)
                client = Client(cluster)
            else:
                client = Client(args.scheduler, timeout=args.connect_timeout)
        r = S.run_study(study, client=client, workers=args.workers, chunk_size=args.chunk_size, progress=args.progress)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    paths = r.save(args.out, parquet=False if args.no_parquet else None)
    ex = r.metadata["execution"]
    where = (
        f"{ex['threads']} local thread(s)" if ex["engine"] == "local" else f"Dask at {ex['scheduler']} ({ex['threads']} threads)"
    )
    print(f"{study.name}: {len(r.table)} points ({r.metadata['failed']} failed) in {ex['elapsed_s']:.2f} s on {where}")
    if study.pareto:
        front = r.pareto()
        print(f"Pareto front: {int(front.sum())} of {int(r.feasible().sum())} feasible points")
        if not args.no_plot:
            fig_path = os.path.join(args.out, f"{study.name}_pareto.{args.format}")
            r.plot_pareto(fig_path, fmt=args.format, dpi=args.dpi)
            paths.append(fig_path)
    for p in paths:
        print(f"- wrote {p}")
    return 0


def _spring_arg(text: str):
    """``--spring``: map, sdm, sdm_eq11 or linear:K (Nm/rad)."""
    if text in ("map", "sdm", "sdm_eq11"):
        return text
    kind, _, k = text.partition(":")
    try:
        if kind == "linear" and float(k) > 0:
            return {"linear": float(k)}
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f"{text!r}: expected map, sdm, sdm_eq11 or linear:K with K > 0 (Nm/rad)")


def _counts_arg(text: str) -> tuple[int, int, int]:
    try:
        counts = tuple(int(c) for c in text.split(","))
    except ValueError:
        counts = ()
    if len(counts) != 3:
        raise argparse.ArgumentTypeError(f"{text!r}: expected three comma-separated integer counts (motor 1, link, motor 2)")
    return counts


def _key(path: str | None) -> str | None:
    """The shared link key from ``--key-file`` (64 hex digits), or None."""
    if path is None:
        return None
    with open(path) as f:
        return f.read().strip()


def _loopback(host: str) -> bool:
    import ipaddress

    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def _cmd_device_reset(args: argparse.Namespace) -> int:
    """``vssea device reset ADDR``: clear a latched watchdog trip and say what was cleared."""
    from . import protocol as P

    key = _key(args.key_file)
    with P.Link(args.address, key=key) as link:
        if args.clock == "stepped":
            link.command()  # the announce: a disabling zero-current command
            before = link.step(timeout=args.timeout)
            link.reset_watchdog()
            after = link.step(timeout=args.timeout)
        else:
            before = link.query(timeout=args.timeout)
            if before is None:
                after = None
            else:
                link.reset_watchdog()
                after = link.query(timeout=args.timeout)
        link.release()
    if before is None or after is None:
        print(
            f"vssea: no answer from {args.address} within {args.timeout:g} s: is it running on the {args.clock} clock, with "
            "this key? (another host may hold its session: it is free when that host releases it, or after its session "
            "timeout)",
            file=sys.stderr,
        )
        return 1
    was = ", ".join(before.status_names) or "none"
    now = ", ".join(after.status_names) or "none"
    if "watchdog_tripped" in before.status_names:
        print(f"{args.address}: cleared a latched watchdog trip (status was: {was}; now: {now})")
    else:
        print(f"{args.address}: nothing to clear, the watchdog was not tripped (status: {was}; now: {now})")
    return 0 if "watchdog_tripped" not in after.status_names else 1


def _cmd_emulate(args: argparse.Namespace) -> int:
    import json
    import signal

    from .simulation import Simulator

    spec = None
    if args.spec:
        with open(args.spec) as f:
            try:
                spec = json.load(f)
            except ValueError as e:
                raise VsseaError(f"{args.spec}: not a JSON scenario spec ({e})") from None
    sim = Simulator(_config(args.config), spring=args.spring)
    key = _key(args.key_file)
    host = args.addr.rpartition(":")[0].strip("[]") or args.addr
    if key is None and not _loopback(host):
        print(
            f"vssea: warning: {args.addr} is reachable from other machines and no --key-file is given: any host on the "
            "network can command this device (give a shared key for authenticated frames)",
            file=sys.stderr,
            flush=True,
        )
    faults = {
        "loss": args.loss,
        "corrupt_crc": args.corrupt,
        "duplicate": args.duplicate,
        "reorder": args.reorder,
        "delay": args.delay_ms * 1e-3,
        "seed": args.fault_seed,
    }
    # SIGTERM and Ctrl-C both end the run at a period boundary and the counters are printed. The
    # handlers are in place before the emulator starts and announces its address, so a signal
    # sent by anyone who has seen the address is handled, however late this thread is scheduled.
    terminated: list[int] = []
    handlers = {s: signal.signal(s, lambda signum, frame: terminated.append(signum)) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        emu = _serve(args, sim, spec, key, faults, terminated)
    finally:
        for s, previous in handlers.items():
            signal.signal(s, previous)
    r = emu.result() or {}
    stats = ", ".join(f"{k} {v}" for k, v in r.get("stats", {}).items())
    trip = r.get("watchdog_trip")
    if trip:
        last = trip["last_command_period"]
        wd = (
            f"watchdog tripped: last enabling command in period {last}, currents zeroed in period "
            f"{trip['trip_period']} ({trip['tripped_us'] - trip['last_command_us']} us later on the device clock)"
        )
    elif r.get("watchdog_tripped"):
        wd = "watchdog tripped"
    else:
        wd = "watchdog not tripped"
    injected = ""
    for side in ("sensors", "commands"):
        c = r.get(f"injected_{side}", {})
        if any(v for k, v in c.items() if k != "frames"):
            injected += f"; injected into {side}: " + ", ".join(f"{k} {v}" for k, v in c.items())
    held = emu.hold_until_enabled and emu.clock == "wall"
    world = f"world clock held {r.get('held_periods', 0)} periods; " if held else ""
    sched = f"; scheduling: {r['realtime_reason']}" if r.get("realtime", "not_requested") != "not_requested" else ""
    print(
        f"vssea emulator: {r.get('periods', 0)} periods; {stats}; {wd}; {world}sessions {r.get('sessions', 0)}; "
        f"applied currents {r.get('applied', [0.0, 0.0])} A{injected}{sched}",
        flush=True,
    )
    if r.get("error"):
        print(f"vssea: error: the emulator's socket failed: {r['error']}", file=sys.stderr)
        return 1
    return 0


def _serve(args: argparse.Namespace, sim: Any, spec: Any, key: Any, faults: dict[str, Any], terminated: list[int]) -> Any:
    """Start the emulator of ``vssea emulate``, announce its address and serve until it ends on
    its own or a signal lands in ``terminated``; returns the stopped emulator."""
    from .device import Emulator

    emu = Emulator(
        args.addr,
        simulator=sim,
        experiment=args.experiment,
        spec=spec,
        watchdog_ms=args.watchdog_ms,
        command_window_ms=args.command_window_ms,
        seconds=args.seconds or None,
        sensor_faults=faults if args.faults_on in ("sensors", "both") else None,
        command_faults=dict(faults, seed=args.fault_seed + 1) if args.faults_on in ("commands", "both") else None,
        encoder_offset=args.encoder_offset,
        hold_until_enabled=args.hold,
        realtime_priority=args.rt_priority,
        clock=args.clock,
        peer_timeout=args.peer_timeout,
        session_timeout=args.session_timeout,
        key=key,
    )
    print(f"vssea emulator on {emu.address} ({args.clock} clock{', authenticated' if key else ''})", flush=True)
    while not emu.wait(0.05):
        if terminated:
            emu.stop()
    return emu


def _figure_args(p: argparse.ArgumentParser) -> None:
    """``--format`` and ``--dpi`` of every command that writes figures."""
    from .figures import DEFAULT_DPI, FORMATS

    p.add_argument(
        "--format",
        choices=FORMATS,
        default="png",
        help="file format of the figures: png (default), svg or pdf (vector; dense point clouds are embedded as images)",
    )
    p.add_argument(
        "--dpi",
        type=_dpi_arg,
        default=DEFAULT_DPI,
        help=f"resolution of the PNG figures and of the images inside SVG / PDF, dots per inch (default {DEFAULT_DPI:g})",
    )


def _dpi_arg(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not 20 <= v <= 1200:
        raise argparse.ArgumentTypeError(f"{text!r} is outside the allowed range [20, 1200] (dots per inch)")
    return v


def _runs_format_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--runs-format",
        choices=("csv", "parquet"),
        default="csv",
        help="data files of the runs: csv (gzip-compressed CSV, default) or parquet (smaller and faster; needs pyarrow: "
        'pip install "vssea[parquet]"); each with its JSON sidecar',
    )


def _link_args(p: argparse.ArgumentParser) -> None:
    """The link and clock options of ``run --device`` and ``calibrate``."""
    p.add_argument(
        "--clock",
        choices=("wall", "stepped"),
        default="wall",
        help="wall: real time on absolute deadlines (a bench; default); stepped: virtual time in lockstep with a device "
        "on the stepped link clock (vssea emulate --clock stepped): the same result under any load",
    )
    p.add_argument(
        "--peer-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="with --clock stepped: how long a silent device is waited for before it counts as gone, s (default 10)",
    )
    p.add_argument(
        "--read-timeout-us",
        type=float,
        default=None,
        help="with --device ADDR on the wall clock: how long a read waits for the device's frame, µs (default 800, or the "
        "device configuration's link.read_timeout_us)",
    )
    p.add_argument(
        "--key-file",
        default=None,
        metavar="FILE",
        help="the link's shared key (64 hex digits): every frame authenticated (default: the device configuration's)",
    )
    p.add_argument(
        "--watchdog-ms",
        type=float,
        default=None,
        help="ask the device for this watchdog timeout at the start (ms; a busy PC stalls its host for tens of ms, the "
        "device's 5 ms default then trips it; default: the device configuration's, or the device's own)",
    )
    p.add_argument(
        "--max-missed-reads",
        type=int,
        default=None,
        metavar="N",
        help="stale readings in a row that are link loss (default 5, or the device configuration's [limits])",
    )
    p.add_argument(
        "--max-overruns",
        type=int,
        default=None,
        metavar="N",
        help="late or skipped ticks in a row that stop the run (0: never; default 10, or the device configuration's)",
    )


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="vssea", description="Variable Stiffness Series Elastic Actuator toolkit")
    p.add_argument("--version", action="version", version=f"vssea {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    mp = sub.add_parser("map", help="torque maps").add_subparsers(dest="map_command", required=True)
    b = mp.add_parser("build", help="build the torque map of a configuration (default: the paper prototype)")
    b.add_argument("--config", help="actuator configuration TOML (default: paper prototype)")
    b.add_argument("--out", default="vssea-out", help="output folder (default: vssea-out)")
    b.add_argument("--nx", type=int, default=256, help="roller positions (default 256)")
    b.add_argument("--nq", type=int, default=256, help="deflections (default 256)")
    b.add_argument("--plots", action="store_true", help="also write Figs. 5c, 7 and 8")
    _figure_args(b)
    b.set_defaults(func=_cmd_map_build)

    cp = sub.add_parser("config", help="actuator configurations").add_subparsers(dest="config_command", required=True)
    s = cp.add_parser(
        "show",
        help="print a configuration as TOML with each value's unit and allowed range as comments (default: the paper "
        "prototype); a file of an older layout version is printed in the current one",
    )
    s.add_argument("file", nargs="?", help="configuration TOML to read")
    s.add_argument("--bare", action="store_true", help="without the comments")
    s.set_defaults(func=_cmd_config_show)
    v = cp.add_parser("validate", help="check a configuration TOML file")
    v.add_argument("file")
    v.set_defaults(func=_cmd_config_validate)

    pl = sub.add_parser("plots", help="write the mechanism figures (Figs. 5c, 7, 8)")
    pl.add_argument("--config", help="actuator configuration TOML (default: paper prototype)")
    pl.add_argument("--out", default="vssea-out", help="output folder")
    _figure_args(pl)
    pl.set_defaults(func=_cmd_plots)

    r = sub.add_parser("run", help="run one of the paper's experiments (fig9 ... fig15) and save it (CSV + JSON)")
    r.add_argument("experiment", help="fig9 ... fig15, or a vssea.EXPERIMENTS name such as fig11_stiff_fast")
    r.add_argument("--mode", choices=("soft", "stiff"), help="stiffness mode (default: the experiment's first)")
    r.add_argument("--variant", help="slow|fast (Figs. 11, 13), regulation|tracking (Fig. 12)")
    r.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="change a parameter (repeatable); pi/2, 2pi accepted"
    )
    r.add_argument("--config", help="actuator configuration TOML (default: paper prototype)")
    r.add_argument("--out", default="vssea-out", help="output folder (default: vssea-out)")
    r.add_argument("--plot", action="store_true", help="also write a figure of the main channels next to the run")
    _figure_args(r)
    _runs_format_arg(r)
    r.add_argument(
        "--device",
        metavar="ADDR",
        help="run on a device through the real-time runner: HOST:PORT of a UDP device (vssea emulate), or 'sim' for the "
        "simulated actuator in process; exit code 1 if the run ended early (fault, lost link)",
    )
    r.add_argument(
        "--device-config",
        metavar="FILE",
        help="device configuration TOML (actuator, [link], [calibration], [limits], [homing]); its [link] address is "
        "used unless --device is given",
    )
    _link_args(r)
    r.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        metavar="N",
        help="with --device: run the loop under SCHED_FIFO at priority N (1..99; needs CAP_SYS_NICE, else it runs at "
        "normal priority and says so)",
    )
    r.add_argument("--quiet", action="store_true", help="with --device: no progress lines")
    r.add_argument(
        "--live",
        action="store_true",
        help="with --device: plot the telemetry as it arrives (a matplotlib window; without a display, OUT/live.png); "
        "frames are skipped for display only when drawing falls behind, the run's log keeps every row",
    )
    r.set_defaults(func=_cmd_run)

    ca = sub.add_parser(
        "calibrate",
        help="guided calibration of a device: preconditions, gear/link zero, roller homing against the end stop",
        description="The core's guided calibration (docs/runner.md): checks the device is enabled, fault-free and at "
        "rest, zeroes the gear and link encoders, homes the rollers against the end stop for the motor-2 zero. "
        "Exit code 1 with the reason in plain words if it fails.",
    )
    ca.add_argument("--device", metavar="ADDR", help="HOST:PORT of a UDP device (vssea emulate), or 'sim'")
    ca.add_argument("--device-config", metavar="FILE", help="device configuration TOML (its [link] address unless --device)")
    ca.add_argument("--config", help="actuator configuration TOML (default: the device configuration's, or the paper prototype)")
    ca.add_argument("--save", action="store_true", help="write the calibration into the --device-config file's [calibration]")
    ca.add_argument(
        "--homing",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="change a homing setting (repeatable), e.g. current=0.3",
    )
    _link_args(ca)
    ca.set_defaults(func=_cmd_calibrate)

    dv = sub.add_parser("device", help="a device by hand: clear a latched watchdog trip").add_subparsers(
        dest="device_command", required=True
    )
    rs = dv.add_parser(
        "reset",
        help="clear the device's latched watchdog trip and say what was cleared",
        description="Connects as a host, reads the status, sends a watchdog reset, reads it again and releases the "
        "session. Exit 0 when the device reports no trip afterwards.",
    )
    rs.add_argument("address", help="HOST:PORT of the device")
    rs.add_argument("--clock", choices=("wall", "stepped"), default="wall", help="the device's link clock (default wall)")
    rs.add_argument("--key-file", default=None, metavar="FILE", help="the link's shared key, if the device authenticates")
    rs.add_argument("--timeout", type=float, default=2.0, metavar="S", help="how long to wait for the device, s (default 2)")
    rs.set_defaults(func=_cmd_device_reset)

    ex = sub.add_parser("experiments", help="list the experiments with their modes, variants and paper defaults")
    ex.set_defaults(func=_cmd_experiments)

    dc = sub.add_parser(
        "docs",
        help="list the documentation files shipped with vssea (docs/*.md), or print one",
        description="The documentation the docstrings, messages and the report cite as docs/NAME.md, shipped in the "
        "package: without NAME, lists them with their paths; with NAME (mechanics, dynamics, ...), prints it.",
    )
    dc.add_argument("name", nargs="?", default=None, help="the document, e.g. dynamics (or docs/dynamics.md)")
    dc.add_argument("--path", action="store_true", help="print the file's path instead of its text")
    dc.set_defaults(func=_cmd_docs)

    rp = sub.add_parser(
        "reproduce",
        help="run every experiment; write runs, Figs. 5c, 7-15, the datasheet and report.md / report.html (claims table)",
    )
    rp.add_argument("--out", default="vssea-out", help="output folder (default: vssea-out)")
    rp.add_argument("--config", help="actuator configuration TOML (default: paper prototype)")
    rp.add_argument("--quiet", action="store_true", help="no progress bar")
    _figure_args(rp)
    _runs_format_arg(rp)
    rp.add_argument(
        "--identified",
        metavar="TOML",
        help="a configuration fitted by `vssea identify`: Section IV's claims re-run with it beside the defaults",
    )
    rp.set_defaults(func=_cmd_reproduce)

    from .identification import DEFAULT_PARAMS

    idp = sub.add_parser(
        "identify",
        help="fit inertias, friction, damping, efficiencies and encoder offsets to recorded runs; write the updated "
        "configuration TOML, the fit report (JSON) and its figure",
        description="Replays the runs' recorded current set-points through the simulator and fits the chosen parameters "
        "to the encoder readings by least squares (docs/identification.md). Writes OUT/identified.toml, "
        "OUT/identified.json and OUT/identified.png (or .svg / .pdf with --format).",
    )
    idp.add_argument("runs", nargs="*", metavar="RUN", help="recorded runs (the .json sidecar or its base path)")
    idp.add_argument(
        "--params",
        help="comma-separated dotted configuration fields and offset.q_g / offset.q_l / offset.q_m2 (default: "
        "the built-in experiment's identifiable set: " + ", ".join(DEFAULT_PARAMS) + ")",
    )
    idp.add_argument("--out", default="vssea-out/identify", help="output folder (default: vssea-out/identify)")
    idp.add_argument("--config", help="the start configuration TOML (default: the first run's configuration)")
    idp.add_argument(
        "--experiment",
        action="store_true",
        help="record the built-in identification experiment first (multisine currents on each motor; in simulation, or "
        "on --device), save its runs under OUT/runs/ and fit them",
    )
    idp.add_argument("--duration", type=float, default=6.0, help="with --experiment: seconds per motor (default 6)")
    idp.add_argument(
        "--stiffness",
        type=float,
        default=50.0,
        help="with --experiment: the stiffness motor 1 is excited at, Nm/rad (default 50)",
    )
    idp.add_argument("--noise", type=float, default=0.0, help="with --experiment in simulation: encoder noise, counts rms")
    idp.add_argument("--seed", type=int, default=0, help="with --noise: the noise's seed")
    idp.add_argument(
        "--initial",
        choices=("spec", "measured"),
        default="spec",
        help="the replay's start: the run's spec (default) or its first readings",
    )
    idp.add_argument("--workers", type=int, default=1, help="threads for the replays (default 1: serial)")
    idp.add_argument("--no-figure", action="store_true", help="no figure")
    _figure_args(idp)
    idp.add_argument("--device", metavar="ADDR", help="with --experiment: record on a device (HOST:PORT, or 'sim')")
    idp.add_argument("--device-config", metavar="FILE", help="with --experiment: device configuration TOML")
    _link_args(idp)
    idp.set_defaults(func=_cmd_identify)

    ds = sub.add_parser("datasheet", help="the VSA datasheet (Grioli et al.) and the paper's Table I row, computed")
    ds.add_argument("--config", help="actuator configuration TOML (default: paper prototype)")
    ds.add_argument("--out", help="also write DIR/datasheet.md, datasheet.json, the families and tables as CSV and the figures")
    ds.add_argument("--no-plots", action="store_true", help="with --out: no figures")
    _figure_args(ds)
    ds.set_defaults(func=_cmd_datasheet)

    sw = sub.add_parser(
        "sweep",
        help="run a sweep or design study from a TOML / YAML study file (docs/sweeps.md): table, metadata, Pareto figure",
    )
    sw.add_argument("study", help="study file (.toml, .yaml, .yml; or a saved sweep's .json to run its study again)")
    sw.add_argument("--out", default="vssea-out/sweeps", help="output folder (default: vssea-out/sweeps)")
    sw.add_argument("--workers", type=int, help="local threads (default: every core)")
    sw.add_argument("--chunk-size", type=int, help="points per chunk / Dask task (default: about 4 chunks per thread, <= 64)")
    sw.add_argument("--scheduler", help="run on a Dask cluster: the scheduler's address (tcp://host:8786)")
    sw.add_argument("--local-cluster", type=int, metavar="N", help="run on a Dask LocalCluster of N worker processes")
    sw.add_argument("--connect-timeout", type=float, default=10.0, help="seconds to wait for the scheduler (default: 10)")
    sw.add_argument("--progress", action="store_true", help="a progress bar")
    sw.add_argument("--no-plot", action="store_true", help="no Pareto figure")
    _figure_args(sw)
    sw.add_argument("--no-parquet", action="store_true", help="no Parquet copy of the table (written when pyarrow is installed)")
    sw.set_defaults(func=_cmd_sweep)

    em = sub.add_parser(
        "emulate",
        help="run the simulated actuator behind the device protocol on UDP (prints its address first)",
        description="The device emulator: the simulated actuator behind the wire protocol (docs/protocol.md) "
        "on UDP with the device watchdog: on the wall clock at its own 1 kHz on absolute deadlines, on the stepped "
        "clock (--clock stepped) a period whenever its host asks (virtual time). The first line is "
        "'vssea emulator on HOST:PORT (CLOCK clock)'. Ctrl-C or SIGTERM stop it (exit code 0) and print the link "
        "counters.",
    )
    em.add_argument("--addr", default="127.0.0.1:5005", help="address to bind, HOST:PORT (default 127.0.0.1:5005; port 0: any)")
    em.add_argument("--seconds", type=float, default=0.0, help="stop after this many seconds (default 0: until stopped)")
    em.add_argument("--watchdog-ms", type=float, default=5.0, help="device watchdog timeout, ms (default 5)")
    em.add_argument(
        "--command-window-ms", type=float, default=0.5, help="how long the device waits for each command, ms (default 0.5)"
    )
    em.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        metavar="N",
        help="run the device loop under SCHED_FIFO at priority N (1..99; needs CAP_SYS_NICE, else normal priority, "
        "said in the exit line)",
    )
    em.add_argument("--config", help="actuator configuration TOML (default: paper prototype)")
    em.add_argument(
        "--spring", type=_spring_arg, default="map", help="spring model: map (default), sdm, sdm_eq11, linear:K (Nm/rad)"
    )
    world = em.add_mutually_exclusive_group()
    world.add_argument("--experiment", help="simulate the world (load, wall, initial state) of this vssea.EXPERIMENTS name")
    world.add_argument("--spec", help="simulate the world of this scenario spec (JSON file)")
    fi = em.add_argument_group("fault injection (per frame, seeded: reproducible)")
    fi.add_argument("--loss", type=float, default=0.0, help="probability that a frame is lost (0..1)")
    fi.add_argument("--corrupt", type=float, default=0.0, help="probability that a frame's CRC is corrupted (0..1)")
    fi.add_argument("--duplicate", type=float, default=0.0, help="probability that a frame is delivered twice (0..1)")
    fi.add_argument("--reorder", type=float, default=0.0, help="probability that a frame is held behind the next (0..1)")
    fi.add_argument("--delay-ms", type=float, default=0.0, help="latency added to every frame, ms")
    fi.add_argument(
        "--faults-on",
        choices=("sensors", "commands", "both"),
        default="both",
        help="which direction the faults act on: the sensor frames sent, the commands received, or both (default)",
    )
    fi.add_argument("--fault-seed", type=int, default=1, help="seed of the fault generator (default 1)")
    em.add_argument(
        "--encoder-offset",
        type=_counts_arg,
        default=None,
        metavar="A,B,C",
        help="counts added to the raw encoder counts (motor 1, link, motor 2): encoders that count from power-up, so "
        "the host must calibrate (default 0,0,0)",
    )
    em.add_argument(
        "--clock",
        choices=("wall", "stepped"),
        default="wall",
        help="wall: the device keeps real time on its own (default); stepped: virtual time in lockstep with its host "
        "(the host must run with --clock stepped too)",
    )
    em.add_argument(
        "--peer-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="with --clock stepped: the silence after which a host counts as gone, s (the device then runs on at wall "
        "pace, so its watchdog trips; default 10)",
    )
    em.add_argument(
        "--session-timeout",
        type=float,
        default=0.5,
        metavar="S",
        help="on the wall clock: how long a silent host keeps its session locked, s (frames from other addresses are "
        "dropped meanwhile; default 0.5)",
    )
    em.add_argument(
        "--key-file",
        default=None,
        metavar="FILE",
        help="the link's shared key (64 hex digits): every frame authenticated; without it, binding an address other "
        "hosts can reach prints a warning",
    )
    em.add_argument(
        "--hold",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="hold the world clock (plant, load profile) until the first enabling command, so a run lines up with the "
        "simulation tick for tick (default: on with --experiment or --spec)",
    )
    em.set_defaults(func=_cmd_emulate)
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return args.func(args)
    except (VsseaError, OSError, ImportError) as e:  # ImportError: an optional dependency (pyarrow) is missing
        print(f"vssea: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
