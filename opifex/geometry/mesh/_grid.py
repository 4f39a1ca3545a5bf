"""Structured Cartesian grids over a box, and grids restricted to a geometry (with cut cells)."""

from __future__ import annotations

import itertools
import numbers
from collections.abc import Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._base import AbstractGeometry
from .._numerics import as_float_array


def check_bounds(bounds: ArrayLike, name: str = "bounds") -> Array:
    """`bounds` as a float `(d, 2)` array with min < max on every axis (ValueError otherwise)."""
    b = as_float_array(bounds)
    if b.ndim != 2 or b.shape[1] != 2 or b.shape[0] < 1:
        raise ValueError(
            f"{name} must have shape (d, 2) (one [min, max] row per axis), got {b.shape}"
        )
    if not np.all(np.asarray(b[:, 1]) > np.asarray(b[:, 0])):
        raise ValueError(f"{name} must have min < max on every axis, got {np.asarray(b).tolist()}")
    return b


def check_resolution(resolution, dim: int, minimum: int = 2) -> tuple[int, ...]:
    """An int (same on every axis) or `dim` ints, each >= `minimum`, as a tuple."""
    if isinstance(resolution, numbers.Integral) and not isinstance(resolution, bool):
        resolution = (int(resolution),) * dim
    if not isinstance(resolution, Sequence) or len(resolution) != dim:
        raise ValueError(f"resolution must be an int or {dim} ints, got {resolution!r}")
    out = []
    for r in resolution:
        if isinstance(r, bool) or not isinstance(r, numbers.Integral) or r < minimum:
            raise ValueError(f"resolution entries must be ints >= {minimum}, got {resolution!r}")
        out.append(int(r))
    return tuple(out)


def structured_grid(
    bounds: Float[ArrayLike, "d 2"], resolution: int | Sequence[int]
) -> tuple[Float[Array, "n d"], tuple[Float[Array, "..."], ...]]:
    """Nodes of a tensor-product grid over a box, endpoints included ('ij' indexing).

    Args:
        bounds: `(d, 2)` array (or list of `(min, max)` pairs), any dimension d.
        resolution: nodes per axis (>= 2), an int for all axes or one per axis.

    Returns:
        `points` of shape `(prod(resolution), d)` in C order (last axis fastest), and the d
        meshgrid arrays of shape `resolution`, so `points[:, i] == grids[i].ravel()`.
    """
    b = check_bounds(bounds)
    res = check_resolution(resolution, b.shape[0])
    axes = [jnp.linspace(b[i, 0], b[i, 1], r) for i, r in enumerate(res)]
    grids = tuple(jnp.meshgrid(*axes, indexing="ij"))
    return jnp.stack([g.ravel() for g in grids], axis=-1), grids


class GeometryGrid(eqx.Module):
    """Nodes of a structured grid that lie in a geometry, with boundary and cut-cell flags.

    Each node owns the control volume `node +- spacing / 2` (the dual cell).

    Attributes:
        points: `(n, d)` nodes with `distance <= 0`.
        index: `(n,)` flat (C-order) index of each node in the full grid of `shape`.
        near_boundary: `(n,)` the boundary may cross the node's control volume:
            `|sdf| <= half the cell diagonal`.  Never misses a crossed cell (an SDF is
            1-Lipschitz); exact where the SDF is exact.
        cut: `(n,)` the control volume is genuinely cut: the SDF changes sign among its centre
            and `2^d` corners (misses only features thinner than a cell).  `cut` implies
            `near_boundary`.
        spacing: `(d,)` grid spacing per axis.
        shape: the full grid's node counts per axis (static).
    """

    points: Float[Array, "n d"]
    index: Int[Array, " n"]
    near_boundary: Bool[Array, " n"]
    cut: Bool[Array, " n"]
    spacing: Float[Array, " d"]
    shape: tuple[int, ...] = eqx.field(static=True)


def geometry_grid(
    geometry: AbstractGeometry,
    resolution: int | Sequence[int],
    bounds: Float[ArrayLike, "d 2"] | None = None,
) -> GeometryGrid:
    """The nodes of `structured_grid(bounds, resolution)` inside `geometry`, flagged.

    The SDF is evaluated in one batched call for the nodes and one for the control-volume
    corners; selecting the inside nodes (a data-dependent size) happens on the host.

    Args:
        geometry: any opifex geometry (its `dim` sets d).
        resolution: nodes per axis (>= 2).
        bounds: `(d, 2)` box; defaults to `geometry.bounds`.

    Returns:
        A `GeometryGrid`.
    """
    if not isinstance(geometry, AbstractGeometry):
        raise ValueError(f"geometry must be an opifex geometry, got {type(geometry).__name__}")
    b = check_bounds(geometry.bounds if bounds is None else bounds)
    if b.shape[0] != geometry.dim:
        raise ValueError(f"bounds must have shape ({geometry.dim}, 2), got {b.shape}")
    res = check_resolution(resolution, geometry.dim)
    points, _ = structured_grid(b, res)
    spacing = (b[:, 1] - b[:, 0]) / (jnp.asarray(res, b.dtype) - 1)
    d = geometry.distance(points)
    half_diag = 0.5 * jnp.sqrt(jnp.sum(spacing * spacing))
    corners = jnp.asarray(list(itertools.product((-0.5, 0.5), repeat=geometry.dim)), b.dtype)
    dc = geometry.distance(points[:, None, :] + corners[None, :, :] * spacing[None, None, :])
    # mixed signs among centre and corners => the boundary passes through the control volume
    any_out = jnp.any(dc > 0, axis=-1) | (d > 0)
    any_in = jnp.any(dc <= 0, axis=-1) | (d <= 0)
    inside = np.asarray(d <= 0)
    idx = np.flatnonzero(inside)
    # the selection runs in numpy: a gather of a data-dependent length would compile anew
    # for every node count (for every domain, in a loop over shapes)
    near = np.asarray(jnp.abs(d) <= half_diag)
    return GeometryGrid(
        points=jnp.asarray(np.asarray(points)[idx]),
        index=jnp.asarray(idx, jnp.int32),
        near_boundary=jnp.asarray(near[idx]),
        cut=jnp.asarray(np.asarray(any_out & any_in)[idx]),
        spacing=spacing,
        shape=res,
    )
