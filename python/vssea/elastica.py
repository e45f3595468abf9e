"""The large-deflection cantilever (the paper's Eqs. 5-7) and the roller contact.

All quantities are dimensionless (lengths over the beam or contact length, forces as
``F L^2 / (E I)``, moments as ``M L / (E I)``, angles in radians). Every function takes scalars or
numpy arrays (broadcast elementwise) and returns the same shape. The solvers are the Rust core's
closed forms in Carlson elliptic integrals (docs/mechanics.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import overload

import numpy as np
from numpy.typing import ArrayLike

from . import _core
from ._arrays import FloatArray, flat, shaped

__all__ = ["TipLoad", "RollerContact", "tip_load", "load_for_deflection", "roller_contact", "ROLLER_U_MAX"]

#: Largest ``y / x`` a roller can hold on the primary branch (contact slope -> pi/2).
ROLLER_U_MAX: float = _core.roller_u_max()


@dataclass(frozen=True)
class TipLoad:
    """Cantilever under a dead tip load."""

    tip_angle: float | np.ndarray
    """Slope at the tip, rad."""
    x: float | np.ndarray
    """Axial tip position over the length, x_tip / L."""
    y: float | np.ndarray
    """Lateral tip position over the length, y_tip / L."""
    clamp_moment: float | np.ndarray
    """Bending moment at the clamp, M(0) L / (E I)."""


@dataclass(frozen=True)
class RollerContact:
    """Leaf held by a frictionless roller."""

    force: float | np.ndarray
    """Normal contact force, F_n x^2 / (E I)."""
    angle: float | np.ndarray
    """Leaf slope at the contact, rad."""
    arc_length: float | np.ndarray
    """Contact arc length over the roller's axial position, s_c / x (>= 1)."""


def tip_load(alpha: ArrayLike, beta: ArrayLike = 0.0) -> TipLoad:
    """Cantilever under a tip load ``alpha = F L^2/(E I)`` inclined by ``beta`` (rad) from lateral.

    ``F_y = F cos(beta)``, ``F_x = -F sin(beta)`` (``beta > 0`` pushes back toward the clamp).
    Primary (non-inflected) branch.

    Args:
        alpha: Dimensionless load(s), in ``[0, 1e4]``.
        beta: Inclination(s) of the load, rad, in ``(-pi/2, pi/2)``; broadcast with ``alpha``.

    Returns:
        A :class:`TipLoad` whose fields have the broadcast shape (floats for scalar input).

    Raises:
        ElasticaError: An argument outside its range or NaN (naming it, its value, ``at element
            i`` for arrays, and the range), not numeric, or shapes that do not broadcast.
    """
    shape, scalar, (a, b) = flat(alpha, beta, names=("alpha", "beta"), error=_core.ElasticaError)
    out = _core.tip_load(a, b)
    return TipLoad(*(shaped(o, shape, scalar) for o in out))


@overload
def load_for_deflection(y: float, beta: float = 0.0) -> float: ...
@overload
def load_for_deflection(y: ArrayLike, beta: ArrayLike = 0.0) -> FloatArray: ...
def load_for_deflection(y: ArrayLike, beta: ArrayLike = 0.0) -> float | FloatArray:
    """The smallest ``alpha`` in ``[0, 1e4]`` whose :func:`tip_load` has lateral tip deflection ``y / L = y``.

    ``y`` grows with the load up to a peak (falling after it for ``beta`` beyond about 0.5), so the
    allowed range is ``[0, y_max(beta)]``: 0.9941 at ``beta = 0``.

    Args:
        y: Lateral tip deflection(s) over the length, dimensionless.
        beta: Inclination(s) of the load, rad; broadcast with ``y``.

    Returns:
        ``alpha = F L^2 / (E I)``, the broadcast shape (a float for scalar input).

    Raises:
        ElasticaError: ``y`` outside ``[0, y_max(beta)]`` (the message says what ``y_max`` is),
            ``beta`` outside ``(-pi/2, pi/2)``, NaN, not numeric, or shapes that do not broadcast.
    """
    shape, scalar, (yy, b) = flat(y, beta, names=("y", "beta"), error=_core.ElasticaError)
    return shaped(_core.load_for_deflection(yy, b), shape, scalar)


def roller_contact(y_over_x: ArrayLike) -> RollerContact:
    """Leaf under a frictionless roller at axial position x holding lateral deflection y.

    The contact force is normal to the bent leaf.

    Args:
        y_over_x: Lateral over axial roller position(s), dimensionless, in ``[0, ROLLER_U_MAX)``
            (about 1.669); scalars or arrays of any shape.

    Returns:
        A :class:`RollerContact` whose fields have the shape of ``y_over_x`` (floats for a scalar).

    Raises:
        ElasticaError: ``y_over_x`` outside its range or NaN (naming the value and the range), or
            not numeric.
    """
    shape, scalar, (u,) = flat(y_over_x, names=("y_over_x",), error=_core.ElasticaError)
    out = _core.roller_contact(u)
    return RollerContact(*(shaped(o, shape, scalar) for o in out))
