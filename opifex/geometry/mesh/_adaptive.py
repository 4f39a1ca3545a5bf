"""Adaptive quadtree (2D) / octree (3D) refinement driven by the signed distance, 2:1 balanced.

The tree is built on the host, level by level: the cells of one level are evaluated in one
batched, jitted SDF call (padded to a power of two, `_padding.py`), never point by point.
Cells are integer coordinates `(level, i_1..i_d)`: cell `i` of level `l` spans
`lo + i * size ... lo + (i + 1) * size` with `size = extent / 2^l` per axis.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._base import AbstractGeometry
from ._grid import check_bounds
from ._padding import padded_distance


class AdaptiveTree(eqx.Module):
    """Leaves of an adaptive quadtree / octree: they tile the root box without overlap.

    Attributes:
        centers: `(n, d)` leaf centres.
        sizes: `(n, d)` leaf edge lengths per axis (`root extent / 2^level`).
        levels: `(n,)` refinement level (0 = the root box).
        crossed: `(n,)` whether the boundary may cross the leaf (`|sdf(center)| <= half
            diagonal`); every crossed leaf is at `max_level`.
        bounds: `(d, 2)` root box.
    """

    centers: Float[Array, "n d"]
    sizes: Float[Array, "n d"]
    levels: Int[Array, " n"]
    crossed: Bool[Array, " n"]
    bounds: Float[Array, "d 2"]

    @property
    def n_leaves(self) -> int:
        return self.levels.shape[0]


def _neighbour_offsets(dim: int) -> np.ndarray:
    """All 3^d - 1 offsets: face, edge and corner neighbours."""
    offs = [o for o in itertools.product((-1, 0, 1), repeat=dim) if any(o)]
    return np.asarray(offs, np.int64)


def _balance(leaves: set[tuple[int, ...]], max_level: int, dim: int) -> set[tuple[int, ...]]:
    """2:1 balance over face, edge and corner neighbours by ripple splitting.

    For every leaf at level L (finest first) each neighbouring region at level L-1 must be
    covered by leaves of level >= L-1; a coarser covering leaf is split along the path down to
    level L-1.  Splits only create leaves coarser than L, which later passes visit, so one
    sweep from fine to coarse suffices (the classic ripple algorithm; Sundar, Sampath & Biros,
    "Bottom-up construction and 2:1 balance refinement of linear octrees in parallel",
    SIAM J. Sci. Comput. 30(5), 2008, sec. 2).
    """
    offsets = _neighbour_offsets(dim)
    children = np.asarray(list(itertools.product((0, 1), repeat=dim)), np.int64)
    by_level: list[set[tuple[int, ...]]] = [set() for _ in range(max_level + 1)]
    for leaf in leaves:
        by_level[leaf[0]].add(leaf[1:])

    def find_leaf(level: int, c: np.ndarray):
        for m in range(level, -1, -1):
            key = tuple(int(v) for v in (c >> (level - m)))
            if key in by_level[m]:
                return m, key
        return None

    for level in range(max_level, 1, -1):
        n_side = 1 << (level - 1)
        for cell in list(by_level[level]):
            target_base = np.asarray(cell, np.int64)
            for off in offsets:
                t = (target_base + off) >> 1  # neighbouring region, at level L-1
                if np.any(t < 0) or np.any(t >= n_side):
                    continue
                found = find_leaf(level - 1, t)
                if found is None or found[0] >= level - 1:
                    continue
                m, key = found
                # split the coarse leaf down to level L-1 along the path to t
                while m < level - 1:
                    by_level[m].discard(key)
                    base = np.asarray(key, np.int64) * 2
                    for ch in children:
                        by_level[m + 1].add(tuple(int(v) for v in base + ch))
                    m += 1
                    key = tuple(int(v) for v in (t >> (level - 1 - m)))
    return {(lvl, *c) for lvl, cells in enumerate(by_level) for c in cells}


def adaptive_refinement(
    geometry: AbstractGeometry,
    max_level: int,
    criterion: Callable[[Array, Array], Array] | None = None,
    min_level: int = 0,
    bounds: Float[ArrayLike, "d 2"] | None = None,
    balance: bool = True,
) -> AdaptiveTree:
    """Refine a quadtree / octree over `bounds` where the boundary crosses a cell.

    A cell is split when `|sdf(center)| <= |cell diagonal| / 2` (for a 1-Lipschitz SDF every
    cell the boundary meets passes this test, and for an exact SDF only cells within half a
    diagonal of the boundary do; Hart, "Sphere tracing", The Visual Computer 12, 1996, sec. 2),
    when `criterion(centers, sizes)` returns True, or while its level is below `min_level`;
    never beyond `max_level`.  Then (optionally) 2:1 balance is enforced over face, edge and
    corner neighbours.

    Args:
        geometry: any opifex geometry; d = `geometry.dim`.
        max_level: finest level (>= 0); the root box is level 0.
        criterion: optional `f(centers (k, d), sizes (k, d)) -> (k,) bool`, jnp-traceable.
        min_level: uniform refinement down to this level.
        bounds: root box `(d, 2)`; defaults to `geometry.bounds`.
        balance: enforce 2:1 balance.

    Returns:
        The leaves as an `AdaptiveTree`.
    """
    if not isinstance(geometry, AbstractGeometry):
        raise ValueError(f"geometry must be an opifex geometry, got {type(geometry).__name__}")
    for name, v in (("max_level", max_level), ("min_level", min_level)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"{name} must be a non-negative int, got {v!r}")
    if min_level > max_level:
        raise ValueError(f"min_level must be <= max_level, got {min_level} > {max_level}")
    if max_level > 20:
        raise ValueError(f"max_level must be <= 20 (2^(20 d) cells), got {max_level}")
    b = check_bounds(geometry.bounds if bounds is None else bounds)
    dim = geometry.dim
    if b.shape[0] != dim:
        raise ValueError(f"bounds must have shape ({dim}, 2), got {b.shape}")
    dtype = np.dtype(b.dtype)
    lo, extent = np.asarray(b[:, 0]), np.asarray(b[:, 1] - b[:, 0])
    crit = None if criterion is None else jax.jit(criterion)
    children = np.asarray(list(itertools.product((0, 1), repeat=dim)), np.int64)

    leaves: set[tuple[int, ...]] = set()
    crossed_set: set[tuple[int, ...]] = set()
    cells = np.zeros((1, dim), np.int64)
    for level in range(max_level + 1):
        size = extent / (1 << level)
        centers = lo + (cells + 0.5) * size
        half_diag = 0.5 * float(np.sqrt(np.sum(size * size)))
        crossed = np.abs(padded_distance(geometry, centers.astype(dtype))) <= half_diag
        split = crossed | (level < min_level)
        if crit is not None:
            sizes = np.broadcast_to(size, centers.shape).astype(dtype)
            asked = np.asarray(crit(jnp.asarray(centers, dtype), jnp.asarray(sizes)), bool)
            if asked.shape != (centers.shape[0],):
                raise ValueError(
                    f"criterion must return shape ({centers.shape[0]},), got {asked.shape}"
                )
            split |= asked
        if level == max_level:
            split[:] = False
        for c, cr in zip(cells[~split], crossed[~split], strict=True):
            key = (level, *(int(v) for v in c))
            leaves.add(key)
            if cr:
                crossed_set.add(key)
        cells = (cells[split][:, None, :] * 2 + children[None, :, :]).reshape(-1, dim)
        if cells.shape[0] == 0:
            break

    if balance:
        leaves = _balance(leaves, max_level, dim)
    ordered = sorted(leaves)
    levels = np.asarray([k[0] for k in ordered], np.int32)
    coords = np.asarray([k[1:] for k in ordered], np.int64).reshape(-1, dim)
    sizes = extent[None, :] / (1 << levels.astype(np.int64))[:, None]
    centers = lo[None, :] + (coords + 0.5) * sizes
    crossed = np.asarray([k in crossed_set for k in ordered], bool)
    return AdaptiveTree(
        centers=jnp.asarray(centers, dtype),
        sizes=jnp.asarray(sizes, dtype),
        levels=jnp.asarray(levels),
        crossed=jnp.asarray(crossed),
        bounds=b,
    )
