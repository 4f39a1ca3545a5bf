"""train_operator, its datasets and GNOEnergy.

What is checked, against what truth:
- datasets: Lennard-Jones energies and forces against a NumPy pair sum and its finite
  differences; manufactured Poisson pairs f = -Laplacian(u) against a 5-point stencil.
- a GNO potential trained on LJ5 clusters: held-out force RMSE at most a fifth of the
  trivial predictor's.  The trivial predictor F = 0 (the best constant: forces of a cluster
  sum to zero and average to ~0 over the set) has RMSE = RMS(F); a fifth of it means the
  model explains more than 1 - 1/25 = 96% of the force variance.  Relaxing from training
  starts with the trained model (fitting.relax) ends, judged by the true LJ energy, within
  0.01 epsilon (0.1%) of the LJ5 minimum -9.103852 (trigonal bipyramid; Wales & Doye,
  J. Phys. Chem. A 101, 5111 (1997)): a force error dF moves the minimum by ~dF / k
  (k ~ 57 epsilon / sigma^2, the pair curvature) and the energy only to second order.
- gradients through the radius graph equal central finite differences (float64), the
  energy is continuous with continuous forces at the cutoff, and one jax.grad reaches
  network weights and a shape parameter (one full-batch SGD step moves each by -lr * FD).
- resume after an interruption == the uninterrupted run, bitwise (weights and history);
  same seed == same run; early stopping on a plateau; compiled programs are reused.
"""

from __future__ import annotations

import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from flax import nnx

from fitting._datasets import (
    EnergyDataset,
    FieldDataset,
    default_domain,
    lj_cluster_dataset,
    mesh_field_dataset,
)
from fitting._train import TRACES, energy_model_for, load_trained, train_operator
from fitting._train_losses import EnergyForceLoss, FieldLoss
from fitting.energies import AbstractEnergy, GNOEnergy, LennardJones, forces
from opifex.geometry import MolecularGeometry, PeriodicCell
from opifex.geometry.molecular import RadiusGraph, radius_graph
from opifex.neural.operators.graph import GraphNeuralOperator

F64 = jnp.float64
LJ5_MINIMUM = -9.103852  # Wales & Doye 1997
# one optimizer object for every run of the LJ5 structure: its compiled epoch is reused
OPT = optax.adam(optax.cosine_decay_schedule(5e-3, 60 * 12, alpha=0.01))


def _operator(seed=0, node_dim=1, edge_dim=8, out_dim=1, hidden=16):
    return GraphNeuralOperator(
        node_dim, hidden, 2, edge_dim, nnx.Rngs(seed), out_dim=out_dim,
        kernel_hidden=(hidden,), param_dtype=F64,
    )  # fmt: skip


def _lj_numpy(x):
    """4 (r^-12 - r^-6) over pairs i < j (epsilon = sigma = 1, no cutoff)."""
    i, j = np.triu_indices(len(x), 1)
    r = np.linalg.norm(x[j] - x[i], axis=-1)
    return float(np.sum(4 * (r**-12 - r**-6)))


@pytest.fixture(scope="module")
def lj5():
    ds = lj_cluster_dataset(256, 5, 0)
    train, val = ds.split(0.25, 1)
    return ds, train, val


@pytest.fixture(scope="module")
def trained(lj5, tmp_path_factory):
    _, train, val = lj5
    ckpt = tmp_path_factory.mktemp("lj5")
    result = train_operator(
        _operator(), train, optimizer=OPT, epochs=60, batch_size=16, validation=val,
        key=0, checkpoint_dir=ckpt, progress=False,
    )  # fmt: skip
    return result, ckpt


# ---------------------------------------------------------------- datasets


def test_lj_dataset_matches_numpy_pair_sum(lj5):
    ds, train, val = lj5
    x = np.asarray(ds.positions)
    assert ds.positions.shape == (256, 5, 3) and ds.forces.shape == (256, 5, 3)
    e_np = np.array([_lj_numpy(xb) for xb in x[:20]])
    np.testing.assert_allclose(np.asarray(ds.energies[:20]), e_np, rtol=1e-12)
    h, b = 1e-6, 3
    fd = np.zeros((5, 3))
    for a in range(5):
        for k in range(3):
            step = np.zeros((5, 3))
            step[a, k] = h
            fd[a, k] = -(_lj_numpy(x[b] + step) - _lj_numpy(x[b] - step)) / (2 * h)
    np.testing.assert_allclose(np.asarray(ds.forces[b]), fd, rtol=1e-6, atol=1e-6)
    d = np.linalg.norm(x[:, :, None] - x[:, None], axis=-1) + 9 * np.eye(5)[None]
    assert d.min() >= 0.8 * 2 ** (1 / 6)  # no overlapping atoms
    assert np.all(np.abs(np.mean(x, axis=1)) < 1e-12)  # centred
    assert np.asarray(ds.energies).min() > LJ5_MINIMUM  # nothing below the global minimum
    # the split is a partition, and the dense spec holds every ordered pair
    assert len(train) + len(val) == 256 and len(val) == 64
    both = np.concatenate([np.asarray(train.positions), np.asarray(val.positions)])
    assert np.unique(both.reshape(256, -1), axis=0).shape[0] == 256
    assert ds.spec.method == "dense" and ds.spec.capacity == 20


@pytest.fixture(scope="module")
def field():
    return mesh_field_dataset(6, 0, resolution=16)


def _grid_index(coords, h):
    return {tuple(np.round((c + 1) / h).astype(int)): k for k, c in enumerate(coords)}


def test_field_dataset_is_a_poisson_pair():
    fd = mesh_field_dataset(6, 0, resolution=16, problem="manufactured")
    coords = np.asarray(fd.coords)
    h = 2 / 15  # 16 nodes over [-1, 1]
    index = _grid_index(coords, h)
    u, f = np.asarray(fd.targets[..., 0]), np.asarray(fd.inputs[..., 0])
    rows, lap = [], []
    for (a, b), k in index.items():
        nb = [index.get((a + 1, b)), index.get((a - 1, b)), index.get((a, b + 1)),
              index.get((a, b - 1))]  # fmt: skip
        if None in nb:
            continue
        rows.append(k)
        lap.append((u[:, nb].sum(axis=1) - 4 * u[:, k]) / h**2)
    lap = np.stack(lap, axis=1)
    # 5-point stencil error h^2 |k|^4 / 12 relative to |k|^2 u, |k|^2 <= 8: under 2%
    err = np.abs(-lap - f[:, rows]) / np.max(np.abs(f), axis=1, keepdims=True)
    assert len(rows) > 100 and err.max() < 0.02
    d = np.asarray(default_domain().distance(fd.coords))
    np.testing.assert_allclose(np.asarray(fd.sdf), d, rtol=1e-14)
    assert np.all(d <= 0)  # nodes are inside the plate with a hole
    assert fd.edges.shape[0] == fd.edge_features.shape[0] and fd.edge_features.shape[1] == 3


def test_dirichlet_field_solves_the_discrete_problem(field):
    # every node's 5-point equation, written out by hand with u = 0 at the grid nodes the
    # domain leaves out: the discrete problem has one solution (its matrix is SPD), so
    # checking each equation checks the targets
    coords = np.asarray(field.coords)
    h = 2 / 15
    index = _grid_index(coords, h)
    u, f = np.asarray(field.targets[..., 0]), np.asarray(field.inputs[..., 0])
    lap = np.zeros_like(u)
    missing = 0
    for (a, b), k in index.items():
        for q in ((a + 1, b), (a - 1, b), (a, b + 1), (a, b - 1)):
            j = index.get(q)
            missing += j is None
            lap[:, k] += (0.0 if j is None else u[:, j]) - u[:, k]
    lap /= h**2
    assert missing > 60  # the square's rim and the hole both impose u = 0
    np.testing.assert_allclose(-lap, f, atol=1e-11 * np.abs(f).max())
    assert np.abs(f).max() > 1.0 and 0.02 < np.abs(u).max() < 1.0
    # the manufactured family shares forcings with the Dirichlet one for the same key
    same = mesh_field_dataset(6, 0, resolution=16, problem="manufactured")
    np.testing.assert_array_equal(np.asarray(same.inputs), np.asarray(field.inputs))
    with pytest.raises(ValueError, match="problem must be one of"):
        mesh_field_dataset(2, 0, resolution=8, problem="neumann")


def test_operator_beats_the_pointwise_baseline():
    # the Dirichlet solution operator is global and depends on the domain: a 3-layer operator
    # must do better than the best pointwise map u = alpha f (what the manufactured family
    # without a boundary condition could not show); observed 0.21 against 0.44
    data = mesh_field_dataset(64, 0, resolution=12)
    train, val = data.split(0.2, 1)
    op = GraphNeuralOperator(2, 8, 3, 3, nnx.Rngs(0), out_dim=1, kernel_hidden=(8,),
                             param_dtype=jnp.float64)  # fmt: skip
    out = train_operator(op, train, loss="field", validation=val, epochs=30, batch_size=8,
                         learning_rate=1e-2, key=0, progress=False)  # fmt: skip
    f_t, u_t = np.asarray(train.inputs[..., 0]), np.asarray(train.targets[..., 0])
    alpha = np.sum(f_t * u_t) / np.sum(f_t * f_t)  # least squares over the training set
    f_v, u_v = np.asarray(val.inputs[..., 0]), np.asarray(val.targets[..., 0])
    baseline = np.mean(np.linalg.norm(u_v - alpha * f_v, axis=1) / np.linalg.norm(u_v, axis=1))
    best = min(out.history["val_relative_l2"])
    assert baseline > 0.35 and best < 0.6 * baseline, (best, baseline)


def _brute_pairs(x, cutoff):
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    return int(np.sum((d < cutoff) & ~np.eye(len(x), dtype=bool)))


def test_cluster_jitter_never_overlaps_and_the_spec_fits_the_data():
    # noise 0.3 s: plain Gaussian jitter would put some pair below 0.8 s in every cluster
    ds = lj_cluster_dataset(4, 64, 0, noise=0.3)
    s = 2 ** (1 / 6)
    x = np.asarray(ds.positions)
    d = np.linalg.norm(x[:, :, None] - x[:, None], axis=-1) + 9 * np.eye(64)[None]
    assert d.min() >= 0.8 * s
    moved = np.linalg.norm(x - x.mean(axis=1, keepdims=True), axis=-1)
    assert moved.max() > 1.0  # the clusters are real clusters, not collapsed
    counts = [_brute_pairs(xb, ds.cutoff) for xb in x]
    assert ds.spec.method == "dense" and ds.spec.capacity == int(np.ceil(1.25 * max(counts)))
    # beyond 256 atoms: cell lists whose bins and capacities hold every configuration
    rng = np.random.default_rng(3)
    pts = np.stack([rng.uniform(-4.0, 4.0, (300, 3)) * (1.0 + 0.3 * k) for k in range(3)])
    big = EnergyDataset(pts, np.zeros(3), np.zeros_like(pts), 1.5)
    assert big.spec.method == "cells"
    for xb in pts:
        g = radius_graph(jnp.asarray(xb), 1.5, spec=big.spec)
        assert not bool(g.overflow) and int(g.n_edges) == _brute_pairs(xb, 1.5)


def test_dataset_errors(field):
    x = jnp.zeros((4, 3, 3))
    with pytest.raises(ValueError, match="energies must have shape"):
        EnergyDataset(x, jnp.zeros(3), x, 2.0)
    with pytest.raises(ValueError, match="forces must have"):
        EnergyDataset(x, jnp.zeros(4), x[:, :2], 2.0)
    with pytest.raises(ValueError, match="positions must have shape"):
        EnergyDataset(jnp.zeros((4, 3)), jnp.zeros(4), jnp.zeros((4, 3)), 2.0)
    with pytest.raises(ValueError, match="cutoff"):
        EnergyDataset(x, jnp.zeros(4), x, -1.0)
    with pytest.raises(ValueError, match="n_atoms"):
        lj_cluster_dataset(4, 1, 0)
    with pytest.raises(ValueError, match="spacing"):
        lj_cluster_dataset(4, 3, 0, energy=AbstractEnergyStub())
    fd = field
    with pytest.raises(ValueError, match="fraction"):
        fd.split(1.5, 0)
    with pytest.raises(ValueError, match="empty"):
        fd.split(0.01, 0)
    with pytest.raises(ValueError, match="targets must have shape"):
        FieldDataset(fd.coords, fd.edges, fd.edge_features, fd.sdf, fd.inputs, fd.targets[:2])


class AbstractEnergyStub(AbstractEnergy):
    cutoff: None = None

    def __call__(self, positions, cell=None, graph=None):
        return jnp.sum(positions**2)


# ---------------------------------------------------------------- GNOEnergy


def _cluster(seed=0, n=5):
    rng = np.random.default_rng(seed)
    return jnp.asarray(rng.uniform(-1.0, 1.0, (n, 3)))


def _numpy_graph(x, cutoff, lattice=None):
    """Brute-force RadiusGraph: every (i, j, image) closer than cutoff (images -1..1)."""
    x = np.asarray(x)
    n = len(x)
    shifts = [(0, 0, 0)] if lattice is None else list(np.ndindex(3, 3, 3))
    rows = []
    for s in shifts:
        s = np.asarray(s) - (0 if lattice is None else 1)
        off = np.zeros(3) if lattice is None else s @ np.asarray(lattice)
        for i in range(n):
            for j in range(n):
                r = np.linalg.norm(x[j] + off - x[i])
                if (i != j or np.any(s != 0)) and r < cutoff:
                    rows.append((i, j, *s))
    a = np.asarray(rows)
    disp = x[a[:, 1]] - x[a[:, 0]] + (0 if lattice is None else a[:, 2:] @ np.asarray(lattice))
    return RadiusGraph(
        jnp.asarray(a[:, 0], jnp.int32), jnp.asarray(a[:, 1], jnp.int32),
        jnp.asarray(a[:, 2:], jnp.int32) if lattice is not None else jnp.zeros((len(a), 3), int),
        jnp.asarray(disp), jnp.asarray(np.linalg.norm(disp, axis=1)), jnp.ones(len(a), bool),
        jnp.asarray(len(a)), jnp.asarray(False),
    )  # fmt: skip


def test_gno_energy_gradient_through_the_graph_equals_finite_differences(lj5):
    ds = lj5[0]
    model = energy_model_for(_operator(seed=3), ds)  # spec path: radius_graph inside
    scales = dict(energy_scale=model.energy_scale, energy_shift=model.energy_shift)
    dense = GNOEnergy(_operator(seed=3), ds.cutoff, neighbor_scale=model.neighbor_scale, **scales)
    x = _cluster()
    d = np.linalg.norm(np.asarray(x)[:, None] - np.asarray(x)[None], axis=-1)
    assert np.any((d > 0.7 * ds.cutoff) & (d < ds.cutoff))  # pairs in the cutoff's taper
    # one compiled gradient with respect to the weights and the positions
    wg, g = jax.jit(jax.grad(lambda m, x: m(x), argnums=(0, 1)))(model, x)
    h = 1e-6
    for a, k in [(0, 0), (2, 1), (4, 2)]:
        step = jnp.zeros_like(x).at[a, k].set(h)
        fd = (model(x + step) - model(x - step)) / (2 * h)
        assert abs(float(g[a, k] - fd)) < 1e-7 * max(1.0, abs(float(fd)))
    # the three graph sources agree: spec, all pairs, a graph passed in
    graph = _numpy_graph(x, ds.cutoff)
    assert abs(float(model(x) - dense(x))) < 1e-12
    assert abs(float(model(x) - model(x, graph=graph))) < 1e-12
    np.testing.assert_allclose(jnp.sum(g, axis=0), 0.0, atol=1e-10)  # translation invariance
    # the same jax.grad reaches the network weights (FD on one weight)
    k = 5
    bump = lambda m, e: eqx.tree_at(lambda t: t.params[k], m, m.params[k] + e)  # noqa: E731
    unit = jnp.zeros_like(model.params[k]).ravel().at[0].set(h).reshape(model.params[k].shape)
    fd_w = (bump(model, unit)(x) - bump(model, -unit)(x)) / (2 * h)
    assert abs(float(wg.params[k].ravel()[0] - fd_w)) < 1e-7 * max(1.0, abs(float(fd_w)))


def test_gno_energy_is_smooth_at_the_cutoff_and_invariant():
    model = GNOEnergy(_operator(seed=1), 2.0, neighbor_scale=2.0)
    base = jnp.array([[0.0, 0.0, 0.0], [1.1, 0.0, 0.0], [0.3, 0.9, 0.0]])

    def with_third(r):
        return jnp.concatenate([base, jnp.array([[r, 0.0, 0.0]])])  # atom 3 vs atom 0 at r

    delta = 1e-4
    inside, outside = with_third(2.0 - delta), with_third(2.0 + delta)
    f_in, f_out = forces(model, inside), forces(model, outside)
    g_in = jax.grad(model)(inside)
    np.testing.assert_allclose(f_in, -g_in, rtol=1e-12, atol=1e-12)  # forces == -grad E
    # pair 0-3 crosses r_c while 1-3 and 2-3 stay inside.  f_c is C^1 (its second
    # derivative jumps at r_c), so the energy change equals the work of the mean force up to
    # O(delta^2) = 1e-8 and the force changes by O(delta); a jump of the energy or of the
    # force at r_c would be O(1) (the pair's contribution, ~1e-2 here)
    work = -float(jnp.sum(0.5 * (f_in + f_out) * (outside - inside)))
    assert abs(float(model(outside) - model(inside)) - work) < 1e-7
    assert float(jnp.max(jnp.abs(f_in - f_out))) < 1e-2
    assert float(jnp.max(jnp.abs(f_in))) > 1e-2  # not a vacuous comparison
    x = _cluster(seed=2)
    rot = jnp.asarray(np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))[0])
    e0 = model(x)
    assert abs(float(model(x @ rot.T + jnp.array([0.3, -1.0, 2.0])[None, :]) - e0)) < 1e-12
    assert abs(float(model(x[::-1]) - e0)) < 1e-12  # identical atoms: permutation invariant
    total = model + LennardJones()
    assert isinstance(model, AbstractEnergy) and total.cutoff == 2.0
    assert abs(float(total(x) - model(x) - LennardJones()(x))) < 1e-12
    # a periodic cell: minimum image (no graph) == the cell's radius graph
    cell = PeriodicCell(jnp.eye(3) * 6.0)
    xg = x * 1.5
    g = _numpy_graph(xg, 2.0, lattice=cell.lattice_vectors)
    assert abs(float(model(xg, cell) - model(xg, cell, g))) < 1e-12


def test_gno_energy_errors():
    with pytest.raises(ValueError, match="out_dim == 1"):
        GNOEnergy(_operator(out_dim=2), 2.0)
    with pytest.raises(ValueError, match="cutoff"):
        GNOEnergy(_operator(), None)
    with pytest.raises(ValueError, match="species must have shape"):
        GNOEnergy(_operator(), 2.0, species=jnp.ones((3, 2)))
    with pytest.raises(ValueError, match="neighbor_scale"):
        GNOEnergy(_operator(), 2.0, neighbor_scale=0.0)
    model = GNOEnergy(_operator(), 2.0, species=jnp.ones((3, 1)))
    with pytest.raises(ValueError, match="species has 3 rows"):
        model(jnp.zeros((4, 3)))
    with pytest.raises(ValueError, match="minimum image"):
        GNOEnergy(_operator(), 2.0)(jnp.zeros((2, 3)), PeriodicCell(jnp.eye(3) * 3.0))


# ---------------------------------------------------------------- training


def test_trained_potential_force_error_and_relaxation(lj5, trained):
    _, train, val = lj5
    result, ckpt = trained
    h = result.history
    assert result.epochs_run == 60 and result.stop_reason == "epochs"
    assert h["val_loss"][result.best_epoch] < 0.02 * h["val_loss"][0]
    assert h["train_loss"][-1] < 0.02 * h["train_loss"][0]
    model = result.model
    assert isinstance(model, GNOEnergy)
    pred = jax.jit(jax.vmap(lambda x: forces(model, x)))(val.positions)
    rmse = float(jnp.sqrt(jnp.mean((pred - val.forces) ** 2)))
    trivial = float(jnp.sqrt(jnp.mean(val.forces**2)))
    print(f"held-out force RMSE {rmse:.3f}, trivial {trivial:.3f}, ratio {trivial / rmse:.1f}")
    assert rmse < 0.2 * trivial
    # the trainer's own validation metric is the same number (size-weighted chunk means)
    assert abs(h["val_force_rmse"][result.best_epoch] - rmse) < 1e-8 * rmse
    # the best checkpoint holds the returned weights
    loaded, _ = load_trained(result.best_checkpoint, energy_model_for(_operator(seed=9), train))
    assert all(np.array_equal(a, b) for a, b in zip(loaded.params, model.params, strict=True))
    header = json.loads(open(ckpt / "best.eqx", "rb").readline())
    assert header["epoch"] == result.best_epoch
    # relaxing with the trained potential ends near the true LJ5 minimum
    from fitting._relax import relax

    lj = LennardJones()
    for b in (0, 7):
        start = np.asarray(val.positions[b])
        out = relax(MolecularGeometry(["Ar"] * 5, start), model, fmax=1e-3, max_steps=500)
        true_energy = float(lj(jnp.asarray(out.positions)))
        print(f"relaxed: true LJ energy {true_energy:.6f} (minimum {LJ5_MINIMUM})")
        assert out.success and abs(true_energy - LJ5_MINIMUM) < 0.01


def _lj5_run(lj5, tmp=None, **kw):
    _, train, val = lj5
    args = dict(optimizer=OPT, epochs=4, batch_size=16, validation=val, key=1, progress=False)
    args.update(kw)
    return train_operator(_operator(), train, checkpoint_dir=tmp, **args)


class _Interrupt(Exception):
    pass


def test_resume_reproduces_the_uninterrupted_run_bitwise(lj5, trained, tmp_path):
    full = _lj5_run(lj5, tmp_path / "a")
    traces = TRACES["epoch"]
    assert full.compile_time < 0.05  # the trained fixture's programs: no recompilation

    def crash(epoch, record):
        if epoch == 1:
            raise _Interrupt

    with pytest.raises(_Interrupt):
        _lj5_run(lj5, tmp_path / "b", callback=crash)
    header = json.loads(open(tmp_path / "b" / "last.ckpt", "rb").readline())
    assert header["state"]["epoch"] == 1  # the checkpoint of epoch 0 survived the crash
    resumed = _lj5_run(lj5, tmp_path / "b", resume=True)
    assert resumed.epochs_run == 4 and resumed.history == full.history
    for a, b in zip(resumed.model.params, full.model.params, strict=True):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    assert resumed.best_epoch == full.best_epoch
    assert TRACES["epoch"] == traces  # nothing was traced again
    # resuming a finished run trains nothing and returns the same model
    again = _lj5_run(lj5, tmp_path / "b", resume=True)
    assert again.steps == 0 and again.history == full.history
    # a finished run extended by two epochs == a six-epoch run (the schedule is explicit)
    longer = _lj5_run(lj5, tmp_path / "a", resume=True, epochs=6)
    six = _lj5_run(lj5, epochs=6)
    assert longer.steps == 2 * 12 and longer.history == six.history
    # same seed, same run; another seed shuffles differently
    same = _lj5_run(lj5, epochs=2)
    assert same.history["train_loss"] == full.history["train_loss"][:2]
    other = _lj5_run(lj5, epochs=2, key=2)
    assert other.history["train_loss"] != same.history["train_loss"]
    with pytest.raises(ValueError, match="cannot resume"):
        _lj5_run(lj5, tmp_path / "b", resume=True, batch_size=8)
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "last.ckpt").write_bytes(b"garbage\n")
    with pytest.raises(ValueError, match=r"last\.ckpt"):
        _lj5_run(lj5, tmp_path / "c", resume=True)
    # a checkpoint cut short (a full disk, a copy interrupted): one ValueError, no traceback
    data = (tmp_path / "b" / "last.ckpt").read_bytes()
    (tmp_path / "c" / "last.ckpt").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="truncated or damaged checkpoint"):
        _lj5_run(lj5, tmp_path / "c", resume=True)


def test_energy_term_fit_early_stopping_and_errors(lj5, capsys):
    _, train, val = lj5
    small, small_val = train.take(jnp.arange(64)), val.take(jnp.arange(32))
    # an equinox energy trains too: LJ parameters recovered from LJ data
    start = LennardJones(epsilon=1.3, sigma=0.9)
    fit = train_operator(start, small, validation=small_val, epochs=80, batch_size=16,
                         learning_rate=5e-2, key=0)  # fmt: skip
    assert "epoch 80/80" in capsys.readouterr().err  # the progress line
    assert abs(float(fit.model.epsilon) - 1) < 0.01 and abs(float(fit.model.sigma) - 1) < 1e-3
    # a plateau (learning rate 0): the first epoch sets the best, then `patience` more
    stop = train_operator(start, small, validation=small_val, optimizer=optax.sgd(0.0),
                          epochs=50, batch_size=16, early_stopping=3, progress=False)  # fmt: skip
    assert stop.stopped_early and stop.stop_reason == "early_stopping"
    assert stop.epochs_run == 4 and len(set(stop.history["val_loss"])) == 1
    with pytest.raises(ValueError, match="batch_size must be at most the 64"):
        train_operator(start, small, batch_size=65, validation=None)
    with pytest.raises(ValueError, match="field loss needs a FieldDataset"):
        train_operator(start, small, loss="field")
    with pytest.raises(ValueError, match="resume=True needs checkpoint_dir"):
        train_operator(start, small, resume=True)
    with pytest.raises(ValueError, match="selects no array leaves"):
        train_operator(start, small, trainable=False)
    with pytest.raises(ValueError, match="validation must be"):
        train_operator(start, small, validation="yes")
    with pytest.raises(ValueError, match="fraction"):
        train_operator(start, small, validation=1.5)
    with pytest.raises(ValueError, match="model must be"):
        train_operator(object(), small)
    with pytest.raises(ValueError, match="energy_weight and force_weight"):
        EnergyForceLoss(0.0, 0.0)


def test_one_grad_reaches_weights_and_shape_parameters(field):
    fd = field
    domain = default_domain()
    op = _operator(seed=4, node_dim=2, edge_dim=3)
    no_geometry = jax.tree.map(lambda _: False, domain)
    trainable = {"model": True, "geometry": eqx.tree_at(lambda g: g.b.radius, no_geometry, True)}
    lr = 1e-3
    out = train_operator(op, fd, loss="field", geometry=domain, trainable=trainable,
                         optimizer=optax.sgd(lr), epochs=1, batch_size=6, validation=None,
                         progress=False)  # fmt: skip
    assert np.array_equal(out.geometry.b.center, domain.b.center)  # frozen leaves stay
    graphdef, state = nnx.split(op)
    h = 1e-6

    @jax.jit
    def loss_at(state, dr, dw):  # the loss with the hole's radius and one weight moved
        m = nnx.merge(graphdef, state)
        m.lift_w[...] = m.lift_w[...].at[1, 2].add(dw)
        geometry = eqx.tree_at(lambda g: g.b.radius, domain, domain.b.radius + dr)
        return FieldLoss()(m, geometry, fd)[0]

    fd_r = (loss_at(state, h, 0.0) - loss_at(state, -h, 0.0)) / (2 * h)
    step_r = (out.geometry.b.radius - domain.b.radius) / -lr
    assert abs(float(fd_r)) > 1e-4 and abs(float(step_r - fd_r)) < 1e-6 * abs(float(fd_r))
    fd_w = (loss_at(state, 0.0, h) - loss_at(state, 0.0, -h)) / (2 * h)
    step_w = (out.model.lift_w[...][1, 2] - op.lift_w[...][1, 2]) / -lr
    assert abs(float(fd_w)) > 1e-4 and abs(float(step_w - fd_w)) < 1e-6 * abs(float(fd_w))
    assert out.history["train_relative_l2"][0] > 0
