"""`PDEProblem` and `QuantumProblem`: what to solve, on which geometry, with which conditions.

Both are plain Python classes (not pytrees) so a user can subclass them the way the guide
does, setting attributes before calling `super().__init__`.  The arrays they hand out
(collocation points, boundary samples, residuals) come from jitted geometry code; wrap a
training step that uses them in `jax.jit` / `eqx.filter_jit` as usual.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PRNGKeyArray

from ..geometry import AbstractGeometry, MolecularGeometry, boundary_tags
from ..geometry._base import BoundarySample
from ..geometry._validation import check_int
from ..geometry.csg import tagged_boundary_quadrature
from .conditions import AbstractBoundaryCondition

SPACE_NAMES = ("x", "y", "z")


def _check_parameters(parameters) -> dict:
    if parameters is None:
        return {}
    if not isinstance(parameters, Mapping):
        raise ValueError(f"parameters must be a mapping (dict), got {type(parameters).__name__}")
    return dict(parameters)


class PDEProblem:
    """A PDE on an opifex geometry: `equation(x, u, u_derivatives) = 0` inside, boundary
    conditions on named parts of the boundary, optional initial conditions.

    Args:
        geometry: the spatial domain (any opifex geometry).
        equation: `equation(x, u, d) -> residual` for one point `x` (spatial coordinates, then
            time when the problem is time dependent), the solution value `u` and the dict `d`
            of its derivatives (see `derivatives`).
        boundary_conditions: a sequence of `DirichletBC` / `NeumannBC` / `RobinBC` /
            `PeriodicBC`.  Their `boundary` tags are checked against the geometry's tags at
            construction when the geometry carries tags; otherwise when sampled.
        initial_conditions: None, or a function `u0(x_space)` (or a sequence of them, one per
            time derivative order starting at 0).
        parameters: a dict of physical parameters (copied).  `"time_domain": (t0, t1)`
            (default (0, 1)) sets the time range sampled for time-dependent problems.
        time_dependent: whether points carry a trailing time coordinate.
    """

    def __init__(
        self,
        geometry: AbstractGeometry,
        equation: Callable,
        boundary_conditions: Sequence[AbstractBoundaryCondition],
        initial_conditions=None,
        parameters: Mapping | None = None,
        time_dependent: bool = False,
    ):
        if not isinstance(geometry, AbstractGeometry):
            raise ValueError(f"geometry must be an opifex geometry, got {type(geometry).__name__}")
        if not callable(equation):
            raise ValueError(
                f"equation must be callable as equation(x, u, u_derivatives), got {equation!r}"
            )
        if isinstance(boundary_conditions, AbstractBoundaryCondition):
            boundary_conditions = [boundary_conditions]
        bcs = tuple(boundary_conditions)
        bad = [b for b in bcs if not isinstance(b, AbstractBoundaryCondition)]
        if bad:
            raise ValueError(
                "boundary_conditions must be DirichletBC / NeumannBC / RobinBC / PeriodicBC "
                f"objects, got {type(bad[0]).__name__}"
            )
        tags = boundary_tags(geometry)
        if tags:
            for bc in bcs:
                names = (bc.boundary,) if isinstance(bc.boundary, str) else bc.boundary
                if isinstance(names, tuple):
                    missing = [n for n in names if n not in tags]
                    if missing:
                        raise ValueError(
                            f"boundary condition names boundary {missing[0]!r}, which is not a tag "
                            f"of the geometry; tags present: {list(tags)}"
                        )
        if initial_conditions is not None and not callable(initial_conditions):
            ics = tuple(initial_conditions)
            if not all(callable(f) for f in ics):
                raise ValueError(
                    "initial_conditions must be a function u0(x) or a sequence of them"
                )
            initial_conditions = ics
        if not isinstance(time_dependent, bool):
            raise ValueError(f"time_dependent must be a bool, got {time_dependent!r}")
        self.geometry = geometry
        self.equation = equation
        self.boundary_conditions = bcs
        self.initial_conditions = initial_conditions
        self.parameters = _check_parameters(parameters)
        self.time_dependent = time_dependent
        t0, t1 = self.time_domain
        if not t1 > t0:
            raise ValueError(
                f"parameters['time_domain'] must be (t0, t1) with t1 > t0, got {(t0, t1)}"
            )

    # ---------------------------------------------------------------- coordinates
    @property
    def coordinate_names(self) -> tuple[str, ...]:
        """Names of the point coordinates: x, y (, z) (, t)."""
        space = SPACE_NAMES[: self.geometry.dim]
        return (*space, "t") if self.time_dependent else space

    @property
    def time_domain(self) -> tuple[float, float]:
        t0, t1 = self.parameters.get("time_domain", (0.0, 1.0))
        return float(t0), float(t1)

    def _with_time(self, points: Array, key: PRNGKeyArray, time=None) -> Array:
        if not self.time_dependent:
            return points
        t0, t1 = self.time_domain
        if time is None:
            t = jax.random.uniform(key, points.shape[:1], points.dtype, t0, t1)
        else:
            t = jnp.full(points.shape[:1], time, points.dtype)
        return jnp.concatenate([points, t[:, None]], axis=1)

    # ---------------------------------------------------------------- sampling
    def generate_collocation_points(self, n_points: int, key: PRNGKeyArray) -> Float[Array, "n d"]:
        """`n_points` interior points uniform in area/volume (and uniform in time)."""
        n = check_int(n_points, "n_points")
        k_space, k_time = jax.random.split(key)
        return self._with_time(self.geometry.sample_interior(n, k_space), k_time)

    def sample_boundary(
        self, condition: AbstractBoundaryCondition | int, n_points: int, key: PRNGKeyArray
    ) -> BoundarySample:
        """Uniform points on the part of the boundary a condition names (by object or index
        into `boundary_conditions`), with outward normals and weights summing to the part's
        measure (times the time span for time-dependent problems)."""
        bc = self.boundary_conditions[condition] if isinstance(condition, int) else condition
        n = check_int(n_points, "n_points")
        k_space, k_time = jax.random.split(key)
        s = tagged_boundary_quadrature(self.geometry, bc.boundary, n, k_space)
        if not self.time_dependent:
            return s
        t0, t1 = self.time_domain
        return BoundarySample(self._with_time(s.points, k_time), s.normals, s.weights * (t1 - t0))

    def sample_initial(self, n_points: int, key: PRNGKeyArray) -> Float[Array, "n d"]:
        """Interior points at the initial time t0 (time-dependent problems only)."""
        if not self.time_dependent:
            raise ValueError("sample_initial needs a time-dependent problem")
        n = check_int(n_points, "n_points")
        return self._with_time(self.geometry.sample_interior(n, key), key, self.time_domain[0])

    # ---------------------------------------------------------------- residuals
    def derivatives(self, u: Callable[[Array], Array], x: Float[Array, " d"]) -> dict[str, Array]:
        """First and second derivatives of a scalar `u` at one point, by coordinate name.

        Keys: each coordinate name ("x", "t", ...), each pair in either order ("xy", "yx",
        "xx", "tt", ...), plus "grad" and "hessian" (all coordinates) and "laplacian" (the
        trace of the spatial block).  Computed with one forward-over-reverse Hessian.
        """
        names = self.coordinate_names
        if x.shape != (len(names),):
            raise ValueError(
                f"points must have shape ({len(names)},) for coordinates {names}, got {x.shape}"
            )
        grad = jax.grad(u)(x)
        hess = jax.hessian(u)(x)
        out: dict[str, Array] = {"grad": grad, "hessian": hess}
        for i, a in enumerate(names):
            out[a] = grad[i]
            for j, b in enumerate(names):
                out[a + b] = hess[i, j]
        d = self.geometry.dim
        out["laplacian"] = jnp.trace(hess[:d, :d])
        return out

    def residual(
        self, u: Callable[[Array], Array], points: Float[Array, "n d"]
    ) -> Float[Array, " n"]:
        """The equation's residual at each point for a solution `u(x) -> scalar`."""
        points = jnp.asarray(points)
        return jax.vmap(lambda x: self.equation(x, u(x), self.derivatives(u, x)))(points)

    def boundary_residuals(
        self, u: Callable[[Array], Array], n_points: int, key: PRNGKeyArray
    ) -> list[Float[Array, " n"]]:
        """Each condition's residual at `n_points` fresh points on its boundary part."""
        keys = jax.random.split(key, max(len(self.boundary_conditions), 1))
        out = []
        for bc, k in zip(self.boundary_conditions, keys, strict=False):
            s = self.sample_boundary(bc, n_points, k)
            out.append(jax.vmap(lambda x, n, bc=bc: bc.residual(u, x, n))(s.points, s.normals))
        return out

    def loss(
        self,
        u: Callable[[Array], Array],
        key: PRNGKeyArray,
        n_interior: int = 1000,
        n_boundary: int = 200,
        boundary_weight: float = 1.0,
    ) -> Float[Array, ""]:
        """Mean squared PDE residual plus `boundary_weight` times each condition's mean
        squared residual: the usual PINN loss, with fresh points from `key`."""
        k_int, k_bc = jax.random.split(key)
        interior = self.residual(u, self.generate_collocation_points(n_interior, k_int))
        total = jnp.mean(interior**2)
        for r in self.boundary_residuals(u, n_boundary, k_bc):
            total = total + boundary_weight * jnp.mean(r**2)
        return total


class QuantumProblem:
    """An electronic-structure problem on a molecule (the container; solvers live elsewhere).

    Args:
        molecular_system: a `MolecularGeometry`; positions in bohr (atomic units).
        method: the method's name, e.g. "neural_dft", "hartree_fock", "vmc" (a non-empty str).
        parameters: a dict (copied).  Checked when present: "computational_domain" (a 3D opifex
            geometry), "grid_spacing" and "basis_cutoff" (positive numbers).
        charge: total charge (int).
        multiplicity: 2S + 1; defaults to 1 for an even electron count and 2 for an odd one,
            and must have the parity the electron count allows.
    """

    def __init__(
        self,
        molecular_system: MolecularGeometry,
        method: str,
        parameters: Mapping | None = None,
        charge: int = 0,
        multiplicity: int | None = None,
    ):
        if not isinstance(molecular_system, MolecularGeometry):
            got = type(molecular_system).__name__
            raise ValueError(f"molecular_system must be a MolecularGeometry, got {got}")
        if not isinstance(method, str) or not method:
            raise ValueError(f"method must be a non-empty string, got {method!r}")
        params = _check_parameters(parameters)
        domain = params.get("computational_domain")
        if domain is not None and (not isinstance(domain, AbstractGeometry) or domain.dim != 3):
            raise ValueError("parameters['computational_domain'] must be a 3D opifex geometry")
        for name in ("grid_spacing", "basis_cutoff"):
            if name in params:
                v = params[name]
                if isinstance(v, bool) or not isinstance(v, numbers.Real) or not v > 0:
                    raise ValueError(f"parameters[{name!r}] must be a positive number, got {v!r}")
        if isinstance(charge, bool) or not isinstance(charge, numbers.Integral):
            raise ValueError(f"charge must be an int, got {charge!r}")
        n_electrons = int(np.sum(np.asarray(molecular_system.atomic_numbers))) - int(charge)
        if n_electrons < 0:
            raise ValueError(f"charge {charge} leaves a negative number of electrons")
        if multiplicity is None:
            multiplicity = 1 if n_electrons % 2 == 0 else 2
        mult = check_int(multiplicity, "multiplicity")
        if (n_electrons - (mult - 1)) % 2 or mult - 1 > n_electrons:
            raise ValueError(
                f"multiplicity {mult} is impossible for {n_electrons} electrons (2S must have "
                "the parity of the electron count and not exceed it)"
            )
        self.molecular_system = molecular_system
        self.method = method
        self.parameters = params
        self.charge = int(charge)
        self.multiplicity = mult

    @property
    def n_electrons(self) -> int:
        """Sum of the atomic numbers minus the charge."""
        return int(np.sum(np.asarray(self.molecular_system.atomic_numbers))) - self.charge

    def nuclear_repulsion_energy(self) -> Float[Array, ""]:
        """E_nn = sum_{i<j} Z_i Z_j / |R_i - R_j| in hartree (positions in bohr).
        Differentiable in the positions (forces are minus its gradient)."""
        pos = self.molecular_system.positions
        z = self.molecular_system.atomic_numbers.astype(pos.dtype)
        i, j = np.triu_indices(pos.shape[0], k=1)
        r = jnp.sqrt(jnp.sum((pos[i] - pos[j]) ** 2, axis=-1))
        return jnp.sum(z[i] * z[j] / r)

    def grid_points(
        self,
        spacing: float | None = None,
        min_distance: float = 0.5,
        domain: AbstractGeometry | None = None,
    ) -> Float[Array, "n 3"]:
        """A regular grid over the domain's bounding box, keeping points inside the domain and
        farther than `min_distance` from every nucleus (host-side: the count depends on the
        data).  `spacing` defaults to parameters["grid_spacing"], `domain` to
        parameters["computational_domain"]."""
        spacing = self.parameters.get("grid_spacing") if spacing is None else spacing
        domain = self.parameters.get("computational_domain") if domain is None else domain
        if spacing is None or not spacing > 0:
            raise ValueError(f"spacing must be a positive number, got {spacing!r}")
        if domain is None:
            raise ValueError("grid_points needs a domain (or parameters['computational_domain'])")
        b = np.asarray(domain.bounds)
        axes = [np.arange(lo, hi, spacing) for lo, hi in b]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        pts = jnp.asarray(grid, self.molecular_system.positions.dtype)
        inside = np.asarray(domain.contains(pts))
        nuclei = self.molecular_system.positions
        d2 = jnp.min(jnp.sum((pts[:, None, :] - nuclei[None, :, :]) ** 2, axis=-1), axis=1)
        keep = inside & (np.asarray(d2) > min_distance**2)
        return pts[np.flatnonzero(keep)]
