"""Host-side helpers that pad point batches to power-of-two sizes before a jitted call.

Host drivers (tree levels, Delaunay rounds, corner candidates) produce arrays whose length
changes from call to call; padding to the next power of two bounds the number of distinct
shapes, so each jitted kernel compiles a handful of times instead of once per call.
"""

from __future__ import annotations

from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

from .._base import AbstractGeometry


def bucket(n: int, minimum: int = 16) -> int:
    """Smallest power of two >= max(n, minimum)."""
    return 1 << max(int(np.ceil(np.log2(max(n, 1)))), int(np.log2(minimum)))


def padded_apply(fn: Callable, x, pad_value: float = 0.0, size: int | None = None):
    """`fn(x)` for an `(n, ...)` batch, evaluated on a copy padded to `size` (default
    `bucket(n)`) rows; the outputs (an array or a tuple) are cut back to n rows, on the host."""
    x = np.asarray(x)
    n = x.shape[0]
    padded = np.full((bucket(n) if size is None else size, *x.shape[1:]), pad_value, x.dtype)
    padded[:n] = x
    out = fn(jnp.asarray(padded))
    if isinstance(out, tuple):
        return tuple(np.asarray(o)[:n] for o in out)
    return np.asarray(out)[:n]


def padded_distance(geometry: AbstractGeometry, x) -> np.ndarray:
    """Signed distance at host points `(n, d)` via one padded, jitted call."""
    return padded_apply(geometry.distance, x)
