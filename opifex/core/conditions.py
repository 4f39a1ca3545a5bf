"""Boundary conditions that name a part of a geometry's boundary.

`boundary` is a tag attached with `opifex.geometry.tag` (it survives CSG: "wall" can be the
outer circle of a slotted annulus and "symmetry" its slot), a sequence of tags, a predicate
`f(point) -> bool` on one point, or None for the whole boundary.  `value` is a number, an
array, or a function `g(x)` of one point `x` (space coordinates, then time if the problem is
time dependent).

Each condition turns a solution `u(x) -> scalar` into a residual at one boundary point with
outward normal `n`, which a PINN drives to zero:

| condition   | residual                                  |
|-------------|-------------------------------------------|
| DirichletBC | u(x) - g(x)                               |
| NeumannBC   | grad u(x) . n - g(x)                      |
| RobinBC     | alpha u(x) + beta grad u(x) . n - g(x)    |
| PeriodicBC  | u(x) - u(x + offset)  (x on `boundary`)   |
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

Boundary = str | Sequence[str] | Callable[[Array], Array] | None


def _check_boundary(boundary) -> Boundary:
    if boundary is None or callable(boundary):
        return boundary
    if isinstance(boundary, str):
        if not boundary:
            raise ValueError("boundary must be a non-empty tag name")
        return boundary
    if isinstance(boundary, Sequence) and boundary and all(isinstance(b, str) for b in boundary):
        return tuple(boundary)
    raise ValueError(
        f"boundary must be a tag, a sequence of tags, a predicate or None, got {boundary!r}"
    )


def _check_value(value):
    if callable(value):
        return value
    try:
        arr = jnp.asarray(value)
    except TypeError as err:
        raise ValueError(
            f"value must be a number, an array or a function of x, got {value!r}"
        ) from err
    if not jnp.issubdtype(arr.dtype, jnp.number):
        raise ValueError(f"value must be numeric, got dtype {arr.dtype}")
    return arr


def _evaluate(value, x: Array) -> Array:
    return jnp.asarray(value(x) if callable(value) else value, x.dtype)


class AbstractBoundaryCondition(eqx.Module):
    """A condition on the part of the boundary named by `boundary`."""

    boundary: eqx.AbstractVar[Boundary]

    @abc.abstractmethod
    def residual(
        self, u: Callable[[Array], Array], x: Float[Array, " d"], normal: Float[Array, " d"]
    ) -> Float[Array, ""]:
        """The condition's residual at one boundary point `x` with outward unit `normal`
        (spatial part; a trailing time coordinate of `x` has no normal component)."""


def _normal_derivative(u, x: Array, normal: Array) -> Array:
    g = jax.grad(u)(x)
    return jnp.dot(g[: normal.shape[0]], normal)


class DirichletBC(AbstractBoundaryCondition):
    """u = value on the boundary part."""

    boundary: Boundary = eqx.field(static=True, converter=_check_boundary)
    value: ArrayLike | Callable = eqx.field(default=0.0, converter=_check_value)

    def residual(self, u, x, normal):
        return u(x) - _evaluate(self.value, x)


class NeumannBC(AbstractBoundaryCondition):
    """du/dn = value on the boundary part (n the outward normal)."""

    boundary: Boundary = eqx.field(static=True, converter=_check_boundary)
    value: ArrayLike | Callable = eqx.field(default=0.0, converter=_check_value)

    def residual(self, u, x, normal):
        return _normal_derivative(u, x, normal) - _evaluate(self.value, x)


class RobinBC(AbstractBoundaryCondition):
    """alpha u + beta du/dn = value on the boundary part."""

    boundary: Boundary = eqx.field(static=True, converter=_check_boundary)
    alpha: ArrayLike = eqx.field(default=1.0, converter=jnp.asarray)
    beta: ArrayLike = eqx.field(default=1.0, converter=jnp.asarray)
    value: ArrayLike | Callable = eqx.field(default=0.0, converter=_check_value)

    def residual(self, u, x, normal):
        du_dn = _normal_derivative(u, x, normal)
        return self.alpha * u(x) + self.beta * du_dn - _evaluate(self.value, x)


class PeriodicBC(AbstractBoundaryCondition):
    """u(x) = u(x + offset) for x on the boundary part (e.g. the left edge of a channel with
    `offset` the channel length along x, which lands on the right edge)."""

    boundary: Boundary = eqx.field(static=True, converter=_check_boundary)
    offset: Float[Array, " d"] = eqx.field(converter=jnp.asarray)

    def __check_init__(self):
        if jnp.ndim(self.offset) != 1:
            raise ValueError(
                f"offset must be a vector (d,) from a point on `boundary` to its partner, "
                f"got {self.offset!r}"
            )

    def residual(self, u, x, normal):
        shift = jnp.zeros_like(x).at[: self.offset.shape[0]].set(self.offset.astype(x.dtype))
        return u(x) - u(x + shift)
