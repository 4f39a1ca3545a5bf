"""Robust losses as residual reweighting, so they work with least-squares solvers.

A robust loss rho acts on the squared scaled residual z = (r / s)^2 and the fit minimises
0.5 * s^2 * sum rho(z_i) (the convention of `scipy.optimize.least_squares`).  Least-squares
solvers only see residuals, so each residual is replaced by

    r~ = r * sqrt(rho(z) / z),   whence   0.5 * sum r~^2 = 0.5 * s^2 * sum rho(z),

the square-rooted form of Triggs, McLauchlan, Hartley & Fitzgibbon, "Bundle Adjustment - A
Modern Synthesis" (2000), sec. 4.3; the gradient of the objective is exact, Gauss-Newton sees
an approximate (robustified) Hessian.  rho(z)/z is written in closed form (or by its Taylor
series near z = 0), so r~ and its derivative stay finite at r = 0.

Definitions (rho(0) = 0, rho'(0) = 1): linear z; Huber z if z <= 1 else 2 sqrt(z) - 1;
soft-L1 2 (sqrt(1 + z) - 1); Cauchy log(1 + z); arctan arctan(z).
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from opifex.geometry._numerics import eps


class AbstractLoss(eqx.Module):
    """A robust loss rho(z) of the squared scaled residual z = (r / scale)^2."""

    @abc.abstractmethod
    def rho(self, z: Float[Array, "..."]) -> Float[Array, "..."]:
        """The loss at z >= 0."""

    @abc.abstractmethod
    def ratio(self, z: Float[Array, "..."]) -> Float[Array, "..."]:
        """rho(z) / z, finite at z = 0 (where it is rho'(0) = 1)."""

    def reweight(self, r: Float[Array, " n"], scale: Float[Array, ""]) -> Float[Array, " n"]:
        """Residuals r~ with 0.5 sum r~^2 = 0.5 scale^2 sum rho((r / scale)^2)."""
        z = (r / scale) ** 2
        return r * jnp.sqrt(self.ratio(z))


class Linear(AbstractLoss):
    """rho(z) = z: ordinary least squares."""

    def rho(self, z):
        return z

    def ratio(self, z):
        return jnp.ones_like(z)


class Huber(AbstractLoss):
    """rho(z) = z for z <= 1, 2 sqrt(z) - 1 beyond (Huber 1964, "Robust estimation of a
    location parameter", eq. 3, in the z = r^2 convention)."""

    def rho(self, z):
        big = z > 1
        return jnp.where(big, 2 * jnp.sqrt(jnp.where(big, z, 1.0)) - 1, z)

    def ratio(self, z):
        big = z > 1
        zs = jnp.where(big, z, 1.0)
        return jnp.where(big, (2 * jnp.sqrt(zs) - 1) / zs, 1.0)


class SoftL1(AbstractLoss):
    """rho(z) = 2 (sqrt(1 + z) - 1), a smooth L1 (Triggs et al. 2000, sec. 4.3)."""

    def rho(self, z):
        return 2 * (jnp.sqrt(1 + z) - 1)

    def ratio(self, z):
        # 2 (sqrt(1+z) - 1) / z = 2 / (sqrt(1+z) + 1): no cancellation at z -> 0
        return 2 / (jnp.sqrt(1 + z) + 1)


class Cauchy(AbstractLoss):
    """rho(z) = log(1 + z), the Cauchy (Lorentzian) loss (Triggs et al. 2000, sec. 4.3)."""

    def rho(self, z):
        return jnp.log1p(z)

    def ratio(self, z):
        # log1p(z)/z = 1 - z/2 + z^2/3 - ...; the series below eps^(1/3) keeps 1/z off 0
        small = z < eps(z.dtype) ** (1 / 3)
        zs = jnp.where(small, 1.0, z)
        return jnp.where(small, 1 - z / 2 + z * z / 3, jnp.log1p(zs) / zs)


class Arctan(AbstractLoss):
    """rho(z) = arctan(z), bounded by pi/2 (scipy.optimize.least_squares' 'arctan')."""

    def rho(self, z):
        return jnp.arctan(z)

    def ratio(self, z):
        # arctan(z)/z = 1 - z^2/3 + ...
        small = z < eps(z.dtype) ** (1 / 3)
        zs = jnp.where(small, 1.0, z)
        return jnp.where(small, 1 - z * z / 3, jnp.arctan(zs) / zs)


_BY_NAME = {
    "linear": Linear,
    "huber": Huber,
    "soft_l1": SoftL1,
    "cauchy": Cauchy,
    "arctan": Arctan,
}


def as_loss(loss: str | AbstractLoss) -> AbstractLoss:
    """A loss object from a name ('linear', 'huber', 'soft_l1', 'cauchy', 'arctan') or object."""
    if isinstance(loss, AbstractLoss):
        return loss
    if isinstance(loss, str) and loss in _BY_NAME:
        return _BY_NAME[loss]()
    raise ValueError(f"loss must be one of {sorted(_BY_NAME)} or an AbstractLoss, got {loss!r}")
