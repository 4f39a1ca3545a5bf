"""Bonded terms over explicit index lists: harmonic bonds and harmonic angles.

Both act on a fixed topology (integer index arrays), so they need no neighbour graph
(`cutoff` is None).  In a periodic cell every arm is the minimum image of its displacement,
which is the right image while bonds are shorter than half the cell's perpendicular width.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from opifex.geometry._numerics import safe_norm, vdot
from opifex.geometry._validation import finite, non_negative

from ._base import AbstractEnergy, check_call, check_indices, nan_unless_finite


def _index_array(name: str, width: int):
    def convert(x) -> Array:
        arr = jnp.asarray(x)
        if arr.size == 0:
            arr = arr.reshape(-1, width).astype(jnp.int32)
        if not jnp.issubdtype(arr.dtype, jnp.integer):
            raise ValueError(f"{name} must be an integer array, got dtype {arr.dtype}")
        _check_width(arr, width, name)
        return arr

    return convert


def _check_width(arr: Array, width: int, name: str) -> None:
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{name} must have shape (m, {width}), got shape {tuple(arr.shape)}")


def _per_item(x: Array, m: int, name: str) -> None:
    if x.shape not in ((), (m,)):
        raise ValueError(f"{name} must be a scalar or have shape ({m},), got shape {x.shape}")


def _arms(positions, cell, origin, tips):
    """Displacements positions[tips] - positions[origin], minimum-imaged in a cell."""
    disp = positions[tips] - positions[origin]
    return disp if cell is None else cell.minimum_image(disp)


class HarmonicBonds(AbstractEnergy):
    """Harmonic bond stretching, sum over bonds of 0.5 k (|x_j - x_i| - r0)^2.

    The harmonic bond term of class-I force fields (e.g. Cornell et al., J. Am. Chem. Soc.
    117, 5179 (1995), written there as K (r - r0)^2, i.e. K = k / 2).

    Args:
        pairs: (m, 2) integer atom indices (i, j) of the bonds.
        k: force constant, scalar or (m,) (energy / length^2).
        r0: rest length, scalar or (m,).
    """

    pairs: Int[Array, "m 2"] = eqx.field(converter=_index_array("pairs", 2))
    k: Float[Array, "..."] = eqx.field(converter=finite("k"))
    r0: Float[Array, "..."] = eqx.field(converter=non_negative("r0"))

    def __check_init__(self):
        m = self.pairs.shape[0]
        _per_item(self.k, m, "k")
        _per_item(self.r0, m, "r0")

    @property
    def cutoff(self) -> None:
        return None

    def __call__(self, positions, cell=None, graph=None):
        positions = check_call(positions, cell, graph)
        check_indices(self.pairs, positions.shape[0], "pairs")
        return nan_unless_finite(_bond_sum(self, positions, cell), positions, cell)


# Jitted as wholes (as the pair sums): eager calls would otherwise dispatch every small
# operation of the vmapped kernels, and their gradients, one by one.
@eqx.filter_jit
def _bond_sum(term: HarmonicBonds, positions, cell):
    m = term.pairs.shape[0]
    r = safe_norm(_arms(positions, cell, term.pairs[:, 0], term.pairs[:, 1]))

    def bond(r, k, r0):
        return 0.5 * k * (r - r0) ** 2

    k, r0 = jnp.broadcast_to(term.k, (m,)), jnp.broadcast_to(term.r0, (m,))
    return jnp.sum(jax.vmap(bond)(r, k, r0))


def bond_angle(u: Float[Array, " d"], v: Float[Array, " d"]) -> Float[Array, ""]:
    """The angle in [0, pi] between two arms, atan2(|u x v|, u . v).

    Unlike arccos(u.v / |u||v|), whose derivative is infinite at 0 and pi, this is
    well-conditioned everywhere and its gradient is finite at straight and folded angles (the
    |u x v| norm is a safe norm).  An arm of zero length gives angle 0 with zero gradient.
    """
    if u.shape[-1] == 3:
        cross = jnp.cross(u, v)
    else:
        cross = (u[0] * v[1] - u[1] * v[0])[None]
    sin_part, cos_part = safe_norm(cross), vdot(u, v)
    # atan2's derivative is 0/0 at (0, 0) (a zero arm): feed it (0, 1) there instead
    ok = sin_part * sin_part + cos_part * cos_part > jnp.finfo(u.dtype).tiny
    return jnp.where(
        ok, jnp.arctan2(jnp.where(ok, sin_part, 0.0), jnp.where(ok, cos_part, 1.0)), 0.0
    )


class HarmonicAngles(AbstractEnergy):
    """Harmonic angle bending, sum over triples of 0.5 k (theta - theta0)^2.

    theta is the angle at the vertex j of the triple (i, j, l) between x_i - x_j and
    x_l - x_j, computed as atan2(|u x v|, u . v) (see `bond_angle`).  The harmonic angle term
    of class-I force fields (Cornell et al., J. Am. Chem. Soc. 117, 5179 (1995), written
    there as K (theta - theta0)^2).

    Args:
        triples: (m, 3) integer atom indices (i, j, l), j the vertex.
        k: force constant, scalar or (m,) (energy / radian^2).
        theta0: rest angle in radians, scalar or (m,).
    """

    triples: Int[Array, "m 3"] = eqx.field(converter=_index_array("triples", 3))
    k: Float[Array, "..."] = eqx.field(converter=finite("k"))
    theta0: Float[Array, "..."] = eqx.field(converter=finite("theta0"))

    def __check_init__(self):
        m = self.triples.shape[0]
        _per_item(self.k, m, "k")
        _per_item(self.theta0, m, "theta0")

    @property
    def cutoff(self) -> None:
        return None

    def angles(self, positions, cell=None) -> Float[Array, " m"]:
        """The (m,) angles theta in radians of the current positions."""
        positions = check_call(positions, cell, None)
        check_indices(self.triples, positions.shape[0], "triples")
        return _angle_values(self.triples, positions, cell)

    def __call__(self, positions, cell=None, graph=None):
        positions = check_call(positions, cell, graph)
        check_indices(self.triples, positions.shape[0], "triples")
        return nan_unless_finite(_angle_sum(self, positions, cell), positions, cell)


@eqx.filter_jit
def _angle_values(triples, positions, cell):
    vertex = triples[:, 1]
    u = _arms(positions, cell, vertex, triples[:, 0])
    v = _arms(positions, cell, vertex, triples[:, 2])
    return jax.vmap(bond_angle)(u, v)


@eqx.filter_jit
def _angle_sum(term: HarmonicAngles, positions, cell):
    m = term.triples.shape[0]
    theta = _angle_values(term.triples, positions, cell)

    def angle(theta, k, theta0):
        return 0.5 * k * (theta - theta0) ** 2

    k, theta0 = jnp.broadcast_to(term.k, (m,)), jnp.broadcast_to(term.theta0, (m,))
    return jnp.sum(jax.vmap(angle)(theta, k, theta0))
