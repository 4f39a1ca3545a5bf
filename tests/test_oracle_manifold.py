"""3D property suite against manifold3d (issue 16): random CSG trees and stacked boxes.

Truth is manifold3d's exact mesh booleans of tessellated leaves (spheres and cylinders with
64 circular segments, boxes exact).  The meshes are inscribed, so the volume of a result is
off by at most the sum of the leaves' volume deficits (the symmetric differences of the
leaves bound the result's); distances are off by at most the largest chord gap (a leaf's
radius minus the least distance from its centre or axis to a face plane, 1.2e-3 r here).
Containment is the mesh's winding number and distances are exact point-to-triangle distances
to the result's mesh (both numpy, written from the definitions), and whether a point is clear
of every leaf's boundary comes from the leaves' closed-form distances.  Monte-Carlo estimates
are held to 4 standard errors (3 for the named case) plus the tessellation error; uniformity
of the boundary samples is a two-sample chi-square test on a 3 x 3 x 3 grid of cells against points
drawn uniformly on the mesh (p > 1e-4).

Counts (each structure compiles one program, `_evaluate`): the named structure box | box with
the stacked boxes of issue 16 (a 1 x 1 x 3 column from two 1 x 1 x 2 boxes overlapping over
z in [1, 2], so four coplanar side-face pieces are carried twice; surface area 14) and 3
random instances (flush, touching, nested), plus 1 random structure of 3 leaves (a sphere
minus a union of a posed cylinder and a box, scaled and tagged) x 4 instances: 8 trees, 512
query points, 4000 boundary samples and 20000-proposal measure estimates each.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

m3 = pytest.importorskip("manifold3d")
if not hasattr(m3.Manifold, "winding_number"):  # new in 4.0; the module has no __version__
    # 3.0.1 and 3.4.1 crash (segmentation fault) evaluating some of these booleans' volumes
    pytest.skip("the manifold3d oracle needs manifold3d >= 4.0", allow_module_level=True)

import _oracle_trees as ot  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from scipy import stats  # noqa: E402

from opifex.geometry import Box, Cylinder, Sphere, posed, scaled, tag  # noqa: E402

N_QUERY_UNIFORM, N_QUERY_NEAR = 384, 128
N_BOUNDARY = 4000
N_ON_MESH_CHECK = 512  # boundary samples whose mesh distance is computed (it is O(P T))
N_MEASURE = 20000
N_REFERENCE = 40000
P_MIN = 1e-4
SEED = 20240617
AXES = np.eye(3)
# the rotation taking the z axis (manifold's cylinder axis) to axis 0, 1, 2
TO_AXIS = (
    np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]),
    np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
    np.eye(3),
)


# ------------------------------------------------------------------ builders
def _affine(a, t):
    return np.hstack([a, np.asarray(t, float)[:, None]])


def _leaf_manifold(node: ot.Node):
    p = node.params
    if node.kind == "box":
        return m3.Manifold.cube(p["size"], True).translate(p["c"])
    if node.kind == "sphere":
        return m3.Manifold.sphere(p["r"], ot.SEGMENTS_3D).translate(p["c"])
    if node.kind == "cylinder":
        cyl = m3.Manifold.cylinder(p["h"], p["r"], p["r"], ot.SEGMENTS_3D, True)
        return cyl.transform(_affine(TO_AXIS[p["axis"]], p["c"]))
    raise AssertionError(node.kind)


def to_manifold(node: ot.Node):
    """The oracle's solid for a tree (cached on the node)."""
    if "_manifold" in node.__dict__:
        return node.__dict__["_manifold"]
    k, p = node.kind, node.params
    if not node.children:
        m = _leaf_manifold(node)
    elif k == "posed":
        m = to_manifold(node.children[0]).transform(_affine(p["R"], p["t"]))
    elif k == "scaled":
        m = to_manifold(node.children[0]).scale([p["s"]] * 3)
    elif k == "tag":
        m = to_manifold(node.children[0])
    else:
        a, b = (to_manifold(c) for c in node.children)
        m = {"union": a + b, "inter": a ^ b, "diff": a - b}[k]
    node.__dict__["_manifold"] = m
    return m


def _f(x):
    # strongly typed float64 leaves (a weakly typed one is a new jit cache key)
    return jnp.asarray(np.asarray(x, np.float64))


def to_opifex(node: ot.Node):
    k, p = node.kind, node.params
    if k == "box":
        return Box(_f(p["c"]), _f(p["size"]))
    if k == "sphere":
        return Sphere(_f(p["c"]), _f(p["r"]))
    if k == "cylinder":
        return Cylinder(_f(p["c"]), _f(p["r"]), _f(p["h"]), _f(AXES[p["axis"]]))
    children = [to_opifex(c) for c in node.children]
    if k == "posed":
        return posed(children[0], _f(p["R"]), _f(p["t"]))
    if k == "scaled":
        return scaled(children[0], _f(p["s"]))
    if k == "tag":
        return tag(children[0], p["name"])
    a, b = children
    return {"union": a | b, "inter": a & b, "diff": a - b}[k]


def _bounds(node):
    b = np.asarray(to_manifold(node).bounding_box(), float)
    return b[:3], b[3:]


# ------------------------------------------------------------------ closed-form leaf truths
def leaf_sdf(leaf: ot.Node, x: np.ndarray) -> np.ndarray:
    """Exact signed distance of a leaf in its own frame (textbook formulas)."""
    p = leaf.params
    rel = x - p["c"]
    if leaf.kind == "sphere":
        return np.linalg.norm(rel, axis=1) - p["r"]
    if leaf.kind == "box":
        q = np.abs(rel) - p["size"] / 2
    else:  # cylinder: a 2D box in (radial, axial)
        k = p["axis"]
        radial = np.linalg.norm(np.delete(rel, k, axis=1), axis=1)
        q = np.stack([radial - p["r"], np.abs(rel[:, k]) - p["h"] / 2], 1)
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


def leaf_truth(leaf: ot.Node) -> tuple[float, float, float]:
    """(volume, surface area, chord gap) of a leaf in its own frame."""
    p = leaf.params
    if leaf.kind == "box":
        a, b, c = p["size"]
        return a * b * c, 2 * (a * b + b * c + c * a), 0.0
    mesh = _leaf_manifold(leaf).to_mesh64()
    v = np.asarray(mesh.vert_properties)[:, :3]
    tri = v[np.asarray(mesh.tri_verts)]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    plane = np.abs(np.sum(n * (tri[:, 0] - p["c"]), axis=1))
    r = p["r"]
    if leaf.kind == "sphere":
        return 4 / 3 * math.pi * r**3, 4 * math.pi * r * r, r - plane.min()
    side = np.abs(n[:, p["axis"]]) < 0.5  # the faces of the lateral surface
    h = p["h"]
    return math.pi * r * r * h, 2 * math.pi * r * (r + h), r - plane[side].min()


def point_mesh_distance(x: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Exact unsigned distance from points (P, 3) to a triangle soup (T, 3, 3): the foot of
    the perpendicular where it falls inside a triangle, else the nearest edge point."""
    a = tri[:, 0]
    n = np.cross(tri[:, 1] - a, tri[:, 2] - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    edges = [(tri[:, i], tri[:, (i + 1) % 3] - tri[:, i]) for i in range(3)]
    out = np.empty(len(x))
    for s in range(0, len(x), 32):
        y = x[s : s + 32, None, :]
        h = np.einsum("btk,tk->bt", y - a, n)
        foot = y - h[..., None] * n
        inside = np.ones(h.shape, bool)
        best = np.full(h.shape, np.inf)
        for e0, d in edges:
            w = y - e0
            inside &= np.einsum("btk,tk->bt", np.cross(d, foot - e0), n) >= 0
            t = np.clip(np.einsum("btk,tk->bt", w, d) / np.sum(d * d, axis=1), 0, 1)
            best = np.minimum(best, np.linalg.norm(w - t[..., None] * d, axis=-1))
        out[s : s + 32] = np.where(inside, np.abs(h), best).min(axis=1)
    return out


def winding_number(x: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Generalised winding number of a closed triangle mesh about points (P, 3): the summed
        solid angles of the triangles over 4 pi (Van Oosterom and Strackee 1983), 1 inside and 0
        outside an outward-oriented mesh (computed here rather than by manifold3d, so that
    containment does not rest on the library that built the mesh)."""

    def dot(u, v):
        return np.einsum("btk,btk->bt", u, v)

    out = np.empty(len(x))
    for s in range(0, len(x), 32):
        a, b, c = (tri[None, :, k] - x[s : s + 32, None, :] for k in range(3))
        la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
        det = dot(a, np.cross(b, c))
        den = la * lb * lc + dot(a, b) * lc + dot(a, c) * lb + dot(b, c) * la
        out[s : s + 32] = np.sum(2 * np.arctan2(det, den), axis=1) / (4 * math.pi)
    return out


# ------------------------------------------------------------------ the oracle of one tree
class Oracle:
    def __init__(self, tree: ot.Node, name: str):
        self.tree, self.name = tree, name
        self.solid = to_manifold(tree)
        self.volume, self.area = self.solid.volume(), self.solid.surface_area()
        mesh = self.solid.to_mesh64()
        self.tri = np.asarray(mesh.vert_properties)[:, :3][np.asarray(mesh.tri_verts)]
        self.world = []
        vol_tol = area_tol = gap = leaf_area = 0.0
        for leaf, a, t in ot.world_leaves(tree):
            s = ot.leaf_scale(a)
            volume, area, leaf_gap = leaf_truth(leaf)
            leaf_mesh = _leaf_manifold(leaf)  # in the leaf's own frame, like its truths
            self.world.append((leaf, a, t, s))
            vol_tol += s**3 * (volume - leaf_mesh.volume())
            # the area of the surviving pieces is off by at most twice their leaves' deficit,
            # plus the strips along the displaced intersection curves
            area_tol += 2 * s * s * (area - leaf_mesh.surface_area()) + 4 * s * leaf_gap
            gap = max(gap, s * leaf_gap)
            leaf_area += s * s * area
        self.tol = gap + 1e-9
        self.volume_tol, self.area_tol = vol_tol + 1e-9, area_tol + 1e-9
        self.leaf_area = leaf_area

    def inside(self, x):
        return winding_number(x, self.tri) > 0.5

    def boundary_distance(self, x):
        return point_mesh_distance(x, self.tri)

    def surface_points(self, rng, n):
        """Uniform in area on the mesh."""
        a, b, c = self.tri[:, 0], self.tri[:, 1], self.tri[:, 2]
        w = np.linalg.norm(np.cross(b - a, c - a), axis=1)
        k = rng.choice(len(w), n, p=w / w.sum())
        u = rng.uniform(size=(n, 2))
        u = np.where(u.sum(1, keepdims=True) > 1, 1 - u, u)
        return a[k] + u[:, :1] * (b[k] - a[k]) + u[:, 1:] * (c[k] - a[k])

    def query_points(self, seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        lo, hi = _bounds(self.tree)
        pad = 0.2 * (hi - lo).max()
        uniform = rng.uniform(lo - pad, hi + pad, (N_QUERY_UNIFORM, 3))
        on = self.surface_points(rng, N_QUERY_NEAR)
        direction = rng.normal(size=on.shape)
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        return np.concatenate([uniform, on + 10 ** rng.uniform(-3, -0.5, (len(on), 1)) * direction])

    def leaf_values(self, x):
        """Each world leaf's signed distance at x (world units)."""
        out = {}
        for leaf, a, t, s in self.world:
            local = (x - t) @ a / (s * s)  # A^-1 = A^T / s^2 for A = s R
            out[id(leaf)] = s * leaf_sdf(leaf, local)
        return out


def _valid(tree: ot.Node) -> bool:
    def ok(node):
        if node.kind in ot.OPS:
            (a0, a1), (b0, b1) = _bounds(node.children[0]), _bounds(node.children[1])
            if to_manifold(node).volume() < 0.02 or np.any((a0 > b1) | (b0 > a1)):
                return False  # empty, or the operands' bounding boxes do not even touch
        return all(ok(c) for c in node.children)

    m = to_manifold(tree)
    if m.volume() < 0.1 or not ok(tree):
        return False
    total = sum(ot.leaf_scale(a) ** 2 * leaf_truth(leaf)[1] for leaf, a, _ in ot.world_leaves(tree))
    return m.surface_area() / total > 0.05


# ------------------------------------------------------------------ the trees
def _box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return ot.Node("box", {"c": (lo + hi) / 2, "size": hi - lo})


STACKED = ot.Node("union", {}, (_box([0, 0, 0], [1, 1, 2]), _box([0, 0, 1], [1, 1, 3])), "named")
NAMED = {"stacked_boxes": (STACKED, 3.0, 14.0)}


RANDOM_SPECS = ((3, {"sphere", "cylinder", "diff"}),)


def _draw():
    rng = np.random.default_rng(SEED)
    structure = ot.Node("union", {}, (ot.Node("box"), ot.Node("box")))
    extra = ot.draw_instances(
        rng, structure, 3, 3, _bounds, _valid, ("flush", "touching", "nested")
    )
    groups = [[("stacked_boxes", STACKED)] + [(f"box_union~{j}", t) for j, t in enumerate(extra)]]
    for i, trees in enumerate(ot.draw_trees(SEED + 1, 3, 4, 3, RANDOM_SPECS, _bounds, _valid)):
        groups.append([(f"random{i}~{j}", t) for j, t in enumerate(trees)])
    return groups


GROUPS = _draw()
TREES = [t for group in GROUPS for _, t in group]
IDS = [name for group in GROUPS for name, _ in group]


@functools.partial(jax.jit, static_argnums=(3, 4))
def _evaluate(g, x, key, n_boundary, n_measure):
    """Everything a tree is checked on, as one program: one compilation per structure.  The
    two estimates share their key, so XLA builds their common proposals once (a quarter less
    compilation on Monte-Carlo trees); each is still checked against its own truth."""
    kq, km = jax.random.split(key)
    return (
        g.distance(x),
        g.boundary_quadrature(n_boundary, kq),
        g.boundary_measure_estimate(n_measure, km),
        g.measure_estimate(n_measure, km),
    )


@functools.cache
def oracle(i: int) -> Oracle:
    return Oracle(TREES[i], f"{IDS[i]}: {TREES[i]}")


@functools.cache
def results(i: int):
    x = oracle(i).query_points(i)
    out = _evaluate(
        to_opifex(TREES[i]), jnp.asarray(x), jax.random.PRNGKey(i), N_BOUNDARY, N_MEASURE
    )
    return x, jax.tree_util.tree_map(np.asarray, out)


def _truths(i: int, o: Oracle):
    if IDS[i] in NAMED:
        _, volume, area = NAMED[IDS[i]]
        assert abs(o.volume - volume) < 1e-9 and abs(o.area - area) < 1e-9, (o.volume, o.area)
        return volume, area, 3
    return o.volume, o.area, 4


# ------------------------------------------------------------------ tests
def test_generator_covers_degenerate_cases():
    """Coplanar (flush), touching, nested and curved leaves are all present."""
    found = {"flush": 0, "touching": 0, "nested": 0, "curved": 0}
    for tree in TREES:
        relations = {n.relation for n in _subtrees(tree)}
        for k in ("flush", "touching", "nested"):
            found[k] += k in relations or (k == "flush" and tree is STACKED)
        found["curved"] += any(leaf.kind != "box" for leaf in ot.leaves(tree))
    assert all(v >= 1 for v in found.values()), found


def _subtrees(node):
    yield node
    for c in node.children:
        yield from _subtrees(c)


@pytest.mark.parametrize("i", range(len(TREES)), ids=IDS)
def test_contains_and_distance_against_manifold(i):
    o = oracle(i)
    x, (d, *_) = results(i)
    inside, bd = o.inside(x), o.boundary_distance(x)
    far = bd > o.tol
    bad = far & ((d <= 0) != inside)
    assert not bad.any(), f"{o.name}: contains disagrees with manifold at {x[bad][:3].tolist()}"
    over = np.abs(d) - bd
    assert over.max() <= o.tol, (
        f"{o.name}: |SDF| exceeds the distance to the mesh by {over.max():.3g} at "
        f"{x[np.argmax(over)].tolist()} (must be a lower bound)"
    )
    values = o.leaf_values(x)
    clear = np.all([np.abs(v) > o.tol for v in values.values()], axis=0)
    set_inside, exact = ot.exactness(o.tree, lambda leaf: values[id(leaf)] <= 0)
    assert np.array_equal(set_inside[clear], inside[clear]), f"{o.name}: oracle set logic"
    exact &= clear
    err = np.abs(d - np.where(inside, -bd, bd))[exact]
    assert not exact.any() or err.max() <= o.tol, (
        f"{o.name}: SDF off the true distance by {err.max():.3g} where the tree claims "
        f"exactness, at {x[exact][np.argmax(err)].tolist()}"
    )


@pytest.mark.parametrize("i", range(len(TREES)), ids=IDS)
def test_boundary_quadrature_against_manifold(i):
    o = oracle(i)
    _, (_, q, _, _) = results(i)
    p, nrm, w = q
    _, area, n_sigma = _truths(i, o)
    off = o.boundary_distance(p[:N_ON_MESH_CHECK])
    assert off.max() <= o.tol, f"{o.name}: boundary sample {off.max():.3g} off the mesh"
    # every sample on some leaf's boundary, and its normal the outward one: the probes at
    # +-delta along it are outside / inside the result by the exact set logic of the leaves
    # (checked against manifold in the containment test), where that logic is unambiguous (the
    # probes clear of every leaf boundary) and a probe cannot have crossed a second piece
    # (every other leaf either carries the sample too or is 2 delta away)
    values = o.leaf_values(p)
    carried = np.min([np.abs(v) for v in values.values()], axis=0)
    assert carried.max() <= 1e-9, f"{o.name}: a sample {carried.max():.3g} off every leaf"
    delta = 1e-2
    usable = np.all([(np.abs(v) <= 1e-9) | (np.abs(v) > 2 * delta) for v in values.values()], 0)
    sides = []
    for probe in (p + delta * nrm, p - delta * nrm):
        at = o.leaf_values(probe)
        usable &= np.all([np.abs(v) > 1e-9 for v in at.values()], axis=0)
        sides.append(ot.exactness(o.tree, lambda leaf, at=at: at[id(leaf)] <= 0)[0])
    wrong = usable & (sides[0] | ~sides[1])
    assert usable.mean() > 0.5 and not wrong.any(), (
        f"{o.name}: {wrong.sum()} of {usable.sum()} normals not outward, e.g. at "
        f"{p[wrong][:3].tolist()}: {nrm[wrong][:3].tolist()}"
    )
    f = min(area / o.leaf_area, 1.0)
    sigma = area * math.sqrt((1 - f) / len(w))
    assert abs(w.sum() - area) <= n_sigma * sigma + o.area_tol, (
        f"{o.name}: quadrature weights sum to {w.sum():.6g}, surface area {area:.6g} "
        f"(standard error {sigma:.3g})"
    )
    # uniformity: cell counts against points uniform on the mesh (cells offset by irrational
    # fractions, so that no face of the grid-aligned boxes lies on a cell wall)
    lo, hi = _bounds(o.tree)
    pad = 0.05 * (hi - lo)
    fractions = np.array([0.0, 0.3183, 0.6667, 1.0])[:, None]
    edges = lo - pad + (hi - lo + 2 * pad) * fractions  # (4, 3): cell walls per axis
    reference = o.surface_points(np.random.default_rng(i), N_REFERENCE)

    def cell(y):
        ijk = [np.clip(np.searchsorted(edges[:, k], y[:, k]) - 1, 0, 2) for k in range(3)]
        return ijk[0] * 9 + ijk[1] * 3 + ijk[2]

    table = np.stack(
        [np.bincount(cell(p), minlength=27), np.bincount(cell(reference), minlength=27)]
    )
    table = table[:, table[1] >= 50]  # cells with a handful of reference points are noise
    pvalue = stats.chi2_contingency(table).pvalue
    assert pvalue > P_MIN, (
        f"{o.name}: boundary samples not uniform in area (chi-square p = {pvalue:.2g}); "
        f"sample / reference counts per cell {table.tolist()}"
    )


@pytest.mark.parametrize("i", range(len(TREES)), ids=IDS)
def test_measure_estimates_against_manifold(i):
    o = oracle(i)
    _, (_, _, area_est, volume_est) = results(i)
    volume, area, n_sigma = _truths(i, o)
    for est, truth, tol, what in (
        (area_est, area, o.area_tol, "surface area"),
        (volume_est, volume, o.volume_tol, "volume"),
    ):
        value, stderr = float(est.value), float(est.stderr)
        assert stderr <= 0.1 * truth, f"{o.name}: {what} stderr {stderr:.3g} is uselessly large"
        assert abs(value - truth) <= n_sigma * stderr + tol, (
            f"{o.name}: {what} estimate {value:.6g} +- {stderr:.3g}, manifold says {truth:.6g}"
        )


def test_exact_measures_of_primitives_and_csg_errors():
    """`measure` / `boundary_measure` are exact on primitives and their Posed, Scaled and
    Tagged wrappers (the definitions, which manifold's tessellation approaches from below),
    and a 3D CSG result raises ValueError pointing to the estimates."""
    checked = 0
    for i, tree in enumerate(TREES):
        for node in _subtrees(tree):
            g, name = to_opifex(node), f"{IDS[i]}: subtree {node}"
            if any(n.kind in ot.OPS for n in _subtrees(node)):
                for what in ("measure", "boundary_measure"):
                    with pytest.raises(ValueError, match="estimate"):
                        getattr(g, what)
                continue
            [(leaf, a, _)] = ot.world_leaves(node)
            s = ot.leaf_scale(a)
            volume, area, _ = leaf_truth(leaf)
            np.testing.assert_allclose(float(g.measure), s**3 * volume, rtol=1e-12, err_msg=name)
            np.testing.assert_allclose(
                float(g.boundary_measure), s * s * area, rtol=1e-12, err_msg=name
            )
            mesh = to_manifold(node)
            assert -1e-12 <= s**3 * volume - mesh.volume() <= 1e-2 * s**3 * volume, name
            checked += 1
    assert checked >= 15
