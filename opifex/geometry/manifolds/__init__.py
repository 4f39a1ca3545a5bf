"""Riemannian manifolds (sphere, Poincaré ball, Euclidean), tangent spaces, and Riemannian
optax optimisers over products of them."""

from ._base import AbstractManifold as AbstractManifold
from ._euclidean import EuclideanManifold as EuclideanManifold
from ._hyperbolic import HyperbolicManifold as HyperbolicManifold
from ._optim import (
    RiemannianAdamState as RiemannianAdamState,
    RiemannianSGDState as RiemannianSGDState,
    riemannian_adam as riemannian_adam,
    riemannian_sgd as riemannian_sgd,
)
from ._sphere import SphericalManifold as SphericalManifold
from ._tangent import TangentSpace as TangentSpace
