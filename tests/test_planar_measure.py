"""Exact `measure` / `boundary_measure` of 2D sharp CSG trees of rectangles, polygons and circles.

Truth from outside, shapely:

- trees of rectangles and polygons: shapely's overlay of the same polygons, to 1e-12;
- trees with circles, area: a rigorous bracket.  The area of a CSG result grows with every
  leaf under an even number of subtractions and shrinks with every other one, so replacing
  the circles by inscribed / circumscribed regular N-gons, chosen by that orientation, gives
  a lower and an upper bound, about pi^3 r^2 / N^2 apart per circle;
- trees with circles, perimeter: shapely's length with inscribed N-gons, within the
  tessellation error (first order in 2 pi / N where a circle touches another leaf, see
  `check_against_shapely`).

Parameters are drawn on a coarse grid and rotations are quarter turns (with exact matrices)
or generic angles, so flush, touching, nested and identical operands are frequent (counted,
and required).  Closed forms for the named flush cases; gradients against the closed-form
shape derivative and central differences.

Compilation dominates: each tree structure compiles once (`measure` is one jitted program per
structure), so the random trees are a few fixed structures with many parameter draws.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from opifex.geometry import (
    BallUnion,
    Box,
    Circle,
    Ellipse,
    MeasureEstimate,
    Polygon,
    Posed,
    Rectangle,
    Scaled,
    rotate,
    scaled,
    smooth_union,
    tag,
    translate,
)
from opifex.geometry.csg._planar_measure import exact_planar_measures, is_exact_planar

shapely = pytest.importorskip("shapely")
affinity = shapely.affinity
ShapelyPolygon, shapely_box = shapely.geometry.Polygon, shapely.geometry.box

F = np.float64  # parameters as non-weak float64 arrays: one compile per structure


def _a(x):
    return jnp.asarray(np.asarray(x, F))


def rotation(angle: float) -> np.ndarray:
    """The rotation matrix, with the entries of quarter turns exact (cos(pi / 2) is 6e-17 in
    floating point, which would tilt flush edges and leave shapely slivers of width 1e-16
    whose two sides count in its perimeter)."""
    m = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    return np.where(np.abs(m) < 1e-15, 0.0, np.where(np.abs(np.abs(m) - 1) < 1e-15, np.sign(m), m))


# ------------------------------------------------------------------ tree specs -> both libraries
# ("rect", cx, cy, w, h) | ("circle", cx, cy, r) | ("poly", vertices) | ("posed", angle, tx,
# ty, child) | ("scaled", s, child) | ("tag", name, child) | (op, a, b), op in union/inter/diff


def to_opifex(s):
    k = s[0]
    if k == "rect":
        return Rectangle(center=_a(s[1:3]), width=_a(s[3]), height=_a(s[4]))
    if k == "circle":
        return Circle(center=_a(s[1:3]), radius=_a(s[3]))
    if k == "poly":
        return Polygon(_a(s[1]))
    if k == "posed":
        return Posed(to_opifex(s[4]), _a(rotation(s[1])), _a(s[2:4]))
    if k == "scaled":
        return Scaled(to_opifex(s[2]), _a(s[1]))
    if k == "tag":
        return tag(to_opifex(s[2]), s[1])
    a, b = to_opifex(s[1]), to_opifex(s[2])
    return {"union": a | b, "inter": a & b, "diff": a - b}[k]


def _moved(s, geom):
    """A shapely geometry moved by the wrapper node `s` (posed, scaled or tag)."""
    if s[0] == "posed":
        m = rotation(s[1])
        return affinity.affine_transform(geom, [*m[0], *m[1], s[2], s[3]])
    if s[0] == "scaled":
        return affinity.scale(geom, s[1], s[1], origin=(0, 0))
    return geom


def to_shapely(s, n_gon: int, outer: bool = False):
    """The tree in shapely, circles as regular `n_gon`-gons: inscribed, or circumscribed where
    `outer` (which flips under each subtracted operand)."""
    k = s[0]
    if k == "rect":
        cx, cy, w, h = s[1:]
        return shapely_box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
    if k == "circle":
        cx, cy, r = s[1:]
        r = r / np.cos(np.pi / n_gon) if outer else r
        t = 2 * np.pi * np.arange(n_gon) / n_gon
        return ShapelyPolygon(np.stack([cx + r * np.cos(t), cy + r * np.sin(t)], -1))
    if k == "poly":
        return ShapelyPolygon(np.asarray(s[1], F))
    if k in ("posed", "scaled", "tag"):
        return _moved(s, to_shapely(s[-1], n_gon, outer))
    a, b = to_shapely(s[1], n_gon, outer), to_shapely(s[2], n_gon, outer != (k == "diff"))
    return {"union": a.union(b), "inter": a.intersection(b), "diff": a.difference(b)}[k]


def has_circle(s) -> bool:
    return s[0] == "circle" or any(isinstance(c, tuple) and has_circle(c) for c in s[1:])


def radii(s) -> list[float]:
    if s[0] == "circle":
        return [s[3]]
    scale = s[1] if s[0] == "scaled" else 1.0
    return [scale * r for c in s[1:] if isinstance(c, tuple) for r in radii(c)]


def leaf_shapes(s, n_gon=64):
    """The leaves in world coordinates (to count degenerate configurations)."""
    if s[0] in ("rect", "circle", "poly"):
        return [to_shapely(s, n_gon)]
    if s[0] in ("posed", "scaled", "tag"):
        return [_moved(s, g) for g in leaf_shapes(s[-1], n_gon)]
    return leaf_shapes(s[1], n_gon) + leaf_shapes(s[2], n_gon)


def polygonal_length(g) -> float:
    """Perimeter of the polygonal part: a result that degenerates to a segment (two rectangles
    meeting along an edge) has measure zero and no boundary, where shapely returns a
    LineString of positive length."""
    parts = shapely.get_parts(g)
    return float(sum(p.length for p in parts if p.geom_type in ("Polygon", "MultiPolygon")))


N_AREA, N_LENGTH = 4096, 16384


def check_against_shapely(spec, area: float, perimeter: float, name: str):
    """Returns the (area, perimeter) deviations from shapely's values."""
    if not has_circle(spec):
        g = to_shapely(spec, 0)
        assert abs(area - g.area) <= 1e-12, (name, area, g.area)
        assert abs(perimeter - polygonal_length(g)) <= 1e-12, (name, perimeter, g.length)
        return abs(area - g.area), abs(perimeter - polygonal_length(g))
    lo, hi = to_shapely(spec, N_AREA).area, to_shapely(spec, N_AREA, outer=True).area
    assert lo - 1e-12 <= area <= hi + 1e-12, (name, lo, area, hi)
    length = polygonal_length(to_shapely(spec, N_LENGTH))
    # The tessellation error is second order in h = 2 pi / N (the chord deficit, the shift of
    # the points where a chord crosses another edge) except where a circle touches another
    # leaf: there shapely's value converges at first order (measured: 3.1e-3, 7.7e-4, 1.9e-4,
    # 4.8e-5 for N = 2^10, 2^12, 2^14, 2^16 on a disc of radius 1/2 touching two edges, whose
    # first-order extrapolation agrees with the exact value to 2e-8).  So: 2 r h per circle.
    tol = sum(2 * r * 2 * np.pi / N_LENGTH for r in radii(spec))
    assert abs(perimeter - length) <= tol, (name, perimeter, length, tol)
    return max(0.0, lo - area, area - hi), abs(perimeter - length) / tol


# ------------------------------------------------------------------ random trees, fixed shapes
# a U with collinear top edges, a clockwise staircase, a triangle with a vertex inside an edge
U = np.array([[0, 0], [3, 0], [3, 2], [2, 2], [2, 1], [1, 1], [1, 2], [0, 2]], F) / 2
STAIR_CW = np.array([[0, 0], [0, 3], [1, 3], [1, 2], [2, 2], [2, 1], [3, 1], [3, 0]], F) / 2
TRI_MID = np.array([[0, 0], [1, 0], [2, 0], [1, 1.5]], F)


def _grid(rng, lo, hi, step=0.5):
    return float(rng.choice(np.arange(lo, hi + step / 2, step)))


def _rect(rng):
    return ("rect", _grid(rng, -1, 1), _grid(rng, -1, 1), _grid(rng, 0.5, 2), _grid(rng, 0.5, 2))


def _circle(rng):
    return ("circle", _grid(rng, -1, 1), _grid(rng, -1, 1), _grid(rng, 0.25, 1.25, 0.25))


def _angle(rng):
    return float(rng.choice([0.0, np.pi / 2, np.pi, np.pi / 6, rng.uniform(-np.pi, np.pi)]))


def _poly(rng, v):
    return ("posed", _angle(rng), _grid(rng, -1, 1), _grid(rng, -1, 1), ("poly", v))


def _maybe_same(variant: int, earlier, fresh):
    """By `variant` (the draw number mod 5): `fresh` (0, 1), the `earlier` leaf again
    (identical operands, 2), shrunk by half about its centre (nested, 3), or moved to touch
    it at a corner (4: a rectangle moved by its size, a disc by its diameter)."""
    if variant < 2:
        return fresh
    if variant == 2:
        return earlier
    if variant == 3:
        return (*earlier[:3], *(0.5 * v for v in earlier[3:]))
    if earlier[0] == "rect":
        return ("rect", earlier[1] + earlier[3], earlier[2] + earlier[4], *earlier[3:])
    return ("circle", earlier[1] + 2 * earlier[3], *earlier[2:])


def _t_polygons(rng, variant):
    r1 = _rect(rng)
    r2 = _maybe_same(variant, r1, _rect(rng))
    return ("diff", ("union", ("inter", r1, r2), _poly(rng, U)), _poly(rng, STAIR_CW))


def _t_rects(rng, variant):
    r1, r3 = _rect(rng), _rect(rng)
    r2 = _maybe_same(variant, r1, _rect(rng))
    inner = ("union", ("diff", r1, r2), ("scaled", _grid(rng, 0.5, 1.5), r3))
    return ("inter", inner, _poly(rng, TRI_MID))


def _t_circles(rng, variant):
    c1 = _circle(rng)
    c2 = _maybe_same(variant, c1, _circle(rng))
    return ("diff", ("union", _rect(rng), c1), ("tag", "hole", c2))


def _t_mixed(rng, variant):
    # c2 is subtracted twice: oriented like c1, which owns their common arcs when identical
    c1 = _circle(rng)
    c2 = _maybe_same(variant, c1, _circle(rng))
    return ("diff", ("inter", _rect(rng), c1), ("diff", _poly(rng, TRI_MID), c2))


TEMPLATES = {"polygons": _t_polygons, "rects": _t_rects, "circles": _t_circles, "mixed": _t_mixed}
DRAWS = 15
# the degenerate configurations each template must show (discs and edges are never flush)
REQUIRED = {k: ("identical", "touching", "nested") for k in ("circles", "mixed")}


def _degeneracies(spec) -> set[str]:
    """Which degenerate configurations the leaves show, with tolerances: a tessellated disc's
    vertex at angle pi is off by sin(pi) r = 1e-16 r, so exact predicates miss tangencies."""
    found = set()
    geoms = leaf_shapes(spec)
    for i, a in enumerate(geoms):
        for b in geoms[i + 1 :]:
            if a.symmetric_difference(b).area < 1e-9:
                found.add("identical")
                continue
            if a.buffer(1e-9).contains(b) or b.buffer(1e-9).contains(a):
                found.add("nested")
            if a.boundary.intersection(b.boundary.buffer(1e-9)).length > 1e-6:
                found.add("flush")
            elif a.distance(b) < 1e-9 and a.intersection(b).area < 1e-9:
                found.add("touching")
    return found


@pytest.mark.parametrize("name", list(TEMPLATES))
def test_random_trees_against_shapely(name):
    rng = np.random.default_rng(sum(map(ord, name)))
    seen: dict[str, int] = {}
    worst = np.zeros(2)
    for draw in range(DRAWS):
        spec = TEMPLATES[name](rng, draw % 5)
        g = to_opifex(spec)
        assert is_exact_planar(g)
        got = float(g.measure), float(g.boundary_measure)
        worst = np.maximum(worst, check_against_shapely(spec, *got, f"{name} draw {draw}: {spec}"))
        for k in _degeneracies(spec):
            seen[k] = seen.get(k, 0) + 1
    if name in ("circles", "mixed"):
        what = "area outside the bracket {:.1e}, perimeter error / tolerance {:.1e}"
    else:
        what = "area error {:.1e}, perimeter error {:.1e}"
    print(f"{name}: worst {what.format(*worst)}, {seen}")
    for k in REQUIRED.get(name, ("identical", "flush", "touching", "nested")):
        assert seen.get(k, 0) >= 2, f"{name}: too few {k} draws: {seen}"


# ------------------------------------------------------------------ closed forms
def rect(x0, y0, x1, y1):
    return ("rect", (x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0)


def circle(cx, cy, r):
    return ("circle", cx, cy, r)


R = 0.5
PLATE = rect(-1, -1, 1, 1)
PI = np.pi
# name: (spec, area, perimeter); each structure (rect op rect, rect - circle, ...) compiles once
CLOSED_FORMS = {
    "L-shape": (("union", rect(0, 0, 2, 1), rect(0, 0, 1, 2)), 3.0, 8.0),
    "stacked identical": (("union", rect(0, 0, 2, 1), rect(0, 0, 2, 1)), 2.0, 6.0),
    "nested union": (("union", rect(0, 0, 2, 2), rect(0.5, 0, 1.5, 1)), 4.0, 8.0),
    "corner-touching": (("union", rect(0, 0, 1, 1), rect(1, 1, 2, 2)), 2.0, 8.0),
    "A - flush neighbour": (("diff", PLATE, rect(1, -1, 3, 1)), 4.0, 8.0),
    "A - A": (("diff", PLATE, PLATE), 0.0, 0.0),
    "notch flush with an edge": (("diff", rect(0, 0, 3, 2), rect(1, 1, 2, 2)), 5.0, 12.0),
    "flush intersection": (("inter", PLATE, rect(0, -1, 1, 1)), 2.0, 6.0),
    # subtracted twice: the island's edges are oriented outward again
    "plate - (frame - island)": (
        ("diff", rect(0, 0, 4, 4), ("diff", rect(1, 1, 3, 3), rect(1.5, 1.5, 2.5, 2.5))),
        13.0,
        28.0,
    ),
    "C | C": (("union", circle(0.3, -0.2, 0.7), circle(0.3, -0.2, 0.7)), PI * 0.49, 1.4 * PI),
    "tangent discs": (("union", circle(0, 0, R), circle(2 * R, 0, R)), 2 * PI * R**2, 4 * PI * R),
    # two circular segments of angle 2 pi / 3
    "lens": (("inter", circle(0, 0, 1), circle(1, 0, 1)), 2 * PI / 3 - 3**0.5 / 2, 4 * PI / 3),
    "plate - disc centred on its edge": (
        ("diff", PLATE, circle(1, 0, R)),
        4 - PI * R**2 / 2,
        8 - 2 * R + PI * R,
    ),
    "plate - disc inside": (("diff", PLATE, circle(0, 0, R)), 4 - PI * R**2, 8 + 2 * PI * R),
    "plate - disc touching inside": (
        ("diff", PLATE, circle(0, 1 - R, R)),
        4 - PI * R**2,
        8 + 2 * PI * R,
    ),
    "plate - disc at a corner": (
        ("diff", PLATE, circle(1, 1, R)),
        4 - PI * R**2 / 4,
        8 - 2 * R + PI * R / 2,
    ),
    "plate - disc outside, touching": (("diff", PLATE, circle(1 + R, 0, R)), 4.0, 8.0),
    "annulus": (("diff", circle(0, 0, 2), circle(0, 0, 0.8)), PI * (4 - 0.64), 2 * PI * 2.8),
    "disc - itself": (("diff", circle(0, 0, 1), circle(0, 0, 1)), 0.0, 0.0),
}


@pytest.mark.parametrize("name", list(CLOSED_FORMS))
def test_closed_forms(name):
    spec, area, perimeter = CLOSED_FORMS[name]
    g = to_opifex(spec)
    np.testing.assert_allclose(float(g.measure), area, rtol=1e-13, atol=1e-13, err_msg=name)
    np.testing.assert_allclose(float(g.boundary_measure), perimeter, rtol=1e-13, atol=1e-13)


def test_wrappers_of_trees_and_estimates_are_exact():
    L = to_opifex(CLOSED_FORMS["L-shape"][0])
    np.testing.assert_allclose(float(scaled(rotate(L, 0.4), 2.0).measure), 12.0, rtol=1e-14)
    np.testing.assert_allclose(float(translate(L, _a([1, 2])).boundary_measure), 8.0, rtol=1e-14)
    key = jax.random.PRNGKey(0)
    # the estimates (compiled under jit) return the eager exact values with stderr 0
    for est, value in ((L.measure_estimate(10, key), L.measure),
                       (L.boundary_measure_estimate(10, key), L.boundary_measure)):  # fmt: skip
        assert isinstance(est, MeasureEstimate) and float(est.stderr) == 0.0
        assert float(est.value) == float(value)


# ------------------------------------------------------------------ gradients
def _plate_minus_disc(r, cx, cy):
    plate = Rectangle(center=_a([0.0, 0.0]), width=_a(2.0), height=_a(2.0))
    return plate - Circle(center=jnp.stack([cx, cy]), radius=r)


def test_area_gradient_is_the_exact_shape_derivative():
    """A disc of radius r whose centre is at distance d = 1 - cx inside the edge x = 1: the
    part of the disc with x <= 1 has area A(d, r) = r^2 (pi - arccos(d / r)) + d sqrt(r^2 - d^2),
    so d area / d r = -2 r (pi - arccos(d / r)) (minus the arc inside) and d area / d cx =
    2 sqrt(r^2 - d^2) (the chord)."""
    r, cx, cy = 0.5, 0.8, 0.1
    d = 1 - cx

    def area(*p):  # eager: the plate - disc structure compiled by test_closed_forms
        return float(_plate_minus_disc(*map(_a, p)).measure)

    grad = jax.grad(lambda *p: _plate_minus_disc(*p).measure, argnums=(0, 1, 2))
    a_in = r * r * (np.pi - np.arccos(d / r)) + d * np.sqrt(r * r - d * d)
    np.testing.assert_allclose(area(r, cx, cy), 4 - a_in, rtol=1e-14)
    g_r, g_cx, g_cy = (float(v) for v in grad(_a(r), _a(cx), _a(cy)))
    np.testing.assert_allclose(g_r, -2 * r * (np.pi - np.arccos(d / r)), rtol=1e-12)
    np.testing.assert_allclose(g_cx, 2 * np.sqrt(r * r - d * d), rtol=1e-12)
    assert abs(g_cy) < 1e-12  # sliding along the edge changes nothing
    h = 1e-6
    for i, exact in enumerate((g_r, g_cx, g_cy)):
        up, dn = [r, cx, cy], [r, cx, cy]
        up[i], dn[i] = up[i] + h, dn[i] - h
        fd = (area(*up) - area(*dn)) / (2 * h)
        assert abs(fd - exact) < 1e-8, (i, fd, exact)


def test_gradients_of_a_mixed_tree_match_central_differences():
    """Area and perimeter of a rotated polygon (with a vertex inside a straight edge) minus a
    disc crossing two of its edges, in every parameter."""

    def measures(v, angle, c, r):
        # the one program behind both properties (g.measure, g.boundary_measure), so that
        # reverse mode differentiates it once
        g = Posed(Polygon(v), angle, _a([0.1, 0.0])) - Circle(center=c, radius=r)
        return jnp.stack(exact_planar_measures(g))

    args = (_a(TRI_MID), _a(0.3), _a([1.2, 0.2]), _a(0.6))
    f = jax.jit(measures)
    jac = jax.jit(jax.jacrev(measures, argnums=(0, 1, 2, 3)))(*args)
    h = 1e-6
    for i, a in enumerate(args):
        flat = np.asarray(a).reshape(-1)
        for k in range(flat.size):
            step = np.zeros_like(flat)
            step[k] = h
            up, dn = [*args], [*args]
            up[i] = _a((flat + step).reshape(np.shape(a)))
            dn[i] = _a((flat - step).reshape(np.shape(a)))
            fd = (np.asarray(f(*up)) - np.asarray(f(*dn))) / (2 * h)
            exact = np.asarray(jac[i]).reshape(2, -1)[:, k]
            np.testing.assert_allclose(exact, fd, atol=1e-7, err_msg=f"argument {i}, entry {k}")
    # a NaN parameter is refused (DESIGN.md, NaN policy): traced, at run time, same message
    v = np.asarray(args[0]).copy()
    v[1, 0] = np.nan
    with pytest.raises(Exception, match="vertices must be finite"):
        jax.block_until_ready(f(_a(v), *args[1:]))


def test_large_polygons_are_cut_against_the_other_leaves_only():
    """Polygons of more than `_SHARED` edges are cut in groups of their own (no n^2 pairs of
    their own edges): a 40-gon with runs of collinear edges (flattened to x = -0.25 near its
    top and bottom) minus a 24-gon overlapping it and a rectangle through its leftmost
    vertex, against shapely."""
    t = 2 * np.pi * np.arange(40) / 40
    big = np.stack([np.cos(t), np.sin(t)], -1)
    big[10:31, 0] = np.minimum(big[10:31, 0], -0.25)
    t = 2 * np.pi * np.arange(24) / 24
    mid = np.stack([0.6 + 0.5 * np.cos(t), 0.5 * np.sin(t)], -1)
    spec = ("diff", ("diff", ("poly", big), ("poly", mid)), rect(-1.0, -0.1, -0.25, 0.1))
    g = to_opifex(spec)
    check_against_shapely(spec, float(g.measure), float(g.boundary_measure), "large polygons")


# ------------------------------------------------------------------ structural fallback
def test_trees_without_an_exact_formula_still_raise():
    rect_ = Rectangle(center=jnp.zeros(2), width=2.0, height=1.0)
    disc = Circle(center=jnp.array([1.0, 0.0]), radius=0.5)
    others = {
        "ellipse leaf": rect_ - Ellipse(center=jnp.zeros(2), semi_axes=jnp.array([0.5, 0.3])),
        "smooth node below": rect_ | smooth_union(disc, translate(disc, jnp.ones(2)), 0.1),
        "ball union leaf": rect_ | BallUnion(centers=jnp.zeros((3, 2)), radii=0.4),
        "3D": Box(center=jnp.zeros(3), size=jnp.ones(3))
        | translate(Box(center=jnp.zeros(3), size=jnp.ones(3)), jnp.array([0.5, 0.0, 0.0])),
    }
    for name, g in others.items():
        assert not is_exact_planar(g), name
        with pytest.raises(ValueError, match="measure_estimate"):
            _ = g.measure
        with pytest.raises(ValueError, match="boundary_measure_estimate"):
            _ = g.boundary_measure
    # and the estimate stays the Monte-Carlo one, with a standard error
    est = others["smooth node below"].measure_estimate(256, jax.random.PRNGKey(1))
    assert float(est.stderr) > 0
