"""The variable stiffness mechanism (VSAM) and its precomputed torque maps.

Units: roller position ``x_r`` in m (from the leaf clamp, ``x_r = eta q_m2``), deflection
``q = q_l - q_g`` in rad, torques in Nm, stiffness in Nm/rad, forces in N, energy in J, stress in Pa.
Every method takes scalars or numpy arrays (broadcast) and returns the same shape.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import overload

import numpy as np
from numpy.typing import ArrayLike

from . import _core
from ._arrays import FloatArray, flat, shaped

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
    """How many points were outside the grid (``x_r`` clamped to the travel, ``|q| > q_max`` extended linearly)."""


def _reasons(codes: np.ndarray) -> np.ndarray:
    return np.asarray(VALIDITY_REASONS, dtype=object)[codes]


class Vsam:
    """The mechanism of an :class:`~vssea.ActuatorConfig`: the small deflection model (SDM, the
    paper's Eqs. 8, 9, 11) and the large deflection model (LDM) of its leaves.

    A uniform leaf (the default ``leaf.profile``) is solved in closed form; any other profile
    (``ActuatorConfig.with_leaf_profile``) by the core's shooting solver (docs/mechanics.md,
    section 7), and its SDM is Eq. 8 with the profile's zero-deflection stiffness.

    Arrays: every method taking ``x_r`` (roller position, m from the leaf clamp) and ``q``
    (deflection ``q_l - q_g``, rad) takes scalars, sequences or numpy arrays of any shape; the
    arguments broadcast together by numpy's rules and the result has the broadcast shape, or is a
    Python ``float`` when every argument is a scalar. Shapes that do not broadcast, or an argument
    that is not numeric, raise :class:`~vssea.ElasticaError` naming the arguments (``ValueError``
    for the one-argument inverses :meth:`zero_deflection_stiffness` and :meth:`roller_for_stiffness`).

    Args:
        config: The actuator (validated when it was made).

    Raises:
        ConfigError: The configuration's mechanism cannot be built (a cross-field constraint).
    """

    def __init__(self, config: _core.ActuatorConfig) -> None:
        self._raw = _core.Vsam(config)
        self.config = config

    @property
    def roller_limits(self) -> tuple[float, float]:
        """Roller travel ``(min, max)``, m from the clamp (stiffest, softest)."""
        return self._raw.roller_limits

    @property
    def eta(self) -> float:
        """Ball-screw transmission ``lead / 2 pi``, m/rad (``x_r = eta q_m2``)."""
        return self._raw.eta

    def stiffness_range(self) -> tuple[float, float]:
        """Zero-deflection stiffness ``(softest, stiffest)`` over the roller travel, Nm/rad."""
        return self._raw.stiffness_range()

    @property
    def is_shooting(self) -> bool:
        """Whether the leaves are solved by shooting (a non-uniform ``leaf.profile``)."""
        return self._raw.is_shooting

    @overload
    def zero_deflection_stiffness(self, x_r: float) -> float: ...
    @overload
    def zero_deflection_stiffness(self, x_r: ArrayLike) -> FloatArray: ...
    def zero_deflection_stiffness(self, x_r: ArrayLike) -> float | FloatArray:
        """Stiffness at ``q = 0`` at roller position ``x_r``, Nm/rad.

        ``3 n E I r^2 / x_r^3`` for a uniform leaf (Eq. 9 at ``q = 0``; the LDM has the same
        limit), ``n r^2 / C(x_r)`` with the compliance ``C(x) = int_0^x (x - s)^2 / EI(s) ds``
        for any profile.

        Args:
            x_r: Roller position(s), m. Not range-checked: outside :attr:`roller_limits` the
                formula is evaluated as written (``inf`` at 0, negative for ``x_r < 0``, NaN
                for NaN).

        Returns:
            Nm/rad, the shape of ``x_r`` (a float for a scalar).
        """
        shape, scalar, (x,) = flat(x_r)
        return shaped(self._raw.zero_deflection_stiffness(x), shape, scalar)

    @overload
    def roller_for_stiffness(self, k: float) -> float: ...
    @overload
    def roller_for_stiffness(self, k: ArrayLike) -> FloatArray: ...
    def roller_for_stiffness(self, k: ArrayLike) -> float | FloatArray:
        """Roller position whose zero-deflection stiffness is ``k``: the inverse of
        :meth:`zero_deflection_stiffness` (closed form for a uniform leaf, bracketed Newton on the
        monotone compliance otherwise).

        Args:
            k: Zero-deflection stiffness(es), Nm/rad.

        Returns:
            m from the clamp, the shape of ``k``; **not** clamped to :attr:`roller_limits` (a
            ``k`` outside :meth:`stiffness_range` gives a position outside the travel; ``k = 0``
            gives ``inf``, a negative or NaN ``k`` a negative position or NaN).
        """
        shape, scalar, (kk,) = flat(k)
        return shaped(self._raw.roller_for_stiffness(kk), shape, scalar)

    def _sdm(self, x_r: ArrayLike, q: ArrayLike, k: int) -> float | FloatArray:
        shape, scalar, (x, qq) = flat(x_r, q, names=("x_r", "q"), error=_core.ElasticaError)
        return shaped(self._raw.sdm(x, qq)[k], shape, scalar)

    @overload
    def sdm_torque(self, x_r: float, q: float) -> float: ...
    @overload
    def sdm_torque(self, x_r: ArrayLike, q: ArrayLike) -> FloatArray: ...
    def sdm_torque(self, x_r: ArrayLike, q: ArrayLike) -> float | FloatArray:
        """Eq. 8 as written, ``48 E I r^2 sin(q/2) / x_r^3`` (for 8 leaves), Nm.

        The small deflection model is evaluated for any ``x_r`` and ``q`` (no range check: it
        is the paper's closed form, ``inf`` at ``x_r = 0``, NaN in, NaN out). ``x_r`` m, ``q``
        rad, broadcast together (see :class:`Vsam`).
        """
        return self._sdm(x_r, q, 0)

    @overload
    def sdm_stiffness(self, x_r: float, q: float) -> float: ...
    @overload
    def sdm_stiffness(self, x_r: ArrayLike, q: ArrayLike) -> FloatArray: ...
    def sdm_stiffness(self, x_r: ArrayLike, q: ArrayLike) -> float | FloatArray:
        """Eq. 9 as written, ``24 E I r^2 cos(q/2) / x_r^3`` (for 8 leaves), Nm/rad; arrays and
        ranges as :meth:`sdm_torque`."""
        return self._sdm(x_r, q, 1)

    @overload
    def sdm_axial_force(self, x_r: float, q: float) -> float: ...
    @overload
    def sdm_axial_force(self, x_r: ArrayLike, q: ArrayLike) -> FloatArray: ...
    def sdm_axial_force(self, x_r: ArrayLike, q: ArrayLike) -> float | FloatArray:
        """Eq. 11 divided by the lever r: the SDM's total axial roller force, N (positive toward
        the free end); arrays and ranges as :meth:`sdm_torque`."""
        return self._sdm(x_r, q, 2)

    @overload
    def sdm_motor2_torque(self, x_r: float, q: float) -> float: ...
    @overload
    def sdm_motor2_torque(self, x_r: ArrayLike, q: ArrayLike) -> FloatArray: ...
    def sdm_motor2_torque(self, x_r: ArrayLike, q: ArrayLike) -> float | FloatArray:
        """The SDM's motor-2 hold torque ``-eta * sdm_axial_force`` (through the ball screw, not
        the lever r), Nm; arrays and ranges as :meth:`sdm_torque`."""
        return self._sdm(x_r, q, 3)

    @overload
    def sdm_motor2_torque_eq11(self, x_r: float, q: float) -> float: ...
    @overload
    def sdm_motor2_torque_eq11(self, x_r: ArrayLike, q: ArrayLike) -> FloatArray: ...
    def sdm_motor2_torque_eq11(self, x_r: ArrayLike, q: ArrayLike) -> float | FloatArray:
        """Eq. 11 exactly as written (lever r), Nm: for comparison with the paper's Fig. 8;
        arrays and ranges as :meth:`sdm_torque`."""
        shape, scalar, (x, qq) = flat(x_r, q, names=("x_r", "q"), error=_core.ElasticaError)
        return shaped(self._raw.sdm_motor2_torque_eq11(x, qq), shape, scalar)

    def ldm(self, x_r: ArrayLike, q: ArrayLike) -> LdmResult:
        """The large deflection model at roller position ``x_r`` and deflection ``q``.

        Each leaf is an elastica held by a frictionless roller (docs/mechanics.md, sections 2-4):
        the exact kinematics of the roller, the contact force normal to the bent leaf, the
        axial force through the ball screw.

        Args:
            x_r: Roller position(s), m from the clamp, on the leaf: ``[leaf.thickness, leaf.length]``
                (the model's range; the travel :attr:`roller_limits` lies inside it).
            q: Deflection(s) ``q_l - q_g``, rad, in ``(-pi/2, pi/2)``, with the lateral roller
                displacement ``r sin|q| / x_r`` below :data:`vssea.elastica.ROLLER_U_MAX`. Broadcast
                with ``x_r`` (see :class:`Vsam`).

        Returns:
            An :class:`LdmResult`: every field an array of the broadcast shape (floats for scalar
            input): torque Nm, stiffness Nm/rad, ``dtorque_dx`` Nm/m, axial force N and its
            derivatives N/rad, N/m, motor-2 torque Nm, lateral force N, arc length m, contact
            angle rad, stress Pa, energy J, and ``valid`` / ``reason``: whether the point is in the
            safe working range, and if not, why (``"roller off the leaf end"``: the contact arc
            is longer than the leaf; ``"bending stress above yield"``: the peak stress exceeds
            ``leaf.yield_strength``; ``"past the torque peak"``: the stiffness is not positive).
            A point outside the safe range is still computed: ``valid`` says whether to trust it.

        Raises:
            ElasticaError: An argument is outside the model's range (NaN included), naming it, its
                value and the allowed range (``at element i`` for arrays); shapes that do not
                broadcast.
        """
        shape, scalar, (x, qq) = flat(x_r, q, names=("x_r", "q"), error=_core.ElasticaError)
        fields, codes = self._raw.ldm(x, qq)
        values = {k: shaped(v, shape, scalar) for k, v in fields.items()}
        valid = shaped(codes == 0, shape, scalar)
        reason = shaped(_reasons(codes), shape, scalar)
        return LdmResult(**values, valid=valid, reason=reason)  # type: ignore[arg-type]

    @overload
    def safe_deflection(self, x_r: float) -> float: ...
    @overload
    def safe_deflection(self, x_r: ArrayLike) -> FloatArray: ...
    def safe_deflection(self, x_r: ArrayLike) -> float | FloatArray:
        """The largest ``q_safe`` (rad) such that every ``|q| <= q_safe`` is valid (:meth:`ldm`)
        at roller position ``x_r`` (m), capped at the deflection hard stop ``vsam.deflection_limit``.

        Returns:
            rad, the shape of ``x_r``; 0 where the model fails (a roller position outside the
            model's range, or NaN): there is no safe deflection there.

        Raises:
            ElasticaError: ``x_r`` is not numeric.
        """
        shape, scalar, (x,) = flat(x_r, names=("x_r",), error=_core.ElasticaError)
        q, _ = self._raw.safe_deflection(x)
        return shaped(q, shape, scalar)

    @overload
    def safe_deflection_reason(self, x_r: float) -> str: ...
    @overload
    def safe_deflection_reason(self, x_r: ArrayLike) -> np.ndarray: ...
    def safe_deflection_reason(self, x_r: ArrayLike) -> str | np.ndarray:
        """The limit that binds at :meth:`safe_deflection` at roller position ``x_r`` (m): one of :data:`VALIDITY_REASONS`
        (``"valid"``: the hard stop binds first); an object array of the shape of ``x_r``, a
        ``str`` for a scalar."""
        shape, scalar, (x,) = flat(x_r, names=("x_r",), error=_core.ElasticaError)
        _, codes = self._raw.safe_deflection(x)
        return shaped(_reasons(codes), shape, scalar)  # type: ignore[return-value]


class TorqueMap:
    """The LDM of a configuration tabulated over roller position x deflection, with fast
    interpolated lookups (what the simulator's ``"map"`` spring and the control loop use).

    Bicubic Hermite interpolation of exact node derivatives; ``stiffness`` is the exact
    q-derivative of the torque interpolant (docs/mechanics.md, "torque maps"). The grid covers
    the roller travel and ``0 <= q <= q_max``; the map is odd in ``q``.

    Arrays: every lookup takes ``x_r`` (m) and ``q`` (rad) as scalars or arrays of any shape,
    broadcast together; the result has the broadcast shape, or is a float when every argument is
    a scalar. A non-numeric argument or shapes that do not broadcast raise :class:`~vssea.MapError`.
    Points outside the grid are not errors: ``x_r`` is clamped to the travel and ``|q| > q_max``
    extended linearly (:attr:`Lookup.n_outside` counts them). NaN in gives NaN out.

    Build one with :meth:`build` or :meth:`load`; the constructor wraps a raw ``vssea._core.TorqueMap``.
    """

    def __init__(self, raw: _core.TorqueMap) -> None:
        self._raw = raw

    @classmethod
    def build(cls, config: _core.ActuatorConfig, nx: int = 256, nq: int = 256, q_max: float | None = None) -> TorqueMap:
        """Tabulate the LDM of ``config`` on ``nx`` roller positions x ``nq`` deflections (the
        default 256 x 256 takes about 0.1 s; the GIL is released).

        Args:
            config: The actuator.
            nx: Roller positions over the travel (whole number, at least 4).
            nq: Deflections over ``[0, q_max]`` (whole number, at least 4).
            q_max: Largest tabulated deflection, rad (default 1.1 x ``vsam.deflection_limit``).

        Raises:
            MapError: ``nx``, ``nq`` or ``q_max`` is out of range (named, with the range), or the
                LDM fails on the grid.
            ConfigError: ``config`` is invalid.
        """
        return cls(_core.TorqueMap.build(config, nx, nq, q_max))

    @classmethod
    def load(cls, path: str | os.PathLike[str], config: _core.ActuatorConfig | None = None) -> TorqueMap:
        """Read a map file (docs/map-format.md).

        Args:
            path: The file.
            config: If given, the map must have been built from exactly this configuration.

        Raises:
            MapError: The file is truncated, corrupt (checksum), damaged inside a valid checksum, or
                was built from another configuration than ``config``.
            OSError: The file cannot be read (``FileNotFoundError`` with the path, ...).
        """
        return cls(_core.TorqueMap.load(os.fspath(path), config))

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the map in the documented format (docs/map-format.md); ``OSError`` if the file
        cannot be written."""
        self._raw.save(os.fspath(path))

    @property
    def config(self) -> _core.ActuatorConfig:
        """The configuration the map was built from."""
        return self._raw.config

    @property
    def grid(self) -> dict[str, float]:
        """The grid: ``x_min``, ``x_max`` (m), ``nx``, ``q_max`` (rad), ``nq``."""
        x_min, x_max, nx, q_max, nq = self._raw.grid
        return {"x_min": x_min, "x_max": x_max, "nx": nx, "q_max": q_max, "nq": nq}

    def lookup(self, x_r: ArrayLike, q: ArrayLike) -> Lookup:
        """Torque, stiffness and motor-2 torque at ``(x_r, q)`` (m, rad), with the count of points
        outside the grid (see :class:`TorqueMap` for arrays and out-of-grid points). Large
        batches are split over the cores with the GIL released; the result is the same bits."""
        if type(x_r) is float and type(q) is float:
            # One point: floats cross as floats (no arrays built; ~1 us from Python).
            t, k, m, inside = self._raw.lookup_point(x_r, q)
            return Lookup(t, k, m, 0 if inside else 1)
        shape, scalar, (x, qq) = flat(x_r, q, names=("x_r", "q"), error=_core.MapError)
        t, k, m, outside = self._raw.lookup(x, qq)
        return Lookup(shaped(t, shape, scalar), shaped(k, shape, scalar), shaped(m, shape, scalar), outside)

    def _point(self, x_r: ArrayLike, q: ArrayLike, i: int) -> float | None:
        """One channel at one point when both arguments are Python floats (the float binding: no
        arrays built); ``None`` otherwise."""
        if type(x_r) is float and type(q) is float:
            return float(self._raw.lookup_point(x_r, q)[i])
        return None

    @overload
    def torque(self, x_r: float, q: float) -> float: ...
    @overload
    def torque(self, x_r: ArrayLike, q: ArrayLike) -> FloatArray: ...
    def torque(self, x_r: ArrayLike, q: ArrayLike) -> float | FloatArray:
        """Spring torque ``tau_s``, Nm (:meth:`lookup`'s ``torque``)."""
        v = self._point(x_r, q, 0)
        return self.lookup(x_r, q).torque if v is None else v  # type: ignore[return-value]

    @overload
    def stiffness(self, x_r: float, q: float) -> float: ...
    @overload
    def stiffness(self, x_r: ArrayLike, q: ArrayLike) -> FloatArray: ...
    def stiffness(self, x_r: ArrayLike, q: ArrayLike) -> float | FloatArray:
        """Stiffness ``d tau_s / dq`` of the interpolant, Nm/rad (:meth:`lookup`'s ``stiffness``)."""
        v = self._point(x_r, q, 1)
        return self.lookup(x_r, q).stiffness if v is None else v  # type: ignore[return-value]

    @overload
    def motor2_torque(self, x_r: float, q: float) -> float: ...
    @overload
    def motor2_torque(self, x_r: ArrayLike, q: ArrayLike) -> FloatArray: ...
    def motor2_torque(self, x_r: ArrayLike, q: ArrayLike) -> float | FloatArray:
        """Torque motor 2 must apply to hold the rollers, Nm (:meth:`lookup`'s ``motor2_torque``)."""
        v = self._point(x_r, q, 2)
        return self.lookup(x_r, q).motor2_torque if v is None else v  # type: ignore[return-value]

    @overload
    def energy(self, x_r: float, q: float) -> float: ...
    @overload
    def energy(self, x_r: ArrayLike, q: ArrayLike) -> FloatArray: ...
    def energy(self, x_r: ArrayLike, q: ArrayLike) -> float | FloatArray:
        """Elastic energy stored in the leaves, J (the integral of the torque interpolant over
        ``q``); arrays and out-of-grid points as :class:`TorqueMap`."""
        shape, scalar, (x, qq) = flat(x_r, q, names=("x_r", "q"), error=_core.MapError)
        return shaped(self._raw.energy(x, qq), shape, scalar)

    @overload
    def zero_deflection_stiffness(self, x_r: float) -> float: ...
    @overload
    def zero_deflection_stiffness(self, x_r: ArrayLike) -> FloatArray: ...
    def zero_deflection_stiffness(self, x_r: ArrayLike) -> float | FloatArray:
        """Stiffness at ``q = 0``, Nm/rad, interpolated along the roller positions (``x_r`` m,
        clamped to the travel)."""
        shape, scalar, (x,) = flat(x_r, names=("x_r",), error=_core.MapError)
        return shaped(self._raw.zero_deflection_stiffness(x), shape, scalar)

    @overload
    def roller_for_stiffness(self, k: float) -> float: ...
    @overload
    def roller_for_stiffness(self, k: ArrayLike) -> FloatArray: ...
    def roller_for_stiffness(self, k: ArrayLike) -> float | FloatArray:
        """Roller position (m) whose zero-deflection stiffness is ``k`` (Nm/rad): what the
        stiffness loop commands. Arrays of any shape; the result has the shape of ``k``.

        Raises:
            MapError: A ``k`` outside the map's stiffness range (naming the first such value and
                the range), or not numeric.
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

    @overload
    def safe_deflection(self, x_r: float) -> float: ...
    @overload
    def safe_deflection(self, x_r: ArrayLike) -> FloatArray: ...
    def safe_deflection(self, x_r: ArrayLike) -> float | FloatArray:
        """Safe deflection at ``x_r`` (rad; see :meth:`Vsam.safe_deflection`), interpolated between
        the tabulated roller positions (``x_r`` m, clamped to the travel)."""
        shape, scalar, (x,) = flat(x_r, names=("x_r",), error=_core.MapError)
        return shaped(self._raw.safe_deflection(x), shape, scalar)
