"""Training sets built from geometry, without downloads.

- `EnergyDataset`: configurations of the same n atoms (positions (b, n, d)), their energies
  (b,) and forces (b, n, d), the graph radius `cutoff` and a host-allocated `NeighborSpec`
  for it.  `lj_cluster_dataset` generates Lennard-Jones or Morse clusters with energies and
  forces from `fitting.energies`.
- `FieldDataset`: operator learning on one mesh: node coordinates of a CSG domain, a radius
  graph over them, the domain's SDF at the nodes, and pairs of input and target fields.
  `mesh_field_dataset` samples Poisson pairs -Laplacian(u) = f (Dirichlet boundary value
  problems solved on the mesh, or manufactured solutions).

Both are equinox modules of arrays: `take(index)` gathers samples (jittable, static batch
shapes) and `split(fraction, key)` draws a validation set.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse
import scipy.sparse.linalg
import scipy.spatial
from jaxtyping import Array, ArrayLike, Float, Int, PRNGKeyArray

from opifex.geometry import AbstractGeometry, Circle, Rectangle, difference
from opifex.geometry._numerics import safe_norm
from opifex.geometry._validation import check_int, finite
from opifex.geometry.mesh import geometry_grid
from opifex.geometry.molecular import NeighborSpec
from opifex.geometry.molecular._neighbors import DENSE_MAX_ATOMS

from .energies import AbstractEnergy, LennardJones, Morse
from .energies._base import check_cutoff


def _check_fraction(fraction) -> float:
    ok = not isinstance(fraction, bool) and np.ndim(fraction) == 0
    value = float(fraction) if ok else math.nan
    if not (0.0 < value < 1.0):
        raise ValueError(f"fraction must be a number in (0, 1), got {fraction!r}")
    return value


def _as_key(key) -> Array:
    """A raw uint32 PRNG key from an int seed, a raw key or a typed key."""
    if isinstance(key, int) and not isinstance(key, bool):
        return jax.random.PRNGKey(key)
    key = jnp.asarray(key) if not isinstance(key, jax.Array) else key
    if jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    if key.dtype != jnp.uint32 or key.shape != (2,):
        raise ValueError(f"key must be an int seed or a PRNG key, got {key!r}")
    return key


def host_rng(key, *salt: int) -> np.random.Generator:
    """A NumPy generator seeded by a PRNG key (and integer salts), for host-side draws.

    Dataset generation and shuffling draw on the host: a jitted JAX sampler compiles for
    seconds per shape on CPU, while the draws themselves are a negligible cost here.  The
    stream is a pure function of (key, salt): same key, same data.
    """
    words = [int(w) for w in np.asarray(_as_key(key)).ravel()]
    return np.random.default_rng([*words, *(int(k) for k in salt)])


def split_indices(n: int, fraction: float, key) -> tuple[np.ndarray, np.ndarray]:
    """Random (train, validation) index arrays, round(fraction * n) validation samples."""
    fraction = _check_fraction(fraction)
    n_val = round(fraction * n)
    if not 1 <= n_val <= n - 1:
        raise ValueError(
            f"fraction {fraction} of {n} samples leaves an empty training or validation set"
        )
    perm = host_rng(key).permutation(n)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


class EnergyDataset(eqx.Module):
    """Configurations of the same atoms with energies and forces.

    Args:
        positions: (b, n, d) coordinates, d = 2 or 3, the same n atoms in every sample.
        energies: (b,) energies.
        forces: (b, n, d) forces (minus the energy gradient).
        cutoff: graph radius a model of this data uses (static, > 0).
        spec: `NeighborSpec` for radius `cutoff` covering every configuration, or None to
            allocate one here on the host, sized from the data with 25% spare capacity: a
            dense search up to 256 atoms, else cell lists (bins of the most compact
            configuration, bin capacity from the fullest bin of any).
    """

    positions: Float[Array, "b n d"]
    energies: Float[Array, " b"]
    forces: Float[Array, "b n d"]
    cutoff: float = eqx.field(static=True)
    spec: NeighborSpec = eqx.field(static=True)

    def __init__(self, positions, energies, forces, cutoff: float, spec=None):
        # a NaN label would train to NaN (or be averaged away by a masked loss) silently
        positions, energies = finite("positions")(positions), finite("energies")(energies)
        forces = finite("forces")(forces)
        if positions.ndim != 3 or positions.shape[2] not in (2, 3) or positions.shape[1] < 1:
            raise ValueError(
                "positions must have shape (b, n, 3) or (b, n, 2) (samples, atoms, coordinates), "
                f"got shape {tuple(positions.shape)}"
            )
        b = positions.shape[0]
        if b < 1:
            raise ValueError("positions must hold at least one configuration")
        if energies.shape != (b,):
            raise ValueError(
                f"energies must have shape ({b},), one per configuration, got shape "
                f"{tuple(energies.shape)}"
            )
        if forces.shape != positions.shape:
            raise ValueError(
                f"forces must have the positions' shape {tuple(positions.shape)}, got shape "
                f"{tuple(forces.shape)}"
            )
        cutoff = check_cutoff(cutoff)
        if cutoff is None:
            raise ValueError("cutoff must be a positive float, got None")
        if spec is None:
            spec = _allocate_spec(positions, cutoff)
        elif not isinstance(spec, NeighborSpec) or spec.periodic:
            raise ValueError("spec must be a non-periodic NeighborSpec or None")
        self.positions, self.energies, self.forces = positions, energies, forces
        self.cutoff, self.spec = cutoff, spec

    def __len__(self) -> int:
        return self.positions.shape[0]

    @property
    def n_atoms(self) -> int:
        """Atoms per configuration."""
        return self.positions.shape[1]

    def take(self, index: Int[ArrayLike, " k"]) -> EnergyDataset:
        """The samples at `index` (jittable; the spec and cutoff are kept)."""
        return eqx.tree_at(
            lambda d: (d.positions, d.energies, d.forces),
            self,
            (self.positions[index], self.energies[index], self.forces[index]),
        )

    def split(self, fraction: float, key) -> tuple[EnergyDataset, EnergyDataset]:
        """(train, validation) with round(fraction * b) random validation samples."""
        train, val = split_indices(len(self), fraction, key)
        return self.take(jnp.asarray(train)), self.take(jnp.asarray(val))


def _pair_counts(x: np.ndarray, cutoff: float) -> np.ndarray:
    """Ordered pairs closer than `cutoff` in each configuration of (b, n, d), on the host."""
    return np.array([2 * len(scipy.spatial.cKDTree(xb).query_pairs(cutoff)) for xb in x])


def _allocate_spec(positions: Array, cutoff: float) -> NeighborSpec:
    # sized from the data, which is fixed: 25% above the largest configuration's pair count
    # (an all-pairs capacity n (n - 1) made training at 128 atoms 6 times slower than this
    # in benchmarks/bench_train.py); the counts come from a k-d tree, so no compilation
    x = np.asarray(positions, np.float64)
    n = x.shape[1]
    counts = _pair_counts(x, cutoff)
    if n <= DENSE_MAX_ATOMS:
        capacity = min(max(1, math.ceil(1.25 * int(counts.max()))), max(1, n * (n - 1)))
        return NeighborSpec("dense", capacity, False)
    # cell lists over each configuration's bounding box (as the search frames an open
    # system): the bins per axis of the most compact configuration keep every bin at least
    # `cutoff` wide in all of them, and the bin capacity covers the fullest bin of any
    lo = x.min(axis=1, keepdims=True)
    extent = np.maximum((x.max(axis=1, keepdims=True) - lo) * (1 + 1e-9) + 1e-12, cutoff)
    grid = np.maximum(np.floor(extent.min(axis=(0, 1)) / cutoff), 1).astype(int)
    bins = np.clip(np.floor((x - lo) / extent * grid).astype(int), 0, grid - 1)
    flat = np.ravel_multi_index(tuple(np.moveaxis(bins, -1, 0)), tuple(grid))  # (b, n)
    fullest = max(int(np.bincount(row, minlength=int(grid.prod())).max()) for row in flat)
    capacity = math.ceil(1.25 * int(counts.max()))
    return NeighborSpec(
        "cells", capacity, False, (), tuple(int(g) for g in grid), math.ceil(1.25 * fullest)
    )


def _hard_core_ball(
    rng: np.random.Generator, b: int, n: int, radius: float, min_dist: float
) -> np.ndarray:
    """b sets of n points uniform in a ball of `radius`, no two closer than `min_dist`.

    Random sequential addition (Widom, J. Chem. Phys. 44, 3888 (1966)): each point is drawn
    uniformly in the ball until it keeps `min_dist` from the points already placed.  A host
    loop over the n insertions, each vectorised over the b sets.
    """
    x = np.zeros((b, n, 3))
    for i in range(n):
        pending = np.arange(b)
        for _ in range(10_000):
            u = rng.normal(size=(pending.size, 3))
            u /= np.linalg.norm(u, axis=-1, keepdims=True)
            p = u * radius * rng.uniform(size=(pending.size, 1)) ** (1 / 3)
            gap = np.linalg.norm(x[pending, :i] - p[:, None], axis=-1).min(axis=1, initial=np.inf)
            ok = gap >= min_dist
            x[pending[ok], i] = p[ok]
            pending = pending[~ok]
            if pending.size == 0:
                break
        else:
            raise ValueError(
                f"could not place {n} atoms {min_dist} apart in a ball of radius {radius}"
            )
    return x


def _nearest(x: np.ndarray) -> np.ndarray:
    """(b, n) distance of every atom to its nearest neighbour (k-d tree per configuration)."""
    return np.stack([scipy.spatial.cKDTree(xb).query(xb, k=2)[0][:, 1] for xb in x])


def _spacing(energy: AbstractEnergy, spacing) -> float:
    if spacing is not None:
        value = float(spacing)
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"spacing must be a positive number, got {spacing!r}")
        return value
    if isinstance(energy, LennardJones):
        return float(2 ** (1 / 6) * energy.sigma)  # the pair minimum
    if isinstance(energy, Morse):
        return float(energy.r_e)
    raise ValueError(
        f"spacing (the equilibrium pair distance) is needed for a {type(energy).__name__}"
    )


def lj_cluster_dataset(
    n_configs: int,
    n_atoms: int,
    key: PRNGKeyArray | int,
    *,
    energy: AbstractEnergy | None = None,
    noise: float = 0.05,
    cutoff: float | None = None,
    spacing: float | None = None,
    max_steps: int = 120,
    min_distance: float = 0.8,
) -> EnergyDataset:
    """Perturbed compact clusters with energies and forces from an energy term.

    Each configuration: n atoms drawn uniformly in a ball of radius 0.7 s n^(1/3) (s the
    pair equilibrium distance; close packing fills a ball of 0.55 s n^(1/3)) with no two
    closer than `min_distance * s` (random sequential addition), relaxed by a random number
    t in [max_steps / 4, max_steps] of normalised steepest-descent steps (the largest atom
    step 0.1 s, shrinking geometrically to 0.002 s), then jittered and centred.  Small t
    leaves rough clusters, large t clusters near a local minimum, so the set spans the path
    a relaxation takes.  The jitter of an atom is Gaussian, standard deviation `noise * s`
    per coordinate, shortened where needed to half the atom's nearest-neighbour distance
    minus `min_distance * s`: no jitter can then bring a pair closer than
    `min_distance * s` (each of the two atoms moves less than half the pair's slack), so
    clusters of any size keep the noise (plain Gaussian jitter of 0.05 s put a pair below
    0.8 s in nearly every 512-atom cluster).  A relaxed configuration with a pair closer
    than that (rare) is drawn again (host-side rejection, a bounded number of rounds).

    Args:
        n_configs: number of configurations b.
        n_atoms: atoms per configuration n (>= 2).
        key: PRNG key or int seed.
        energy: the reference energy (default `LennardJones()`, epsilon = sigma = 1, no
            cutoff); any `AbstractEnergy` with `spacing` given.
        noise: jitter standard deviation in units of s.
        cutoff: graph radius for models of this data (default 2.2 s, about 2.5 sigma for
            Lennard-Jones, the usual truncation).
        spacing: s (default 2^(1/6) sigma for Lennard-Jones, r_e for Morse).
        max_steps: most descent steps.
        min_distance: smallest allowed pair distance in units of s.

    Returns:
        An `EnergyDataset`; energies and forces in the energy's units.
    """
    n_configs = check_int(n_configs, "n_configs")
    n_atoms = check_int(n_atoms, "n_atoms", minimum=2)
    max_steps = check_int(max_steps, "max_steps", minimum=4)
    energy = LennardJones() if energy is None else energy
    if not isinstance(energy, AbstractEnergy):
        raise ValueError(f"energy must be an AbstractEnergy, got {type(energy).__name__}")
    s = _spacing(energy, spacing)
    if isinstance(noise, bool) or not (np.ndim(noise) == 0 and float(noise) >= 0):
        raise ValueError(f"noise must be a number >= 0, got {noise!r}")
    cutoff = 2.2 * s if cutoff is None else cutoff
    key = _as_key(key)
    dtype = jnp.result_type(float)
    relax = _descent(energy, float(s), max_steps)
    out = np.zeros((n_configs, n_atoms, 3))
    todo = np.arange(n_configs)
    radius = 0.7 * s * n_atoms ** (1 / 3)
    floor = min_distance * s
    for attempt in range(20):  # host-side rejection of overlapping configurations
        rng = host_rng(key, attempt)
        x0 = _hard_core_ball(rng, n_configs, n_atoms, radius, floor)
        t_stop = rng.integers(max_steps // 4, max_steps + 1, size=n_configs)
        jitter = noise * s * rng.normal(size=(n_configs, n_atoms, 3))
        # a full batch every round: one compiled shape
        x = np.asarray(relax(jnp.asarray(x0, dtype), jnp.asarray(t_stop)), np.float64)
        x = x[: todo.size]
        nearest = _nearest(x)
        ok = nearest.min(axis=1) >= floor
        # each atom moves less than half its slack to the nearest neighbour: a pair (i, j)
        # then stays at least d_ij - (d_i - floor) / 2 - (d_j - floor) / 2 >= floor apart
        slack = np.maximum(nearest - floor, 0.0)[..., None] / 2
        length = np.linalg.norm(jitter[: todo.size], axis=-1, keepdims=True)
        x = x + jitter[: todo.size] * np.minimum(1.0, slack / np.maximum(length, 1e-300))
        x = x - x.mean(axis=1, keepdims=True)
        out[todo[ok]] = x[ok]
        todo = todo[~ok]
        if todo.size == 0:
            break
    else:
        raise ValueError(
            f"could not draw {todo.size} of the clusters without a pair closer than "
            f"min_distance * spacing = {floor}; lower min_distance"
        )
    positions = jnp.asarray(out, dtype)
    energies, forces = _label(energy, positions)
    return EnergyDataset(positions, energies, forces, cutoff)


def _descent(energy, s: float, max_steps: int):
    """Jitted normalised steepest descent of a batch (b, n, 3), t_stop (b,) steps each."""
    decay = (0.002 / 0.1) ** (1 / max_steps)

    def one(x0, t_stop):
        grad = jax.grad(lambda x: energy(x))

        def step(x, t):
            g = grad(x)
            gmax = jnp.max(safe_norm(g))
            size = 0.1 * s * decay ** t.astype(x.dtype)
            dx = -size * g / jnp.maximum(gmax, jnp.finfo(x.dtype).tiny)
            return jnp.where(t < t_stop, x + dx, x), None

        x, _ = jax.lax.scan(step, x0, jnp.arange(max_steps))
        return x

    return jax.jit(jax.vmap(one))


def _label(energy: AbstractEnergy, positions: Array) -> tuple[Array, Array]:
    value_and_grad = jax.jit(jax.vmap(jax.value_and_grad(lambda x: energy(x))))
    e, g = value_and_grad(positions)
    return e, -g


class FieldDataset(eqx.Module):
    """Input and target fields on the nodes of one mesh, for operator learning.

    Args:
        coords: (n, d) node coordinates.
        edges: (e, 2) (sender, receiver) rows of the radius graph over the nodes.
        edge_features: (e, k) edge features (here displacement / h and distance / h, h the
            graph radius).
        sdf: (n,) signed distance of the domain at the nodes (negative inside).
        inputs: (b, n, c) input fields.
        targets: (b, n, o) target fields.
    """

    coords: Float[Array, "n d"]
    edges: Int[Array, "e 2"]
    edge_features: Float[Array, "e k"]
    sdf: Float[Array, " n"]
    inputs: Float[Array, "b n c"]
    targets: Float[Array, "b n o"]

    def __check_init__(self):
        n = self.coords.shape[0]
        if self.coords.ndim != 2:
            raise ValueError(f"coords must have shape (n, d), got {self.coords.shape}")
        if self.edges.ndim != 2 or self.edges.shape[1] != 2:
            raise ValueError(f"edges must have shape (e, 2), got {self.edges.shape}")
        if self.edge_features.ndim != 2 or self.edge_features.shape[0] != self.edges.shape[0]:
            raise ValueError(
                f"edge_features must have shape ({self.edges.shape[0]}, k), got "
                f"{self.edge_features.shape}"
            )
        if self.sdf.shape != (n,):
            raise ValueError(f"sdf must have shape ({n},), got {self.sdf.shape}")
        if self.inputs.ndim != 3 or self.inputs.shape[1] != n:
            raise ValueError(f"inputs must have shape (b, {n}, c), got {self.inputs.shape}")
        if self.targets.ndim != 3 or self.targets.shape[:2] != self.inputs.shape[:2]:
            raise ValueError(
                f"targets must have shape ({self.inputs.shape[0]}, {n}, o), got "
                f"{self.targets.shape}"
            )

    def __len__(self) -> int:
        return self.inputs.shape[0]

    def take(self, index: Int[ArrayLike, " k"]) -> FieldDataset:
        """The samples at `index` (jittable; the mesh and graph are shared)."""
        return eqx.tree_at(
            lambda d: (d.inputs, d.targets), self, (self.inputs[index], self.targets[index])
        )

    def split(self, fraction: float, key) -> tuple[FieldDataset, FieldDataset]:
        """(train, validation) with round(fraction * b) random validation samples."""
        train, val = split_indices(len(self), fraction, key)
        return self.take(jnp.asarray(train)), self.take(jnp.asarray(val))


def default_domain() -> AbstractGeometry:
    """The plate with a hole: the square [-1, 1]^2 minus a disc of radius 0.4 at (0.3, 0.2)."""
    square = Rectangle(center=jnp.zeros(2), width=2.0, height=2.0)
    return difference(square, Circle(center=jnp.array([0.3, 0.2]), radius=0.4))


def dirichlet_laplacian(grid) -> scipy.sparse.csc_matrix:
    """-Laplacian_h with u = 0 off the domain, on the nodes of a `GeometryGrid` (n, n), SPD.

    The standard (2d + 1)-point finite-difference stencil (5 points in 2D, 7 in 3D):
    (-Laplacian_h u)_i = sum_a (2 u_i - u_{i+e_a} - u_{i-e_a}) / h_a^2, where a neighbour that is
    not a node of the grid (outside the domain or past the grid's edge) contributes u = 0: the
    Dirichlet condition on the staircase boundary, first-order accurate in h near a curved
    boundary (LeVeque, Finite Difference Methods for Ordinary and Partial Differential
    Equations (2007), Sec. 3.2; the first-order treatment of irregular boundaries, Sec. 3.9).
    Symmetric positive definite (a Dirichlet graph Laplacian), so every solve is unique.
    """
    shape = tuple(int(k) for k in grid.shape)
    index = np.asarray(grid.index, np.int64)
    n = index.shape[0]
    spacing = np.asarray(grid.spacing, np.float64)
    slot = np.full(math.prod(shape), -1, np.int64)
    slot[index] = np.arange(n)
    multi = np.stack(np.unravel_index(index, shape))  # (d, n) grid coordinates of each node
    rows, cols, vals = [np.arange(n)], [np.arange(n)], [np.full(n, np.sum(2 / spacing**2))]
    for a, size in enumerate(shape):
        for step in (-1, 1):
            q = multi.copy()
            q[a] += step
            on_grid = (q[a] >= 0) & (q[a] < size)
            nb = np.full(n, -1, np.int64)
            nb[on_grid] = slot[np.ravel_multi_index(q[:, on_grid], shape)]
            keep = nb >= 0
            rows.append(np.nonzero(keep)[0])
            cols.append(nb[keep])
            vals.append(np.full(int(keep.sum()), -1 / spacing[a] ** 2))
    return scipy.sparse.csc_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    )


_PROBLEMS = ("dirichlet", "manufactured")


def mesh_field_dataset(
    n_samples: int,
    key: PRNGKeyArray | int,
    *,
    domain: AbstractGeometry | None = None,
    resolution: int = 16,
    n_modes: int = 3,
    max_wavenumber: int = 2,
    radius: float | None = None,
    problem: str = "dirichlet",
) -> FieldDataset:
    """Poisson pairs (f, u), -Laplacian(u) = f, on the grid nodes of a domain.

    The forcing is a random sum of sine modes, f(x) = sum_m c_m sin(k_m . x + phi_m), with
    integer wave vectors k_m (components in [-K, K], not zero), phases phi_m ~ U[0, 2 pi) and
    c_m ~ N(0, 1).  Two problems:

    - `"dirichlet"` (default): the boundary value problem -Laplacian(u) = f in the domain,
      u = 0 on its boundary, discretised by `dirichlet_laplacian` (the finite-difference
      stencil with u = 0 at grid nodes outside the domain) and solved exactly (sparse LU) on
      the host.  Its solution operator f -> u is global and depends on the domain's shape,
      which the operator sees through the SDF node feature: the operator-learning problem.
      The targets are the discrete solution, exact to rounding for that discretisation (not
      the continuous one, which differs by O(h) near curved boundaries).
    - `"manufactured"`: u = sum_m c_m / |k_m|^2 sin(k_m . x + phi_m) in closed form (the method
      of manufactured solutions, Roache, J. Fluids Eng. 124, 4 (2002)), with no boundary
      condition.  f -> u is then the inverse Laplacian on this family, which no local model
      learns well (a mode's |k|^2 cannot be read off one neighbourhood cheaply): in our runs a
      4-layer operator stayed at the pointwise baseline u = alpha f (relative L2 0.53 against
      0.58), while on the Dirichlet problem it reached 0.15 against 0.53.

    Nodes are the `geometry_grid(domain, resolution)` nodes inside the domain; the graph joins
    nodes closer than `radius` (default 1.5 grid spacings).

    Args:
        n_samples: number of pairs b.
        key: PRNG key or int seed.
        domain: a 2D or 3D geometry (default `default_domain()`, a plate with a hole).
        resolution: grid nodes per axis over the domain's bounds.
        n_modes: terms per sample.
        max_wavenumber: K, the largest wave-vector component.
        radius: graph radius (default 1.5 times the largest grid spacing).
        problem: `"dirichlet"` or `"manufactured"`.

    Returns:
        A `FieldDataset` with inputs f (b, n, 1), targets u (b, n, 1) and the SDF.
    """
    n_samples = check_int(n_samples, "n_samples")
    n_modes = check_int(n_modes, "n_modes")
    max_wavenumber = check_int(max_wavenumber, "max_wavenumber")
    if problem not in _PROBLEMS:
        raise ValueError(f"problem must be one of {_PROBLEMS}, got {problem!r}")
    domain = default_domain() if domain is None else domain
    if not isinstance(domain, AbstractGeometry):
        raise ValueError(f"domain must be an opifex geometry, got {type(domain).__name__}")
    grid = geometry_grid(domain, resolution)
    coords = grid.points
    h = float(jnp.max(grid.spacing)) * 1.5 if radius is None else float(radius)
    # host-side setup: a k-d tree finds the pairs in O(n log n), and one mesh's graph never
    # changes, so no jitted radius graph is needed; arrays whose length depends on the
    # domain are built in numpy (eager jnp ops would compile once per node count)
    pts = np.asarray(coords, np.float64)
    pairs = scipy.spatial.cKDTree(pts).query_pairs(h, output_type="ndarray")
    senders = np.concatenate([pairs[:, 0], pairs[:, 1]])
    receivers = np.concatenate([pairs[:, 1], pairs[:, 0]])
    order = np.lexsort((senders, receivers))  # grouped by receiver, as a reader expects
    edges_np = np.stack([senders[order], receivers[order]], axis=1)
    disp = pts[edges_np[:, 1]] - pts[edges_np[:, 0]]
    feats = np.concatenate([disp / h, np.linalg.norm(disp, axis=1, keepdims=True) / h], axis=1)
    # the SDF on the nodes padded to the full grid: the same shapes as geometry_grid's own
    # evaluation, whatever the domain's node count
    padded = np.zeros((math.prod(grid.shape), pts.shape[1]), pts.dtype)
    padded[: pts.shape[0]] = pts
    sdf = np.asarray(domain.distance(jnp.asarray(padded, coords.dtype)))[: pts.shape[0]]
    d = coords.shape[1]
    rng = host_rng(key)
    waves = rng.integers(1, max_wavenumber + 1, size=(n_samples, n_modes, d))
    signs = rng.choice(np.array([-1, 1]), size=waves.shape)
    kv = waves * signs  # (b, m, d), no zero component
    k2 = np.sum(kv * kv, axis=-1)  # |k|^2, (b, m)
    phase = rng.uniform(0.0, 2 * np.pi, size=(n_samples, n_modes))
    coef = rng.normal(size=(n_samples, n_modes))
    modes = np.sin(np.einsum("bmd,nd->bnm", kv, pts) + phase[:, None, :])  # (b, n, m)
    f = np.einsum("bm,bnm->bn", coef, modes)
    if problem == "dirichlet":
        lu = scipy.sparse.linalg.splu(dirichlet_laplacian(grid))
        u = lu.solve(np.ascontiguousarray(f.T)).T  # one factorisation, b right-hand sides
    else:
        u = np.einsum("bm,bnm->bn", coef / k2, modes)
    return FieldDataset(
        coords=coords,
        edges=jnp.asarray(edges_np, jnp.int32),
        edge_features=jnp.asarray(feats, coords.dtype),
        sdf=jnp.asarray(sdf, coords.dtype),
        inputs=jnp.asarray(f[..., None], coords.dtype),
        targets=jnp.asarray(u[..., None], coords.dtype),
    )
