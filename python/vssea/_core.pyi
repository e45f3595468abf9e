# Type stubs of the extension module vssea._core (crates/vssea-py). Signatures only: the
# documentation of every class and function is its Rust `///` comment, which PyO3 makes its
# `__doc__` (what `help()` and the API reference show), so the two cannot drift; a test checks
# that this file holds no docstrings. `python -m mypy.stubtest vssea._core` (run by the tests)
# checks that this file names exactly what the module registers, with the same parameters.
#
# Arrays cross the binding as contiguous 1-D float64 numpy arrays (anything else is refused with
# a ValueError or TypeError); the Python layer (vssea.mechanics, vssea.elastica) broadcasts.

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, ClassVar, Final, Protocol, TypedDict, final, type_check_only

import numpy as np
from numpy.typing import NDArray

from vssea.types import (
    Clock,
    Derivative,
    ExperimentMode,
    ExperimentName,
    ExperimentVariant,
    LeafProfileKind,
    PanelName,
    ValidityReason,
)

_F64 = NDArray[np.float64]
_StrPath = str | os.PathLike[str]
_Value = float | bool

__all__ = [
    "__version__",
    "VsseaError",
    "ConfigError",
    "MapError",
    "ElasticaError",
    "ScenarioError",
    "DeviceConfigError",
    "ProtocolError",
    "CalibrationError",
    "LDM_FIELDS",
    "ActuatorConfig",
    "Vsam",
    "TorqueMap",
    "tip_load",
    "load_for_deflection",
    "roller_contact",
    "roller_u_max",
    "validity_reasons",
    "CHANNELS",
    "FAULT_NAMES",
    "MAX_TICKS",
    "run_scenario",
    "run_batch",
    "SOFT",
    "STIFF",
    "experiment_table",
    "experiment_panels",
    "experiment_parameters",
    "experiment_params",
    "experiment_spec",
    "deflection_for_torque",
    "Pid",
    "PROTOCOL_VERSION",
    "FRAME_MAGIC",
    "FRAME_HEADER_LEN",
    "FRAME_CRC_LEN",
    "MAX_FRAME_LEN",
    "CURRENT_BOUND",
    "DEFAULT_WATCHDOG_US",
    "FRAME_TYPES",
    "DEVICE_STATUS_BITS",
    "COMMAND_FLAG_BITS",
    "encode_frame",
    "decode_frame",
    "EmulatorHandle",
    "SimulatedActuator",
    "RUN_CHANNELS",
    "SAFETY_FAULTS",
    "run_device",
    "calibrate_device",
    "StopFlag",
    "default_limits",
    "default_calibration",
    "default_homing",
    "homing_settings",
    "DeviceConfig",
]

__version__: Final[str]

# ---------------------------------------------------------------------------------------------
# Errors (crates/vssea-py/src/errors.rs)

class VsseaError(ValueError): ...
class ConfigError(VsseaError): ...
class MapError(VsseaError): ...
class ElasticaError(VsseaError): ...
class ScenarioError(VsseaError): ...
class DeviceConfigError(ConfigError): ...
class ProtocolError(VsseaError): ...

class CalibrationError(VsseaError):
    name: str

# ---------------------------------------------------------------------------------------------
# Configuration, elastica, mechanism, torque maps (crates/vssea-py/src/lib.rs)

LDM_FIELDS: Final[list[str]]

@final
class ActuatorConfig:
    @staticmethod
    def paper_prototype() -> ActuatorConfig: ...
    @staticmethod
    def from_toml_string(text: str) -> ActuatorConfig: ...
    @staticmethod
    def from_toml(path: _StrPath) -> ActuatorConfig: ...
    def to_toml_string(self, comments: bool = False) -> str: ...
    def to_toml(self, path: _StrPath) -> None: ...
    @staticmethod
    def fields() -> list[tuple[str, str, float, float, bool]]: ...
    def __getitem__(self, key: str, /) -> float: ...
    def replace(self, changes: dict[str, float]) -> ActuatorConfig: ...
    def validate(self) -> None: ...
    @property
    def eta(self) -> float: ...
    @property
    def peak_output_torque(self) -> float: ...
    @property
    def max_output_speed(self) -> float: ...
    @property
    def leaf_rigidity(self) -> float: ...
    @property
    def leaf_volume(self) -> float: ...
    @property
    def leaf_profile(self) -> dict[str, Any]: ...
    def with_leaf_profile(
        self,
        kind: LeafProfileKind,
        *,
        width_tip: float | None = None,
        thickness_tip: float | None = None,
        end: Sequence[float] | None = None,
        width: Sequence[float] | None = None,
        thickness: Sequence[float] | None = None,
        s: Sequence[float] | None = None,
        rigidity: Sequence[float] | None = None,
    ) -> ActuatorConfig: ...
    def __eq__(self, value: object, /) -> bool: ...
    __hash__: ClassVar[None]  # type: ignore[assignment]

def tip_load(alpha: _F64, beta: _F64) -> tuple[_F64, _F64, _F64, _F64]: ...
def load_for_deflection(y: _F64, beta: _F64) -> _F64: ...
def roller_contact(y_over_x: _F64) -> tuple[_F64, _F64, _F64]: ...
def roller_u_max() -> float: ...
def validity_reasons() -> list[ValidityReason]: ...

@final
class Vsam:
    def __new__(cls, config: ActuatorConfig) -> Vsam: ...
    @property
    def roller_limits(self) -> tuple[float, float]: ...
    def stiffness_range(self) -> tuple[float, float]: ...
    @property
    def is_shooting(self) -> bool: ...
    def zero_deflection_stiffness(self, x_r: _F64) -> _F64: ...
    def roller_for_stiffness(self, k: _F64) -> _F64: ...
    def sdm(self, x_r: _F64, q: _F64) -> tuple[_F64, _F64, _F64, _F64]: ...
    def sdm_motor2_torque_eq11(self, x_r: _F64, q: _F64) -> _F64: ...
    def ldm(self, x_r: _F64, q: _F64) -> tuple[dict[str, _F64], NDArray[np.uint8]]: ...
    def safe_deflection(self, x_r: _F64) -> tuple[_F64, NDArray[np.uint8]]: ...
    @property
    def eta(self) -> float: ...

@final
class TorqueMap:
    @staticmethod
    def build(config: ActuatorConfig, nx: int | None = None, nq: int | None = None, q_max: float | None = None) -> TorqueMap: ...
    @staticmethod
    def load(path: _StrPath, config: ActuatorConfig | None = None) -> TorqueMap: ...
    def save(self, path: _StrPath) -> None: ...
    @property
    def config(self) -> ActuatorConfig: ...
    @property
    def grid(self) -> tuple[float, float, int, float, int]: ...
    def lookup(self, x_r: _F64, q: _F64) -> tuple[_F64, _F64, _F64, int]: ...
    def lookup_point(self, x_r: float, q: float) -> tuple[float, float, float, bool]: ...
    def energy(self, x_r: _F64, q: _F64) -> _F64: ...
    def roller_for_stiffness(self, k: _F64) -> _F64: ...
    def zero_deflection_stiffness(self, x_r: _F64) -> _F64: ...
    def safe_deflection(self, x_r: _F64) -> _F64: ...

# ---------------------------------------------------------------------------------------------
# Scenarios (crates/vssea-py/src/sim.rs)

CHANNELS: Final[list[tuple[str, str, str]]]
FAULT_NAMES: Final[list[tuple[str, int]]]
MAX_TICKS: Final[int]

@type_check_only
class _ScenarioSummary(TypedDict):
    ticks: int
    faults: int
    fault_names: list[str]
    final_state: dict[str, float]

def run_scenario(
    config: ActuatorConfig,
    map: TorqueMap | None,
    spec: str,
    samples: dict[str, _F64] | None = None,
    record: str | None = None,
) -> tuple[_F64, _F64, _ScenarioSummary]: ...
def run_batch(
    jobs: list[tuple[ActuatorConfig, TorqueMap | None, str, dict[str, _F64] | None]],
    record: str | None = None,
    threads: int = 0,
    lanes: int = 4,
) -> tuple[_F64, list[int], _F64, list[_ScenarioSummary]]: ...

# ---------------------------------------------------------------------------------------------
# The paper's experiments (crates/vssea-py/src/experiments.rs)

SOFT: Final[float]
STIFF: Final[float]

@type_check_only
class _ExperimentRow(TypedDict):
    name: ExperimentName
    figure: str
    title: str
    modes: tuple[ExperimentMode, ...]
    variants: tuple[ExperimentVariant, ...]
    defaults: dict[str, dict[str, _Value]]
    needs_map: bool
    units: dict[str, str]

def experiment_table() -> list[_ExperimentRow]: ...
def experiment_panels() -> list[tuple[PanelName, ExperimentName, ExperimentMode | None, ExperimentVariant | None, str]]: ...
def experiment_parameters() -> list[tuple[str, str, str]]: ...
def experiment_params(
    name: ExperimentName | PanelName,
    mode: ExperimentMode | None = None,
    variant: ExperimentVariant | None = None,
    overrides: dict[str, _Value] | None = None,
) -> tuple[ExperimentName, ExperimentMode | None, ExperimentVariant | None, dict[str, _Value]]: ...
def experiment_spec(
    config: ActuatorConfig,
    map: TorqueMap | None,
    name: ExperimentName | PanelName,
    mode: ExperimentMode | None = None,
    variant: ExperimentVariant | None = None,
    params: dict[str, _Value] | None = None,
) -> str: ...
def deflection_for_torque(config: ActuatorConfig, map: TorqueMap, stiffness: float, torque: float) -> float: ...

# ---------------------------------------------------------------------------------------------
# The PID (crates/vssea-py/src/control.rs)

@final
class Pid:
    def __new__(
        cls,
        kp: float,
        ki: float,
        kd: float,
        output_limit: float = ...,
        integral_limit: float = ...,
        derivative: Derivative = "on_error",
    ) -> Pid: ...
    def update(self, r: float, y: float, y_rate: float, dt: float, r_rate: float = 0.0) -> float: ...
    def update_terms(
        self, r: float, y: float, y_rate: float, dt: float, r_rate: float = 0.0
    ) -> tuple[float, float, float, float, bool]: ...
    def reset(self) -> None: ...
    @property
    def integral(self) -> float: ...

# ---------------------------------------------------------------------------------------------
# Wire frames (crates/vssea-py/src/device/frames.rs)

PROTOCOL_VERSION: Final[int]
FRAME_MAGIC: Final[bytes]
FRAME_HEADER_LEN: Final[int]
FRAME_CRC_LEN: Final[int]
MAX_FRAME_LEN: Final[int]
CURRENT_BOUND: Final[float]
DEFAULT_WATCHDOG_US: Final[int]
FRAME_TYPES: Final[list[tuple[str, int, int]]]
DEVICE_STATUS_BITS: Final[list[tuple[str, int]]]
COMMAND_FLAG_BITS: Final[list[tuple[str, int]]]

def encode_frame(frame: dict[str, Any], key: str | None = None) -> bytes: ...
def decode_frame(data: bytes, key: str | None = None) -> dict[str, Any]: ...

# ---------------------------------------------------------------------------------------------
# Backends, the emulator, runs and calibration (crates/vssea-py/src/device/)

@type_check_only
class _DriverLike(Protocol):
    def read(self, counts: NDArray[np.int64], currents: _F64, /) -> int | None: ...
    def write(self, currents: _F64, enable: bool, /) -> None: ...

# "sim", a UDP device {"address", "read_timeout", "key", "watchdog_timeout_us"} or a driver.
_Backend = str | dict[str, Any] | _DriverLike

@final
class EmulatorHandle:
    def __new__(
        cls,
        config: ActuatorConfig,
        map: TorqueMap | None,
        spec: str,
        address: str,
        watchdog_us: int,
        command_window_us: int,
        seconds: float | None = None,
        sensor_faults: dict[str, float] | None = None,
        command_faults: dict[str, float] | None = None,
        encoder_offset: Sequence[int] | None = None,
        hold_until_enabled: bool = False,
        realtime_priority: int | None = None,
        clock: Clock = "wall",
        peer_timeout: float = 10.0,
        session_timeout: float = 0.5,
        key: str | None = None,
    ) -> EmulatorHandle: ...
    @property
    def address(self) -> str: ...
    def stop(self) -> None: ...
    def wait(self, timeout: float = 0.0) -> bool: ...
    def result(self) -> dict[str, Any] | None: ...

@final
class SimulatedActuator:
    def __new__(cls, config: ActuatorConfig, map: TorqueMap | None, spec: str) -> SimulatedActuator: ...
    def read(self, counts: NDArray[np.int64], currents: _F64) -> None: ...
    def write(self, currents: _F64, enable: bool) -> None: ...
    @property
    def ticks(self) -> int: ...
    def state(self) -> dict[str, float]: ...

@final
class StopFlag:
    def __new__(cls) -> StopFlag: ...
    def set(self) -> None: ...
    def is_set(self) -> bool: ...

RUN_CHANNELS: Final[list[tuple[str, str, str]]]
SAFETY_FAULTS: Final[list[tuple[int, str, str]]]

def run_device(
    config: ActuatorConfig,
    map: TorqueMap | None,
    spec: str,
    backend: _Backend,
    calibration: dict[str, Any] | None = None,
    clock: Clock = "wall",
    spin_us: float = 100.0,
    limits: dict[str, Any] | None = None,
    max_consecutive_overruns: int | None = None,
    observer: Callable[[_F64], object] | None = None,
    interval: float = 0.05,
    stop: StopFlag | None = None,
    realtime_priority: int | None = None,
    peer_timeout: float = 10.0,
    wire_precision: bool = False,
) -> tuple[_F64, dict[str, Any], BaseException | None]: ...
def calibrate_device(
    config: ActuatorConfig,
    backend: _Backend,
    calibration: dict[str, Any] | None = None,
    homing: dict[str, Any] | None = None,
    dt: float = 1e-3,
    clock: Clock = "wall",
    world: str | None = None,
    map: TorqueMap | None = None,
    encoder_offset: Sequence[int] | None = None,
    stop: StopFlag | None = None,
    interval: float = 0.05,
    limits: dict[str, Any] | None = None,
    peer_timeout: float = 10.0,
    observer: Callable[[_F64], object] | None = None,
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]: ...

# ---------------------------------------------------------------------------------------------
# Device configuration files (crates/vssea-py/src/device/config.rs)

def default_limits(config: ActuatorConfig, dt: float) -> dict[str, Any]: ...
def default_calibration(config: ActuatorConfig) -> dict[str, Any]: ...
def default_homing() -> dict[str, Any]: ...
def homing_settings(changes: dict[str, Any] | None = None) -> dict[str, Any]: ...

@final
class DeviceConfig:
    def __new__(
        cls,
        address: str,
        *,
        actuator: ActuatorConfig | None = None,
        actuator_file: str | None = None,
        period_us: int = 1000,
        read_timeout_us: int = 800,
        watchdog_timeout_us: int | None = None,
        key: str | None = None,
        key_file: str | None = None,
        calibration: dict[str, Any] | None = None,
        limits: dict[str, Any] | None = None,
        homing: dict[str, Any] | None = None,
        base_dir: _StrPath | None = None,
    ) -> DeviceConfig: ...
    @staticmethod
    def from_toml(path: _StrPath) -> DeviceConfig: ...
    @staticmethod
    def from_toml_string(text: str, base_dir: _StrPath | None = None) -> DeviceConfig: ...
    def to_toml_string(self) -> str: ...
    def to_toml(self, path: _StrPath | None = None) -> Path: ...
    @property
    def path(self) -> Path | None: ...
    @property
    def base_dir(self) -> Path: ...
    @property
    def actuator_file(self) -> str | None: ...
    @property
    def actuator(self) -> ActuatorConfig | None: ...
    @property
    def link(self) -> dict[str, Any]: ...
    @link.setter
    def link(self, value: dict[str, Any]) -> None: ...
    @property
    def calibration(self) -> dict[str, Any] | None: ...
    @calibration.setter
    def calibration(self, value: dict[str, Any] | None) -> None: ...
    @property
    def limits(self) -> dict[str, Any] | None: ...
    @limits.setter
    def limits(self, value: dict[str, Any] | None) -> None: ...
    @property
    def homing(self) -> dict[str, Any] | None: ...
    @homing.setter
    def homing(self, value: dict[str, Any] | None) -> None: ...
    def resolve(self) -> dict[str, Any]: ...
    def __eq__(self, value: object, /) -> bool: ...
    __hash__: ClassVar[None]  # type: ignore[assignment]
