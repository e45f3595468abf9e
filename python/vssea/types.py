"""The names vssea takes, as ``Literal`` types: a misspelt mode or experiment is a type error.

``Simulator.run("link_positon", ...)`` is caught by mypy or an IDE before it runs (at run time
the core still refuses it with a :class:`~vssea.ScenarioError` naming the allowed values). Each
alias lists exactly what the Rust core accepts; ``tests/test_types.py`` checks every one against
the core (the scenario spec's enums, the experiment table, the profile kinds), so the two cannot
drift apart. Use them in your own annotations::

    from vssea.types import Mode

    def settle(sim: vssea.Simulator, mode: Mode) -> float: ...
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal, TypeAlias, TypedDict

from numpy.typing import ArrayLike

__all__ = [
    "Clock",
    "CurrentLimit",
    "Derivative",
    "ExperimentMode",
    "ExperimentName",
    "ExperimentVariant",
    "Gains",
    "GainsArg",
    "Initial",
    "LeafProfileKind",
    "LinearSpring",
    "Mode",
    "Motor2Mode",
    "MotorModel",
    "PanelName",
    "PlantOptions",
    "ProfileArg",
    "ProfileKind",
    "RunArgs",
    "ScenarioOptions",
    "SensorOptions",
    "SpringModel",
    "SpringName",
    "ValidityReason",
    "Wall",
    "WallSide",
]

Mode: TypeAlias = Literal["off", "torque", "gear_position", "link_position", "deflection", "current"]
"""What motor 1 regulates: zero current; open-loop torque (Nm at the gear output); the gear angle
(Eq. 12), the link angle (Eq. 13) or the deflection ``q_l - q_g`` (Eq. 14), rad; or the motor
current set-point itself, A (the reference sent unchanged: a replay of recorded currents)."""

Motor2Mode: TypeAlias = Literal["off", "stiffness", "roller", "stiffness_at_deflection", "current"]
"""What motor 2 regulates: zero current; the zero-deflection stiffness (Nm/rad); the roller
position ``x_r`` (m); the local stiffness at the measured deflection (Nm/rad); or its current
set-point, A (a replay of recorded currents)."""

Derivative: TypeAlias = Literal["on_error", "on_measurement"]
"""A PID's derivative source: ``Kd (r_dot - y_dot)`` (the paper's Eqs. 12-14) or ``-Kd y_dot``."""

SpringName: TypeAlias = Literal["map", "sdm", "sdm_eq11"]
"""The named spring models: the torque map of the large deflection model; Eq. 8 with the
conservative axial force; Eq. 8 with Eq. 11's axial force."""


class LinearSpring(TypedDict):
    """A linear torsion spring with no axial force: ``{"linear": k}``, k in Nm/rad."""

    linear: float


SpringModel: TypeAlias = SpringName | LinearSpring | float
"""A spring model: a name, ``{"linear": k}`` or a number ``k`` (a linear spring, Nm/rad)."""

MotorModel: TypeAlias = Literal["current_source", "electrical"]
"""How the drivers turn a current set-point into motor current: an ideal current source, or the
motor as an electrical machine behind its driver (current loop, supply voltage, back-EMF; the
default)."""

CurrentLimit: TypeAlias = Literal["none", "peak", "peak_then_continuous"]
"""The drivers' current limit model: none (analysis only); the peak current; the peak, then the
continuous current once the I^2 t estimate exceeds it (the default)."""

WallSide: TypeAlias = Literal["above", "below"]
"""Which side of its angle a wall pushes back from."""

ProfileKind: TypeAlias = Literal["constant", "step", "ramp", "sine", "one_minus_cos", "samples"]
"""The kinds of time profile (:class:`vssea.profiles`)."""

Clock: TypeAlias = Literal["wall", "stepped"]
"""A run's clock: real time on absolute deadlines, or virtual time in lockstep with the device."""

LeafProfileKind: TypeAlias = Literal["uniform", "tapered", "stepped", "table"]
"""The leaf profiles of ``ActuatorConfig.with_leaf_profile``."""

ValidityReason: TypeAlias = Literal["valid", "roller off the leaf end", "bending stress above yield", "past the torque peak"]
"""Why a large-deflection point is (in)valid (``Vsam.ldm(...).reason``)."""

ExperimentName: TypeAlias = Literal["fig9", "fig10", "fig11", "fig12", "fig13", "fig14", "fig15"]
"""The paper's experiments (Section IV, Figs. 9-15)."""

PanelName: TypeAlias = Literal[
    "fig9_soft",
    "fig9_stiff",
    "fig10_stiff",
    "fig10_soft",
    "fig11_stiff_slow",
    "fig11_soft_slow",
    "fig11_stiff_fast",
    "fig11_soft_fast",
    "fig12_soft",
    "fig12_stiff",
    "fig12_soft_tracking",
    "fig12_stiff_tracking",
    "fig13_slow",
    "fig13_fast",
    "fig14_soft",
    "fig14_stiff",
]
"""Every panel of Figs. 9-14 under its flat name (:data:`vssea.EXPERIMENTS`)."""

ExperimentMode: TypeAlias = Literal["soft", "stiff"]
"""The stiffness setting an experiment runs at: 21 or 985 Nm/rad (paper, Section IV)."""

ExperimentVariant: TypeAlias = Literal["slow", "fast", "regulation", "tracking"]
"""An experiment's variants (Fig. 11 and 13: slow / fast; Fig. 12: regulation / tracking)."""


# ---------------------------------------------------------------------------------------------
# The keyword arguments of Simulator.run (the fields of the core's scenario spec,
# vssea_core::sim::spec::ScenarioSpec): every key optional, unknown keys a type error.

ProfileArg: TypeAlias = float | Mapping[str, Any] | ArrayLike
"""A reference, stiffness schedule or load: a number (constant), a :class:`vssea.profiles` dict,
or a 1-D array of one value per control tick."""


class Gains(TypedDict):
    """PID gains, referred to the output the loop drives: ``kp`` Nm/rad, ``ki`` Nm/(rad s),
    ``kd`` Nm s/rad for motor 1 (torque at the gear output); the same units on the motor-2 angle."""

    kp: float
    ki: float
    kd: float


GainsArg: TypeAlias = Gains | tuple[float, float, float]
"""Gains as ``{"kp", "ki", "kd"}`` or a ``(kp, ki, kd)`` triple."""


class _WallRequired(TypedDict):
    angle: float
    stiffness: float
    damping: float


class Wall(_WallRequired, total=False):
    """A spring-damper wall on the link, acting only in contact: ``angle`` rad, ``stiffness``
    Nm/rad, ``damping`` Nm s/rad, ``side`` (default ``"above"``: it blocks ``q_l > angle``)."""

    side: WallSide


class Initial(TypedDict, total=False):
    """The initial state, at rest: ``gear`` and ``link`` angles, rad (default 0), ``roller``
    position, m from the clamp (default: where the motor-2 reference at ``t = 0`` puts it)."""

    gear: float
    link: float
    roller: float


class SensorOptions(TypedDict, total=False):
    """Sensor options: ``velocity_cutoff`` Hz (default 50; ``float("inf")``: raw backward
    difference), ``angle_noise`` encoder counts (standard deviation before quantization, default
    0), ``current_noise`` A (default 0), ``seed`` of the noise (default 0)."""

    velocity_cutoff: float
    angle_noise: float
    current_noise: float
    seed: int


class PlantOptions(TypedDict, total=False):
    """Plant model options (defaults in brackets): ``friction_speed`` rad/s at the motor shafts (1,
    the Coulomb terms' regularisation), ``link_friction_speed`` rad/s (0.1, the link's and the
    relative friction's), ``gear_load_smoothing`` Nm (1, the width of the transmitted torque's
    smoothed magnitude in the gear's loss), ``motor_model`` (``"electrical"``),
    ``deflection_stop_stiffness`` Nm/rad (2e4), ``deflection_stop_damping``
    Nm s/rad (250), ``roller_stop_stiffness`` N/m (1e8), ``roller_stop_damping`` N s/m (2e5),
    ``current_limit`` (``"peak_then_continuous"``), ``thermal_time_constant`` s (170, of the
    drivers' I^2 t estimate), ``speed_limit`` (False: whether the drivers fade the current beyond
    the motors' maximum speed)."""

    friction_speed: float
    link_friction_speed: float
    gear_load_smoothing: float
    motor_model: MotorModel
    deflection_stop_stiffness: float
    deflection_stop_damping: float
    roller_stop_stiffness: float
    roller_stop_damping: float
    current_limit: CurrentLimit
    thermal_time_constant: float
    speed_limit: bool


class ScenarioOptions(TypedDict, total=False):
    """The scenario's other fields (``**options`` of :meth:`vssea.Simulator.run`): ``dt`` s (1e-3),
    ``substeps`` (RK4 steps per period, 10), ``output_limit`` / ``integral_limit`` Nm at the gear
    output (motor 1's PID saturation and integral clamp), ``derivative``, ``motor2_mode``
    (``"stiffness"``), ``motor2_gains``, ``motor2_output_limit`` / ``motor2_integral_limit`` Nm,
    ``motor2_derivative``, ``initial`` and ``plant``."""

    dt: float
    substeps: int
    output_limit: float
    integral_limit: float
    derivative: Derivative
    motor2_mode: Motor2Mode
    motor2_gains: GainsArg
    motor2_output_limit: float
    motor2_integral_limit: float
    motor2_derivative: Derivative
    initial: Initial
    plant: PlantOptions


class RunArgs(ScenarioOptions, total=False):
    """Every keyword argument of :meth:`vssea.Simulator.run`: what
    :meth:`~vssea.Simulator.experiment` takes as overrides."""

    mode: Mode
    duration: float
    reference: ProfileArg | None
    stiffness: ProfileArg | None
    load: ProfileArg | None
    motor1_disturbance: ProfileArg | None
    motor2_disturbance: ProfileArg | None
    wall: Wall | None
    gains: GainsArg | None
    seed: int | None
    spring: SpringModel | None
    sensors: SensorOptions | None
