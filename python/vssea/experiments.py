"""The paper's experiments (Section IV, Figs. 9-15) as named, parameterized experiments.

An experiment is plain data: a name (``"fig9"`` ... ``"fig15"``), the modes it runs in (``"soft"``,
``"stiff"``), its variants (``"slow"`` / ``"fast"``, ``"regulation"`` / ``"tracking"``) and a table of
parameters whose defaults are the paper's. :func:`run` turns ``(name, mode, variant, overrides)``
into a :meth:`Simulator.run <vssea.Simulator.run>` call and returns a :class:`~vssea.results.Run`
(named channels with units, the parameters, the configuration, the software version and the seed).

The table is the core's (``vssea_core::sim::experiments``): the figures, titles, modes, variants,
defaults and units, and the scenario each panel runs. This module, :meth:`Simulator.experiment
<vssea.Simulator.experiment>` (whose flat names such as ``"fig11_stiff_fast"`` are panels of it) and
the Rust tests all read that one table.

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

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from . import _core
from ._core import ActuatorConfig, ScenarioError
from .simulation import Simulator, _experiment_kwargs

if TYPE_CHECKING:
    from .results import Run

__all__ = ["EXPERIMENTS", "Experiment", "get", "names", "resolve", "run", "run_kwargs"]

# Keys of a run that are not scenario parameters: the configuration, the spring model, the seed.
_EXTRA = ("spring", "seed")


def _is_extra(key: str) -> bool:
    return key.startswith("config.") or key in _EXTRA


@dataclass(frozen=True)
class Experiment:
    """One of the paper's experiments: what it shows, its modes, variants and parameters (a view of
    the core's table, ``vssea_core::sim::experiments``)."""

    name: str
    figure: str
    title: str
    modes: tuple[str, ...]
    """Modes it runs in (``()`` when the mode does not apply, as in Fig. 13)."""
    variants: tuple[str, ...]
    """Variants (``()`` when there is one scenario per mode)."""
    defaults: Mapping[str, Mapping[str, object]]
    """Parameter defaults (the paper's) by ``"mode/variant"`` key; ``"*"`` holds the common ones."""
    units: Mapping[str, str] = field(default_factory=dict)
    """Parameter -> unit."""
    needs_map: bool = False
    """Whether the scenario is chosen from the torque map (Fig. 14's deflection for 5 Nm)."""

    def panels(self) -> list[tuple[str | None, str | None]]:
        """Every ``(mode, variant)`` the paper shows, in the paper's panel order."""
        modes = self.modes or (None,)
        variants = self.variants or (None,)
        return [(m, v) for m in modes for v in variants]

    def params(self, mode: str | None = None, variant: str | None = None, **overrides) -> dict:
        """The parameters of one panel: the paper's defaults with ``overrides`` applied.

        ``config.<field>``, ``spring`` and ``seed`` pass through (they change the run, not the
        scenario); any other key must be a parameter of the panel, of its kind."""
        scenario = {k: v for k, v in overrides.items() if not _is_extra(k)}
        try:
            _, _, _, p = _core.experiment_params(self.name, mode, variant, scenario)
        except ScenarioError as e:
            if "unknown parameter" in str(e):
                raise ScenarioError(f"{e}, seed, spring, config.<field>") from None
            raise
        p.update({k: v for k, v in overrides.items() if _is_extra(k)})
        return p

    def label(self, mode: str | None, variant: str | None) -> str:
        """``fig11/stiff/fast``: the panel's name in file names and reports."""
        return "/".join(x for x in (self.name, mode, variant) if x)


EXPERIMENTS: dict[str, Experiment] = {
    e["name"]: Experiment(
        e["name"], e["figure"], e["title"], e["modes"], e["variants"], e["defaults"], e["units"], e["needs_map"]
    )
    for e in _core.experiment_table()
}
"""The paper's experiments by name (``fig9`` ... ``fig15``), in figure order."""

#: The flat panel names (:data:`vssea.EXPERIMENTS`): name -> (experiment, mode, variant).
PANELS: dict[str, tuple[str, str | None, str | None]] = {n: (e, m, v) for n, e, m, v, _ in _core.experiment_panels()}


def names() -> list[str]:
    """The experiment names, in figure order."""
    return list(EXPERIMENTS)


def get(name: str) -> Experiment:
    """The experiment called ``name`` (:class:`~vssea.ScenarioError` naming the choices if unknown)."""
    try:
        return EXPERIMENTS[name]
    except KeyError:
        raise ScenarioError(f'unknown experiment "{name}"; one of {", ".join(EXPERIMENTS)}') from None


def resolve(name: str, mode: str | None = None, variant: str | None = None) -> tuple[Experiment, str | None, str | None]:
    """``"fig11"`` or a :data:`vssea.EXPERIMENTS` name such as ``"fig11_stiff_fast"`` -> experiment, mode, variant."""
    exp, mode, variant, _ = _core.experiment_params(name, mode, variant, None)
    return EXPERIMENTS[exp], mode, variant


def _split(params: dict) -> tuple[dict, dict, dict]:
    """Scenario parameters, ``config.*`` changes and the simulator-level options."""
    scenario = {k: v for k, v in params.items() if not _is_extra(k)}
    config = {k[len("config.") :]: v for k, v in params.items() if k.startswith("config.")}
    extra = {k: params[k] for k in _EXTRA if k in params}
    return scenario, config, extra


def run_kwargs(sim: Simulator, exp: Experiment, params: dict, mode: str | None = None, variant: str | None = None) -> dict:
    """The keyword arguments of :meth:`Simulator.run` for ``params`` (what :meth:`Experiment.params`
    gives for ``mode`` / ``variant``; with every parameter given, the panel only selects defaults)."""
    scenario, _, extra = _split(params)
    kwargs = _experiment_kwargs(sim, exp.name, mode, variant, scenario)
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
    **overrides: Any,
) -> Run:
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
    result = sim.run(**run_kwargs(sim, exp, params, mode, variant))
    return Run.from_sim(result, sim.config, experiment=exp.name, mode=mode, variant=variant, params=params)
