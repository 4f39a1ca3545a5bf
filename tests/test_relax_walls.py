"""Walls with edges and corners: exact projections and both native solvers (issue 17).

Truth comes from closed forms (the projection onto a box is coordinate clipping; onto a box
cut by a sphere, the nearest point of the circle where they meet), from scipy's NNLS for the
tangent-cone projection, and from scipy's SLSQP for the constrained minima of LJ clusters.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jaxtyping import Array
from scipy.optimize import minimize, nnls
from test_relax import icosahedron13

from fitting._atom_constraints import AtomContext, KeepInside, KeepOutside
from fitting._relax import relax
from fitting._relax_solvers import FIRE, LBFGS
from fitting.energies import FromFunction, LennardJones
from opifex.geometry import Box, Difference, Intersection, Posed, Sphere, Union
from opifex.geometry.molecular import MolecularGeometry

LJ = LennardJones(1.0, 1.0)
SOLVERS = {"FIRE": FIRE(), "LBFGS": LBFGS()}
# the same objects for every case: one compiled relaxation per solver and structure
BOX = Box(center=jnp.array([0.5, -1.0, 2.0]), size=jnp.array([2.0, 4.0, 6.0]))
LO, HI = np.array([-0.5, -3.0, -1.0]), np.array([1.5, 1.0, 5.0])


class Pull(eqx.Module):
    """E = sum_a k_a/2 |x_a - target_a|^2 - force_a . x_a (array leaves: cases with other
    numbers reuse the compiled relaxation)."""

    target: Array
    k: Array
    force: Array

    def __call__(self, x, cell):
        spring = 0.5 * self.k[:, None] * (x - self.target) ** 2
        return jnp.sum(spring) - jnp.sum(self.force * x)


def pull(target, k=1.0, force=(0.0, 0.0, 0.0)) -> FromFunction:
    """Springs of stiffness k (scalar or per atom) to `target` (n, 3) plus constant forces."""
    target = jnp.atleast_2d(jnp.asarray(target, float))
    k = jnp.broadcast_to(jnp.asarray(k, float), target.shape[:1])
    force = jnp.broadcast_to(jnp.asarray(force, float), target.shape)
    return FromFunction(Pull(target, k, force))


def argon(positions) -> MolecularGeometry:
    positions = np.atleast_2d(np.asarray(positions, float))
    return MolecularGeometry(["Ar"] * len(positions), positions)


def context(x, active=None) -> AtomContext:
    x = jnp.asarray(x)
    band = 64 * np.finfo(float).eps * max(1.0, float(jnp.max(jnp.abs(x))))
    return AtomContext(
        x,
        jnp.ones(len(x)),
        jnp.ones(len(x), bool),
        None,
        jnp.asarray(1e-6),
        jnp.asarray(band if active is None else active),
    )


def lj_numpy(x: np.ndarray) -> float:
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)[np.triu_indices(len(x), 1)]
    return float(np.sum(4 * (d**-12 - d**-6)))


# ---------------------------------------------------------------- closed forms, one atom each

MARGIN = 0.25
# (start, target of a spring, its stiffness, a constant force): the optimum is the
# projection of target + force / k onto the box shrunk by the margin, i.e. clipping.
BOX_CASES = {
    "face": ([0.0, 0.0, 0.0], [3.0, -0.5, 1.5], 1.0, [0.0, 0.0, 0.0]),
    "edge": ([0.0, 0.0, 0.0], [-2.0, 0.4, 9.0], 1.0, [0.0, 0.0, 0.0]),
    "corner": ([0.0, 0.0, 0.0], [3.0, 4.0, -7.0], 1.0, [0.0, 0.0, 0.0]),
    # a weak spring and a strong constant pull out through a corner
    "corner-force": ([1.0, -2.0, 3.0], [0.5, -1.0, 2.0], 0.1, [2.0, -3.0, 5.0]),
}
ACTIVE_FACES = {"face": 1, "edge": 2, "corner": 3, "corner-force": 3}
CLOSED_FORM_SOLVERS = {**SOLVERS, "LBFGS-restart": LBFGS(restart_on_active_change=True)}


@pytest.mark.parametrize("solver", list(CLOSED_FORM_SOLVERS))
def test_box_face_edge_corner_reach_the_clipped_optimum(solver):
    # one non-interacting atom per case, all in one relaxation (one compile per solver)
    start = np.array([c[0] for c in BOX_CASES.values()])
    target = np.array([c[1] for c in BOX_CASES.values()])
    k = np.array([c[2] for c in BOX_CASES.values()])
    force = np.array([c[3] for c in BOX_CASES.values()])
    # fmax well below 1e-4: the free coordinates are off by fmax / k (FIRE converges
    # linearly, so this is what 1e-6 in position takes)
    res = relax(
        argon(start),
        pull(target, k=k, force=force),
        constraints=KeepInside(BOX, margin=MARGIN),
        solver=CLOSED_FORM_SOLVERS[solver],
        fmax=1e-8,
        max_steps=5000,
    )
    assert res.success, res.message
    assert res.fmax <= 1e-8
    assert all(v <= res.constraint_tol for v in res.violations.values())
    free_optimum = target + force / k[:, None]
    want = np.clip(free_optimum, LO + MARGIN, HI - MARGIN)
    clipped = (free_optimum < LO + MARGIN) | (free_optimum > HI - MARGIN)
    assert clipped.sum(axis=1).tolist() == list(ACTIVE_FACES.values())
    err = np.max(np.abs(res.positions - want), axis=1)
    print(
        f"box {solver}: {res.steps} steps, fmax {res.fmax:.1e}, |x - x*| per case:",
        dict(zip(BOX_CASES, err.tolist(), strict=True)),
    )
    assert np.all(err <= 1e-7), err
    # on the active faces the projection is exact clipping, to a few ulps
    np.testing.assert_allclose(res.positions[clipped], want[clipped], rtol=0, atol=1e-14)
    e_want = np.sum(0.5 * k[:, None] * (want - target) ** 2 - force * want)
    assert res.energy == pytest.approx(e_want, abs=1e-12)


def test_lbfgs_restart_option_is_checked():
    with pytest.raises(ValueError, match="restart_on_active_change"):
        LBFGS(restart_on_active_change=1)


R_CUT = 1.2
# the cube [-1, 1]^3 cut by the ball |p| <= R_CUT (a rim circle of radius sqrt(R^2 - 1) on
# each face) with a spherical dent of radius 0.5 in its +x face (a second rim there)
DENT = np.array([1.0, 0.0, 0.0])
CUBE = Box(center=jnp.zeros(3), size=jnp.full(3, 2.0))
CUT_CUBE = Intersection(CUBE, Sphere(jnp.zeros(3), R_CUT))
DENTED = Difference(CUBE, Sphere(jnp.asarray(DENT), 0.5))
CUT_DENTED = Difference(CUT_CUBE, Sphere(jnp.asarray(DENT), 0.5))


def _cut_rim_optimum(t):
    """Nearest point to t (beyond the +x face) where it lies on the cut rim
    {x = 1, y^2 + z^2 = R^2 - 1}: checked by KKT (t - p = a e_x + b p / R, a, b > 0)."""
    t = np.asarray(t, float)
    radius = math.sqrt(R_CUT**2 - 1)
    p = np.array([1.0, *(radius * t[1:] / np.linalg.norm(t[1:]))])
    b = (t[1] - p[1]) * R_CUT / p[1]
    a = (t[0] - p[0]) - b * p[0] / R_CUT
    assert a > 0 and b > 0
    np.testing.assert_allclose(t - p, a * np.eye(3)[0] + b * p / R_CUT, atol=1e-12)
    return p


def _dent_rim_optimum(t):
    """Nearest point to t = (x > 1, y, z near the dent's axis): the dent's rim
    {x = 1, y^2 + z^2 = 0.25} (a convex wedge there: the face and the ball's outside)."""
    t = np.asarray(t, float)
    return np.array([1.0, *(0.5 * t[1:] / np.linalg.norm(t[1:]))])


@pytest.mark.parametrize("solver", list(SOLVERS))
def test_csg_rims_reach_the_closed_form(solver):
    # atom 0 pulled out beyond the cut rim, atom 1 into the dent: both end on a rim (a face
    # and a sphere active at once) of one CSG region, Difference(Intersection(...), ...)
    start = np.array([[0.0, 0.0, 0.0], [0.0, 0.3, -0.2]])
    target = np.array([[3.0, 1.5, 0.9], [1.2, 0.1, -0.05]])
    want = np.stack([_cut_rim_optimum(target[0]), _dent_rim_optimum(target[1])])
    res = relax(
        argon(start),
        pull(target),
        constraints=KeepInside(CUT_DENTED),
        solver=SOLVERS[solver],
        fmax=1e-8,
        max_steps=3000,
    )
    assert res.success, res.message
    x = res.positions
    err = np.max(np.abs(x - want), axis=1)
    print(f"CSG rims {solver}: {res.steps} steps, fmax {res.fmax:.1e}, |x - x*| = {err}")
    # along a rim the spring is softer (0.22 along the dent's rim): 1e-8 / 0.22 in position
    assert np.all(err <= 1e-7), err
    assert res.energy == pytest.approx(0.5 * np.sum((want - target) ** 2), abs=1e-12)
    assert all(v <= res.constraint_tol for v in res.violations.values())


# ---------------------------------------------------------------- the projections themselves


def _cone_truth(f, normals):
    """argmin |v - f| s.t. n_j . v <= 0: v = f - N^T mu with mu = argmin_{mu >= 0}
    |N^T mu - f| (the dual; scipy NNLS), and mu."""
    normals = np.atleast_2d(normals)
    mu, _ = nnls(normals.T, f)
    return f - normals.T @ mu, mu


def test_force_projection_is_the_cone_projection_over_all_active_faces():
    rng = np.random.default_rng(0)
    rot = np.asarray(
        jax.scipy.linalg.expm(jnp.asarray([[0, -0.4, 0.3], [0.4, 0, -0.2], [-0.3, 0.2, 0]]))
    )
    posed = Posed(BOX, rotation=jnp.asarray(rot), translation=jnp.array([0.3, 0.0, -0.2]))
    e = np.eye(3)
    # (wall, points on it, the outward normals of the faces through each point)
    corner, edge = HI.copy(), np.array([HI[0], LO[1], 2.0])
    cases = [
        (KeepInside(BOX), [corner, edge], [e, [e[0], -e[1]]]),
        (
            KeepInside(posed),
            [rot @ corner + [0.3, 0, -0.2], rot @ edge + [0.3, 0, -0.2]],
            [e @ rot.T, np.array([e[0], -e[1]]) @ rot.T],
        ),
        (
            KeepInside(CUT_CUBE),
            [_cut_rim_optimum([3.0, 1.5, 0.9])],
            [[e[0], _cut_rim_optimum([3.0, 1.5, 0.9]) / R_CUT]],
        ),
        (
            KeepInside(DENTED),
            [_dent_rim_optimum([1.2, 0.1, -0.05])],
            [[e[0], -(_dent_rim_optimum([1.2, 0.1, -0.05]) - [1.0, 0, 0]) / 0.5]],
        ),
    ]
    for wall, points, normals in cases:
        x = jnp.asarray(np.asarray(points))
        f = 3 * rng.standard_normal((100, *x.shape))
        project = jax.jit(jax.vmap(wall.project_forces, in_axes=(None, 0, None)))
        ours = np.asarray(project(x, jnp.asarray(f), context(x, active=1e-12)))
        several = 0
        for fk, ok in zip(f, ours, strict=True):
            truth = [_cone_truth(fa, na) for fa, na in zip(fk, normals, strict=True)]
            np.testing.assert_allclose(ok, np.stack([v for v, _ in truth]), atol=1e-12)
            several += sum(int(np.sum(mu > 1e-9) >= 2) for _, mu in truth)
        # forces blocked by two or three faces at once are among them
        assert several >= 5, several


def _nearest_feasible(y, candidates, inside):
    """The nearest of the feasible `candidates` (k, 3) to y."""
    ok = np.array([inside(c) for c in candidates])
    d = np.where(ok, np.linalg.norm(candidates - y, axis=1), np.inf)
    return candidates[np.argmin(d)]


def _cut_cube_projection(y):
    """Brute-force projection onto the cube [-1, 1]^3 cut by the ball |p| <= R_CUT: the
    nearest feasible point among the nearest points of each stratum of the boundary (y
    itself, the clipped point on the cube, the radial point on the sphere, the nearest point
    of each of the six rim circles {p_i = +-1, |p| = R_CUT}).  The projection is the
    nearest point of its own stratum, and every candidate kept is feasible."""
    r = math.sqrt(R_CUT**2 - 1)
    cands = [y, np.clip(y, -1, 1), R_CUT * y / np.linalg.norm(y)]
    for i in range(3):
        for s in (-1.0, 1.0):
            q = y.copy()
            q[i] = 0.0
            c = r * q / np.linalg.norm(q)
            c[i] = s
            cands.append(c)
    tol = 1e-12
    return _nearest_feasible(
        y,
        np.asarray(cands),
        lambda c: np.all(np.abs(c) <= 1 + tol) and np.linalg.norm(c) <= R_CUT + tol,
    )


def _dented_projection(y):
    """Brute-force projection onto the cube minus the ball |p - (1, 0, 0)| < 0.5 (not convex:
    the nearest feasible point among y, the clipped point, the radial point on the sphere
    and the nearest point of the rim circle {x = 1, y^2 + z^2 = 0.25})."""
    c0 = np.array([1.0, 0.0, 0.0])
    q = y - c0
    rim = np.array([1.0, *(0.5 * y[1:] / np.linalg.norm(y[1:]))])
    cands = np.asarray([y, np.clip(y, -1, 1), c0 + 0.5 * q / np.linalg.norm(q), rim])
    tol = 1e-12
    return _nearest_feasible(
        y, cands, lambda c: np.all(np.abs(c) <= 1 + tol) and np.linalg.norm(c - c0) >= 0.5 - tol
    )


def test_position_projection_is_exact_on_csg_edges():
    rng = np.random.default_rng(1)
    # points near the cut cube's rims and the dent's rim, where two pieces are often active
    # at the projection (an optimiser's trial steps are small)
    rim = _cut_rim_optimum([3.0, 1.5, 0.9])
    outward = np.abs(rng.standard_normal((20, 2))) * 0.3
    y_cut = np.concatenate(
        [
            rim + 0.2 * rng.standard_normal((20, 3)),
            # in the rim's normal cone (face normal and ball normal, plus a little noise)
            rim
            + outward[:, :1] * [1.0, 0, 0]
            + outward[:, 1:] * rim / R_CUT
            + 0.02 * rng.standard_normal((20, 3)),
        ]
    )
    y_dent = np.array([1.0, 0.4, 0.0]) + 0.15 * rng.standard_normal((40, 3))
    ball_gap = (
        lambda p: R_CUT - np.linalg.norm(p, axis=1),
        lambda p: np.linalg.norm(p - [1.0, 0, 0], axis=1) - 0.5,
    )
    cases = (
        (CUT_CUBE, _cut_cube_projection, y_cut, ball_gap[0]),
        (DENTED, _dented_projection, y_dent, ball_gap[1]),
    )
    for geometry, projection, y, gap in cases:
        wall = KeepInside(geometry)
        project = jax.jit(lambda y, ctx, wall=wall: wall.project_positions(y, ctx))
        ours = np.asarray(project(jnp.asarray(y), context(y)))
        truth = np.stack([projection(p) for p in y])
        np.testing.assert_allclose(ours, truth, atol=1e-12)
        assert np.all(np.asarray(geometry.distance(ours)) <= 1e-12)
        # the cases include edges: both pieces active at the projection
        on_face = np.isclose(np.max(np.abs(truth), axis=1), 1.0, rtol=0, atol=1e-12)
        on_ball = np.abs(gap(truth)) <= 1e-12
        print(type(geometry).__name__, "projections onto a rim:", np.sum(on_face & on_ball))
        assert np.sum(on_face & on_ball) >= 10


def test_union_projections_pick_the_nearest_clause():
    # an L-shaped union of two boxes (not convex): its set is the union of two clauses, the
    # projection is the nearer of the two clippings, and at the reflex crease x = y = 1 the
    # allowed directions are the union of the two boxes' cones
    lo = np.zeros(3)
    hi_a, hi_b = np.array([2.0, 1.0, 1.0]), np.array([1.0, 2.0, 1.0])
    ell = Union(
        Box(center=jnp.asarray(hi_a / 2), size=jnp.asarray(hi_a)),
        Box(center=jnp.asarray(hi_b / 2), size=jnp.asarray(hi_b)),
    )
    wall = KeepInside(ell)
    y = np.random.default_rng(2).uniform(-1.0, 3.5, (200, 3))
    ours = np.asarray(eqx.filter_jit(wall.project_positions)(jnp.asarray(y), context(y)))
    ca, cb = np.clip(y, lo, hi_a), np.clip(y, lo, hi_b)
    nearer_a = np.linalg.norm(ca - y, axis=1) <= np.linalg.norm(cb - y, axis=1)
    np.testing.assert_allclose(ours, np.where(nearer_a[:, None], ca, cb), atol=1e-14)
    assert 20 < nearer_a.sum() < 180
    crease = jnp.array([[1.0, 1.0, 0.5]] * 3)
    f = jnp.array([[1.0, 0.5, 0.0], [0.5, 1.0, 0.3], [-1.0, 1.0, 0.0]])
    # pulled out over A's top face it slides on it, over B's side face on that, and into B
    # it is free
    want = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.3], [-1.0, 1.0, 0.0]]
    got = eqx.filter_jit(wall.project_forces)(crease, f, context(crease, active=1e-12))
    np.testing.assert_allclose(np.asarray(got), want, atol=1e-15)


# ---------------------------------------------------------------- clusters against SLSQP


def _pair_distances(x):
    return np.sort(np.linalg.norm(x[:, None] - x[None], axis=-1)[np.triu_indices(len(x), 1)])


def _lj_value_and_grad():
    f = jax.jit(jax.value_and_grad(lambda z: LJ(z.reshape(-1, 3))))
    return lambda z: tuple(np.asarray(a, float) for a in f(jnp.asarray(z)))


@pytest.mark.parametrize("solver", list(SOLVERS))
def test_lj13_pressed_into_a_box_matches_slsqp(solver):
    # LJ13 (radius 1.1) in a box of half-sizes (0.85, 0.85, 0.5): every outer atom is pressed
    # onto a face, the four with |z| = 0.58 onto an edge.  SLSQP with the box as bounds from
    # the same (clipped) start reaches the same constrained minimum.
    half = np.array([0.85, 0.85, 0.5])
    box = Box(center=jnp.zeros(3), size=jnp.asarray(2 * half))
    start = icosahedron13() + 0.02 * np.random.default_rng(3).standard_normal((13, 3))
    res = relax(
        argon(start),
        LJ,
        constraints=KeepInside(box),
        solver=SOLVERS[solver],
        fmax=1e-4,
        max_steps=3000,
    )
    assert res.success, res.message
    x = np.asarray(res.positions)
    z0 = np.clip(start, -half, half).ravel()
    bounds = list(zip(np.tile(-half, 13), np.tile(half, 13), strict=True))
    ref = minimize(
        _lj_value_and_grad(),
        z0,
        jac=True,
        bounds=bounds,
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 2000},
    )
    assert ref.success, ref.message
    print(
        f"LJ13 in a box {solver}: {res.steps} steps, fmax {res.fmax:.1e}, E {res.energy:.8f}, "
        f"SLSQP {ref.fun:.8f} ({ref.nit} iterations)"
    )
    assert res.energy == pytest.approx(ref.fun, rel=1e-6)
    assert res.energy == pytest.approx(lj_numpy(x), abs=1e-9)
    # the same minimum up to the box's symmetries (mirror images are equally likely from a
    # start this symmetric): the same sorted pair distances
    np.testing.assert_allclose(_pair_distances(x), _pair_distances(ref.x.reshape(13, 3)), atol=1e-3)
    # atoms on edges (two faces active) and the walls hold exactly
    on = np.isclose(np.abs(x), half, rtol=0, atol=1e-12)
    assert np.sum(on.sum(axis=1) >= 2) >= 4
    assert np.all(np.abs(x) <= half + 1e-12)


@pytest.mark.parametrize("solver", list(SOLVERS))
def test_cluster_pressed_onto_a_sphere_is_a_constrained_minimum(solver):
    # 16 LJ atoms pulled toward the centre of a ball of radius 1.5 they must stay out of: most
    # end on the sphere, pressed onto it.  The default L-BFGS did not converge here (fmax
    # 5-7: a step in the tangent plane left the sphere, the atoms cycled on and off it).
    n, radius = 16, 1.5
    rng = np.random.default_rng(7)
    dirs = rng.standard_normal((n, 3))
    start = (radius + 0.4 + 0.4 * rng.random((n, 1))) * dirs / np.linalg.norm(dirs, axis=1)[:, None]
    k = 1.0
    energy = LJ + pull(np.zeros((n, 3)), k=k)
    ball = Sphere(center=jnp.zeros(3), radius=radius)
    res = relax(
        argon(start),
        energy,
        constraints=KeepOutside(ball),
        solver=SOLVERS[solver],
        fmax=1e-4,
        max_steps=3000,
    )
    assert res.success, res.message
    x = np.asarray(res.positions)
    r = np.linalg.norm(x, axis=1)
    assert np.all(r >= radius - 1e-12)
    on = np.abs(r - radius) <= 1e-12
    assert on.sum() >= 8

    value_and_grad = jax.jit(jax.value_and_grad(lambda z: energy(z.reshape(-1, 3))))

    def fun(z):
        e, g = value_and_grad(jnp.asarray(z))
        return float(e), np.asarray(g, float)

    cons = {
        "type": "ineq",
        "fun": lambda z: np.linalg.norm(z.reshape(-1, 3), axis=1) - radius,
        "jac": lambda z: _sphere_jac(z.reshape(-1, 3)),
    }
    # SLSQP started at our minimum stays there (a point that is not a constrained local
    # minimum would be left downhill) ...
    ref = minimize(
        fun,
        x.ravel(),
        jac=True,
        constraints=[cons],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 1000},
    )
    assert ref.success, ref.message
    print(
        f"sphere {solver}: {res.steps} steps, fmax {res.fmax:.1e}, {on.sum()} on the sphere, "
        f"E {res.energy:.8f}, SLSQP from it {ref.fun:.8f}"
    )
    assert res.energy == pytest.approx(ref.fun, rel=1e-6)
    assert res.energy <= ref.fun + 1e-6 * abs(ref.fun)
    np.testing.assert_allclose(x, ref.x.reshape(n, 3), atol=1e-3)
    # ... and the multipliers of the atoms on the sphere are non-negative (KKT): the raw
    # force pushes each of them into the ball
    g = fun(x.ravel())[1].reshape(n, 3)
    radial_force = np.sum(-g[on] * x[on], axis=1) / radius
    assert np.all(radial_force <= 1e-4)
    assert np.sum(radial_force < -0.1) >= 8


def _sphere_jac(x):
    n = len(x)
    jac = np.zeros((n, 3 * n))
    for a in range(n):  # host-side Jacobian for scipy
        jac[a, 3 * a : 3 * a + 3] = x[a] / np.linalg.norm(x[a])
    return jac
