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


def _number_array(x: ArrayLike, name: str) -> Array:
    """A float array from a real numeric input; bools and complex numbers are refused."""
    try:
        kind = jnp.asarray(x).dtype.kind  # (lists may hold tracers: not np.asarray)
    except TypeError:
        raise ValueError(f"{name} must be a real number or array of them, got {x!r}") from None
    if kind == "b":
        raise ValueError(f"{name} must be a real number or array of them, got a bool: {x!r}")
    if kind == "c":
        raise ValueError(f"{name} must be real, got the complex value {x!r}")
    if kind not in "iuf":
        raise ValueError(f"{name} must be a real number or array of them, got {x!r}")
    return as_float_array(x)


def finite(name: str) -> Callable[[ArrayLike], Array]:
    """Converter: float array whose entries must all be finite (no NaN or inf)."""

    def convert(x: ArrayLike) -> Array:
        return check_value(_number_array(x, name), jnp.isfinite, name, "finite")

    return convert


def positive(name: str) -> Callable[[ArrayLike], Array]:
    """Converter: float array whose entries must all be finite and > 0."""

    def convert(x: ArrayLike) -> Array:
        arr = _number_array(x, name)
        return check_value(arr, lambda a: (a > 0) & jnp.isfinite(a), name, "positive and finite")

    return convert


def non_negative(name: str) -> Callable[[ArrayLike], Array]:
    """Converter: float array whose entries must all be finite and >= 0."""

    def convert(x: ArrayLike) -> Array:
        arr = _number_array(x, name)
        ok = lambda a: (a >= 0) & jnp.isfinite(a)  # noqa: E731
        return check_value(arr, ok, name, "non-negative and finite")

    return convert


def nonzero_vector(name: str) -> Callable[[ArrayLike], Array]:
    """Converter: finite float vector that must not be zero (a direction)."""

    def convert(x: ArrayLike) -> Array:
        arr = _number_array(x, name)
        ok = lambda a: jnp.any(a != 0) & jnp.all(jnp.isfinite(a))  # noqa: E731
        return check_value(arr, ok, name, "a non-zero finite vector")

    return convert
