"""The variable stiffness mechanism (VSAM) and its precomputed torque maps.

Units: roller position ``x_r`` in m (from the leaf clamp, ``x_r = eta q_m2``), deflection
``q = q_l - q_g`` in rad, torques in Nm, stiffness in Nm/rad, forces in N, energy in J, stress in Pa.
Every method takes scalars or numpy arrays (broadcast) and returns the same shape.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from . import _core
from ._arrays import flat, shaped

__all__ = ["Vsam", "TorqueMap", "LdmResult", "Lookup", "VALIDITY_REASONS"]

#: Reason strings indexed by the validity code of :class:`LdmResult`.
VALIDITY_REASONS: tuple[str, ...] = tuple(_core.validity_reasons())


@dataclass(frozen=True)
class LdmResult:
    """Large deflection model at each point (arrays, or floats for scalar input)."""

    torque: float | np.ndarray
    """Spring torque tau_s, Nm (odd in q)."""
    stiffness: float | np.ndarray
    """d tau_s / dq, Nm/rad."""
    dtorque_dx: float | np.ndarray
    """d tau_s / d x_r, Nm/m."""
    axial_force: float | np.ndarray
    """Total axial roller force, N (positive toward the free end)."""
    daxial_dq: float | np.ndarray
    """d axial_force / dq, N/rad."""
    daxial_dx: float | np.ndarray
    """d axial_force / d x_r, N/m."""
    motor2_torque: float | np.ndarray
    """Torque motor 2 must apply to hold the rollers, -eta * axial_force, Nm."""
    lateral_force: float | np.ndarray
    """Lateral force of one leaf on its roller, N."""
    arc_length: float | np.ndarray
    """Arc length from the clamp to the contact, m."""
    contact_angle: float | np.ndarray
    """Leaf slope at the contact, rad."""
    stress: float | np.ndarray
    """Peak bending stress along the leaf, Pa (at the clamp for a uniform leaf)."""
    energy: float | np.ndarray
    """Elastic energy in all leaves, J."""
    valid: bool | np.ndarray
    """Inside the safe working range."""
    reason: str | np.ndarray
    """``"valid"``, ``"roller off the leaf end"``, ``"bending stress above yield"`` or ``"past the torque peak"``."""


@dataclass(frozen=True)
class Lookup:
    """Torque-map lookup result."""

    torque: float | np.ndarray
    """Spring torque, Nm."""
    stiffness: float | np.ndarray
    """d torque / dq of the interpolant, Nm/rad."""
    motor2_torque: float | np.ndarray
    """Motor-2 hold torque, Nm."""
    n_outside: int
    """How many points were outside the grid (x_r clamped to the travel, |q| > q_max extended linearly)."""


def _reasons(codes: np.ndarray) -> np.ndarray:
    return np.asarray(VALIDITY_REASONS, dtype=object)[codes]


class Vsam:
    """The mechanism of an :class:`~vssea.ActuatorConfig`: SDM (Eqs. 8, 9, 11) and LDM.

    A uniform leaf (the default ``leaf.profile``) is solved in closed form; any other profile
    (``ActuatorConfig.with_leaf_profile``) by the core's shooting solver (docs/mechanics.md,
    section 7), and its SDM is Eq. 8 with the profile's zero-deflection stiffness."""

    def __init__(self, config: _core.ActuatorConfig) -> None:
        self._raw = _core.Vsam(config)
        self.config = config

    @property
    def roller_limits(self) -> tuple[float, float]:
        """Roller travel ``(min, max)``, m from the clamp (stiffest, softest)."""
        return self._raw.roller_limits

    @property
    def eta(self) -> float:
        """Ball-screw transmission ``lead / 2 pi``, m/rad."""
        return self._raw.eta

    def stiffness_range(self) -> tuple[float, float]:
        """Zero-deflection stiffness ``(softest, stiffest)``, Nm/rad."""
        return self._raw.stiffness_range()

    @property
    def is_shooting(self) -> bool:
        """Whether the leaves are solved by shooting (a non-uniform ``leaf.profile``)."""
        return self._raw.is_shooting

    def zero_deflection_stiffness(self, x_r):
        """Stiffness at q = 0 at roller position ``x_r`` (m), Nm/rad: ``3 n E I r^2 / x_r^3`` for a
        uniform leaf, ``n r^2 / C(x_r)`` with the compliance ``C(x) = int_0^x (x - s)^2 / EI(s) ds``
        for any profile."""
        shape, scalar, (x,) = flat(x_r)
        return shaped(self._raw.zero_deflection_stiffness(x), shape, scalar)

    def roller_for_stiffness(self, k):
        """Roller position (m, not clamped to the travel) whose zero-deflection stiffness is ``k``
        (Nm/rad): the inverse of :meth:`zero_deflection_stiffness` (closed form for a uniform leaf)."""
        shape, scalar, (kk,) = flat(k)
        return shaped(self._raw.roller_for_stiffness(kk), shape, scalar)

    def _sdm(self, x_r, q, k: int):
        shape, scalar, (x, qq) = flat(x_r, q, names=("x_r", "q"), error=_core.ElasticaError)
        return shaped(self._raw.sdm(x, qq)[k], shape, scalar)

    def sdm_torque(self, x_r, q):
        """Eq. 8 as written: ``48 E I r^2 sin(q/2) / x_r^3`` (for 8 leaves), Nm."""
        return self._sdm(x_r, q, 0)

    def sdm_stiffness(self, x_r, q):
        """Eq. 9 as written: ``24 E I r^2 cos(q/2) / x_r^3`` (for 8 leaves), Nm/rad."""
        return self._sdm(x_r, q, 1)

    def sdm_axial_force(self, x_r, q):
        """Eq. 11 divided by the lever r: total axial roller force of the SDM, N."""
        return self._sdm(x_r, q, 2)

    def sdm_motor2_torque(self, x_r, q):
        """SDM motor-2 hold torque ``-eta * sdm_axial_force`` (ball screw, not lever r), Nm."""
        return self._sdm(x_r, q, 3)

    def sdm_motor2_torque_eq11(self, x_r, q):
        """Eq. 11 exactly as written (lever r), Nm: for comparison with the paper's Fig. 8."""
        shape, scalar, (x, qq) = flat(x_r, q, names=("x_r", "q"), error=_core.ElasticaError)
        return shaped(self._raw.sdm_motor2_torque_eq11(x, qq), shape, scalar)

    def ldm(self, x_r, q) -> LdmResult:
        """Large deflection model at roller position ``x_r`` (m) and deflection ``q`` (rad)."""
        shape, scalar, (x, qq) = flat(x_r, q, names=("x_r", "q"), error=_core.ElasticaError)
        fields, codes = self._raw.ldm(x, qq)
        values = {k: shaped(v, shape, scalar) for k, v in fields.items()}
        valid = shaped(codes == 0, shape, scalar)
        reason = shaped(_reasons(codes), shape, scalar)
        return LdmResult(**values, valid=valid, reason=reason)

    def safe_deflection(self, x_r):
        """Largest ``q_safe`` (rad) with every ``|q| <= q_safe`` valid, capped at the hard stop."""
        shape, scalar, (x,) = flat(x_r, names=("x_r",), error=_core.ElasticaError)
        q, _ = self._raw.safe_deflection(x)
        return shaped(q, shape, scalar)

    def safe_deflection_reason(self, x_r):
        """The limit that binds at :meth:`safe_deflection` (``"valid"``: the hard stop)."""
        shape, scalar, (x,) = flat(x_r, names=("x_r",), error=_core.ElasticaError)
        _, codes = self._raw.safe_deflection(x)
        return shaped(_reasons(codes), shape, scalar)


class TorqueMap:
    """Precomputed LDM over roller position x deflection, with fast interpolated lookups.

    Bicubic Hermite interpolation of exact node derivatives; ``stiffness`` is the exact
    q-derivative of the torque interpolant (docs/mechanics.md, "torque maps").
    """

    def __init__(self, raw: _core.TorqueMap) -> None:
        self._raw = raw

    @classmethod
    def build(cls, config: _core.ActuatorConfig, nx: int = 256, nq: int = 256, q_max: float | None = None):
        """Tabulate the LDM of ``config`` on ``nx`` roller positions x ``nq`` deflections.

        ``q_max`` (rad) defaults to 1.1 x the configured deflection hard stop.
        """
        return cls(_core.TorqueMap.build(config, nx, nq, q_max))

    @classmethod
    def load(cls, path: str | os.PathLike, config: _core.ActuatorConfig | None = None):
        """Read a map file; raises :class:`~vssea.MapError` if it is truncated, corrupt or was
        built from another configuration than ``config`` (when given)."""
        return cls(_core.TorqueMap.load(os.fspath(path), config))

    def save(self, path: str | os.PathLike) -> None:
        """Write the map in the documented format (docs/map-format.md)."""
        self._raw.save(os.fspath(path))

    @property
    def config(self) -> _core.ActuatorConfig:
        """The configuration the map was built from."""
        return self._raw.config

    @property
    def grid(self) -> dict:
        """``x_min``, ``x_max`` (m), ``nx``, ``q_max`` (rad), ``nq``."""
        x_min, x_max, nx, q_max, nq = self._raw.grid
        return {"x_min": x_min, "x_max": x_max, "nx": nx, "q_max": q_max, "nq": nq}

    def lookup(self, x_r, q) -> Lookup:
        """Torque, stiffness and motor-2 torque at ``(x_r, q)``, with the out-of-grid count."""
        if type(x_r) is float and type(q) is float:
            # One point: floats cross as floats (no arrays built; ~1 us from Python).
            t, k, m, inside = self._raw.lookup_point(x_r, q)
            return Lookup(t, k, m, 0 if inside else 1)
        shape, scalar, (x, qq) = flat(x_r, q, names=("x_r", "q"), error=_core.MapError)
        t, k, m, outside = self._raw.lookup(x, qq)
        return Lookup(shaped(t, shape, scalar), shaped(k, shape, scalar), shaped(m, shape, scalar), outside)

    def _point(self, x_r, q, i: int):
        if type(x_r) is float and type(q) is float:
            return self._raw.lookup_point(x_r, q)[i]
        return None

    def torque(self, x_r, q):
        """Spring torque, Nm."""
        v = self._point(x_r, q, 0)
        return self.lookup(x_r, q).torque if v is None else v

    def stiffness(self, x_r, q):
        """Stiffness d tau / dq, Nm/rad."""
        v = self._point(x_r, q, 1)
        return self.lookup(x_r, q).stiffness if v is None else v

    def motor2_torque(self, x_r, q):
        """Motor-2 hold torque, Nm."""
        v = self._point(x_r, q, 2)
        return self.lookup(x_r, q).motor2_torque if v is None else v

    def energy(self, x_r, q):
        """Elastic energy stored in the leaves, J."""
        shape, scalar, (x, qq) = flat(x_r, q, names=("x_r", "q"), error=_core.MapError)
        return shaped(self._raw.energy(x, qq), shape, scalar)

    def zero_deflection_stiffness(self, x_r):
        """Stiffness at q = 0, Nm/rad."""
        shape, scalar, (x,) = flat(x_r, names=("x_r",), error=_core.MapError)
        return shaped(self._raw.zero_deflection_stiffness(x), shape, scalar)

    def roller_for_stiffness(self, k):
        """Roller position (m) whose zero-deflection stiffness is ``k`` (Nm/rad).

        Raises :class:`~vssea.MapError` for ``k`` outside the map's stiffness range.
        """
        shape, scalar, (kk,) = flat(k, names=("k",), error=_core.MapError)
        lo = float(self._raw.zero_deflection_stiffness(np.array([self.grid["x_max"]]))[0])
        hi = float(self._raw.zero_deflection_stiffness(np.array([self.grid["x_min"]]))[0])
        # Round-off tolerance at the ends (the bounds come from the tabulated nodes).
        bad = ~((kk >= lo * (1 - 1e-12)) & (kk <= hi * (1 + 1e-12)))
        if bad.any():
            i = int(np.argmax(bad))
            raise _core.MapError(f"k = {kk[i]} is outside the map's stiffness range [{lo}, {hi}] Nm/rad")
        return shaped(self._raw.roller_for_stiffness(kk), shape, scalar)

    def safe_deflection(self, x_r):
        """Safe deflection at ``x_r`` (rad), interpolated between the tabulated roller positions."""
        shape, scalar, (x,) = flat(x_r, names=("x_r",), error=_core.MapError)
        return shaped(self._raw.safe_deflection(x), shape, scalar)
