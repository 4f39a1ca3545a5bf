"""`GNOEnergy`: a graph neural operator used as an interatomic potential.

The chain is positions -> radius graph -> edge features -> operator -> per-atom energies ->
sum, all one differentiable JAX function, so forces are minus the gradient of the predicted
energy *through the graph construction* (the displacements of the radius graph are
differentiable in the positions; its integer edge lists are not, and need not be).

Smoothness.  A potential used for relaxation or dynamics must be continuous with continuous
forces when an atom crosses the cutoff.  The operator's own quadrature weight 1/|N(x)| (Li et
al. 2020) jumps when the neighbour count changes, and the kernel of an edge of zero features
is not zero, so the energy would jump.  Here every edge instead carries the weight
f_c(r) / n_avg, with the cosine cutoff function

    f_c(r) = 0.5 (cos(pi r / r_c) + 1) for r < r_c, 0 beyond

(Behler & Parrinello, Phys. Rev. Lett. 98, 146401 (2007)), which vanishes at r_c with
zero slope, so energy and forces are continuous there.  n_avg (`neighbor_scale`) is a fixed
normaliser, the average number of neighbours of the training data, as in NequIP (Batzner et
al., Nat. Commun. 13, 2453 (2022)): a normalisation by the live count sum_y f_c would again
jump for an atom whose only neighbour enters the cutoff.

Edge features are Gaussian radial basis functions of the distance, exp(-(r - mu_k)^2 /
(2 w^2)) with K centres mu_k evenly spaced on [0, r_c] and width w their spacing (SchNet:
Schuett, Sauceda, Kindermans, Tkatchenko, Mueller, J. Chem. Phys. 148, 241722 (2018)).
Distances only: the energy is invariant to rotations, translations and
permutations of identical atoms, and the forces sum to zero.
"""

from __future__ import annotations

import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from opifex.geometry._numerics import as_float_array, safe_norm
from opifex.geometry._validation import finite
from opifex.geometry.molecular import NeighborSpec, PeriodicCell, RadiusGraph, radius_graph

from ._base import AbstractEnergy, check_call, check_cutoff, nan_unless_finite
from ._pair import _check_minimum_image, _guard_minimum_image


def cosine_cutoff(r: Float[Array, "..."], cutoff: float) -> Float[Array, "..."]:
    """Behler-Parrinello cutoff 0.5 (cos(pi r / r_c) + 1) inside r_c, 0 outside (PRL 98,
    146401 (2007)): one at r = 0, zero with zero slope at r = r_c (C^1, not C^2)."""
    inside = r < cutoff
    rr = jnp.where(inside, r, cutoff)  # the cosine beyond r_c would rise again
    return jnp.where(inside, 0.5 * (jnp.cos(jnp.pi * rr / cutoff) + 1.0), 0.0)


def radial_basis(r: Float[Array, " e"], cutoff: float, n_basis: int) -> Float[Array, "e k"]:
    """K Gaussians exp(-(r - mu_k)^2 / (2 w^2)), mu_k = k r_c / (K - 1), w = r_c / (K - 1)
    (w = r_c for K = 1): the SchNet distance expansion (J. Chem. Phys. 148, 241722 (2018))."""
    width = cutoff / max(n_basis - 1, 1)
    centres = jnp.arange(n_basis, dtype=r.dtype) * width
    z = (r[:, None] - centres[None, :]) / width
    return jnp.exp(-0.5 * z * z)


def _dense_pairs(n: int) -> tuple[Array, Array]:
    """Every ordered pair i != j (static index arrays: n is a static shape)."""
    i, j = np.nonzero(~np.eye(n, dtype=bool))
    return jnp.asarray(i, jnp.int32), jnp.asarray(j, jnp.int32)


class GNOEnergy(AbstractEnergy):
    """A `GraphNeuralOperator` (out_dim 1) turned into a potential energy.

    E(x) = energy_scale * sum_i u_i(x) + energy_shift * n, where u_i is the operator's output
    at atom i on the radius graph of cutoff r_c, with node features `species` (ones when
    None), edge features `radial_basis(r)` (K = the operator's `edge_dim`) and edge weights
    `cosine_cutoff(r) / neighbor_scale` (see the module docstring).  The operator's own
    `readout` is not used: the per-atom outputs are summed here.

    The graph is, in this order of preference: the `graph` passed to the call (its edges and
    shifts; distances are recomputed from the positions and cell); a `radius_graph` with the
    stored `spec` (a host-allocated `NeighborSpec`, checked for overflow at run time); or all
    ordered pairs i != j (minimum image in a cell, which needs r_c below half of every cell
    width), the right choice for small clusters.

    The weights are stored as the leaves of the operator's `nnx` state (`params`, with the
    static `graphdef` / `treedef`), so the module is an ordinary equinox pytree: `jax.grad`
    with respect to it reaches the network weights, and its static half is hashable (as
    `fitting.relax` needs).  `operator` rebuilds the flax module.

    Args:
        operator: a `GraphNeuralOperator` with `out_dim == 1`.
        cutoff: r_c, the graph radius (static, > 0).
        spec: optional `NeighborSpec` from `allocate_radius_graph` for radius r_c.
        species: optional (n, node_dim) node features (e.g. one-hot elements); ones if None.
        energy_scale: scalar multiplying the summed outputs (an energy unit).
        energy_shift: scalar energy per atom added to the sum.
        neighbor_scale: the normaliser n_avg of the edge weights (static, > 0).
    """

    params: tuple[Array, ...]
    energy_scale: Float[Array, ""]
    energy_shift: Float[Array, ""]
    species: Float[Array, "n f"] | None
    graphdef: Any = eqx.field(static=True)
    treedef: Any = eqx.field(static=True)
    cutoff: float = eqx.field(static=True)
    neighbor_scale: float = eqx.field(static=True)
    spec: NeighborSpec | None = eqx.field(static=True)

    def __init__(
        self,
        operator: Any,
        cutoff: float,
        *,
        spec: NeighborSpec | None = None,
        species: Float[ArrayLike, "n f"] | None = None,
        energy_scale: float | Float[ArrayLike, ""] = 1.0,
        energy_shift: float | Float[ArrayLike, ""] = 0.0,
        neighbor_scale: float = 1.0,
    ):
        # flax is imported here, not at module level: `import fitting` stays free of it
        from flax import nnx

        from opifex.neural.operators.graph import GraphNeuralOperator

        if not isinstance(operator, GraphNeuralOperator):
            raise ValueError(
                f"operator must be a GraphNeuralOperator, got {type(operator).__name__}"
            )
        if operator.out_dim != 1:
            raise ValueError(
                f"operator must have out_dim == 1 (one energy per atom), got {operator.out_dim}"
            )
        cutoff = check_cutoff(cutoff)
        if cutoff is None:
            raise ValueError("cutoff must be a positive float (the graph radius), got None")
        if spec is not None and not isinstance(spec, NeighborSpec):
            raise ValueError(f"spec must be a NeighborSpec or None, got {type(spec).__name__}")
        scale = float(neighbor_scale) if np.ndim(neighbor_scale) == 0 else math.nan
        if isinstance(neighbor_scale, bool) or not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"neighbor_scale must be a positive number, got {neighbor_scale!r}")
        if species is not None:
            species = as_float_array(species)
            if species.ndim != 2 or species.shape[1] != operator.node_dim:
                raise ValueError(
                    f"species must have shape (n, {operator.node_dim}) (node_dim), got shape "
                    f"{tuple(species.shape)}"
                )
        graphdef, state = nnx.split(operator)
        leaves, treedef = jax.tree_util.tree_flatten(state)
        self.params = tuple(leaves)
        self.graphdef, self.treedef = graphdef, treedef
        self.energy_scale = finite("energy_scale")(energy_scale)
        self.energy_shift = finite("energy_shift")(energy_shift)
        if self.energy_scale.shape != () or self.energy_shift.shape != ():
            raise ValueError("energy_scale and energy_shift must be scalars")
        self.species = species
        self.cutoff, self.neighbor_scale, self.spec = cutoff, scale, spec

    @property
    def state(self) -> Any:
        """The operator's weights as an `nnx.State`."""
        return jax.tree_util.tree_unflatten(self.treedef, list(self.params))

    @property
    def operator(self) -> Any:
        """The flax `GraphNeuralOperator` with the current weights (`nnx.merge`)."""
        from flax import nnx

        return nnx.merge(self.graphdef, self.state)

    @property
    def n_basis(self) -> int:
        """K, the number of radial basis functions (the operator's `edge_dim`)."""
        return self.operator.edge_dim

    def __call__(self, positions, cell=None, graph=None):
        positions = check_call(positions, cell, graph)
        self._check_atoms(positions.shape[0])
        if graph is None and cell is not None and not self._use_spec(cell):
            _check_minimum_image(cell, self.cutoff, type(self).__name__)
        return nan_unless_finite(_energy(self, positions, cell, graph), positions, cell)

    def energies(self, positions: Float[ArrayLike, "b n d"]) -> Float[Array, " b"]:
        """Energies of a batch of open (non-periodic) configurations of the same atoms.

        One disjoint-union graph for the whole batch (cheaper than a `vmap`, whose batched
        scatters are slow to differentiate on CPU).

        Args:
            positions: (b, n, d) coordinates.

        Returns:
            (b,) energies, equal to calling the energy on each configuration.
        """
        positions = as_float_array(positions)
        if positions.ndim != 3 or positions.shape[2] not in (2, 3):
            raise ValueError(
                f"positions must have shape (b, n, 3) or (b, n, 2), got shape "
                f"{tuple(positions.shape)}"
            )
        self._check_atoms(positions.shape[1])
        return _batch_energies(self, positions)

    def _check_atoms(self, n: int) -> None:
        if self.species is not None and self.species.shape[0] != n:
            raise ValueError(
                f"species has {self.species.shape[0]} rows but the positions have {n} atoms"
            )

    def _use_spec(self, cell) -> bool:
        return self.spec is not None and self.spec.periodic == (cell is not None)

    def _edges(self, positions, cell, graph):
        """(senders, receivers, displacements, mask) of one configuration."""
        if graph is not None:
            i, j = graph.senders, graph.receivers
            disp = positions[j] - positions[i]
            if cell is not None:
                disp = disp + graph.shifts.astype(positions.dtype) @ cell.lattice_vectors
            return i, j, disp, graph.mask, jnp.asarray(False)
        if self._use_spec(cell):
            g = radius_graph(positions, self.cutoff, cell=cell, spec=self.spec)
            return g.senders, g.receivers, g.displacements, g.mask, g.overflow
        i, j = _dense_pairs(positions.shape[0])
        disp = positions[j] - positions[i]
        if cell is not None:
            disp = cell.minimum_image(disp)
        return i, j, disp, jnp.ones(i.shape, bool), jnp.asarray(False)

    def _union_energies(self, senders, receivers, disp, mask, n: int):
        """Energies of b graphs of n atoms each, given (b, e) edge arrays."""
        b, e = senders.shape
        dtype = disp.dtype
        r = safe_norm(disp)  # (b, e); zero displacement (padding) has a finite gradient
        live = mask & (r < self.cutoff)
        weight = jnp.where(live, cosine_cutoff(r, self.cutoff), 0.0) / self.neighbor_scale
        model = self.operator
        feats = radial_basis(r.reshape(b * e), self.cutoff, model.edge_dim)
        offsets = (jnp.arange(b, dtype=jnp.int32) * n)[:, None]
        s = (senders + offsets).reshape(b * e)
        t = (receivers + offsets).reshape(b * e)
        if self.species is None:
            nodes = jnp.ones((b * n, model.node_dim), dtype)
        else:
            nodes = jnp.tile(self.species.astype(dtype), (b, 1))
        # the operator's lifting, kernel-integral layers and projection, with the smooth
        # edge weights in place of its 1/|N(x)| (a loop over the few layers, not atoms)
        v = nodes @ model.lift_w[...].astype(dtype) + model.lift_b[...].astype(dtype)[None, :]
        for layer in model.layers:
            v = layer(v, s, t, feats, weight.reshape(b * e).astype(dtype))
        u = v @ model.proj_w[...].astype(dtype) + model.proj_b[...].astype(dtype)[None, :]
        per_config = jnp.sum(u[:, 0].reshape(b, n), axis=1)
        scale = self.energy_scale.astype(dtype)
        return scale * per_config + self.energy_shift.astype(dtype) * n


@eqx.filter_jit
def _energy(model: GNOEnergy, positions, cell: PeriodicCell | None, graph: RadiusGraph | None):
    """One configuration (arguments checked), jitted as a whole like the pair sums."""
    i, j, disp, mask, overflow = model._edges(positions, cell, graph)
    n = positions.shape[0]
    total = model._union_energies(i[None], j[None], disp[None], mask[None], n)[0]
    if graph is None and cell is not None and not model._use_spec(cell):
        total = _guard_minimum_image(total, cell, model.cutoff, type(model).__name__)
    return eqx.error_if(
        total,
        overflow,
        "GNOEnergy: the radius graph overflowed its spec; allocate a larger NeighborSpec",
    )


@eqx.filter_jit
def _batch_energies(model: GNOEnergy, positions):
    n = positions.shape[1]
    i, j, disp, mask, overflow = jax.vmap(lambda x: model._edges(x, None, None))(positions)
    out = model._union_energies(i, j, disp, mask, n)
    return eqx.error_if(
        out,
        jnp.any(overflow),
        "GNOEnergy: the radius graph overflowed its spec; allocate a larger NeighborSpec",
    )
