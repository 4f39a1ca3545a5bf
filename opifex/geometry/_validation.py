"""Construction-time checks shared by the geometry classes.

Static facts (shapes, ranks) raise `ValueError` naming the argument.  Value facts (a positive
radius) raise `ValueError` when the value is concrete, and are attached with `eqx.error_if`
when it is traced, so that an invalid radius built inside `jit` fails at run time with the same
message instead of silently producing NaN.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from ._numerics import as_float_array


def is_traced(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def check_int(value, name: str, minimum: int = 1) -> int:
    """A static Python (or NumPy) integer >= `minimum`, bools rejected; else ValueError."""
    ok = isinstance(value, numbers.Integral) and not isinstance(value, bool) and value >= minimum
    if not ok:
        want = "a positive int" if minimum == 1 else f"an int >= {minimum}"
        raise ValueError(f"{name} must be {want}, got {value!r}")
    return int(value)


def check_shape(value: Array, expected: tuple, name: str) -> None:
    """Raise `ValueError` unless `value.shape == expected` (None matches any size)."""
    shape = jnp.shape(value)
    ok = len(shape) == len(expected) and all(
        e is None or s == e for s, e in zip(shape, expected, strict=True)
    )
    if not ok:
        want = "(" + ", ".join("n" if e is None else str(e) for e in expected)
        want += ",)" if len(expected) == 1 else ")"
        raise ValueError(f"{name} must have shape {want}, got shape {tuple(shape)}")


def check_value(arr: Array, predicate, name: str, what: str) -> Array:
    """Check `predicate(arr)` elementwise: ValueError if concrete, `eqx.error_if` if traced."""
    if is_traced(arr):
        return eqx.error_if(arr, ~jnp.all(predicate(arr)), f"{name} must be {what}")
    if not np.all(np.asarray(predicate(arr))):
        raise ValueError(f"{name} must be {what}, got {np.asarray(arr)!r}")
    return arr


def positive(name: str) -> Callable[[ArrayLike], Array]:
    """Converter: float array whose entries must all be > 0."""

    def convert(x: ArrayLike) -> Array:
        return check_value(as_float_array(x), lambda a: a > 0, name, "positive")

    return convert


def non_negative(name: str) -> Callable[[ArrayLike], Array]:
    """Converter: float array whose entries must all be >= 0."""

    def convert(x: ArrayLike) -> Array:
        return check_value(as_float_array(x), lambda a: a >= 0, name, "non-negative")

    return convert


def nonzero_vector(name: str) -> Callable[[ArrayLike], Array]:
    """Converter: float vector that must not be zero (a direction)."""

    def convert(x: ArrayLike) -> Array:
        arr = as_float_array(x)
        return check_value(arr, lambda a: jnp.any(a != 0), name, "a non-zero vector")

    return convert
