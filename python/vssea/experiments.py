"""The paper's experiments (Section IV, Figs. 9-15) as named, parameterized experiments.

An experiment is plain data: a name (``"fig9"`` ... ``"fig15"``), the modes it runs in (``"soft"``,
``"stiff"``), its variants (``"slow"`` / ``"fast"``, ``"regulation"`` / ``"tracking"``) and a table of
parameters whose defaults are the paper's. :func:`run` turns ``(name, mode, variant, overrides)``
into a :meth:`Simulator.run <vssea.Simulator.run>` call and returns a :class:`~vssea.results.Run`
(named channels with units, the parameters, the configuration, the software version and the seed).

With the defaults, every (experiment, mode, variant) runs exactly the scenario of the matching
:meth:`Simulator.experiment <vssea.Simulator.experiment>` name (``fig11`` stiff fast is
``"fig11_stiff_fast"``); ``tests/test_experiments.py`` checks the specs are equal.

Parameters and units (each experiment lists its own in :attr:`Experiment.defaults`):
``stiffness`` Nm/rad (zero-deflection, what motor 2 holds), ``reference`` rad, ``load`` Nm,
``load_time`` / ``start`` / ``duration`` s, ``amplitude`` rad (or fraction for ``modulation``),
``frequency`` Hz, ``deflection`` rad (paper's sign ``q_l - q_g``), ``torque`` Nm, ``wall_stiffness``
Nm/rad, ``wall_damping`` Nm s/rad, ``seed`` (sensor noise). Keys ``config.<field>`` (e.g.
``config.vsam.relative_damping``) change the actuator configuration for the run, ``spring``
selects the spring model (``map``, ``sdm``, ...).

Fig. 15 is not a separate run in the paper: it is the energy of the Fig. 14 runs. ``fig15`` runs
the Fig. 14 scenario; :func:`vssea.analysis.modulation_energy` computes the figure's quantities.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from ._core import ActuatorConfig, ScenarioError
from .simulation import SOFT, STIFF, Simulator, _deflection_for_torque, profiles

__all__ = ["EXPERIMENTS", "Experiment", "get", "names", "resolve", "run", "run_kwargs"]


@dataclass(frozen=True)
class Experiment:
    """One of the paper's experiments: what it shows, its modes, variants and parameters."""

    name: str
    figure: str
    title: str
    modes: tuple[str, ...]
    """Modes it runs in (``()`` when the mode does not apply, as in Fig. 13)."""
    variants: tuple[str, ...]
    """Variants (``()`` when there is one scenario per mode)."""
    defaults: Mapping[str, Mapping[str, object]]
    """Parameter defaults (the paper's) by ``"mode/variant"`` key; ``"*"`` holds the common ones."""
    build: Callable[[Simulator, dict], dict] = field(repr=False)
    """Parameters -> keyword arguments of :meth:`Simulator.run`."""
    units: Mapping[str, str] = field(default_factory=dict)
    """Parameter -> unit."""

    def panels(self) -> list[tuple[str | None, str | None]]:
        """Every ``(mode, variant)`` the paper shows, in the paper's panel order."""
        modes = self.modes or (None,)
        variants = self.variants or (None,)
        return [(m, v) for m in modes for v in variants]

    def params(self, mode: str | None = None, variant: str | None = None, **overrides) -> dict:
        """The parameters of one panel: the paper's defaults with ``overrides`` applied."""
        mode, variant = self._check(mode, variant)
        p: dict = dict(self.defaults.get("*", {}))
        for key in (mode, variant, f"{mode}/{variant}"):
            p.update(self.defaults.get(str(key), {}))
        for k, v in overrides.items():
            if k not in p and not k.startswith("config.") and k not in ("spring", "seed"):
                allowed = ", ".join(sorted(p)) + ", seed, spring, config.<field>"
                raise ScenarioError(f"{self.name}: unknown parameter {k!r}; one of {allowed}")
            d = p.get(k)
            if (
                isinstance(d, bool)
                and not isinstance(v, bool)
                or (isinstance(d, int | float) and not isinstance(d, bool) and not isinstance(v, int | float))
            ):
                unit = f" ({self.units[k]})" if k in self.units else ""
                raise ScenarioError(f"{self.name}: parameter {k!r} expects a {type(d).__name__}{unit}, got {v!r}")
            p[k] = v
        return p

    def _check(self, mode, variant):
        if self.modes:
            mode = mode or self.modes[0]
            if mode not in self.modes:
                raise ScenarioError(f"{self.name}: mode {mode!r} is not one of {', '.join(self.modes)}")
        elif mode is not None:
            raise ScenarioError(f"{self.name}: takes no mode (got {mode!r})")
        if self.variants:
            variant = variant or self.variants[0]
            if variant not in self.variants:
                raise ScenarioError(f"{self.name}: variant {variant!r} is not one of {', '.join(self.variants)}")
        elif variant is not None:
            raise ScenarioError(f"{self.name}: has no variants (got {variant!r})")
        return mode, variant

    def label(self, mode: str | None, variant: str | None) -> str:
        """``fig11/stiff/fast``: the panel's name in file names and reports."""
        return "/".join(x for x in (self.name, mode, variant) if x)


def _wall(p: dict) -> dict:
    return {"angle": 0.0, "stiffness": p["wall_stiffness"], "damping": p["wall_damping"], "side": "above"}


def _load_step(mode: str, p: dict) -> dict:
    """A held reference and stiffness with a load step (Figs. 9 and 10)."""
    return {
        "mode": mode,
        "duration": p["duration"],
        "reference": p["reference"],
        "stiffness": p["stiffness"],
        "load": profiles.step(p["load_time"], p["load"]),
    }


def _b9(sim: Simulator, p: dict) -> dict:
    return _load_step("gear_position", p)


def _b10(sim: Simulator, p: dict) -> dict:
    return _load_step("link_position", p)


def _b11(sim: Simulator, p: dict) -> dict:
    return {
        "mode": "link_position",
        "duration": p["duration"],
        "reference": profiles.one_minus_cos(p["amplitude"], p["frequency"], start=p["start"]),
        "stiffness": p["stiffness"],
    }


def _b12(sim: Simulator, p: dict) -> dict:
    dq = p["deflection"]
    if p["tracking"]:
        reference = profiles.sine(p["amplitude"] * dq, p["frequency"], offset=dq, start=p["start"])
    else:
        reference = profiles.step(p["start"], dq)
    return {
        "mode": "deflection",
        "duration": p["duration"],
        "reference": reference,
        "stiffness": p["stiffness"],
        "wall": _wall(p),
    }


def _b13(sim: Simulator, p: dict) -> dict:
    lo, hi = sim.config["rollers.min"], sim.config["rollers.max"]
    x_soft, x_stiff = hi - 2e-5, lo + 2e-5
    f = p["frequency"]
    return {
        "mode": "gear_position",
        "duration": p["hold"] + 1.0 / f + p["start"],
        "motor2_mode": "roller",
        "stiffness": profiles.one_minus_cos(0.5 * (x_stiff - x_soft), f, offset=x_soft, start=p["start"], cycles=1.0),
    }


#: Eq. 14's proportional gain (Fig. 12 caption), Nm/rad at the gear output.
_EQ14_KP = 2500.0


def _b14(sim: Simulator, p: dict) -> dict:
    k = p["stiffness"]
    # Equal output torque in both modes (the paper's comparison): the deflection loop settles where
    # the spring torque balances its P term, tau_s(dq) = Kp (dq_ref - dq), so the reference is the
    # deflection of the wanted torque plus torque / Kp (Ki = 15 would take (Kp + k) / Ki ~ 200 s).
    dq = -(_deflection_for_torque(sim, k, p["torque"]) + p["torque"] / _EQ14_KP)
    return {
        "mode": "deflection",
        "duration": p["duration"],
        "reference": profiles.ramp(0.0, p["ramp"], 0.0, dq),
        "stiffness": profiles.sine(0.5 * p["modulation"] * k, p["frequency"], offset=p["stiffness_mean"], start=p["start"]),
        "wall": _wall(p),
    }


_WALL = {"wall_stiffness": 1e4, "wall_damping": 20.0}
_FIG14 = {
    "*": {"torque": 5.0, "modulation": 0.1, "frequency": 0.5, "start": 2.0, "duration": 4.0, "ramp": 0.5, **_WALL},
    "soft": {"stiffness": SOFT, "stiffness_mean": 1.05 * SOFT},
    "stiff": {"stiffness": STIFF, "stiffness_mean": 0.95 * STIFF},
}
_UNITS = {
    "stiffness": "Nm/rad",
    "stiffness_mean": "Nm/rad",
    "reference": "rad",
    "load": "Nm",
    "load_time": "s",
    "duration": "s",
    "start": "s",
    "hold": "s",
    "ramp": "s",
    "amplitude": "rad",
    "frequency": "Hz",
    "deflection": "rad",
    "torque": "Nm",
    "modulation": "1",
    "tracking": "bool",
    "wall_stiffness": "Nm/rad",
    "wall_damping": "Nm s/rad",
}


def _units(defaults) -> dict:
    keys = {k for d in defaults.values() for k in d}
    return {k: _UNITS[k] for k in sorted(keys)}


def _exp(name, figure, title, modes, variants, defaults, build) -> Experiment:
    return Experiment(name, figure, title, modes, variants, defaults, build, _units(defaults))


EXPERIMENTS: dict[str, Experiment] = {
    e.name: e
    for e in (
        _exp(
            "fig9",
            "Fig. 9",
            "gear-position PID (Eq. 12) at pi/2 with a load on the link after 2 s",
            ("soft", "stiff"),
            (),
            {
                "*": {"reference": math.pi / 2, "load_time": 2.0, "duration": 4.5},
                "soft": {"stiffness": SOFT, "load": 5.0},
                "stiff": {"stiffness": STIFF, "load": 15.0},
            },
            _b9,
        ),
        _exp(
            "fig10",
            "Fig. 10",
            "link-position PID (Eq. 13) at pi/2 with a load on the link",
            ("soft", "stiff"),
            (),
            {
                "*": {"reference": math.pi / 2},
                "soft": {"stiffness": SOFT, "load": 0.5, "load_time": 3.0, "duration": 4.0},
                "stiff": {"stiffness": STIFF, "load": 10.0, "load_time": 2.5, "duration": 5.0},
            },
            _b10,
        ),
        _exp(
            "fig11",
            "Fig. 11",
            "link trajectory tracking (Eq. 13), K (1 - cos(2 pi f (t - 1)))",
            ("soft", "stiff"),
            ("slow", "fast"),
            {
                "*": {"start": 1.0},
                "soft": {"stiffness": SOFT},
                "stiff": {"stiffness": STIFF},
                "slow": {"amplitude": 2 * math.pi, "frequency": 0.1, "duration": 6.0},
                "fast": {"amplitude": math.pi / 2, "frequency": 1.0, "duration": 2.5},
            },
            _b11,
        ),
        _exp(
            "fig12",
            "Fig. 12",
            "force control by the deflection PID (Eq. 14) against a wall",
            ("soft", "stiff"),
            ("regulation", "tracking"),
            {
                "*": {"start": 1.0, "duration": 4.0, "amplitude": 0.5, "frequency": 0.5, **_WALL},
                "soft": {"stiffness": SOFT, "deflection": -0.2},
                "stiff": {"stiffness": STIFF, "deflection": -0.02},
                "regulation": {"tracking": False},
                "tracking": {"tracking": True},
            },
            _b12,
        ),
        _exp(
            "fig13",
            "Fig. 13",
            "stiffness modulation at equilibrium: rollers soft -> stiff -> soft, one (1 - cos) cycle",
            (),
            ("slow", "fast"),
            {"*": {"start": 1.0, "hold": 1.0}, "slow": {"frequency": 0.1}, "fast": {"frequency": 1.0}},
            _b13,
        ),
        _exp(
            "fig14",
            "Fig. 14",
            "10 % stiffness modulation at a non-equilibrium position (5 Nm against the wall)",
            ("stiff", "soft"),
            (),
            _FIG14,
            _b14,
        ),
        _exp(
            "fig15",
            "Fig. 15",
            "energy of stiffness modulation vs the energy stored in the springs (the Fig. 14 runs)",
            ("stiff", "soft"),
            (),
            _FIG14,
            _b14,
        ),
    )
}

# (experiment, mode, variant) -> Simulator.experiment name, for the scenarios the core's tests pin.
_LEGACY = {
    ("fig9", "soft", None): "fig9_soft",
    ("fig9", "stiff", None): "fig9_stiff",
    ("fig10", "soft", None): "fig10_soft",
    ("fig10", "stiff", None): "fig10_stiff",
    ("fig12", "soft", "regulation"): "fig12_soft",
    ("fig12", "stiff", "regulation"): "fig12_stiff",
    ("fig12", "soft", "tracking"): "fig12_soft_tracking",
    ("fig12", "stiff", "tracking"): "fig12_stiff_tracking",
    ("fig13", None, "slow"): "fig13_slow",
    ("fig13", None, "fast"): "fig13_fast",
    ("fig14", "soft", None): "fig14_soft",
    ("fig14", "stiff", None): "fig14_stiff",
}
for _m in ("soft", "stiff"):
    for _v in ("slow", "fast"):
        _LEGACY[("fig11", _m, _v)] = f"fig11_{_m}_{_v}"


def names() -> list[str]:
    """The experiment names, in figure order."""
    return list(EXPERIMENTS)


def get(name: str) -> Experiment:
    """The experiment called ``name`` (:class:`~vssea.ScenarioError` naming the choices if unknown)."""
    try:
        return EXPERIMENTS[name]
    except KeyError:
        raise ScenarioError(f"unknown experiment {name!r}; one of {', '.join(EXPERIMENTS)}") from None


def resolve(name: str, mode: str | None = None, variant: str | None = None) -> tuple[Experiment, str | None, str | None]:
    """``"fig11"`` or a :data:`vssea.EXPERIMENTS` name such as ``"fig11_stiff_fast"`` -> experiment, mode, variant."""
    if name not in EXPERIMENTS:
        for (e, m, v), legacy in _LEGACY.items():
            if legacy == name:
                if (mode or m) != m or (variant or v) != v:
                    raise ScenarioError(
                        f"{name} is {EXPERIMENTS[e].label(m, v)}; it cannot take mode {mode!r} / variant {variant!r}"
                    )
                return EXPERIMENTS[e], m, v
    exp = get(name)
    mode, variant = exp._check(mode, variant)
    return exp, mode, variant


def _split(params: dict) -> tuple[dict, dict, dict]:
    """Scenario parameters, ``config.*`` changes and the simulator-level options."""
    scenario = {k: v for k, v in params.items() if not k.startswith("config.") and k not in ("spring", "seed")}
    config = {k[len("config.") :]: v for k, v in params.items() if k.startswith("config.")}
    extra = {k: params[k] for k in ("spring", "seed") if k in params}
    return scenario, config, extra


def run_kwargs(sim: Simulator, exp: Experiment, params: dict) -> dict:
    """The keyword arguments of :meth:`Simulator.run` for ``params`` (scenario keys only)."""
    scenario, _, extra = _split(params)
    kwargs = exp.build(sim, scenario)
    kwargs.update(extra)
    return kwargs


def simulator_for(params: dict, config: ActuatorConfig | None = None, base: Simulator | None = None) -> Simulator:
    """The simulator of a run: ``base`` (or a new one on ``config``) unless ``config.*`` keys change the configuration."""
    _, changes, _ = _split(params)
    if changes and base is not None and hasattr(base, "backend"):
        raise ScenarioError(
            f"config.* changes ({', '.join(sorted(changes))}) cannot be applied on a device: its actuator is what it is; "
            "run them on a Simulator"
        )
    if changes:
        cfg = (base.config if base is not None else config or ActuatorConfig.paper_prototype()).replace(changes)
        return Simulator(cfg)
    if base is not None:
        return base
    return Simulator(config)


def run(
    name: str,
    mode: str | None = None,
    variant: str | None = None,
    *,
    simulator: Simulator | None = None,
    config: ActuatorConfig | None = None,
    **overrides,
):
    """Run experiment ``name`` in ``mode`` / ``variant`` (defaults: the first of each) with the paper's
    parameters changed by ``overrides``; returns a :class:`vssea.results.Run`.

    ``simulator`` reuses a simulator (and its torque map) across runs; a
    :class:`vssea.device.Device` runs the same experiment through the real-time runner on its
    backend (the in-process simulation, a UDP device, a Python driver) and the :class:`Run` then
    holds the device's run-log channels, with the timing channels (:meth:`vssea.device.DeviceResult.to_run`).
    Raises :class:`~vssea.ScenarioError` for an unknown experiment, mode, variant or parameter
    (and for ``config.*`` changes on a device).
    """
    from .results import Run

    exp, mode, variant = resolve(name, mode, variant)
    params = exp.params(mode, variant, **overrides)
    sim = simulator_for(params, config, simulator)
    result = sim.run(**run_kwargs(sim, exp, params))
    return Run.from_sim(result, sim.config, experiment=exp.name, mode=mode, variant=variant, params=params)
