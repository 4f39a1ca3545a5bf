"""`relax` / `relax_batch`: move atoms (and optionally the cell) to a local energy minimum
while they respect geometric constraints.

The host side validates everything before any work, sizes the neighbour list, compiles the
relaxation once per structure (ahead of time, cached at module level: a second relaxation of
the same structure, with new positions or new parameter values, does not retrace), runs it,
reallocates the neighbour list and continues when it overflowed, and turns the outcome into
a `RelaxResult` with a success flag and a message.  The traced loop is in `_relax_loop`.

Convergence is ASE's force criterion: the largest per-atom force norm, after the
constraints' projection, at most `fmax` (for inequality constraints this is the norm of the
projected gradient, the first-order KKT residual).  Constraint violations are checked at the
end against `constraint_tol` (default max(1e-6, 100 eps max(1, max abs(x))) in the positions'
length unit: 1e-6 in float64, 1.2e-4 in float32 for coordinates of order 10); an infeasible
start (still violated after projecting the starting positions) is reported without
relaxing.
"""

from __future__ import annotations

import math
import time
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import ArrayLike, Float

from opifex.geometry import Box
from opifex.geometry._numerics import eps
from opifex.geometry._validation import check_int
from opifex.geometry.molecular import MolecularGeometry, PeriodicCell, allocate_radius_graph
from opifex.geometry.molecular._neighbors import DENSE_MAX_ATOMS

from . import _atom_constraints as ac, _relax_loop
from ._relax_result import RelaxResult, Trajectory
from ._relax_solvers import FIRE, LBFGS
from ._solvers import is_jaxopt
from .energies import AbstractEnergy, as_energy

_COMPILED: dict[Any, Any] = {}
_SWEEPS = 10  # alternating-projection rounds when several constraints interact
_PER_STRUCTURE = ("z_start", "reference", "step0", "state0")  # batched entries of dyn
_SKIN = 0.2  # default Verlet skin, as a fraction of the energy's cutoff
_ACTIVE_ULPS = 64  # width of the band where an inequality counts as active, in ulps


def trace_count() -> int:
    """How many times a relaxation has been traced in this process (no-retrace tests)."""
    return _relax_loop.TRACES["relax"]


def _solver_kind(solver: Any) -> str:
    if isinstance(solver, FIRE | LBFGS):
        return "native"
    if isinstance(solver, optx.AbstractMinimiser):
        return "optimistix"
    if is_jaxopt(solver):
        name = type(solver).__name__
        if name not in ("ProjectedGradient", "LBFGSB"):
            raise ValueError(
                f"jaxopt solver {name} is not supported by relax: pass ProjectedGradient "
                "(projection = the constraints) or LBFGSB (box bounds from KeepInside(Box))"
            )
        return "jaxopt"
    raise ValueError(
        "solver must be fitting FIRE() or LBFGS(), an optimistix minimiser (optx.BFGS, "
        f"optx.LBFGS, ...) or a jaxopt ProjectedGradient / LBFGSB, got {type(solver).__name__}"
    )


def _check_finite_positive(x, name: str) -> float:
    if isinstance(x, bool) or np.ndim(x) != 0:
        raise ValueError(f"{name} must be a positive number, got {x!r}")
    value = float(x)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number, got {x!r}")
    return value


def _check_positions(positions, n_atoms: int, batched: bool) -> jax.Array:
    arr = np.asarray(positions)
    want = "(batch, n, 3)" if batched else "(n, 3)"
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"positions must be a numeric array of shape {want}")
    ok = arr.ndim == (3 if batched else 2) and arr.shape[-2:] == (n_atoms, 3)
    if not ok or (batched and arr.shape[0] == 0):
        raise ValueError(
            f"positions must have shape {want} with n = {n_atoms} atoms, got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError("positions contain NaN or infinite coordinates")
    return jnp.asarray(positions)


def _constraint_names(constraints) -> list[str]:
    return [f"{i}:{type(c).__name__}" for i, c in enumerate(constraints)]


def _box_bounds(constraints, n: int, dtype) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) per coordinate from KeepInside(Box) constraints, for jaxopt LBFGSB."""
    lower = np.full((n, 3), -np.inf)
    upper = np.full((n, 3), np.inf)
    for c in constraints:
        if isinstance(c, ac.FixAtoms):
            continue  # held by reparameterisation (lower = upper = start)
        if not (isinstance(c, ac.KeepInside) and type(c.geometry) is Box):
            raise ValueError(
                "jaxopt LBFGSB takes only box bounds: constraints must be KeepInside(Box(...)) "
                f"and FixAtoms, got {type(c).__name__}; use FIRE() or LBFGS() instead"
            )
        idx = np.arange(n) if c.atoms is None else np.asarray(c.atoms)
        half = 0.5 * np.asarray(c.geometry.size) - float(c.margin)
        center = np.asarray(c.geometry.center)
        lower[idx] = np.maximum(lower[idx], (center - half)[None, :])
        upper[idx] = np.minimum(upper[idx], (center + half)[None, :])
    return jnp.asarray(lower, dtype), jnp.asarray(upper, dtype)


def _prepare(
    molecule,
    positions,
    energy,
    constraints,
    cell,
    relax_cell,
    pressure,
    solver,
    fmax,
    max_steps,
    trajectory,
    constraint_tol,
    cell_factor,
    capacity_factor,
    skin,
    batched,
):
    """Validate (ValueError before any work) and split into hashable config and array dyn."""
    if not isinstance(molecule, MolecularGeometry):
        raise ValueError(f"molecule must be a MolecularGeometry, got {type(molecule).__name__}")
    n = molecule.n_atoms
    x = _check_positions(molecule.positions if positions is None else positions, n, batched)
    energy = as_energy(energy)
    if not isinstance(energy, AbstractEnergy):  # pragma: no cover - as_energy guarantees it
        raise ValueError("energy must be an energy or a callable")
    constraints = ac.as_atom_constraints(constraints)
    for c in constraints:
        c.check(n, 3)
    fmax = _check_finite_positive(fmax, "fmax")
    max_steps = check_int(max_steps, "max_steps", minimum=0)
    if cell is not None:
        if not isinstance(cell, PeriodicCell):
            raise ValueError(f"cell must be a PeriodicCell or None, got {type(cell).__name__}")
        if cell.dim != 3:
            raise ValueError(f"cell must be 3D for a molecule's (n, 3) positions, got {cell.dim}D")
    if relax_cell and cell is None:
        raise ValueError("relax_cell=True needs a periodic cell: pass cell=PeriodicCell(...)")
    if relax_cell and not cell.fully_periodic:
        raise ValueError(
            f"relax_cell=True needs a fully periodic cell, got pbc={cell.pbc}: the stress "
            "along an open axis is not defined; relax the positions in a fixed cell instead"
        )
    if relax_cell and constraints:
        raise ValueError(
            "relax_cell=True does not take constraints yet (they would have to follow the "
            "deforming cell); relax the positions under constraints in a fixed cell instead"
        )
    if isinstance(pressure, bool) or np.ndim(pressure) != 0 or not math.isfinite(pressure):
        raise ValueError(f"pressure must be a finite number, got {pressure!r}")
    if pressure != 0 and not relax_cell:
        raise ValueError("pressure is the target of a cell relaxation: it needs relax_cell=True")
    solver = LBFGS() if solver is None else solver
    kind = _solver_kind(solver)
    others = [c for c in constraints if not isinstance(c, ac.FixAtoms)]
    if kind == "optimistix" and others:
        raise ValueError(
            "optimistix minimisers take only FixAtoms (by reparameterisation); with "
            f"{type(others[0]).__name__} use solver=FIRE() or LBFGS(), which project"
        )
    if trajectory and kind != "native":
        raise ValueError("trajectory=True needs solver=FIRE() or LBFGS()")
    dtype = jnp.result_type(x.dtype, float)
    x = x.astype(dtype)
    scale = max(1.0, float(np.max(np.abs(np.asarray(x)))))
    if constraint_tol is None:
        constraint_tol = max(1e-6, 100 * eps(dtype) * scale)
    constraint_tol = _check_finite_positive(constraint_tol, "constraint_tol")
    cf = float(n) if cell_factor is None else _check_finite_positive(cell_factor, "cell_factor")
    capacity_factor = _check_finite_positive(capacity_factor, "capacity_factor")
    if capacity_factor < 1:
        raise ValueError(f"capacity_factor must be >= 1, got {capacity_factor!r}")

    cutoff = energy.cutoff
    use_graph = cutoff is not None and (cell is not None or n > DENSE_MAX_ATOMS)
    if skin is None:
        skin = 0.0 if (relax_cell or cutoff is None) else _SKIN * float(cutoff)
    elif isinstance(skin, bool) or np.ndim(skin) != 0 or not (0 <= float(skin) < math.inf):
        raise ValueError(f"skin must be a number >= 0 or None, got {skin!r}")
    skin = float(skin)
    lattice0 = None if cell is None else cell.lattice_vectors.astype(dtype)
    if relax_cell:
        eye = jnp.broadcast_to(cf * jnp.eye(3, dtype=dtype), (*x.shape[:-2], 3, 3))
        z_start = jnp.concatenate([x, eye], axis=-2)
    else:
        z_start = x
    energy_arrays, energy_static = eqx.partition(energy, eqx.is_array)
    cons_arrays, cons_static = eqx.partition(constraints, eqx.is_array)
    solver_arrays, solver_static = eqx.partition(solver, eqx.is_array)
    config = {
        "kind": kind,
        "energy": energy_static,
        "constraints": cons_static,
        "solver": solver_static,
        "max_steps": max_steps,
        "spec": None,
        "radius": None if cutoff is None else float(cutoff) + skin,
        "skin": skin,
        "relax_cell": bool(relax_cell),
        "trajectory": bool(trajectory),
        "sweeps": _SWEEPS,
        "batched": batched,
        "jaxopt_bounds": kind == "jaxopt" and type(solver).__name__ == "LBFGSB",
    }
    batch_shape = x.shape[:-2]
    dyn = {
        "energy": energy_arrays,
        "constraints": cons_arrays,
        "solver": solver_arrays,
        "z_start": z_start,
        "reference": x,
        "masses": molecule.masses.astype(dtype),
        "lattice0": lattice0,
        "cell0": None if cell is None else cell.with_lattice(lattice0),
        "pressure": jnp.asarray(pressure, dtype),
        "fmax": jnp.asarray(fmax, dtype),
        "tol": jnp.asarray(constraint_tol, dtype),
        # a projected coordinate is exact to a few ulps of the largest coordinate
        "active": jnp.asarray(_ACTIVE_ULPS * eps(dtype) * scale, dtype),
        "cell_factor": jnp.asarray(cf, dtype),
        "step0": jnp.zeros(batch_shape, jnp.int32),
        "bounds": None,
        "state0": None,
    }
    if config["jaxopt_bounds"]:
        lower, upper = _box_bounds(constraints, n, dtype)
        if relax_cell:  # the three cell rows are unbounded
            pad = jnp.full((3, 3), jnp.inf, dtype)
            lower, upper = jnp.concatenate([lower, -pad]), jnp.concatenate([upper, pad])
        dyn["bounds"] = (lower, upper)
    graph_info = (use_graph, config["radius"], cell, capacity_factor)
    return config, dyn, constraints, graph_info


def _allocate(graph_info, positions, lattices) -> Any:
    """A neighbour spec large enough for every structure (host side, numpy work)."""
    use_graph, cutoff, cell, capacity_factor = graph_info
    if not use_graph:
        return None
    positions = np.asarray(positions).reshape(-1, *np.shape(positions)[-2:])
    specs = []
    for k, x in enumerate(positions):  # host-side allocation, once per structure
        c = cell
        if lattices is not None:
            c = PeriodicCell(np.asarray(lattices).reshape(-1, 3, 3)[k], cell.pbc)
        specs.append(allocate_radius_graph(x, cutoff, cell=c, capacity_factor=capacity_factor))
    spec = specs[0]
    if len(specs) > 1:
        spec = spec._replace(
            capacity=max(s.capacity for s in specs),
            bin_capacity=max(s.bin_capacity for s in specs),
            images=tuple(max(i) for i in zip(*[s.images for s in specs], strict=True)),
        )
        if any(s.grid != spec.grid or s.method != spec.method for s in specs):
            # different cell grids: fall back to the largest dense search
            spec = spec._replace(method="dense", grid=(), bin_capacity=0)
    return spec


def _compiled(config, dyn):
    """AOT-compiled relaxation from the module-level cache: (callable, compile seconds)."""
    leaves, treedef = jax.tree_util.tree_flatten(dyn)
    avals = tuple((np.shape(a), jnp.result_type(a)) for a in leaves)
    key = (tuple(sorted(config.items(), key=lambda kv: kv[0])), treedef, avals)
    hit = _COMPILED.get(key)
    if hit is not None:
        return hit, 0.0
    fn = _relax_loop.run if config["kind"] == "native" else _relax_loop.run_external
    axes = {k: (0 if k in _PER_STRUCTURE else None) for k in dyn}
    if config["batched"] and config["kind"] == "native":

        def body(d):
            return _relax_loop.run_batched(config, d, axes)

    elif config["batched"]:
        body = jax.vmap(lambda d: fn(config, d), in_axes=(axes,))
    else:

        def body(d):
            return fn(config, d)

    t0 = time.perf_counter()
    compiled = jax.jit(body).lower(dyn).compile()
    elapsed = time.perf_counter() - t0
    _COMPILED[key] = compiled
    return compiled, elapsed


def _solve(config, dyn, graph_info, max_reallocations):
    """Run, reallocating the neighbour list and continuing while it overflows."""
    spec = _allocate(graph_info, dyn["reference"], None)
    compile_time = solve_time = 0.0
    traj_x = traj_e = None
    reallocations = 0
    while True:
        config = dict(config, spec=spec)
        fn, elapsed = _compiled(config, dyn)
        compile_time += elapsed
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(dyn))
        solve_time += time.perf_counter() - t0
        state = out.pop("solver_state", None)
        out = jax.tree_util.tree_map(np.asarray, out)
        if config["trajectory"]:
            traj_x, traj_e = _stitch(traj_x, traj_e, out, np.asarray(dyn["step0"]))
        overflow = np.asarray(out["overflow"])
        if not overflow.any() or reallocations >= max_reallocations or spec is None:
            break
        if not np.all(np.isfinite(out["positions"])):
            break  # blew up: reported as non-finite, nothing to reallocate for
        # continue from the iterate whose evaluation overflowed, in the solver state it was
        # proposed from, with the budget that is left: the same steps as an uninterrupted
        # run.  The reference (FixAtoms, bond lengths) stays the original start.
        reallocations += 1
        lattices = out["lattice"] if config["relax_cell"] else None
        spec = _allocate(graph_info, out["positions"], lattices)
        dyn = dict(
            dyn,
            z_start=jnp.asarray(out["rows"]),
            step0=jnp.asarray(out["steps"]),
            state0=state,
        )
    traj = None if traj_x is None else (traj_x, traj_e)
    return out, compile_time, solve_time, traj, reallocations


def _stitch(traj_x, traj_e, out, step0):
    """Merge the iterates of one run (steps step0..steps) into the host trajectory."""
    new_x, new_e = out["trajectory_positions"], out["trajectory_energies"]
    if traj_x is None:
        return new_x.copy(), new_e.copy()
    steps = np.arange(new_e.shape[-1])
    take = (steps >= step0[..., None]) & (steps <= np.asarray(out["steps"])[..., None])
    traj_x = np.where(take[..., None, None], new_x, traj_x)
    traj_e = np.where(take, new_e, traj_e)
    return traj_x, traj_e


def _with_positions(molecule, positions) -> tuple:
    """Copies of `molecule` at each of `positions` (batch, n, 3).

    One transfer to the device and a pytree unflatten per structure: `eqx.tree_at` and one
    `jnp.asarray` per structure took 15 ms for a batch of 64, a sixth of the relaxation."""
    marker = object()
    leaves, treedef = jax.tree_util.tree_flatten(
        eqx.tree_at(lambda m: m.positions, molecule, marker), is_leaf=lambda x: x is marker
    )
    slot = next(i for i, leaf in enumerate(leaves) if leaf is marker)
    out = []
    for x in jax.device_put(list(np.asarray(positions))):  # host-side, once per structure
        leaves[slot] = x
        out.append(jax.tree_util.tree_unflatten(treedef, leaves))
    return tuple(out)


def _message(item, fmax, max_steps, tol, names, reallocations) -> tuple[bool, str]:
    steps, fm = int(item["steps"]), float(item["max_force"])
    viol = np.asarray(item["violations"])
    start = np.asarray(item["start_violations"])
    if not bool(item["feasible"]):
        k = int(np.argmax(start))
        return False, (
            f"infeasible start: after projecting the starting positions constraint {names[k]} "
            f"is still violated by {start[k]:.3g} > constraint_tol {tol:.3g}; not relaxed"
        )
    if not bool(item["finite"]):
        return False, f"non-finite energy or forces after {steps} steps"
    if bool(item["overflow"]):
        return False, (
            f"the neighbour list still overflowed after {reallocations} reallocations "
            f"(step {steps}); raise capacity_factor or max_reallocations"
        )
    bad = np.nonzero(viol > tol)[0]
    if bad.size:
        k = int(bad[np.argmax(viol[bad])])
        return False, (
            f"constraint {names[k]} violated by {viol[k]:.3g} > constraint_tol {tol:.3g} "
            f"at the end (max force {fm:.3g}, {steps} steps)"
        )
    if fm <= fmax:
        return True, f"converged: max force {fm:.3g} <= fmax {fmax:.3g} after {steps} steps"
    return False, (
        f"not converged: max force {fm:.3g} > fmax {fmax:.3g} after {steps} steps "
        f"(max_steps = {max_steps}); raise max_steps or change the solver"
    )


def _run(
    molecule,
    positions,
    energy,
    *,
    constraints,
    cell,
    relax_cell,
    pressure,
    solver,
    fmax,
    max_steps,
    trajectory,
    throw,
    constraint_tol,
    cell_factor,
    capacity_factor,
    skin,
    max_reallocations,
    batched,
    caller,
) -> RelaxResult:
    config, dyn, constraints, graph_info = _prepare(
        molecule,
        positions,
        energy,
        constraints,
        cell,
        relax_cell,
        pressure,
        solver,
        fmax,
        max_steps,
        trajectory,
        constraint_tol,
        cell_factor,
        capacity_factor,
        skin,
        batched,
    )
    max_reallocations = check_int(max_reallocations, "max_reallocations", minimum=0)
    out, compile_time, solve_time, traj, reallocations = _solve(
        config, dyn, graph_info, max_reallocations
    )
    names = _constraint_names(constraints)
    tol, fmax_value = float(dyn["tol"]), float(dyn["fmax"])
    batch = out["energy"].shape
    items = (
        [jax.tree_util.tree_map(lambda a, k=k: a[k], out) for k in np.ndindex(batch)]
        if batched
        else [out]
    )
    outcomes = [_message(it, fmax_value, max_steps, tol, names, reallocations) for it in items]
    success = np.asarray([ok for ok, _ in outcomes]).reshape(batch)
    messages = tuple(msg for _, msg in outcomes)
    if throw and not success.all():
        bad = int(np.argmin(success.ravel()))
        where = f" (structure {bad})" if batched else ""
        raise RuntimeError(f"{caller} failed{where}: {messages[bad]}")

    def as_cell(lattice):
        return PeriodicCell(jnp.asarray(lattice), cell.pbc)

    if batched:
        mol = _with_positions(molecule, out["positions"])
        if relax_cell:
            cell_out = tuple(as_cell(lat) for lat in out["lattice"])
        else:
            cell_out = cell
    else:
        mol = _with_positions(molecule, out["positions"][None])[0]
        cell_out = as_cell(out["lattice"]) if relax_cell else cell

    def scalar(a, convert):
        return convert(a) if not batched else np.asarray(a)

    trajectory_out = None
    if traj is not None:
        if batched:
            last = int(np.max(out["steps"])) + 1
            trajectory_out = Trajectory(traj[0][:, :last], traj[1][:, :last])
        else:
            last = int(out["steps"]) + 1
            trajectory_out = Trajectory(traj[0][:last], traj[1][:last])
    viol = np.asarray(out["violations"])
    return RelaxResult(
        molecule=mol,
        positions=np.asarray(out["positions"]),
        cell=cell_out,
        energy=scalar(out["energy"], float),
        enthalpy=scalar(out["enthalpy"], float),
        forces=np.asarray(out["forces"]),
        fmax=scalar(out["max_force"], float),
        steps=scalar(out["steps"], int),
        success=bool(success) if not batched else success,
        message=messages[0] if not batched else messages,
        violations={
            name: (float(viol[..., k]) if not batched else viol[..., k])
            for k, name in enumerate(names)
        },
        constraint_tol=tol,
        compile_time=compile_time,
        solve_time=solve_time,
        trajectory=trajectory_out,
        reallocations=reallocations,
    )


def relax(
    molecule: MolecularGeometry,
    energy: Any,
    *,
    constraints: Any = (),
    cell: PeriodicCell | None = None,
    relax_cell: bool = False,
    pressure: float = 0.0,
    solver: Any = None,
    fmax: float = 0.05,
    max_steps: int = 1000,
    trajectory: bool = False,
    throw: bool = False,
    constraint_tol: float | None = None,
    cell_factor: float | None = None,
    capacity_factor: float = 1.5,
    skin: float | None = None,
    max_reallocations: int = 4,
) -> RelaxResult:
    """Relax atomic positions (and optionally the cell) to a local minimum of `energy`.

    Args:
        molecule: the starting structure (`positions` (n, 3); masses from its symbols).
        energy: a `fitting.energies` term (LennardJones, Morse, HarmonicBonds, sums, ...)
            or any callable `E(positions, cell) -> scalar`.  Terms with a `cutoff` get a
            neighbour graph rebuilt at every evaluation when `cell` is given or there are
            more than 256 atoms; otherwise pair terms sum all pairs.
        constraints: `FixAtoms`, `FixCenterOfMass`, `FixBondLengths` / `FixBondLength`,
            `KeepInside(geometry)`, `KeepOutside(geometry)`, `MinimumDistance` objects.
        cell: a 3D `PeriodicCell` for a periodic system (positions are not wrapped).
        relax_cell: also relax the lattice (deformation gradient, ASE's UnitCellFilter
            idea) to minimise the enthalpy E + pressure * V.
        pressure: target pressure (energy / length^3) of a cell relaxation.
        solver: `LBFGS()` (default), `FIRE()`, an optimistix minimiser (`optx.BFGS`,
            `optx.LBFGS`; FixAtoms only, stops by its own rtol/atol) or a jaxopt
            `ProjectedGradient` / `LBFGSB` template (jaxopt checks `fun` at construction, so
            give any placeholder such as `fun=lambda x: 0.0`: relax replaces it, and the
            projection; `LBFGSB` takes box bounds from `KeepInside(Box)` only).  Reuse the same
            objects to reuse the compiled solve.
        fmax: convergence threshold on the largest per-atom force norm (ASE's fmax; 0.05 is
            ASE's default, energies to ~1e-6 need ~1e-4 or less).
        max_steps: solver step budget.
        trajectory: also return every iterate (FIRE / LBFGS only).
        throw: raise `RuntimeError` on failure instead of returning it.
        constraint_tol: tolerance on every constraint violation at the end (length units;
            default max(1e-6, 100 eps max(1, max abs(x)))).
        cell_factor: scale of the cell rows in a cell relaxation (default n_atoms).
        capacity_factor: neighbour-list headroom (see `allocate_radius_graph`).
        skin: Verlet skin: the graph is built with radius cutoff + skin and rebuilt only
            when an atom has moved more than skin / 2 since (default 0.2 cutoff; 0, rebuild
            at every evaluation, in a cell relaxation).
        max_reallocations: how often an overflowing neighbour list is reallocated on the host
            before giving up.

    Returns:
        A `RelaxResult`.
    """
    return _run(
        molecule,
        None,
        energy,
        constraints=constraints,
        cell=cell,
        relax_cell=relax_cell,
        pressure=pressure,
        solver=solver,
        fmax=fmax,
        max_steps=max_steps,
        trajectory=trajectory,
        throw=throw,
        constraint_tol=constraint_tol,
        cell_factor=cell_factor,
        capacity_factor=capacity_factor,
        skin=skin,
        max_reallocations=max_reallocations,
        batched=False,
        caller="relax",
    )


def relax_batch(
    molecule: MolecularGeometry,
    positions: Float[ArrayLike, "batch n 3"],
    energy: Any,
    **options: Any,
) -> RelaxResult:
    """Relax many structures of the same molecule at once (one compiled, `vmap`ped loop).

    Args:
        molecule: supplies the atoms (symbols, masses); its own positions are ignored.
        positions: (batch, n, 3) starting positions, one structure per row.
        energy: as for `relax`.
        **options: every keyword of `relax` (constraints are shared by all structures and
            refer to each structure's own start; a cell is shared; a cell relaxation relaxes
            each structure's own copy).

    Returns:
        A `RelaxResult` whose arrays have a leading batch axis (`molecule` and a relaxed
        `cell` become tuples); `result[i]` is the i-th structure's own result.  The loop runs
        until every structure has stopped; finished ones are held fixed meanwhile, so each
        result equals its one-by-one relaxation.
    """
    defaults = {
        "constraints": (),
        "cell": None,
        "relax_cell": False,
        "pressure": 0.0,
        "solver": None,
        "fmax": 0.05,
        "max_steps": 1000,
        "trajectory": False,
        "throw": False,
        "constraint_tol": None,
        "cell_factor": None,
        "capacity_factor": 1.5,
        "skin": None,
        "max_reallocations": 4,
    }
    unknown = sorted(set(options) - set(defaults))
    if unknown:
        raise ValueError(f"relax_batch got unknown keyword(s) {unknown}")
    kwargs = dict(defaults, **options)
    return _run(molecule, positions, energy, batched=True, caller="relax_batch", **kwargs)
