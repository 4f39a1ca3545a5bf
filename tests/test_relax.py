"""fitting.relax: LJ cluster minima, constraints by projection, cell relaxation, batching."""

from __future__ import annotations

import json
import math
import warnings

import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest
from scipy.optimize import minimize_scalar

from fitting._atom_constraints import (
    AtomContext,
    FixAtoms,
    FixBondLength,
    FixBondLengths,
    FixCenterOfMass,
    KeepInside,
    KeepOutside,
    MinimumDistance,
)
from fitting._relax import relax, relax_batch, trace_count
from fitting._relax_solvers import FIRE, LBFGS
from fitting.energies import FromFunction, HarmonicAngles, HarmonicBonds, LennardJones
from opifex.geometry import Box, Sphere
from opifex.geometry.molecular import (
    MolecularGeometry,
    PeriodicCell,
    create_computational_domain_with_molecular_exclusion,
)

# Cambridge Cluster Database global minima (Wales & Doye, J. Phys. Chem. A 101, 5111 (1997))
LJ13_MIN = -44.326801
LJ38_MIN = -173.928427
SEEDS = range(5)

LJ = LennardJones(1.0, 1.0)
LBFGS_SOLVER = LBFGS()
FIRE_SOLVER = FIRE()
TIGHT = {"fmax": 1e-5, "max_steps": 3000}


def icosahedron13() -> np.ndarray:
    """Centre plus the 12 vertices of an icosahedron at radius 1.1."""
    phi = (1 + math.sqrt(5)) / 2
    v = []
    for a in (-1, 1):
        for b in (-phi, phi):
            v += [(0, a, b), (a, b, 0), (b, 0, a)]
    v = np.asarray(v, float)
    v /= np.linalg.norm(v[0])
    return np.vstack([np.zeros(3), 1.1 * v])


def truncated_octahedron38() -> np.ndarray:
    """The fcc truncated octahedron: integer (x, y, z) with x + y + z odd and
    x^2 + y^2 + z^2 in {1, 3, 5}, scaled by a / 2 with a = 2^(1/6) sqrt(2)."""
    r = range(-3, 4)
    pts = [
        (x, y, z)
        for x in r
        for y in r
        for z in r
        if (x + y + z) % 2 == 1 and x * x + y * y + z * z in (1, 3, 5)
    ]
    return np.asarray(pts, float) * (2 ** (1 / 6) * math.sqrt(2)) / 2


def argon(positions) -> MolecularGeometry:
    return MolecularGeometry(["Ar"] * len(positions), positions)


def lj_energy_numpy(x: np.ndarray) -> float:
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)[np.triu_indices(len(x), 1)]
    return float(np.sum(4 * (d**-12 - d**-6)))


@pytest.fixture(scope="module")
def minima():
    """Global minima relaxed tightly from the ideal geometries, and 0.1 sigma noisy starts."""
    out = {}
    for name, start in (("LJ13", icosahedron13()), ("LJ38", truncated_octahedron38())):
        res = relax(argon(start), LJ, solver=LBFGS_SOLVER, **TIGHT)
        assert res.success, res.message
        gm = np.asarray(res.positions)
        noisy = [gm + 0.1 * np.random.default_rng(s).standard_normal(gm.shape) for s in SEEDS]
        out[name] = (gm, noisy, res)
    return out


@pytest.mark.parametrize("name, reference", [("LJ13", LJ13_MIN), ("LJ38", LJ38_MIN)])
@pytest.mark.parametrize("solver", [LBFGS_SOLVER, FIRE_SOLVER], ids=["LBFGS", "FIRE"])
def test_lj_clusters_reach_global_minimum_from_noise(minima, name, reference, solver):
    gm, noisy, _ = minima[name]
    assert abs(lj_energy_numpy(gm) - reference) <= 1e-6
    steps = []
    for start in noisy:
        res = relax(argon(start), LJ, solver=solver, **TIGHT)
        assert res.success, res.message
        assert abs(res.energy - reference) <= 1e-6, (res.energy, reference)
        assert res.fmax <= 1e-5
        # the reported energy is the energy of the reported positions
        assert res.energy == pytest.approx(lj_energy_numpy(res.positions), abs=1e-9)
        steps.append(res.steps)
    print(f"{name} {type(solver).__name__} steps per seed: {steps}")
    if name == "LJ38" and isinstance(solver, LBFGS):
        assert max(steps) <= 60  # the benchmark's budget (ASE's LBFGS takes 118-169 here)


@pytest.mark.parametrize("solver", [LBFGS_SOLVER, FIRE_SOLVER], ids=["LBFGS", "FIRE"])
def test_huge_initial_forces_do_not_blow_up(minima, solver):
    # LJ13 squeezed by 20%: forces of ~10^2 epsilon/sigma at the start; the per-atom step
    # cap (maxstep) keeps both solvers from throwing atoms apart, and they return to the
    # icosahedron (the compiled relaxations of the test above are reused)
    gm = minima["LJ13"][0]
    start = 0.8 * gm
    first = relax(argon(start), LJ, solver=solver, fmax=1e3, max_steps=TIGHT["max_steps"])
    assert first.fmax > 100
    res = relax(argon(start), LJ, solver=solver, **TIGHT)
    assert res.success, res.message
    assert abs(res.energy - LJ13_MIN) <= 1e-6


def test_second_relax_of_same_structure_does_not_retrace(minima):
    _, noisy, _ = minima["LJ13"]
    relax(argon(noisy[0]), LJ, solver=LBFGS_SOLVER, **TIGHT)
    before = trace_count()
    res = relax(argon(noisy[1] + 0.01), LJ, solver=LBFGS_SOLVER, **TIGHT)
    assert trace_count() == before
    assert res.compile_time == 0.0 and res.success


def test_batched_relaxations_equal_one_by_one(minima):
    # the structures stop at different steps (finished ones are frozen while the others go
    # on) and their memories pass the 32-slot window at different steps
    _, noisy, _ = minima["LJ13"]
    starts = np.stack(noisy[1:4])
    kw = dict(solver=LBFGS_SOLVER, trajectory=True, **TIGHT)
    batch = relax_batch(argon(noisy[0]), starts, LJ, **kw)
    assert batch.positions.shape == (3, 13, 3) and batch.success.all()
    assert len(set(batch.steps.tolist())) == 3 and batch.steps.max() > 32
    for k in range(3):
        one = relax(argon(starts[k]), LJ, **kw)
        np.testing.assert_allclose(batch.positions[k], one.positions, atol=1e-10)
        assert batch[k].steps == one.steps
        assert batch[k].energy == pytest.approx(one.energy, abs=1e-12)
        last = one.steps + 1
        np.testing.assert_allclose(
            batch.trajectory.positions[k, :last], one.trajectory.positions, atol=1e-10
        )
        assert np.all(np.isnan(batch.trajectory.energies[k, last:]))


def _lj_forces_numpy(x: np.ndarray) -> np.ndarray:
    d = x[:, None, :] - x[None, :, :]
    r2 = np.sum(d * d, axis=-1) + np.eye(len(x))
    inv6 = r2**-3
    # -dU/dx_i for U = sum_{i<j} 4 (r^-12 - r^-6)
    coef = (48 * inv6 * inv6 - 24 * inv6) / r2
    np.fill_diagonal(coef, 0.0)
    return np.sum(coef[:, :, None] * d, axis=1)


def _two_loop_lbfgs(x0, memory, fmax, max_steps, maxstep=0.2, alpha=70.0):
    """Reference L-BFGS iterates: the textbook two-loop recursion (Nocedal & Wright, Alg.
    7.4) over a Python list of pairs, with the rules of `LBFGS`: H0 = (s.y / y.y) I of the
    newest pair (1 / alpha before any), pairs without curvature or a non-descent direction
    clear the memory, every atom moves at most `maxstep`."""
    x, pairs, prev, out = np.array(x0, float), [], None, []
    for step in range(max_steps + 1):
        f = _lj_forces_numpy(x)
        out.append(x.copy())
        if step == max_steps or np.linalg.norm(f, axis=1).max() <= fmax:
            break
        if prev is not None:
            s, y = (x - prev[0]).ravel(), (prev[1] - f).ravel()
            if s @ y > np.finfo(float).eps * np.linalg.norm(s) * np.linalg.norm(y):
                pairs = [*pairs, (s, y)][-memory:]
            else:
                pairs = []
        q, coeffs = f.ravel().copy(), []
        for s, y in reversed(pairs):
            a = (s @ q) / (s @ y)
            q -= a * y
            coeffs.append(a)
        gamma = 1 / alpha
        if pairs:
            s, y = pairs[-1]
            gamma = (s @ y) / (y @ y)
        p = gamma * q
        for (s, y), a in zip(pairs, reversed(coeffs), strict=True):
            p += s * (a - (y @ p) / (s @ y))
        p = p.reshape(x.shape)
        if np.sum(p * f) <= 0:
            p, pairs = f / alpha, []
        longest = np.linalg.norm(p, axis=1).max()
        prev = (x, f)
        x = x + p * min(1.0, maxstep / longest)
    return np.asarray(out)


def test_lbfgs_matches_the_two_loop_recursion_through_window_and_wrap(minima):
    # memory 40 on LJ38: the products read the first 32 slots, then all 40, then the ring
    # wraps and overwrites the oldest pair; every iterate must be the textbook one
    start = minima["LJ38"][1][0]
    res = relax(argon(start), LJ, solver=LBFGS(memory=40), trajectory=True, **TIGHT)
    assert res.success, res.message
    assert res.steps > 45  # the memory filled and wrapped
    ref = _two_loop_lbfgs(start, 40, TIGHT["fmax"], TIGHT["max_steps"])
    assert res.steps == len(ref) - 1
    np.testing.assert_allclose(res.trajectory.positions, ref, rtol=0, atol=1e-12)


def test_fix_atoms_do_not_move_and_forces_are_minus_the_gradient(minima):
    _, noisy, _ = minima["LJ13"]
    start = noisy[2]
    fixed = [0, 5, 7]
    res = relax(argon(start), LJ, constraints=FixAtoms(fixed), solver=LBFGS_SOLVER, **TIGHT)
    assert res.success, res.message
    np.testing.assert_array_equal(res.positions[fixed], start[fixed])  # bit for bit
    assert np.all(res.forces[fixed] == 0)
    # free atoms: the reported forces are -dE/dx by central differences at the end point
    x, h = np.asarray(res.positions), 1e-5
    free = [i for i in range(13) if i not in fixed]
    for i in free[:4]:
        for k in range(3):
            xp, xm = x.copy(), x.copy()
            xp[i, k] += h
            xm[i, k] -= h
            fd = -(lj_energy_numpy(xp) - lj_energy_numpy(xm)) / (2 * h)
            assert res.forces[i, k] == pytest.approx(fd, abs=1e-7)
    # and at a non-stationary point: the start, evaluated only (a huge fmax stops the loop
    # at step 0; fmax is data, so this reuses the compiled relaxation)
    res0 = relax(argon(start), LJ, solver=LBFGS_SOLVER, fmax=1e3, max_steps=TIGHT["max_steps"])
    assert res0.steps == 0 and res0.fmax > 1.0
    np.testing.assert_array_equal(res0.positions, start)
    for i, k in [(1, 0), (4, 2), (12, 1)]:
        xp, xm = start.copy(), start.copy()
        xp[i, k] += h
        xm[i, k] -= h
        fd = -(lj_energy_numpy(xp) - lj_energy_numpy(xm)) / (2 * h)
        assert res0.forces[i, k] == pytest.approx(fd, rel=1e-7, abs=1e-7)


def test_fix_bond_length_and_center_of_mass(minima):
    _, noisy, _ = minima["LJ13"]
    start = noisy[3]
    mol = MolecularGeometry(["Ar"] * 6 + ["Ne"] * 7, start)  # unequal masses
    cons = (FixBondLength(0, 3), FixBondLengths([[1, 2]], lengths=[1.2]), FixCenterOfMass())
    res = relax(mol, LJ, constraints=cons, solver=LBFGS_SOLVER, **TIGHT)
    assert res.success, res.message
    x = res.positions
    assert abs(np.linalg.norm(x[3] - x[0]) - np.linalg.norm(start[3] - start[0])) <= 1e-8
    assert abs(np.linalg.norm(x[2] - x[1]) - 1.2) <= 1e-8
    m = np.asarray(mol.masses)
    com0 = m @ start / m.sum()
    np.testing.assert_allclose(m @ x / m.sum(), com0, atol=1e-10)
    assert all(v <= 1e-8 for v in res.violations.values())
    # the constrained minimum lies above the free one
    assert res.energy > LJ13_MIN


def test_minimum_distance_closed_form():
    # two LJ atoms attract beyond 2^(1/6); with d_min = 1.3 they stop exactly at 1.3
    start = np.array([[0.0, 0.0, 0.0], [1.6, 0.3, -0.2]])
    res = relax(argon(start), LJ, constraints=MinimumDistance(1.3), solver=LBFGS_SOLVER, **TIGHT)
    assert res.success, res.message
    d = np.linalg.norm(res.positions[1] - res.positions[0])
    assert d >= 1.3 - 1e-12 and d == pytest.approx(1.3, abs=1e-9)
    assert res.energy == pytest.approx(4 * (1.3**-12 - 1.3**-6), abs=1e-9)


def _pull(target_index, target, k=1.0):
    """Springs pulling atoms `target_index` (k,) to the points `target` (k, 3)."""
    target = jnp.asarray(target)

    def energy(x, cell):
        return 0.5 * k * jnp.sum((x[target_index] - target) ** 2)

    return energy


def _cone_projection_nnls(x, f, free, dmin):
    """Brute-force truth: the projection onto {f': (f'_b - f'_a) . u_ab >= 0 on contacts}
    over the free atoms, from its dual min_{mu >= 0} |G mu + f|^2 (scipy's NNLS)."""
    from scipy.optimize import nnls

    n = len(x)
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)
             if np.linalg.norm(x[b] - x[a]) <= dmin + 1e-9]  # fmt: skip
    g = np.zeros((n, 3, len(pairs)))
    for k, (a, b) in enumerate(pairs):
        u = (x[b] - x[a]) / np.linalg.norm(x[b] - x[a])
        g[a, :, k] -= u
        g[b, :, k] += u
    idx = np.flatnonzero(free)
    g, fv = g[idx].reshape(-1, len(pairs)), f[idx].ravel()
    mu, _ = nnls(g, -fv)
    out = f.copy()
    out[idx] = (fv + g @ mu).reshape(-1, 3)
    return out


def test_minimum_distance_force_projection_is_the_exact_cone_projection():
    # a rhombus of four atoms at contact (five contact pairs sharing atoms) and a far atom:
    # the projection must equal the brute-force one, with and without a fixed atom
    x = np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0], [0.5, -np.sqrt(3) / 2, 0],
                  [3, 3, 3]], float)  # fmt: skip
    # squeezing forces (toward the rhombus's centre) plus noise: every contact is pressed
    f = -3 * (x - x[:4].mean(axis=0)) + np.random.default_rng(0).normal(size=x.shape)
    f[4] = 0.0
    for free in (np.ones(5, bool), np.array([False, True, True, True, True])):
        g = np.where(free[:, None], f, 0.0)
        ctx = AtomContext(jnp.asarray(x), jnp.ones(5), jnp.asarray(free), None,
                          jnp.asarray(1e-6), jnp.asarray(1e-12))  # fmt: skip
        ours = np.asarray(MinimumDistance(1.0).project_forces(jnp.asarray(x), jnp.asarray(g), ctx))
        truth = _cone_projection_nnls(x, g, free, 1.0)
        changed = np.linalg.norm(truth - g, axis=1) > 0.1
        assert changed.sum() >= 3  # contacts that share atoms all change the forces
        np.testing.assert_allclose(ours, truth, atol=1e-12)


def test_walls_closed_form():
    # atom 0 inside a sphere, pulled to a point outside it: ends at the nearest sphere point;
    # atom 1 outside another sphere, pulled to its centre: ends on it along the start ray
    ball_a = Sphere(center=jnp.zeros(3), radius=2.0)
    ball_b = Sphere(center=jnp.array([10.0, 0.0, 0.0]), radius=1.5)
    target = np.array([[5.0, 1.0, -2.0], [10.0, 0.0, 0.0]])
    start = np.array([[0.3, 0.1, 0.0], [13.0, 1.0, 1.0]])
    energy = FromFunction(_pull(jnp.array([0, 1]), target))
    cons = (KeepInside(ball_a, atoms=[0]), KeepOutside(ball_b, atoms=[1]))
    # FIRE converges linearly: a tight fmax, since the position error is ~ fmax / k
    res = relax(argon(start), energy, constraints=cons, solver=FIRE_SOLVER, fmax=1e-9)
    assert res.success, res.message
    want0 = 2.0 * target[0] / np.linalg.norm(target[0])
    ray = start[1] - target[1]
    want1 = target[1] + 1.5 * ray / np.linalg.norm(ray)
    np.testing.assert_allclose(res.positions[0], want0, atol=1e-8)
    np.testing.assert_allclose(res.positions[1], want1, atol=1e-8)
    assert all(v <= res.constraint_tol for v in res.violations.values())


def test_lbfgs_squeezes_lj13_into_a_sphere(minima):
    # LJ13 pressed into a sphere of radius 1 about its centre: the minimum is the regular
    # icosahedron with its 12 outer atoms on the sphere and the centre atom at the centre
    # (the free cluster's radius is 1.09).  Its energy in closed form: 12 centre pairs at
    # r = 1, 30 edges a = 1 / sin(2 pi / 5), 30 pairs at phi a, 6 antipodal pairs at 2.
    # Twelve atoms are pressed onto the wall at once; a quasi-Newton direction that kept
    # inward components there made LBFGS cycle on and off the wall (3000 steps, fmax 43).
    u = lambda r: 4 * (r**-12 - r**-6)  # noqa: E731
    a = 1 / math.sin(2 * math.pi / 5)
    phi = (1 + math.sqrt(5)) / 2
    closed_form = 12 * u(1.0) + 30 * u(a) + 30 * u(phi * a) + 6 * u(2.0)
    gm, noisy, _ = minima["LJ13"]
    start = noisy[0] - noisy[0].mean(axis=0) + gm.mean(axis=0)
    centre = jnp.asarray(gm.mean(axis=0))
    wall = KeepInside(Sphere(center=centre, radius=1.0))
    res = relax(argon(start), LJ, constraints=[wall], solver=LBFGS_SOLVER, fmax=1e-6,
                max_steps=500)  # fmt: skip
    assert res.success, res.message
    assert res.steps < 100  # 25 steps from this start (FIRE: 187)
    assert abs(float(res.energy) - closed_form) < 1e-9
    radii = np.linalg.norm(np.asarray(res.positions) - np.asarray(centre), axis=1)
    assert np.sum(np.abs(radii - 1.0) < 1e-9) == 12 and radii.max() <= 1.0 + res.constraint_tol


def test_water_in_exclusion_domain():
    # the guide's setting: a box around a "solute" minus 2.0 balls around its atoms; a water
    # (harmonic O-H bonds, H-O-H angle) is pulled by its oxygen into the first ball
    solute = MolecularGeometry(["C", "C"], np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]]))
    domain = create_computational_domain_with_molecular_exclusion(
        solute, box_dimensions=jnp.array([10.0, 10.0, 10.0]), exclusion_radius=2.0, buffer_zone=1.0
    )
    r0, theta0 = 0.9572, math.radians(104.52)
    half = 0.5 * theta0
    o = np.array([-3.2, 1.0, 0.5])
    arms = np.array([[-np.sin(half), np.cos(half), 0.0], [-np.sin(half), -np.cos(half), 0.0]])
    water = MolecularGeometry(["O", "H", "H"], np.vstack([o, o + r0 * arms]))
    energy = (
        HarmonicBonds([[0, 1], [0, 2]], k=45.0, r0=r0)
        + HarmonicAngles([[1, 0, 2]], k=3.3, theta0=theta0)
        + FromFunction(_pull(jnp.array([0]), np.zeros((1, 3)), k=2.0))
    )
    res = relax(
        water,
        energy,
        constraints=KeepInside(domain),
        solver=LBFGS_SOLVER,
        trajectory=True,
        fmax=1e-6,
        max_steps=3000,
    )
    assert res.success, res.message
    x = res.positions
    tol = res.constraint_tol
    assert np.all(np.asarray(domain.distance(x)) <= tol)
    # the oxygen rests on the exclusion sphere (the wall is active) ...
    assert np.linalg.norm(x[0]) == pytest.approx(2.0, abs=1e-8)
    # ... and the water keeps its ideal geometry (nothing in the optimum strains it)
    assert np.linalg.norm(x[1] - x[0]) == pytest.approx(r0, abs=1e-6)
    assert np.linalg.norm(x[2] - x[0]) == pytest.approx(r0, abs=1e-6)
    u, v = x[1] - x[0], x[2] - x[0]
    angle = np.arccos(u @ v / np.linalg.norm(u) / np.linalg.norm(v))
    assert angle == pytest.approx(theta0, abs=1e-6)
    # every iterate of the trajectory respected the domain
    traj = res.trajectory
    assert traj.positions.shape == (res.steps + 1, 3, 3)
    assert np.all(np.asarray(domain.distance(traj.positions)) <= tol)
    assert traj.energies[-1] == pytest.approx(res.energy, abs=1e-12)
    assert traj.energies[-1] < traj.energies[0]


def test_infeasible_start_is_reported():
    ball = Sphere(center=jnp.zeros(3), radius=1.0)
    start = np.array([[3.0, 0.0, 0.0], [0.2, 0.0, 0.0]])
    cons = (FixAtoms([0]), KeepInside(ball))
    res = relax(argon(start), LJ, constraints=cons, solver=FIRE_SOLVER)
    assert not res.success and res.steps == 0
    assert "infeasible start" in res.message and "KeepInside" in res.message
    with pytest.raises(RuntimeError, match="infeasible start"):
        relax(argon(start), LJ, constraints=cons, solver=FIRE_SOLVER, throw=True)


def test_bad_inputs_raise_before_any_work(minima):
    mol = argon(minima["LJ13"][0])
    with pytest.raises(ValueError, match="energy"):
        relax(mol, 3.0)
    with pytest.raises(ValueError, match="constraints"):
        relax(mol, LJ, constraints=[1])
    with pytest.raises(ValueError, match="FixAtoms indices"):
        relax(mol, LJ, constraints=FixAtoms([13]))
    with pytest.raises(ValueError, match="FixBondLengths pairs"):
        relax(mol, LJ, constraints=FixBondLength(0, 20))
    with pytest.raises(ValueError, match="fmax"):
        relax(mol, LJ, fmax=0.0)
    with pytest.raises(ValueError, match="cell"):
        relax(mol, LJ, cell=PeriodicCell(np.eye(2)))
    with pytest.raises(ValueError, match="positions must be finite"):
        relax(argon(np.full((2, 3), np.nan)), LJ)
    with pytest.raises(ValueError, match="relax_cell"):
        relax(mol, LJ, relax_cell=True)
    with pytest.raises(ValueError, match="solver"):
        relax(mol, LJ, solver="bfgs")
    with pytest.raises(ValueError, match="max_steps"):
        relax(mol, LJ, max_steps=-1)
    with pytest.raises(ValueError, match="positions"):
        relax_batch(mol, np.zeros((2, 5, 3)), LJ)
    with pytest.raises(ValueError, match="KeepInside geometry"):
        KeepInside("ball")
    with pytest.raises(ValueError, match="distance must be positive"):
        MinimumDistance(-1.0)


def _fcc_energy_per_atom(a: float, cutoff: float) -> float:
    """Brute-force LJ energy per atom of fcc (shifted at the cutoff) by explicit images."""
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) * a
    m = math.ceil(cutoff / a) + 1
    shifts = np.array(
        [(i, j, k) for i in range(-m, m + 1) for j in range(-m, m + 1) for k in range(-m, m + 1)]
    )
    pts = (basis[None, :, :] + a * shifts[:, None, :]).reshape(-1, 3)
    r = np.linalg.norm(pts, axis=1)
    r = r[(r > 1e-9) & (r < cutoff)]
    shift = 4 * (cutoff**-12 - cutoff**-6)
    return 0.5 * float(np.sum(4 * (r**-12 - r**-6) - shift))


@pytest.mark.parametrize(
    "cutoff, pressure, capacity_factor",
    [(2.5, 0.0, 1.5), (2.5, 0.5, 1.5), (5.0, 0.0, 1.5)],
    ids=["rc2.5", "rc2.5-pressure", "rc5"],
)
def test_periodic_fcc_crystal_relaxes_to_lattice_constant(cutoff, pressure, capacity_factor):
    # the 4-atom cubic cell is narrower than the cutoff: the neighbour list sums images
    # truth: minimise the enthalpy per atom e(a) + P a^3 / 4 of the perfect fcc crystal
    truth = minimize_scalar(
        lambda a: _fcc_energy_per_atom(a, cutoff) + pressure * a**3 / 4,
        bounds=(1.3, 1.8),
        method="bounded",
        options={"xatol": 1e-10},
    ).x
    a0 = 1.60
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) * a0
    res = relax(
        argon(basis),
        LennardJones(1.0, 1.0, cutoff=cutoff),
        cell=PeriodicCell(a0 * np.eye(3)),
        relax_cell=True,
        pressure=pressure,
        solver=FIRE_SOLVER if cutoff == 5.0 else LBFGS_SOLVER,
        fmax=1e-8,
        max_steps=500,
        capacity_factor=capacity_factor,
    )
    assert res.success, res.message
    lattice = np.asarray(res.cell.lattice_vectors)
    np.testing.assert_allclose(np.linalg.norm(lattice, axis=1), truth, atol=1e-5)
    np.testing.assert_allclose(lattice / truth, np.eye(3), atol=1e-5)  # stays cubic
    assert res.energy / 4 == pytest.approx(_fcc_energy_per_atom(truth, cutoff), abs=1e-8)
    if cutoff == 5.0:
        a12, a6 = 12.13188, 14.45392  # fcc lattice sums (Kittel, ch. 3)
        analytic = math.sqrt(2) * (2 * a12 / a6) ** (1 / 6)
        # the cutoff drops the 1/r^6 tail: truth - analytic is 1.03e-3 at 5 sigma (2.7e-4 at
        # 8, 7.9e-5 at 12: it closes as the cutoff grows)
        assert 0 < truth - analytic <= 1.1e-3


def test_periodic_positions_relax_to_perfect_crystal():
    # 2 x 2 x 2 fcc supercell at the zero-pressure lattice constant, atoms displaced by
    # 0.1 sigma noise, fixed cell: relaxes back to the perfect crystal.  The neighbour list
    # has a Verlet skin and is rebuilt as atoms move; sized exactly (capacity_factor=1) it
    # overflows once the crystal orders, and is reallocated on the host and continued
    cutoff = 2.5
    a = minimize_scalar(
        lambda a: _fcc_energy_per_atom(a, cutoff),
        bounds=(1.4, 1.8),
        method="bounded",
        options={"xatol": 1e-10},
    ).x
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) * a
    cells = np.array([[i, j, k] for i in range(2) for j in range(2) for k in range(2)])
    perfect = (basis[None] + a * cells[:, None]).reshape(-1, 3)
    start = perfect + 0.1 * np.random.default_rng(7).standard_normal(perfect.shape)
    res = relax(
        argon(start),
        LennardJones(1.0, 1.0, cutoff=cutoff),
        cell=PeriodicCell(2 * a * np.eye(3)),
        solver=LBFGS_SOLVER,
        fmax=1e-7,
        max_steps=500,
        capacity_factor=1.0,
    )
    assert res.success, res.message
    assert res.reallocations >= 1
    assert res.energy / 32 == pytest.approx(_fcc_energy_per_atom(a, cutoff), abs=1e-10)
    # the same crystal up to a rigid translation (the energy is translation invariant)
    shift = np.mean(res.positions - perfect, axis=0)
    np.testing.assert_allclose(res.positions - shift[None, :], perfect, atol=1e-6)


def test_optimistix_minimiser_with_fixed_atoms_matches_native_lbfgs(minima):
    # atoms fixed at noisy positions strain the cluster: both solvers must find the same
    # constrained minimum (FixAtoms by reparameterisation for optimistix, projection here)
    start = minima["LJ13"][1][2]
    fix = FixAtoms([0, 5, 7])
    native = relax(argon(start), LJ, constraints=fix, solver=LBFGS_SOLVER, **TIGHT)
    solver = optx.LBFGS(rtol=1e-12, atol=1e-12)
    res = relax(argon(start), LJ, solver=solver, constraints=fix, **TIGHT)
    assert res.success and native.success, (res.message, native.message)
    assert res.energy > LJ13_MIN + 1e-3  # strained
    assert res.energy == pytest.approx(native.energy, abs=1e-9)
    np.testing.assert_allclose(res.positions, native.positions, atol=1e-5)
    np.testing.assert_array_equal(res.positions[[0, 5, 7]], start[[0, 5, 7]])
    with pytest.raises(ValueError, match="FIRE"):
        relax(argon(start), LJ, solver=solver, constraints=KeepInside(Sphere(jnp.zeros(3), 9.0)))


def test_jaxopt_projected_gradient_and_lbfgsb_through_the_adapter(tmp_path):
    with warnings.catch_warnings():  # jaxopt is deprecated upstream
        warnings.simplefilter("ignore", DeprecationWarning)
        jaxopt = pytest.importorskip("jaxopt", exc_type=ImportError)
    # one atom inside a sphere pulled to a point outside it: ends at the nearest sphere point
    target = np.array([[5.0, 1.0, -2.0]])
    energy = FromFunction(_pull(jnp.array([0]), target))
    start = argon(np.array([[0.3, 0.1, 0.0]]))
    # jaxopt checks `fun` at construction: any placeholder, relax replaces it (and projection)
    pg = jaxopt.ProjectedGradient(fun=lambda x: 0.0, projection=lambda x, h: x, tol=1e-12)
    ball = Sphere(center=jnp.zeros(3), radius=2.0)
    res = relax(start, energy, solver=pg, constraints=KeepInside(ball), fmax=1e-8, max_steps=200)
    assert res.success, res.message
    np.testing.assert_allclose(
        res.positions[0], 2.0 * target[0] / np.linalg.norm(target), atol=1e-9
    )
    # L-BFGS-B takes box bounds from KeepInside(Box): the pull ends clipped to the box
    box = Box(center=jnp.zeros(3), size=jnp.array([2.0, 4.0, 6.0]))
    lbfgsb = jaxopt.LBFGSB(fun=lambda x: 0.0, tol=1e-12)
    with pytest.raises(ValueError, match="box bounds"):
        relax(start, energy, solver=lbfgsb, constraints=KeepInside(ball))
    res = relax(start, energy, solver=lbfgsb, constraints=KeepInside(box), fmax=1e-8)
    assert res.success, res.message
    np.testing.assert_allclose(res.positions[0], [1.0, 1.0, -2.0], atol=1e-9)
    # the result is saved atomically as JSON
    res.save(tmp_path / "relaxed.json")
    data = json.loads((tmp_path / "relaxed.json").read_text())
    assert data["success"] and data["energy"] == pytest.approx(res.energy)
