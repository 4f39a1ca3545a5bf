"""NaN in, NaN out: a non-finite point never gets a plausible distance, `contains` is False
for it, and its normal is NaN (issue 18, group 1)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from opifex.geometry import (
    BallUnion,
    Box,
    Capsule,
    Circle,
    Cylinder,
    Ellipse,
    Polygon,
    Posed,
    Rectangle,
    Scaled,
    SmoothUnion,
    Sphere,
    Tagged,
    Torus,
)


def _catalogue():
    c = Circle(center=jnp.array([0.1, 0.0]), radius=1.0)
    r = Rectangle(center=jnp.array([0.5, 0.0]), width=2.0, height=1.0)
    s = Sphere(center=jnp.zeros(3), radius=1.0)
    b = Box(center=jnp.zeros(3), size=jnp.array([1.0, 2.0, 3.0]))
    return {
        "circle": c,
        "rectangle": r,
        "ellipse": Ellipse(center=jnp.zeros(2), semi_axes=jnp.array([2.0, 1.0])),
        "polygon": Polygon(jnp.array([[0.0, 0.0], [2.0, 0.0], [1.0, 1.5]])),
        "capsule2": Capsule(jnp.array([0.0, 0.0]), jnp.array([1.0, 0.0]), 0.3),
        "sphere": s,
        "box": b,
        "capsule3": Capsule(jnp.zeros(3), jnp.array([0.0, 0.0, 1.0]), 0.3),
        "cylinder": Cylinder(center=jnp.zeros(3), radius=1.0, height=2.0),
        "torus": Torus(center=jnp.zeros(3), major_radius=2.0, minor_radius=0.5),
        "union": c | r,
        "difference": r - c,
        "intersection3": b & s,
        "smooth": SmoothUnion(c, r, 0.2),
        "posed": Posed(b, jnp.eye(3), jnp.array([1.0, 0.0, 0.0])),
        "scaled": Scaled(s, 2.0),
        "tagged": Tagged(c, "wall"),
        "balls": BallUnion(jnp.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), jnp.array([0.5, 0.7])),
    }


CASES = _catalogue()


def _bad_points(dim):
    pts = []
    for bad in (np.nan, np.inf, -np.inf):
        for k in range(dim):
            p = np.zeros(dim)
            p[k] = bad
            pts.append(p)
    return jnp.asarray(np.array(pts))


@pytest.mark.parametrize("name", sorted(CASES))
def test_nonfinite_points_are_never_inside(name):
    geo = CASES[name]
    pts = _bad_points(geo.dim)
    d = np.asarray(geo.distance(pts))
    inside = np.asarray(geo.contains(pts))
    normals = np.asarray(geo.compute_normal(pts))
    n_nan = geo.dim  # the first `dim` points carry a NaN
    assert np.all(np.isnan(d[:n_nan])), d
    assert not inside.any(), inside
    assert np.all(np.isnan(normals[:n_nan])), normals
    # +-inf: distance +inf or NaN (never finite, never negative)
    assert not np.any(np.isfinite(d[n_nan:])), d
    assert not np.any(d[n_nan:] <= 0), d
    # under jit too, and the value of a gradient evaluation is NaN
    assert np.isnan(float(jax.jit(lambda g, x: g.distance(x))(geo, pts[0])))
    value, _ = jax.value_and_grad(lambda x: geo.distance(x))(pts[0])
    assert np.isnan(float(value))


def test_energies_of_nonfinite_positions_are_nan():
    from fitting.energies import HarmonicBonds, LennardJones, Morse
    from opifex.geometry import PeriodicCell
    from opifex.geometry.molecular import radius_graph

    x = np.random.default_rng(0).uniform(size=(12, 3)) * 4
    cell = PeriodicCell(4.0 * np.eye(3))
    terms = [
        LennardJones(cutoff=1.8),
        LennardJones(),
        Morse(D_e=1.0, a=1.5, r_e=1.1, cutoff=1.8),
        HarmonicBonds(jnp.array([[0, 1], [1, 2]]), 1.0, 1.0),
        LennardJones(cutoff=1.8) + HarmonicBonds(jnp.array([[0, 1]]), 1.0, 1.0),
    ]
    for bad in (np.nan, np.inf):
        y = x.copy()
        y[3, 1] = bad
        for term in terms:
            assert np.isnan(float(term(jnp.asarray(y)))), term
            if term.cutoff is not None:
                assert np.isnan(float(term(jnp.asarray(y), cell)))
                graph = radius_graph(x, 1.8, cell=cell)  # a graph of the finite positions
                assert np.isnan(float(term(jnp.asarray(y), cell, graph)))
        # finite positions stay finite
        assert np.isfinite(float(terms[0](jnp.asarray(x), cell)))


def test_radius_graph_refuses_nonfinite_positions():
    from opifex.geometry import PeriodicCell
    from opifex.geometry.molecular import allocate_radius_graph, radius_graph

    x = np.random.default_rng(0).uniform(size=(30, 3)) * 4
    cell = PeriodicCell(4.0 * np.eye(3))
    y = x.copy()
    y[3, 1] = np.nan
    for c in (cell, None):
        with pytest.raises(ValueError, match="atom 3"):
            radius_graph(y, 1.2, cell=c)
        spec = allocate_radius_graph(x, 1.2, cell=c, capacity_factor=2.0)
        g = jax.jit(lambda p, spec=spec, c=c: radius_graph(p, 1.2, cell=c, spec=spec))
        assert not bool(g(jnp.asarray(x)).overflow)
        assert bool(g(jnp.asarray(y)).overflow)  # under jit: reported, never a quiet graph


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: Circle(center=jnp.array([np.nan, 0.0]), radius=1.0), "center must be finite"),
        (lambda: Circle(center=jnp.zeros(2), radius=np.inf), "radius must be positive and fin"),
        (lambda: Circle(center=jnp.zeros(2), radius=True), "radius must be a real number"),
        (lambda: Sphere(center=jnp.array([0.0, 1j, 0.0]), radius=1.0), "center must be real"),
        (lambda: Box(center=jnp.zeros(3), size=jnp.array([1.0, np.inf, 1.0])), "size must be"),
        (lambda: Capsule(jnp.zeros(3), jnp.array([np.inf, 0, 0]), 0.3), "end must be finite"),
        (lambda: Polygon(jnp.array([[0.0, 0.0], [np.nan, 0.0], [1.0, 1.0]])), "vertices must"),
        (lambda: Posed(Circle(jnp.zeros(2), 1.0), 0.0, jnp.array([np.inf, 0.0])), "translation"),
        (lambda: Scaled(Circle(jnp.zeros(2), 1.0), np.inf), "factor must be positive and fin"),
        (lambda: SmoothUnion(CASES["circle"], CASES["rectangle"], np.nan), "k must be"),
        (lambda: Torus(jnp.zeros(3), np.inf, 0.5), "major_radius must be positive"),
        (lambda: BallUnion(jnp.array([[0.0, np.nan, 0.0]]), jnp.array([1.0])), "centers must"),
    ],
)
def test_nonfinite_parameters_raise_at_construction(build, message):
    with pytest.raises(ValueError, match=message):
        build()


def test_nonfinite_traced_parameters_fail_at_run_time():
    @jax.jit
    def dist(r):
        return Circle(center=jnp.array([0.0, r]), radius=1.0).distance(jnp.zeros(2))

    assert float(dist(0.5)) == pytest.approx(-0.5)
    # a list holding a traced value converts too (the type check must not call np.asarray)
    listed = jax.jit(lambda r: Circle(center=[r, 0.0], radius=1.0).distance(jnp.zeros(2)))
    assert float(listed(0.5)) == pytest.approx(-0.5)
    with pytest.raises(Exception, match="center must be finite"):
        dist(jnp.nan).block_until_ready()


@pytest.mark.parametrize(
    ("build", "message"),
    [
        ("LennardJones(epsilon=np.nan)", "epsilon must be finite"),
        ("LennardJones(sigma=np.inf)", "sigma must be positive"),
        ("Morse(D_e=1.0, a=1.0, r_e=-1.0)", "r_e must be positive"),
        ("Morse(D_e=np.inf, a=1.0, r_e=1.0)", "D_e must be finite"),
        ("HarmonicBonds(jnp.array([[0, 1]]), np.nan, 1.0)", "k must be finite"),
        ("HarmonicBonds(jnp.array([[0, 1]]), 1.0, -1.0)", "r0 must be non-negative"),
        ("Coulomb(jnp.array([1.0, np.nan]), cutoff=2.0)", "charges must be finite"),
    ],
)
def test_energy_parameters_must_be_finite(build, message):
    from fitting.energies import Coulomb, HarmonicBonds, LennardJones, Morse  # noqa: F401

    with pytest.raises(ValueError, match=message):
        eval(build)


def test_molecule_and_neighbour_arguments_must_be_finite():
    from opifex.geometry import MolecularGeometry
    from opifex.geometry.molecular import allocate_radius_graph

    with pytest.raises(ValueError, match="positions must be finite"):
        MolecularGeometry(("H", "H"), jnp.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="charges must be finite"):
        MolecularGeometry(("H",), jnp.zeros((1, 3)), jnp.array([np.inf]))
    x = np.random.default_rng(0).uniform(size=(10, 3))
    for bad in (0.0, -1.0, np.inf, np.nan, True):
        with pytest.raises(ValueError, match="capacity_factor must be"):
            allocate_radius_graph(x, 0.5, capacity_factor=bad)
    with pytest.raises(ValueError, match="cutoff must be positive and finite"):
        allocate_radius_graph(x, np.inf)


def test_energy_dataset_refuses_nonfinite_labels():
    from fitting import EnergyDataset

    x = np.random.default_rng(0).uniform(size=(2, 4, 3)) * 3
    f = np.zeros((2, 4, 3))
    EnergyDataset(x, np.array([1.0, 2.0]), f, cutoff=1.5)
    with pytest.raises(ValueError, match="energies must be finite"):
        EnergyDataset(x, np.array([1.0, np.nan]), f, cutoff=1.5)
    f[1, 2, 0] = np.inf
    with pytest.raises(ValueError, match="forces must be finite"):
        EnergyDataset(x, np.array([1.0, 2.0]), f, cutoff=1.5)
