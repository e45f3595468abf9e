"""Broadcasting helpers: scalars or arrays in, the same shape out (the one place that copies)."""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

#: The arrays results come back as.
FloatArray: TypeAlias = NDArray[np.float64]


def flat(
    *args: object, names: tuple[str, ...] = (), error: type[Exception] = ValueError
) -> tuple[tuple[int, ...], bool, list[np.ndarray]]:
    """Broadcast the arguments together and return (shape, all_scalar, contiguous 1-D float64 copies).

    An argument that is not a number or an array of numbers, or shapes that do not broadcast, raise
    ``error`` naming the argument (``names[i]`` for argument ``i``).
    """
    converted = []
    for i, a in enumerate(args):
        name = names[i] if i < len(names) else f"argument {i}"
        try:
            raw = np.asarray(a)
            # numpy turns None (and None inside a list) into NaN under dtype=float: refuse it
            # rather than compute with a NaN nobody passed.
            if raw.dtype == object and any(x is None for x in raw.reshape(-1)):
                raise TypeError("None is not a number")
            converted.append(np.asarray(raw, dtype=np.float64))
        except (TypeError, ValueError) as e:
            raise error(f"{name} = {a!r}: expected a number or an array of numbers ({e})") from None
    try:
        arrays = np.broadcast_arrays(*converted)
    except ValueError:
        shapes = ", ".join(f"{names[i] if i < len(names) else i}: {c.shape}" for i, c in enumerate(converted))
        raise error(f"the arguments' shapes do not broadcast together ({shapes})") from None
    shape = arrays[0].shape
    scalar = all(np.ndim(a) == 0 for a in args)
    return shape, scalar, [np.ascontiguousarray(a.reshape(-1)) for a in arrays]


def shaped(values: np.ndarray, shape: tuple[int, ...], scalar: bool) -> float | FloatArray:
    """Reshape a 1-D result to the broadcast shape; a Python float for scalar input."""
    if scalar:
        v = values[0]
        return v.item() if isinstance(v, np.generic) else v
    return values.reshape(shape)
