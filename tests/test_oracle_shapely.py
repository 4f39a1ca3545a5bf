"""2D property suite against shapely (issue 16): random CSG trees and the named flush cases.

Truth is shapely's overlay of finely tessellated leaves (circles and ellipses as 1024-chord
inscribed polygons, coordinates snapped to a 1e-9 grid).  The tessellation error is bounded
and is the tolerance: an inscribed chord is within r (1 - cos(pi / 1024)) ~ 4.7e-6 r of its
arc, and an ellipse's chords are the affine image of a circle's, within max(a, b) times that;
areas differ by at most the leaves' area deficits (the symmetric differences of the leaves
bound that of the result).  Monte-Carlo estimates are held to 4 standard errors (3 for the
named cases) plus the tessellation error; uniformity of boundary samples is a chi-square
test on 20 equal arc-length bins of shapely's boundary at p > 1e-4, which a correct sampler
fails about once in 10^4 runs and the +25..100 % over-sampling of a flush piece fails at p ~ 0.

Compilation dominates (3-12 s of CPU per tree structure for the sampler and the estimates),
so trees share structures and each structure compiles one program (`_evaluate`):
- 5 named structures with exact truths (L = union of two rectangles with collinear outer
  edges, a flush intersection, C | C, A minus a neighbour touching it from outside, a hole
  cut by an operand of the union it is cut from), each with 3 more random instances (flush,
  touching, nested or identical operands);
- 2 random structures (3 and 4 leaves, depth 2 and 3, with posed, scaled and tagged nodes,
  a polygon with collinear edges, circles and an ellipse), 4 instances each;
so 28 trees, each with 2048 query points (a quarter within 0.3 of the boundary) checked for
the tree and every boolean subtree in it, 4000 boundary samples and 20000-proposal measure
estimates; plus the polygons with collinear non-adjacent edges (U, T, E, stairs) as
primitives, in both orientations.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

# 2.1: orient_polygons and dwithin
shapely = pytest.importorskip("shapely", minversion="2.1")

import _oracle_trees as ot  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from scipy import special, stats  # noqa: E402
from shapely import affinity  # noqa: E402

from opifex.geometry import Circle, Ellipse, Polygon, Rectangle, posed, scaled, tag  # noqa: E402

PREC = 1e-9  # shapely grid: kills round-off slivers between edges that are flush up to 1e-16
CHORD_GAP = 1 - math.cos(math.pi / (4 * ot.QUAD_SEGS))
N_QUERY_UNIFORM, N_QUERY_NEAR = 1536, 512
N_BOUNDARY = 4000
N_MEASURE = 20000
N_BINS = 20
P_MIN = 1e-4
SEED = 20240616


# ------------------------------------------------------------------ builders
def _clean(geom):
    """The polygonal part of an overlay result (lower-dimensional leftovers such as the shared
    edge of two touching squares have no area and are not on the regularised boundary)."""
    parts = [p for p in shapely.get_parts(geom) if p.geom_type == "Polygon" and p.area > 0]
    return shapely.union_all(parts, grid_size=PREC) if parts else shapely.Polygon()


def _leaf_shapely(node: ot.Node):
    p = node.params
    if node.kind == "rect":
        (cx, cy), (w, h) = p["c"], p["size"]
        return shapely.box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
    if node.kind == "circle":
        return shapely.Point(*p["c"]).buffer(p["r"], quad_segs=ot.QUAD_SEGS)
    if node.kind == "ellipse":
        unit = shapely.Point(0.0, 0.0).buffer(1.0, quad_segs=ot.QUAD_SEGS)
        return affinity.translate(affinity.scale(unit, *p["ab"], origin=(0, 0)), *p["c"])
    if node.kind == "polygon":
        return shapely.Polygon(p["v"])
    raise AssertionError(node.kind)


def _affine(geom, a, t):
    m = [a[0, 0], a[0, 1], a[1, 0], a[1, 1], t[0], t[1]]
    return shapely.set_precision(affinity.affine_transform(geom, m), PREC)


def to_shapely(node: ot.Node):
    """The oracle's region for a tree (cached on the node)."""
    if "_shapely" in node.__dict__:
        return node.__dict__["_shapely"]
    k, p = node.kind, node.params
    if not node.children:
        g = shapely.set_precision(_leaf_shapely(node), PREC)
    elif k == "posed":
        g = _affine(to_shapely(node.children[0]), p["R"], p["t"])
    elif k == "scaled":
        g = _affine(to_shapely(node.children[0]), p["s"] * np.eye(2), np.zeros(2))
    elif k == "tag":
        g = to_shapely(node.children[0])
    else:
        a, b = (to_shapely(c) for c in node.children)
        op = {"union": shapely.union, "inter": shapely.intersection, "diff": shapely.difference}
        g = _clean(op[k](a, b, grid_size=PREC))
    node.__dict__["_shapely"] = g
    return g


def _f(x):
    # strongly typed float64 leaves: a Python float would make a weakly typed array, which
    # is another jit cache key and a recompilation of the same structure
    return jnp.asarray(np.asarray(x, np.float64))


def to_opifex(node: ot.Node):
    k, p = node.kind, node.params
    if k == "rect":
        return Rectangle(_f(p["c"]), _f(p["size"][0]), _f(p["size"][1]))
    if k == "circle":
        return Circle(_f(p["c"]), _f(p["r"]))
    if k == "ellipse":
        return Ellipse(_f(p["c"]), _f(p["ab"]))
    if k == "polygon":
        return Polygon(_f(p["v"]))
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
    x0, y0, x1, y1 = to_shapely(node).bounds
    return np.array([x0, y0]), np.array([x1, y1])


def leaf_truth(leaf: ot.Node) -> tuple[float, float, float]:
    """(area, perimeter, chord gap) of a leaf in its own frame, from the definitions."""
    p = leaf.params
    if leaf.kind == "rect":
        w, h = p["size"]
        return w * h, 2 * (w + h), 0.0
    if leaf.kind == "circle":
        r = p["r"]
        return math.pi * r * r, 2 * math.pi * r, r * CHORD_GAP
    if leaf.kind == "ellipse":
        a, b = max(p["ab"]), min(p["ab"])
        return math.pi * a * b, 4 * a * special.ellipe(1 - (b / a) ** 2), a * CHORD_GAP
    v = np.asarray(p["v"], float)
    w = np.roll(v, -1, axis=0)
    area = 0.5 * abs(np.sum(v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1]))
    return area, float(np.linalg.norm(w - v, axis=1).sum()), 0.0


# ------------------------------------------------------------------ the oracle of one tree
class Oracle:
    """Everything the checks need to know about one tree, from shapely."""

    def __init__(self, tree: ot.Node, name: str):
        self.tree, self.name = tree, name
        self.geom = to_shapely(tree)
        shapely.prepare(self.geom)
        self.area, self.length = self.geom.area, self.geom.boundary.length
        self.world = []
        area_tol = length_tol = gap = leaf_length = 0.0
        for leaf, a, t in ot.world_leaves(tree):
            s = ot.leaf_scale(a)
            area, perimeter, leaf_gap = leaf_truth(leaf)
            g = _affine(_leaf_shapely(leaf), a, t)
            ring = g.boundary
            shapely.prepare(g)
            shapely.prepare(ring)
            self.world.append((leaf, g, ring))
            # inscribed leaves: the result's area is off by at most the leaves' deficits; its
            # length by their perimeter deficits (twice, generously) and displaced crossings
            area_tol += abs(s * s * area - g.area)
            length_tol += 2 * abs(s * perimeter - g.length) + 8 * s * leaf_gap
            gap = max(gap, s * leaf_gap)
            leaf_length += s * perimeter
        self.tol = gap + 4 * PREC  # distance tolerance: chord gap plus grid snapping
        self.area_tol = area_tol + 1e-9
        self.length_tol = length_tol + 1e-9
        self.leaf_length = leaf_length  # total measure of the leaves' boundaries

    def query_points(self, seed: int) -> np.ndarray:
        """Uniform in the padded bounding box, and a quarter near the boundary (offsets from
        1e-4 to 0.3 in random directions), where flush seams and corners are."""
        rng = np.random.default_rng(seed)
        x0, y0, x1, y1 = self.geom.bounds
        pad = 0.2 * max(x1 - x0, y1 - y0)
        uniform = rng.uniform([x0 - pad, y0 - pad], [x1 + pad, y1 + pad], (N_QUERY_UNIFORM, 2))
        on = self.boundary_points(rng, N_QUERY_NEAR)
        direction = rng.normal(size=on.shape)
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        offset = 10 ** rng.uniform(-4, -0.5, (N_QUERY_NEAR, 1))
        return np.concatenate([uniform, on + offset * direction])

    def rings(self, oriented: bool = False):
        g = shapely.orient_polygons(self.geom) if oriented else self.geom
        return [r for p in shapely.get_parts(g) for r in (p.exterior, *p.interiors)]

    def boundary_points(self, rng, n: int) -> np.ndarray:
        """Uniform in arc length on shapely's boundary."""
        coords = [np.asarray(r.coords) for r in self.rings()]
        segs = np.concatenate([np.stack([c[:-1], c[1:]], 1) for c in coords])
        lengths = np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1)
        pick = rng.choice(len(segs), n, p=lengths / lengths.sum())
        u = rng.uniform(size=(n, 1))
        return segs[pick, 0] + u * (segs[pick, 1] - segs[pick, 0])

    def chord_normals(self, x):
        """Outward unit normal of the boundary chord nearest to each point, and the point's
        distance to the nearest corner (a vertex where the boundary turns by > 1 degree)."""
        segs, corners = [], []
        for ring in self.rings(oriented=True):
            c = np.asarray(ring.coords)[:-1]
            d = np.roll(c, -1, axis=0) - c
            segs.append(np.stack([c, c + d], 1))
            before = np.roll(d, 1, axis=0)
            cross = before[:, 0] * d[:, 1] - before[:, 1] * d[:, 0]
            turn = np.arctan2(cross, np.sum(before * d, axis=1))
            corners.append(c[np.abs(turn) > math.radians(1)])
        segs = np.concatenate(segs)
        tree = shapely.STRtree(shapely.linestrings(segs))
        nearest = tree.query_nearest(shapely.points(x), all_matches=False)[1]
        d = segs[nearest, 1] - segs[nearest, 0]
        # exterior rings counter-clockwise and holes clockwise: the region is on the left
        normal = np.stack([d[:, 1], -d[:, 0]], 1) / np.linalg.norm(d, axis=1, keepdims=True)
        corners = np.concatenate(corners)
        if not len(corners):
            return normal, np.full(len(x), np.inf)
        return normal, shapely.distance(shapely.multipoints(corners), shapely.points(x))

    def inside(self, x):
        return shapely.contains_xy(self.geom, x[:, 0], x[:, 1])

    def boundary_distance(self, x):
        return shapely.distance(self.geom.boundary, shapely.points(x))

    def arc_position(self, x) -> np.ndarray:
        """Arc-length coordinate in [0, length) of each point's projection on the boundary."""
        rings = self.rings()
        pts = shapely.points(x)
        nearest = np.argmin(np.stack([shapely.distance(r, pts) for r in rings]), axis=0)
        offsets = np.concatenate([[0.0], np.cumsum([r.length for r in rings])])
        s = np.empty(len(x))
        for i, r in enumerate(rings):
            sel = nearest == i
            s[sel] = offsets[i] + shapely.line_locate_point(r, pts[sel])
        return s

    def leaf_masks(self, x):
        """Each world leaf's inside mask, and whether x is clear of every leaf boundary."""
        pts = shapely.points(x)
        inside, clear = {}, np.ones(len(x), bool)
        for leaf, g, ring in self.world:
            inside[id(leaf)] = shapely.contains_xy(g, x[:, 0], x[:, 1])
            clear &= ~shapely.dwithin(ring, pts, self.tol)
        return inside, clear


def _valid(tree: ot.Node) -> bool:
    def areas_ok(node):
        # every boolean node does something: its operands meet (or touch) and its result
        # has some area
        if node.kind in ot.OPS:
            a, b = (to_shapely(c) for c in node.children)
            if to_shapely(node).area < 0.02 or not a.intersects(b):
                return False
        return all(areas_ok(c) for c in node.children)

    g = to_shapely(tree)
    if g.area < 0.1 or not areas_ok(tree):
        return False
    total = sum(ot.leaf_scale(a) * leaf_truth(leaf)[1] for leaf, a, _ in ot.world_leaves(tree))
    return g.boundary.length / total > 0.05  # the rejection sampler's acceptance rate


# ------------------------------------------------------------------ the trees
def _rect(x0, y0, x1, y1):
    return ot.Node(
        "rect", {"c": np.array([x0 + x1, y0 + y1]) / 2, "size": np.array([x1 - x0, y1 - y0])}
    )


def _op(kind, a, b):
    return ot.Node(kind, {}, (a, b), "named")


def _unit_circle():
    return ot.Node("circle", {"c": np.zeros(2), "r": 1.0})


# name: (exact instance, its area, its perimeter)
NAMED = {
    # the L of issue 16: flush outer edges x = 0 and y = 0 carried by both rectangles
    "L_union": (_op("union", _rect(0, 0, 2, 1), _rect(0, 0, 1, 2)), 3.0, 8.0),
    # both operands carry the top and bottom edges of [1, 2] x [0, 1]
    "flush_intersection": (_op("inter", _rect(0, 0, 2, 1), _rect(1, 0, 3, 1)), 1.0, 4.0),
    "C_or_C": (_op("union", _unit_circle(), _unit_circle()), math.pi, 2 * math.pi),
    # B touches A from outside along x = 1: A - B is A, the shared edge counted once
    "A_minus_flush_neighbour": (_op("diff", _rect(0, 0, 1, 1), _rect(1, 0, 2, 1)), 1.0, 4.0),
    # a hole cut by an operand of the union it is cut from: P's edges are carried by the
    # union's P (outward normal away from the hole) and by the subtracted P (into the hole);
    # only the latter is the result's boundary (found by this suite: 16 instead of 12)
    "hole_cut_by_its_own_operand": (
        _op(
            "diff",
            _op("union", _rect(-1, -1, 1, 1), _rect(-0.5, -0.5, 0.5, 0.5)),
            _rect(-0.5, -0.5, 0.5, 0.5),
        ),
        3.0,
        12.0,
    ),
}
N_RANDOM_PER_NAMED = 3
# the random instances of the named structures: degenerate relations of their operands
RELATIONS = {
    "L_union": ("flush", "touching", "nested"),
    "flush_intersection": ("flush", "nested", "identical"),
    "C_or_C": ("flush", "touching", "nested"),
    "A_minus_flush_neighbour": ("flush", "touching", "nested"),
    "hole_cut_by_its_own_operand": ("identical", "flush", "identical"),
}


# the random structures: (number of leaves, kinds of node they must contain)
RANDOM_SPECS = ((3, {"polygon", "diff", "circle"}), (4, {"ellipse", "inter", "union", "posed"}))


def _structure_of(tree: ot.Node) -> ot.Node:
    return ot.Node(tree.kind, {}, tuple(_structure_of(c) for c in tree.children))


def _draw():
    rng = np.random.default_rng(SEED)
    groups = []
    for name, (tree, _, _) in NAMED.items():
        structure = _structure_of(tree)
        extra = ot.draw_instances(
            rng, structure, N_RANDOM_PER_NAMED, 2, _bounds, _valid, RELATIONS[name]
        )
        groups.append([(name, tree)] + [(f"{name}~{j}", t) for j, t in enumerate(extra)])
    # 2 random structures x 4 instances
    for i, trees in enumerate(ot.draw_trees(SEED + 1, 2, 4, 4, RANDOM_SPECS, _bounds, _valid)):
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
    o = oracle(i)
    x = o.query_points(i)
    out = _evaluate(
        to_opifex(TREES[i]), jnp.asarray(x), jax.random.PRNGKey(i), N_BOUNDARY, N_MEASURE
    )
    return x, jax.tree_util.tree_map(np.asarray, out)


def _truths(i: int, o: Oracle) -> tuple[float, float, float]:
    """(area, length, n_sigma): the closed form for the named instances (cross-checked
    against shapely here), shapely's numbers for the random ones."""
    if IDS[i] in NAMED:
        _, area, length = NAMED[IDS[i]]
        assert abs(o.area - area) <= o.area_tol and abs(o.length - length) <= o.length_tol, (
            f"{o.name}: shapely's area {o.area} / length {o.length} vs {area} / {length}"
        )
        return area, length, 3
    return o.area, o.length, 4


# ------------------------------------------------------------------ checks
def check_distance(d: np.ndarray, x: np.ndarray, o: Oracle) -> int:
    """Sign (so `contains`), bound and, where the tree claims it, exactness of the SDF against
    shapely; returns the number of points where exactness was checked."""
    inside, bd = o.inside(x), o.boundary_distance(x)
    far = bd > o.tol
    bad = far & ((d <= 0) != inside)
    assert not bad.any(), (
        f"{o.name}: contains / SDF sign disagrees with shapely at {bad.sum()} points, e.g. "
        f"{x[bad][:3].tolist()}"
    )
    over = np.abs(d) - bd
    assert over.max() <= o.tol, (
        f"{o.name}: |SDF| exceeds the true distance by {over.max():.3g} at "
        f"{x[np.argmax(over)].tolist()} (must be a lower bound)"
    )
    leaf_inside, clear = o.leaf_masks(x)
    set_inside, exact = ot.exactness(o.tree, lambda leaf: leaf_inside[id(leaf)])
    assert np.array_equal(set_inside[clear], inside[clear]), f"{o.name}: oracle set logic"
    exact &= clear
    if not exact.any():
        return 0
    err = np.abs(d - np.where(inside, -bd, bd))[exact]
    assert err.max() <= o.tol, (
        f"{o.name}: SDF off the true distance by {err.max():.3g} where the tree claims "
        f"exactness, at {x[exact][np.argmax(err)].tolist()}"
    )
    return int(exact.sum())


def check_boundary_sample(o: Oracle, points, normals, weights, length, n_sigma) -> None:
    off = o.boundary_distance(points)
    assert off.max() <= o.tol, (
        f"{o.name}: boundary sample {points[np.argmax(off)].tolist()} is {off.max():.3g} from "
        "shapely's boundary"
    )
    # normals: the outward normal of the nearest boundary chord (the tessellation turns it by
    # at most 0.2 degrees), away from corners, where the SDF gradient is a one-sided average
    normal, corner_distance = o.chord_normals(points)
    smooth = corner_distance > 1e-3
    cosine = np.sum(normal * normals, axis=1)
    wrong = smooth & (cosine < math.cos(math.radians(1)))
    assert smooth.mean() > 0.8 and not wrong.any(), (
        f"{o.name}: {wrong.sum()} normals not outward, e.g. at {points[wrong][:3].tolist()}: "
        f"{normals[wrong][:3].tolist()} instead of {normal[wrong][:3].tolist()}"
    )
    # weights: (total leaf length) x (kept fraction f) from at least n / f proposals, so the
    # relative standard error is at most sqrt((1 - f) / n)
    f = min(length / o.leaf_length, 1.0)
    sigma = length * math.sqrt((1 - f) / len(weights))
    assert abs(weights.sum() - length) <= n_sigma * sigma + o.length_tol, (
        f"{o.name}: quadrature weights sum to {weights.sum():.6g}, boundary length is "
        f"{length:.6g} (standard error {sigma:.3g})"
    )
    s = o.arc_position(points)
    counts = np.bincount(
        np.minimum((s / o.length * N_BINS).astype(int), N_BINS - 1), minlength=N_BINS
    )
    pvalue = stats.chisquare(counts).pvalue
    assert pvalue > P_MIN, (
        f"{o.name}: boundary samples not uniform in arc length (chi-square p = {pvalue:.2g}); "
        f"counts per {o.length / N_BINS:.3g}-long bin {counts.tolist()}"
    )


def check_estimate(o: Oracle, est, truth: float, tol: float, what: str, n_sigma: float):
    value, stderr = float(est.value), float(est.stderr)
    # a huge standard error would make the comparison vacuous
    assert stderr <= 0.1 * truth, f"{o.name}: {what} stderr {stderr:.3g} is uselessly large"
    assert abs(value - truth) <= n_sigma * stderr + tol, (
        f"{o.name}: {what} estimate {value:.6g} +- {stderr:.3g}, truth {truth:.6g}"
    )


# ------------------------------------------------------------------ tests
def test_generator_covers_degenerate_cases():
    """The fixed trees do contain the configurations the suite exists for."""
    seen = {"flush": 0, "touching": 0, "nested": 0, "identical": 0, "polygon": 0}
    for i, tree in enumerate(TREES):
        geoms = [g for _, g, _ in oracle(i).world]
        found = set()
        for j, a in enumerate(geoms):
            for b in geoms[j + 1 :]:
                if a.equals(b):
                    found.add("identical")
                if a.boundary.intersection(b.boundary.buffer(1e-7)).length > 1e-3:
                    found.add("flush")
                if a.touches(b):
                    found.add("touching")
                if a.contains_properly(b) or b.contains_properly(a):
                    found.add("nested")
        if any(leaf.kind == "polygon" for leaf in ot.leaves(tree)):
            found.add("polygon")
        for k in found:
            seen[k] += 1
    assert all(v >= 2 for v in seen.values()), f"too few degenerate trees: {seen}"


def _subtrees(node: ot.Node):
    yield node
    for c in node.children:
        yield from _subtrees(c)


@pytest.mark.parametrize("i", range(len(TREES)), ids=IDS)
def test_contains_and_distance_against_shapely(i):
    """The tree, and each boolean subtree (the exactness claims of inner nodes hold there: a
    union of differences is exact nowhere, its operands are exact inside)."""
    x, (d, *_) = results(i)
    exact = check_distance(d, x, oracle(i))
    for j, node in enumerate(n for n in _subtrees(TREES[i]) if n.kind in ot.OPS):
        if node is TREES[i]:
            continue
        o = Oracle(node, f"{IDS[i]}, subtree {node}")
        y = o.query_points(1000 * i + j)
        exact += check_distance(np.asarray(to_opifex(node).distance(jnp.asarray(y))), y, o)
    assert exact > 0, f"{oracle(i).name}: exactness checked nowhere"


@pytest.mark.parametrize("i", range(len(TREES)), ids=IDS)
def test_boundary_quadrature_against_shapely(i):
    o = oracle(i)
    _, (_, q, _, _) = results(i)
    _, length, n_sigma = _truths(i, o)
    check_boundary_sample(o, q.points, q.normals, q.weights, length, n_sigma)


@pytest.mark.parametrize("i", range(len(TREES)), ids=IDS)
def test_measure_estimates_against_shapely(i):
    o = oracle(i)
    _, (_, _, perimeter, area) = results(i)
    true_area, length, n_sigma = _truths(i, o)
    check_estimate(o, perimeter, length, o.length_tol, "boundary measure", n_sigma)
    check_estimate(o, area, true_area, o.area_tol, "area", n_sigma)


def _no_csg(node: ot.Node) -> bool:
    return node.kind not in ot.OPS and all(_no_csg(c) for c in node.children)


def test_exact_measures_of_primitives_and_wrappers():
    """`measure` / `boundary_measure` of every primitive subtree and every Posed, Scaled and
    Tagged wrapper of one are exact (their definitions, which agree with shapely's
    tessellation).  CSG results are checked through `measure_estimate`, exact (stderr 0) or
    not, in `test_measure_estimates_against_shapely`."""
    checked = 0
    for i, tree in enumerate(TREES):
        for node in _subtrees(tree):
            if not _no_csg(node):
                continue
            g, name = to_opifex(node), f"{IDS[i]}: subtree {node}"
            [(leaf, a, _)] = ot.world_leaves(node)
            s = ot.leaf_scale(a)
            area, perimeter, _ = leaf_truth(leaf)
            np.testing.assert_allclose(float(g.measure), s * s * area, rtol=1e-12, err_msg=name)
            np.testing.assert_allclose(
                float(g.boundary_measure), s * perimeter, rtol=1e-12, err_msg=name
            )
            assert abs(to_shapely(node).area - s * s * area) <= 1e-4 * s * s * area, name
            checked += 1
    assert checked >= 40


@functools.partial(jax.jit, static_argnums=3)
def _polygon_evaluate(g, x, vertices, n_boundary, key):
    """A polygon's checks as one program (one compilation per vertex count)."""
    return g.distance(x), g.compute_normal(vertices), g.boundary_quadrature(n_boundary, key)


@pytest.mark.parametrize("name", ["U", "T", "E", "stairs"])
def test_polygons_with_collinear_edges(name):
    """Simple polygons with collinear non-adjacent edges (U, T, E, stairs; issue 16, items 2
    and 3), U, T and stairs also with straight vertices (collinear adjacent edges), construct
    in either orientation; measures are exact, the SDF is exact everywhere, boundary samples
    are uniform, and at every vertex (convex, reflex or straight) the normal leads out of the
    polygon.  (The L7 polygon of the random trees has a straight vertex too.)"""
    v = 0.5 * np.asarray(ot.POLYGON_TEMPLATES[name], float) - 0.25
    for vertices in (v, v[::-1]):
        leaf = ot.Node("polygon", {"template": name, "v": vertices})
        g, o = to_opifex(leaf), Oracle(leaf, f"polygon {name}")
        np.testing.assert_allclose(float(g.measure), o.area, rtol=1e-12, err_msg=name)
        np.testing.assert_allclose(float(g.boundary_measure), o.length, rtol=1e-12, err_msg=name)
        x = o.query_points(11)
        d, n, q = (
            jax.tree_util.tree_map(np.asarray, r)
            for r in _polygon_evaluate(
                g, jnp.asarray(x), jnp.asarray(vertices), N_BOUNDARY, jax.random.PRNGKey(6)
            )
        )
        exact = check_distance(d, x, o)
        assert exact == np.sum(o.boundary_distance(x) > o.tol), f"{name}: exact everywhere"
        check_boundary_sample(o, q.points, q.normals, q.weights, o.length, 3)
        # the vertex normal is the normalised bisector of the two edges' outward normals (issue
        # 16, item 2): it leads out of the polygon, at a distance (an in-edge fallback
        # direction would stay on the boundary)
        ccw = shapely.Polygon(vertices).exterior.is_ccw
        e = np.roll(vertices, -1, axis=0) - vertices
        edge_normal = np.stack([e[:, 1], -e[:, 0]], 1) / np.linalg.norm(e, axis=1, keepdims=True)
        edge_normal *= 1 if ccw else -1
        bisector = edge_normal + np.roll(edge_normal, 1, axis=0)
        bisector /= np.linalg.norm(bisector, axis=1, keepdims=True)
        off = shapely.distance(o.geom, shapely.points(vertices + 1e-3 * n))
        wrong = (np.sum(n * bisector, axis=1) < 1 - 1e-9) | (off < 5e-4)
        assert not wrong.any(), (
            f"polygon {name}: vertex normals {n[wrong].tolist()} at {vertices[wrong].tolist()}, "
            f"bisectors {bisector[wrong].tolist()}"
        )
