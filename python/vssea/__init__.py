"""vssea: design, simulation and real-time control of a Variable Stiffness Series Elastic Actuator.

The physics lives in the Rust core (``vssea._core``); this package is a thin layer over it.
SI units and radians throughout.
"""

from __future__ import annotations

from . import analysis, design, device, elastica, experiments, identification, mass, protocol, results, sweep
from ._core import ActuatorConfig, ConfigError, ElasticaError, MapError, Pid, VsseaError
from ._core import __version__ as _core_version
from .device import CalibrationError, DeviceConfig, DeviceConfigError
from .identification import Identification, IdentificationError, identify
from .mechanics import TorqueMap, Vsam
from .results import ResultFileError, Run
from .simulation import CHANNELS, EXPERIMENTS, BatchResult, ScenarioError, SimResult, Simulator, batch, grid, profiles

__version__ = _core_version

__all__ = [
    "CHANNELS",
    "EXPERIMENTS",
    "ActuatorConfig",
    "BatchResult",
    "CalibrationError",
    "ConfigError",
    "DeviceConfig",
    "DeviceConfigError",
    "ElasticaError",
    "Identification",
    "IdentificationError",
    "MapError",
    "Pid",
    "ResultFileError",
    "Run",
    "ScenarioError",
    "SimResult",
    "Simulator",
    "TorqueMap",
    "Vsam",
    "VsseaError",
    "analysis",
    "batch",
    "design",
    "device",
    "elastica",
    "experiments",
    "grid",
    "identification",
    "identify",
    "mass",
    "protocol",
    "results",
    "profiles",
    "sweep",
    "__version__",
]
