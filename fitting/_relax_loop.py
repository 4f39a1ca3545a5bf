"""The traced part of `relax`: one compiled relaxation, written for a single structure.

`run(config, dyn)` is what the driver compiles (and `vmap`s for batches).  `config` holds
hashable structure (the static halves of the energy, constraints and solver, sizes, the
neighbour-list spec); `dyn` holds arrays.  Variables are "rows" z of shape (m, 3):

- positions only: z = x (m = n);
- with cell relaxation: z = [u; c D] (m = n + 3), with lattice L = L0 D and positions
  x = u D (rows are lattice vectors, x = f L), minimising the enthalpy H = E(x, L) + P det(L),
  the deformation-gradient parametrisation of ASE's `UnitCellFilter` (Tadmor, Smith,
  Bernstein & Kaxiras, Phys. Rev. B 59, 235 (1999)).  The factor c (default n, ASE's
  `cell_factor`) makes the cell rows' generalised forces -dH/dD / c comparable to atomic
  forces: at D = I, dH/dD = V (sigma + P I) (sigma the stress), which grows with the size.

One `lax.while_loop` runs the solver until the largest row force (Euclidean norm per row,
ASE's fmax) is <= fmax, max_steps is reached, the energy is not finite, the start is
infeasible, or the neighbour list overflowed (the driver then reallocates and continues).
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx

from opifex.geometry._numerics import safe_norm
from opifex.geometry.molecular import radius_graph

from . import _atom_constraints as ac

TRACES = {"relax": 0}  # incremented at trace time: lets tests prove there was no retrace


def _parts(config, dyn):
    energy = eqx.combine(dyn["energy"], config["energy"])
    constraints = eqx.combine(dyn["constraints"], config["constraints"])
    solver = eqx.combine(dyn["solver"], config["solver"])
    ref = dyn["reference"]
    free = ac.free_mask(constraints, ref.shape[0])
    ctx = ac.AtomContext(ref, dyn["masses"], free, dyn["cell0"], dyn["tol"], dyn["active"])
    return energy, constraints, solver, ctx


def as_cell(dyn, lattice):
    """The starting cell (its pbc and minimum-image tables) with the lattice `lattice`."""
    return None if lattice is None else dyn["cell0"].with_lattice(lattice)


def unpack(config, dyn, z):
    """Positions and lattice (None for open systems) of the rows z."""
    lattice0 = dyn["lattice0"]
    if not config["relax_cell"]:
        return z, lattice0
    n = z.shape[0] - 3
    deform = z[n:] / dyn["cell_factor"]
    return z[:n] @ deform, lattice0 @ deform


def _graph(config, dyn, z):
    """Radius graph (radius cutoff + skin) at the rows z, and whether it overflowed."""
    spec = config["spec"]
    if spec is None:
        return None, jnp.asarray(False)
    x, lattice = unpack(config, dyn, jax.lax.stop_gradient(z))
    cell = as_cell(dyn, lattice)
    graph = radius_graph(x, config["radius"], cell=cell, spec=spec)
    # radius_graph reports a graph that may be incomplete for `spec` (too few images for a
    # shrunken cell, bins thinner than the cutoff, capacities exceeded)
    return graph, graph.overflow


def _refresh(config, dyn, z, graph, overflow, x_build):
    """Verlet-list reuse: rebuild the graph only when an atom moved more than half the skin
    since the last build (Verlet, Phys. Rev. 159, 98 (1967)); every evaluation in a cell
    relaxation, whose deforming lattice would need a strain-dependent criterion."""
    if config["spec"] is None:
        return graph, overflow, x_build
    x, _ = unpack(config, dyn, z)
    if config["relax_cell"] or config["skin"] == 0:
        graph, overflow = _graph(config, dyn, z)
        return graph, overflow, x
    moved = jnp.max(safe_norm(x - x_build)) > 0.5 * config["skin"]

    def rebuild(_):
        g, o = _graph(config, dyn, z)
        return g, o, x

    return jax.lax.cond(moved, rebuild, lambda _: (graph, overflow, x_build), None)


def objective_fn(config, dyn, energy):
    """(z, graph) -> (H(z), E): the enthalpy with the graph held fixed."""

    def objective(z, graph):
        x, lattice = unpack(config, dyn, z)
        cell = as_cell(dyn, lattice)
        e = energy(x, cell, graph)
        h = e
        if config["relax_cell"]:
            h = e + dyn["pressure"] * jnp.abs(jnp.linalg.det(lattice))
        return h, e

    return objective


def _evaluate(config, dyn, energy, constraints, ctx):
    objective = objective_fn(config, dyn, energy)

    def evaluate(z, graph):
        """(H, E, projected forces, unprojected forces) at the rows z."""
        (h, e), g = jax.value_and_grad(objective, has_aux=True)(z, graph)
        raw = f = -g
        if not config["relax_cell"]:
            f = ac.project_forces(constraints, z, f, ctx, config["sweeps"])
        return h, e, f, raw

    return evaluate


def _project(config, constraints, ctx):
    if config["relax_cell"] or not constraints:
        return lambda z: z
    return lambda z: ac.project_positions(constraints, z, ctx, config["sweeps"])


def _max_force(f):
    return jnp.max(safe_norm(f))


def _atom_forces(config, dyn, z, f):
    """Forces -dE/dx on the atoms from the row forces: the rows themselves for positions
    only; in a cell relaxation x = u D, so dE/du = dE/dx D^T (and P V does not depend on u)."""
    if not config["relax_cell"]:
        return f
    n = z.shape[0] - 3
    deform = z[n:] / dyn["cell_factor"]
    return jnp.linalg.solve(deform, f[:n].T).T


def _finish(config, dyn, energy, constraints, ctx, z, extra):
    """Everything the host needs, at the final rows z (a freshly built graph)."""
    x, lattice = unpack(config, dyn, z)
    cell = as_cell(dyn, lattice)
    graph, overflow = _graph(config, dyn, z)
    e, g = jax.value_and_grad(lambda x: energy(x, cell, graph))(x)
    f_atoms = -g
    if not config["relax_cell"]:
        f_atoms = ac.project_forces(constraints, x, f_atoms, ctx, config["sweeps"])
    out = {
        "positions": x,
        "lattice": lattice,
        "rows": z,
        "energy": e,
        "forces": f_atoms,
        "violations": ac.violations(constraints, x, ctx),
        "overflow": overflow | extra.pop("overflow"),
    }
    out.update(extra)
    return out


def _native(config, dyn):
    """The three traced pieces of a FIRE / LBFGS relaxation of one structure: `init()` (the
    loop carry at the start), `body(carry)` (one iteration) and `outputs(carry)`."""
    energy, constraints, solver, ctx = _parts(config, dyn)
    evaluate = _evaluate(config, dyn, energy, constraints, ctx)
    project = _project(config, constraints, ctx)
    max_steps, record, fmax = config["max_steps"], config["trajectory"], dyn["fmax"]
    z0 = project(dyn["z_start"])
    x0, _ = unpack(config, dyn, z0)
    dtype = x0.dtype
    start_violation = ac.violations(constraints, x0, ctx)
    feasible = jnp.all(start_violation <= dyn["tol"])

    def tangent_at(z, raw):
        if config["relax_cell"] or not constraints:
            return lambda v: v
        # a step direction (LBFGS's H f, FIRE's velocity) is not the force: it keeps no normal
        # component where the forces press an atom onto a wall (`project_direction`)
        return lambda v: ac.project_directions(constraints, z, v, raw, ctx, config["sweeps"])

    def finite(h, f):
        return jnp.isfinite(h) & jnp.all(jnp.isfinite(f))

    def init():
        graph_shape = jax.eval_shape(lambda z: _graph(config, dyn, z)[0], z0)
        graph0 = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), graph_shape)
        if record:
            traj_x = jnp.full((max_steps + 1, *x0.shape), jnp.nan, dtype)
            traj_e = jnp.full((max_steps + 1,), jnp.nan, dtype)
        else:
            traj_x = traj_e = jnp.zeros((0,), dtype)
        # the solver state starts from zero forces (the first step only records x0, f0), or
        # is the state a previous run stopped in (neighbour-list reallocation: then the
        # continuation makes exactly the steps the uninterrupted run would have made)
        state0 = dyn["state0"]
        return dict(
            z=z0,
            h=jnp.zeros((), dtype),
            e=jnp.zeros((), dtype),
            f=jnp.zeros_like(z0),
            state=solver.init(z0, jnp.zeros_like(z0)) if state0 is None else state0,
            step=dyn["step0"],
            graph=graph0,
            overflow=jnp.asarray(False),
            x_build=jnp.full_like(x0, jnp.inf),  # forces a build at the first evaluation
            traj_x=traj_x,
            traj_e=traj_e,
            done=jnp.asarray(False),
        )

    def body(c, window=None):
        # In a batch the loop runs until every structure has stopped, and a structure that
        # has (c["done"]) must come out unchanged.  Selecting the whole carry would copy
        # the solver's memory every step (O(k N) per structure for LBFGS), so only the
        # small entries are selected here and the solver freezes its own state.
        stopped = c["done"]
        old = lambda new, prev: jnp.where(stopped, prev, new)  # noqa: E731
        z, step = c["z"], c["step"]
        graph, overflow, x_build = _refresh(config, dyn, z, c["graph"], c["overflow"], c["x_build"])
        h, e, f, raw = evaluate(z, graph)
        traj_x, traj_e = c["traj_x"], c["traj_e"]
        if record:
            x, _ = unpack(config, dyn, z)
            traj_x = traj_x.at[step].set(old(x, traj_x[step]))
            traj_e = traj_e.at[step].set(old(e, traj_e[step]))
        done = (step >= max_steps) | (_max_force(f) <= fmax) | ~feasible | overflow | ~finite(h, f)
        done = stopped | done
        dx, state = solver.step(c["state"], z, f, tangent_at(z, raw), frozen=done, window=window)
        graph = jax.tree_util.tree_map(old, graph, c["graph"])
        return dict(
            z=jnp.where(done, z, project(z + dx)),
            h=old(h, c["h"]),
            e=old(e, c["e"]),
            f=old(f, c["f"]),
            state=state,
            step=jnp.where(done, step, step + 1),
            graph=graph,
            overflow=old(overflow, c["overflow"]),
            x_build=old(x_build, c["x_build"]),
            traj_x=traj_x,
            traj_e=traj_e,
            done=done,
        )

    def outputs(c):
        z = c["z"]
        x, lattice = unpack(config, dyn, z)
        return {
            "positions": x,
            "lattice": lattice,
            "rows": z,
            "energy": c["e"],
            "enthalpy": c["h"],
            "forces": _atom_forces(config, dyn, z, c["f"]),
            "violations": ac.violations(constraints, x, ctx),
            "overflow": c["overflow"],
            "steps": c["step"],
            "max_force": _max_force(c["f"]),
            "finite": finite(c["h"], c["f"]),
            "feasible": feasible,
            "start_violations": start_violation,
            "trajectory_positions": c["traj_x"],
            "trajectory_energies": c["traj_e"],
            "solver_state": c["state"],
        }

    return init, body, outputs


def run(config: dict[str, Any], dyn: dict[str, Any]) -> dict[str, Any]:
    """One relaxation with FIRE or LBFGS (traced once per structure; see the module doc).

    Each loop iteration evaluates the current iterate, then (unless it stops there) proposes
    the next one, so the energy and the graph appear once in the compiled program (the
    compile time on CPU grows with every copy).
    """
    TRACES["relax"] += 1
    init, body, outputs = _native(config, dyn)
    return outputs(jax.lax.while_loop(lambda c: ~c["done"], body, init()))


def run_batched(config: dict[str, Any], dyn: dict[str, Any], axes: dict[str, Any]) -> dict:
    """A batch of FIRE / LBFGS relaxations in one loop: `run` with the loop body `vmap`ped.

    `vmap` of the whole `while_loop` would also work, but its batching rule selects every
    entry of the carry between old and new at every iteration (to hold finished structures
    still), which for LBFGS's memory is several full copies per step; here the loop runs
    while any structure is running and the body freezes finished ones itself.
    """
    TRACES["relax"] += 1

    def pieces(d):
        return _native(config, d)

    solver = eqx.combine(dyn["solver"], config["solver"])
    carry = jax.vmap(lambda d: pieces(d)[0](), in_axes=(axes,))(dyn)
    step = jax.vmap(lambda d, c, w: pieces(d)[1](c, w), in_axes=(axes, 0, None))

    def body(c):
        # the solver's window (LBFGS: how many memory slots the products read) is the widest
        # any running structure needs, unbatched, so that one branch runs for all
        need = jax.vmap(solver.window)(c["state"])
        return step(dyn, c, jnp.max(jnp.where(c["done"], 0, need)))

    carry = jax.lax.while_loop(lambda c: jnp.any(~c["done"]), body, carry)
    return jax.vmap(lambda d, c: pieces(d)[2](c), in_axes=(axes, 0))(dyn, carry)


def _row_free(config, constraints, n_rows):
    n_atoms = n_rows - 3 if config["relax_cell"] else n_rows
    free = ac.free_mask(constraints, n_atoms)
    if config["relax_cell"]:
        free = jnp.concatenate([free, jnp.ones(3, bool)])
    return free


def run_external(config: dict[str, Any], dyn: dict[str, Any]) -> dict[str, Any]:
    """One relaxation with an optimistix minimiser or a jaxopt solver: E minimised over the
    free rows (FixAtoms by reparameterisation: fixed rows are held at their start inside the
    objective), other constraints through jaxopt's projection or box bounds."""
    TRACES["relax"] += 1
    energy, constraints, solver, ctx = _parts(config, dyn)
    objective = objective_fn(config, dyn, energy)
    project = _project(config, constraints, ctx)
    z_start = project(dyn["z_start"])
    x0, _ = unpack(config, dyn, z_start)
    start_violation = ac.violations(constraints, x0, ctx)
    feasible = jnp.all(start_violation <= dyn["tol"])
    free = _row_free(config, constraints, z_start.shape[0])

    def held(z):
        return jnp.where(free[:, None], z, z_start)

    def value(z, args=None):
        z = held(z)
        return objective(z, _graph(config, dyn, z)[0])[0]

    if config["kind"] == "optimistix":
        sol = optx.minimise(value, solver, z_start, max_steps=config["max_steps"], throw=False)
        z, steps = sol.value, jnp.asarray(sol.stats["num_steps"], jnp.int32)
    else:
        from ._jaxopt_adapter import minimise_jaxopt

        bounds = None
        if config["jaxopt_bounds"]:
            lower, upper = dyn["bounds"]
            bounds = (
                jnp.where(free[:, None], lower, z_start),
                jnp.where(free[:, None], upper, z_start),
            )
        z, steps = minimise_jaxopt(
            value, solver, z_start, config["max_steps"], projection=project, bounds=bounds
        )
    z = project(held(z))
    graph, overflow = _graph(config, dyn, z)
    (h, _), g = jax.value_and_grad(objective, has_aux=True)(z, graph)
    f = -g
    if not config["relax_cell"]:
        f = ac.project_forces(constraints, z, f, ctx, config["sweeps"])
    extra = {
        "steps": steps + dyn["step0"],
        "max_force": _max_force(f),
        "enthalpy": h,
        "finite": jnp.isfinite(h) & jnp.all(jnp.isfinite(f)),
        "feasible": feasible,
        "start_violations": start_violation,
        "overflow": overflow,
        "trajectory_positions": jnp.zeros((0,), z.dtype),
        "trajectory_energies": jnp.zeros((0,), z.dtype),
    }
    return _finish(config, dyn, energy, constraints, ctx, z, extra)
