"""Radius graphs (neighbour lists) with periodic images, for any cutoff and any cell.

Two static-shape algorithms share one output format:

- dense: every ordered pair times every lattice image that can be within the cutoff.  With
  positions wrapped to fractional [0, 1), a pair's fractional offset lies in (-1, 1), and a
  vector of length < c has |fractional component k| <= c / w_k (w_k the perpendicular width),
  so the images |s_k| <= ceil(c / w_k) suffice: correct for cutoffs larger than the cell.
- cells: atoms binned on a grid in fractional coordinates whose bins are at least `cutoff`
  wide perpendicular to each face, so a neighbour is always in one of the 3^d adjacent bins
  (exact for skewed cells by the same bound); O(N) work.  Only half the neighbour bins are
  searched and each pair is emitted in both directions.  Used when every axis has >= 3 bins.

Open axes (`cell.pbc[k]` False, and every axis of an open system) are neither wrapped nor
imaged: the search frame stretches the lattice vector along them to the atoms' extent.

`allocate_radius_graph` runs on the host with concrete inputs and sizes the static
capacities; `radius_graph` (jittable with a given spec) fills them and reports overflow as
data, computed on the device: `overflow` is True whenever the result may be incomplete for
the spec (edges or a bin over capacity, a dense search with fewer images than the live cell
and cutoff need, bins thinner than the cutoff, a non-finite position or lattice), and then it
must be reallocated (which raises `ValueError` for non-finite positions).
"""

from __future__ import annotations

import functools
import itertools
import math
import numbers
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._numerics import as_float_array, safe_norm, vsum
from .._validation import is_traced
from ._cell import PeriodicCell

DENSE_MAX_ATOMS = 256


class NeighborSpec(NamedTuple):
    """Static sizes of a radius graph (hashable: pass it through jit as a static argument)."""

    method: str  # "dense" or "cells"
    capacity: int  # maximum number of edges
    periodic: bool  # a cell was given
    images: tuple[int, ...] = ()  # dense: image range per axis (0 along open axes)
    grid: tuple[int, ...] = ()  # cells: bins per axis
    bin_capacity: int = 0
    pbc: tuple[bool, ...] = ()  # the cell's pbc (all False for an open system)


class RadiusGraph(eqx.Module):
    """Directed edges i -> j with |x_j + shift @ L - x_i| < cutoff (i != j or shift != 0).

    Arrays have static length `capacity`; entries with `mask == False` are padding (sender
    and receiver 0).  `displacements = x_j + shift @ L - x_i` and `distances` are
    differentiable in the positions and the lattice; `shifts` are integer image offsets with
    respect to the positions as given (not wrapped).
    """

    senders: Int[Array, " capacity"]
    receivers: Int[Array, " capacity"]
    shifts: Int[Array, "capacity d"]
    displacements: Float[Array, "capacity d"]
    distances: Float[Array, " capacity"]
    mask: Bool[Array, " capacity"]
    n_edges: Int[Array, ""]
    overflow: Bool[Array, ""]


def _frame(positions, lattice, pbc, cutoff):
    """(frame lattice, origin, fractional coordinates) with x = origin + f @ frame.

    Periodic axes keep the cell's lattice vector.  Along an open axis (every axis of an
    open system, whose lattice is the identity) the frame's vector is the cell's, stretched
    to span the atoms' extent, so its fractional coordinates lie in [0, 1); never thinner
    than the cutoff, so a grid of at least one bin covers it.
    """
    d = positions.shape[-1]
    if lattice is None:
        lattice = jnp.eye(d, dtype=positions.dtype)
    frac = jnp.linalg.solve(lattice.T, positions.T).T
    if all(pbc):
        return lattice, jnp.zeros(d, positions.dtype), frac
    periodic = jnp.asarray(pbc)
    lo = jnp.where(periodic, 0.0, jnp.min(frac, axis=0))
    extent = jnp.max(frac, axis=0) - lo
    # pad so the largest coordinate is strictly inside, and never thinner than the cutoff
    thinnest = cutoff / _perpendicular_widths(lattice)
    stretch = jnp.where(periodic, 1.0, jnp.maximum(extent * (1 + 1e-9) + 1e-12, thinnest))
    return lattice * stretch[:, None], lo @ lattice, (frac - lo[None, :]) / stretch[None, :]


def _perpendicular_widths(lattice):
    return 1.0 / safe_norm(jnp.linalg.inv(lattice).T)


def _compact(capacity, valid, senders, receivers, shifts):
    """Write the valid candidates, in order, into `capacity` slots."""
    senders, receivers = senders.astype(jnp.int32), receivers.astype(jnp.int32)
    slot = jnp.cumsum(valid.astype(jnp.int32)) - 1
    slot = jnp.where(valid & (slot < capacity), slot, capacity)
    out_s = jnp.zeros(capacity, jnp.int32).at[slot].set(senders, mode="drop")
    out_r = jnp.zeros(capacity, jnp.int32).at[slot].set(receivers, mode="drop")
    out_k = jnp.zeros((capacity, shifts.shape[-1]), jnp.int32).at[slot].set(shifts, mode="drop")
    n_edges = jnp.sum(valid.astype(jnp.int32))
    return out_s, out_r, out_k, n_edges


def _dense_candidates(spec, wrapped, lattice, cutoff):
    n, d = wrapped.shape
    rng = [range(-k, k + 1) for k in spec.images] if spec.periodic else [range(1)] * d
    # how many images the live cell needs: a vector shorter than the cutoff has
    # |fractional component k| < cutoff / w_k, so |s_k| <= ceil(cutoff / w_k) for wrapped pairs
    if spec.periodic:
        needed = jnp.ceil(cutoff / _perpendicular_widths(lattice))
        allocated = jnp.asarray(spec.images, needed.dtype)
        too_few = jnp.any(jnp.asarray(spec.pbc) & (needed > allocated))
    else:
        too_few = jnp.asarray(False)
    shifts = jnp.asarray(list(itertools.product(*rng)), jnp.int32)  # (S, d)
    offsets = shifts.astype(wrapped.dtype) @ lattice
    disp = (wrapped[None, :, None, :] - wrapped[:, None, None, :]) + offsets[None, None]
    dist = safe_norm(disp)  # (n, n, S)
    i = jnp.broadcast_to(jnp.arange(n)[:, None, None], dist.shape)
    j = jnp.broadcast_to(jnp.arange(n)[None, :, None], dist.shape)
    self_image = (i == j) & jnp.all(shifts == 0, axis=-1)[None, None, :]
    valid = (dist < cutoff) & ~self_image
    k = jnp.broadcast_to(shifts[None, None], (*dist.shape, d))
    return valid.ravel(), i.ravel(), j.ravel(), k.reshape(-1, d), too_few


def _cell_edges(spec, wrapped_frac, wrapped, lattice, cutoff):
    """Cell-list edges: a validity mask over (atom, neighbour bin, slot) candidates, then
    only the kept ones are decoded.

    Per candidate the work is a gather and a squared distance; no index arrays are
    materialised for the ~20x more candidates than edges.  Compaction finds the candidate of
    each output slot by binary search in the running count (a gather), which on CPU is
    several times cheaper than scattering every candidate.
    """
    n, d = wrapped.shape
    grid = jnp.asarray(spec.grid, jnp.int32)
    n_bins = math.prod(spec.grid)
    strides = jnp.asarray([math.prod(spec.grid[k + 1 :]) for k in range(d)], jnp.int32)
    cell_of = jnp.floor(wrapped_frac * grid[None, :]).astype(jnp.int32)
    cell_of = jnp.clip(cell_of, 0, grid[None, :] - 1)
    bin_id = jnp.sum(cell_of * strides[None, :], axis=-1)
    order = jnp.argsort(bin_id)
    sorted_bins = bin_id[order]
    start = jnp.searchsorted(sorted_bins, jnp.arange(n_bins), side="left")
    rank = jnp.arange(n) - start[sorted_bins]
    table = jnp.full((n_bins, spec.bin_capacity), -1, jnp.int32)
    table = table.at[sorted_bins, rank].set(order.astype(jnp.int32), mode="drop")
    bin_overflow = jnp.any(rank >= spec.bin_capacity)

    # Half shell: the own bin plus the lexicographically positive half of the neighbours
    # (13 of 26 in 3D).  With >= 3 bins per periodic axis (open axes do not wrap) b + o and
    # b - o are distinct, so every unordered pair {i, j + image} is found exactly once: from
    # i when j's bin is at a positive offset, and within the own bin only as i < j.  Each
    # pair is then emitted in both directions with opposite shifts, halving the candidate
    # pass.
    half = [o for o in itertools.product((-1, 0, 1), repeat=d) if o > (0,) * d]
    offsets = jnp.asarray([(0,) * d, *half], jnp.int32)  # (1 + (3^d - 1) / 2, d)
    nb = cell_of[:, None, :] + offsets[None, :, :]
    periodic = jnp.asarray(spec.pbc)[None, None, :]  # wrap periodic axes, clip open ones
    inside = (nb >= 0) & (nb < grid[None, None, :])
    shift = jnp.where(periodic, jnp.floor_divide(nb, grid[None, None, :]), 0)
    nb_ok = jnp.all(periodic | inside, axis=-1)
    nb = jnp.where(
        periodic, nb - shift * grid[None, None, :], jnp.clip(nb, 0, grid[None, None, :] - 1)
    )
    nb_bin = jnp.sum(nb * strides[None, None, :], axis=-1)  # (n, n_offsets)
    shift_cart = shift.astype(wrapped.dtype) @ lattice  # (n, n_offsets, d)
    cut2 = cutoff * cutoff
    own_bin = (jnp.arange(offsets.shape[0]) == 0)[:, None]
    # positions laid out by bin (empty slots at +inf, so they are never within the cutoff):
    # each neighbour bin is then one contiguous block instead of B scattered gathers
    pos_table = jnp.where((table >= 0)[..., None], wrapped[jnp.maximum(table, 0)], jnp.inf)

    def atom_mask(i):
        j = table[nb_bin[i]]  # (n_offsets, B)
        rel = pos_table[nb_bin[i]] + (shift_cart[i] - wrapped[i][None, :])[:, None, :]
        r2 = vsum(rel * rel)
        once = ~own_bin | (j > i)
        return nb_ok[i][:, None] & once & (r2 < cut2)

    valid = jax.vmap(atom_mask)(jnp.arange(n)).ravel()  # (n * n_offsets * B,)
    running = jnp.cumsum(valid.astype(jnp.int32))
    n_pairs = running[-1]
    n_pick = (spec.capacity + 1) // 2
    pick = jnp.searchsorted(running, jnp.arange(1, n_pick + 1, dtype=jnp.int32))
    pick = jnp.minimum(pick, valid.shape[0] - 1)
    per_atom = offsets.shape[0] * spec.bin_capacity
    first = (pick // per_atom).astype(jnp.int32)
    offset_id = (pick % per_atom) // spec.bin_capacity
    second = jnp.maximum(table[nb_bin[first, offset_id], pick % spec.bin_capacity], 0)
    k = shift[first, offset_id]
    # interleave i -> j (shift k) and j -> i (shift -k) so real edges stay a prefix
    senders = jnp.stack([first, second], axis=1).ravel()[: spec.capacity]
    receivers = jnp.stack([second, first], axis=1).ravel()[: spec.capacity]
    shifts = jnp.stack([k, -k], axis=1).reshape(-1, d)[: spec.capacity]
    n_edges = 2 * n_pairs
    # the bins must stay at least `cutoff` wide; otherwise neighbours can be missed
    too_thin = jnp.any(_perpendicular_widths(lattice) / grid.astype(lattice.dtype) < cutoff)
    return senders, receivers, shifts, n_edges, bin_overflow | too_thin


@functools.partial(jax.jit, static_argnums=0)
def _update(spec: NeighborSpec, positions, cutoff, lattice_or_none):
    live = None if lattice_or_none is None else jax.lax.stop_gradient(lattice_or_none)
    lattice, origin, frac = _frame(jax.lax.stop_gradient(positions), live, spec.pbc, cutoff)
    floor = jnp.where(jnp.asarray(spec.pbc), jnp.floor(frac), 0.0)
    wrapped_frac = frac - floor
    wrapped = origin[None, :] + wrapped_frac @ lattice
    if spec.method == "dense":
        valid, i, j, k, extra = _dense_candidates(spec, wrapped, lattice, cutoff)
        senders, receivers, shifts, n_edges = _compact(spec.capacity, valid, i, j, k)
    else:
        senders, receivers, shifts, n_edges, extra = _cell_edges(
            spec, wrapped_frac, wrapped, lattice, cutoff
        )
    # shifts relative to the caller's (unwrapped) positions: x = wrapped + floor @ L
    unwrap = floor.astype(jnp.int32)
    shifts = shifts + unwrap[senders] - unwrap[receivers]
    mask = jnp.arange(spec.capacity) < jnp.minimum(n_edges, spec.capacity)
    shifts = jnp.where(mask[:, None], shifts, 0)
    disp = positions[receivers] - positions[senders]
    if lattice_or_none is not None:  # the live lattice: displacements differentiable in it
        disp = disp + shifts.astype(positions.dtype) @ lattice_or_none
    disp = jnp.where(mask[:, None], disp, 0.0)
    dist = jnp.where(mask, safe_norm(disp), 0.0)
    # a non-finite position has no neighbours (comparisons with NaN are False): never a
    # plausible complete graph
    finite = jnp.all(jnp.isfinite(positions))
    if lattice_or_none is not None:
        finite = finite & jnp.all(jnp.isfinite(lattice_or_none))
    overflow = (n_edges > spec.capacity) | extra | ~finite
    return RadiusGraph(senders, receivers, shifts, disp, dist, mask, n_edges, overflow)


def _check_inputs(positions, cutoff, cell):
    positions = as_float_array(positions)
    if positions.ndim != 2 or positions.shape[1] not in (2, 3) or positions.shape[0] < 1:
        raise ValueError(
            f"positions must have shape (n, 3) or (n, 2), got shape {tuple(positions.shape)}"
        )
    if cell is not None and not isinstance(cell, PeriodicCell):
        raise ValueError(f"cell must be a PeriodicCell or None, got {type(cell).__name__}")
    if cell is not None and cell.dim != positions.shape[1]:
        raise ValueError(f"cell is {cell.dim}D but positions are {positions.shape[1]}D")
    if not is_traced(positions):
        bad = np.flatnonzero(~np.all(np.isfinite(np.asarray(positions)), axis=1))
        if bad.size:
            raise ValueError(
                f"positions must be finite: atom {int(bad[0])} is at "
                f"{np.asarray(positions)[bad[0]].tolist()} ({bad.size} non-finite atoms)"
            )
    return positions


def allocate_radius_graph(
    positions: Float[ArrayLike, "n d"],
    cutoff: float,
    *,
    cell: PeriodicCell | None = None,
    method: str = "auto",
    capacity_factor: float = 1.25,
) -> NeighborSpec:
    """Size a radius graph on the host from concrete inputs (numpy work; not jittable).

    `capacity_factor` leaves room for the graph to grow as positions move before
    reallocation is needed; `method` is "dense", "cells" or "auto" (cells when there are
    more than 256 atoms and at least 3 bins per axis).
    """
    positions = _check_inputs(positions, cutoff, cell)
    cutoff = float(cutoff)
    if not (cutoff > 0 and math.isfinite(cutoff)):
        raise ValueError(f"cutoff must be positive and finite, got {cutoff}")
    factor_ok = isinstance(capacity_factor, numbers.Real) and not isinstance(capacity_factor, bool)
    if not (factor_ok and 0 < capacity_factor < math.inf):
        raise ValueError(
            f"capacity_factor must be a positive finite number, got {capacity_factor!r}"
        )
    if method not in ("auto", "dense", "cells"):
        raise ValueError(f"method must be 'auto', 'dense' or 'cells', got {method!r}")
    n, d = positions.shape
    periodic = cell is not None
    pbc = cell.pbc if periodic else (False,) * d
    lattice_arg = None if cell is None else cell.lattice_vectors
    lattice, _, frac = _frame(positions, lattice_arg, pbc, cutoff)
    widths = np.asarray(_perpendicular_widths(lattice))
    grid = tuple(int(g) for g in np.maximum(np.floor(widths / cutoff), 1))
    cells_ok = all(g >= 3 for g, p in zip(grid, pbc, strict=True) if p)
    if method == "cells" and not cells_ok:
        raise ValueError(
            "method='cells' needs at least 3 bins per periodic axis: the cutoff must be below "
            f"a third of every periodic perpendicular cell width {widths.round(6).tolist()}; "
            "use 'dense'"
        )
    use_cells = method == "cells" or (method == "auto" and cells_ok and n > DENSE_MAX_ATOMS)
    images = (
        tuple(math.ceil(cutoff / w) if p else 0 for w, p in zip(widths, pbc, strict=True))
        if periodic
        else ()
    )
    if use_cells:
        f = np.asarray(frac)
        f = np.where(np.asarray(pbc), f - np.floor(f), f)
        bins = np.clip(np.floor(f * np.asarray(grid)).astype(int), 0, np.asarray(grid) - 1)
        occupancy = np.bincount(np.ravel_multi_index(bins.T, grid), minlength=math.prod(grid))
        bin_capacity = max(1, math.ceil(occupancy.max() * capacity_factor))
        spec = NeighborSpec("cells", 1, periodic, images, grid, bin_capacity, pbc)
    else:
        spec = NeighborSpec("dense", 1, periodic, images, grid, 0, pbc)
    count = int(_update(spec, positions, cutoff, lattice_arg).n_edges)
    capacity = max(1, math.ceil(count * capacity_factor))
    return spec._replace(capacity=capacity)


def radius_graph(
    positions: Float[ArrayLike, "n d"],
    cutoff: float,
    *,
    cell: PeriodicCell | None = None,
    spec: NeighborSpec | None = None,
    method: str = "auto",
) -> RadiusGraph:
    """Every ordered pair (i, j, image) closer than `cutoff`, with shifts and displacements.

    Without `spec`, sizes are allocated on the host from the concrete inputs (exact
    capacity); pass a `spec` from `allocate_radius_graph` to call it under `jit` and check
    `overflow` (reallocate when it is True).
    """
    positions = _check_inputs(positions, cutoff, cell)
    if spec is None:
        traced = [is_traced(positions)] + ([is_traced(cell.lattice_vectors)] if cell else [])
        if any(traced):
            raise ValueError(
                "radius_graph on traced inputs (inside jit, grad or vmap) needs "
                "spec=allocate_radius_graph(...) computed beforehand on concrete values: the "
                "edge capacity is a static size chosen on the host"
            )
        spec = allocate_radius_graph(
            positions, cutoff, cell=cell, method=method, capacity_factor=1.0
        )
    pbc = cell.pbc if cell is not None else (False,) * positions.shape[1]
    if spec.pbc == ():  # a spec written by hand without pbc: all axes alike
        spec = spec._replace(pbc=(spec.periodic,) * positions.shape[1])
    if spec.periodic != (cell is not None) or spec.pbc != pbc:
        raise ValueError(
            f"spec was allocated for a different periodicity (pbc={spec.pbc}) than `cell` "
            f"(pbc={pbc}); allocate a new spec"
        )
    lattice = None if cell is None else cell.lattice_vectors
    return _update(spec, positions, jnp.asarray(cutoff, positions.dtype), lattice)
