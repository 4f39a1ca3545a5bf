"""Training a GNO potential with `fitting.train_operator`: steps per second and peak memory as
the graphs grow, and the time to a target force error, against hand-written optax loops.

Model: `GraphNeuralOperator(1, 16, 2 layers, 8 radial basis functions, kernel MLP (16,))`
wrapped as a `GNOEnergy` by `fitting.energy_model_for`; loss `EnergyForceLoss()` (energy per
atom and force mean squared errors, forces through the radius graph); float32; optax Adam
with a cosine decay from 5e-3.

1. Scaling: Lennard-Jones clusters from `lj_cluster_dataset` (noise 0.02 s) of 8, 32, 128
   and 512 atoms, each batch holding 512 atoms
   (batch size 512 / n), so a step does about the same number of atom updates in every row
   and steps per second falls only with the edges per atom.  The neighbour spec is the one
   the dataset allocates (sized from the data: dense up to 256 atoms, cell lists beyond);
   128 atoms is run again with a spec sized by `allocate_radius_graph` (capacity 1.25 times
   the largest graph of the set), which should now match the default.  Steps per second
   leave out the first epoch (warm-up); 4 epochs of 4 steps.  Each size runs in a fresh
   interpreter so that its memory peak is its own:
   `jax.local_devices()[0].memory_stats()["peak_bytes_in_use"]` where the backend reports it
   (GPU), else the growth of the process's maximum resident set
   (`resource.getrusage`) over the training call, compilation included (the CPU case).
2. Time to target: LJ8 clusters (320 training, 64 validation configurations, batch 16), run
   until the validation force RMSE is below 0.2 (then 0.1) times the trivial predictor's
   (F = 0, RMSE = RMS of the validation forces): at 0.2 the model explains 96% of the force
   variance, the threshold tests/test_train.py uses.  Best of 2 runs per trainer.

Peers, what a user writes without the framework: the same `GNOEnergy`, `eqx.partition` into
weights and static parts, one `jax.jit` function (gather the batch, loss, `jax.grad`, optax
update) called per batch from a Python loop ("jitted step"), or the same step under
`lax.scan` over an epoch's batches ("jitted lax.scan epoch", time-to-target only), with one
jitted validation pass per epoch.  They draw the same batches in the same order as
`train_operator` (the same per-epoch shuffles) from the same weights, so all follow the
same trajectory (the epochs to target agree) and the ratios of their times are the
framework's overhead or gain.  Compile time is reported apart from training time.

Run: python benchmarks/bench_train.py [--sizes 8 32 128 512] [--skip-target] [--render-only]
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import time
from pathlib import Path

ATOMS_PER_BATCH = 512
TARGET_FRACTIONS = (0.2, 0.1)
REPEATS = 2
HIDDEN, LAYERS, N_BASIS = 16, 2, 8
LEARNING_RATE = 5e-3


def _operator(seed: int = 0):
    from flax import nnx

    from opifex.neural.operators.graph import GraphNeuralOperator

    return GraphNeuralOperator(
        1, HIDDEN, LAYERS, N_BASIS, nnx.Rngs(seed), out_dim=1, kernel_hidden=(HIDDEN,)
    )


def _peak_bytes() -> tuple[int, str]:
    """(current high-water mark in bytes, what it measures)."""
    import jax

    stats = jax.local_devices()[0].memory_stats()
    if stats and "peak_bytes_in_use" in stats:
        return int(stats["peak_bytes_in_use"]), "device peak_bytes_in_use"
    # ru_maxrss is in KiB on Linux (bytes on macOS)
    scale = 1 if sys.platform == "darwin" else 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * scale, "host max RSS growth"


class Peer:
    """The hand-written loop: a jitted optax step per batch called from Python (`scan=False`),
    or the same step under `lax.scan` over each epoch's batches (`scan=True`)."""

    def __init__(self, model, optimizer, train, val=None, scan: bool = False):
        import equinox as eqx
        import jax
        import jax.numpy as jnp

        params, static = eqx.partition(model, eqx.is_inexact_array)
        self.params, self.optimizer, self.scan = params, optimizer, scan
        self.train, self.val = train, val
        n = train.positions.shape[1]

        def predict(params, x):
            m = eqx.combine(params, static)

            def total(x):
                e = m.energies(x)
                return jnp.sum(e), e

            g, e = jax.grad(total, has_aux=True)(x)
            return e, -g

        def loss(params, x, e_ref, f_ref):
            e, f = predict(params, x)
            return jnp.mean(((e - e_ref) / n) ** 2) + jnp.mean((f - f_ref) ** 2)

        def step(params, opt_state, positions, energies, forces, idx):
            value, grads = jax.value_and_grad(loss)(
                params, positions[idx], energies[idx], forces[idx]
            )
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return eqx.apply_updates(params, updates), opt_state, value

        def epoch(params, opt_state, positions, energies, forces, order):
            def body(carry, idx):
                p, s, value = step(*carry, positions, energies, forces, idx)
                return (p, s), value

            (params, opt_state), values = jax.lax.scan(body, (params, opt_state), order)
            return params, opt_state, values[-1]

        def force_rmse(params, positions, forces):
            _, f = predict(params, positions)
            return jnp.sqrt(jnp.mean((f - forces) ** 2))

        self._step = jax.jit(epoch if scan else step)
        self._rmse = jax.jit(force_rmse)

    def compile(self, batch_size: int, steps_per_epoch: int) -> float:
        import jax.numpy as jnp

        t0 = time.perf_counter()
        d = self.train
        shape = (steps_per_epoch, batch_size) if self.scan else (batch_size,)
        idx = jnp.zeros(shape, jnp.int32)
        opt_state = self.optimizer.init(self.params)
        self._step = self._step.lower(
            self.params, opt_state, d.positions, d.energies, d.forces, idx
        ).compile()
        if self.val is not None:
            v = self.val
            self._rmse = self._rmse.lower(self.params, v.positions, v.forces).compile()
        return time.perf_counter() - t0

    def run(self, orders, target=None) -> dict:
        """Train over `orders` (per-epoch (steps, batch) index arrays); stop at `target`."""
        import jax

        d = self.train
        params, opt_state = self.params, self.optimizer.init(self.params)
        rmse, epochs, steps, ends = math.nan, 0, 0, []
        t0 = time.perf_counter()
        for order in orders:
            for idx in [order] if self.scan else order:
                params, opt_state, value = self._step(
                    params, opt_state, d.positions, d.energies, d.forces, idx
                )
            steps += len(order)
            epochs += 1
            if self.val is not None:
                rmse = float(self._rmse(params, self.val.positions, self.val.forces))
            else:
                jax.block_until_ready(value)
            ends.append(time.perf_counter())
            if target is not None and rmse < target:
                break
        return {
            "train_s": time.perf_counter() - t0,
            "epoch_ends": ends,
            "epochs": epochs,
            "steps": steps,
            "val_force_rmse": rmse,
        }


def _orders(key, n_train: int, batch_size: int, epochs: int):
    """train_operator's batches: epoch e's shuffle of the training indices, from (key, e)."""
    from fitting._datasets import host_rng
    from fitting._train import _SHUFFLE_SALT

    steps = n_train // batch_size
    return [
        host_rng(key, _SHUFFLE_SALT, e)
        .permutation(n_train)[: steps * batch_size]
        .reshape(steps, batch_size)
        for e in range(epochs)
    ]


def _rate(ends: list[float], steps_per_epoch: int) -> float:
    """Steps per second from epoch end times, leaving out the first epoch (warm-up)."""
    return (len(ends) - 1) * steps_per_epoch / (ends[-1] - ends[0])


def scaling_row(n_atoms: int, spec_method: str | None, epochs: int = 4) -> dict:
    """One size, in this process: ours, then the peer on the same batches."""
    import jax
    import jax.numpy as jnp
    import optax

    import fitting
    from fitting._datasets import _as_key
    from opifex.geometry.molecular import allocate_radius_graph

    batch = max(1, ATOMS_PER_BATCH // n_atoms)
    steps_per_epoch = 4
    t0 = time.perf_counter()
    data = fitting.lj_cluster_dataset(batch * steps_per_epoch, n_atoms, 0, noise=0.02)
    if spec_method is not None:
        # the capacity from the largest graph of the set, 25% spare (host-side sizing)
        x = jax.device_get(data.positions)
        spec = max(
            (allocate_radius_graph(xb, data.cutoff, method=spec_method) for xb in x),
            key=lambda s: s.capacity * max(s.bin_capacity, 1),
        )
        data = fitting.EnergyDataset(data.positions, data.energies, data.forces, data.cutoff, spec)
    data_s = time.perf_counter() - t0
    model = fitting.energy_model_for(_operator(), data)
    optimizer = optax.adam(optax.cosine_decay_schedule(LEARNING_RATE, epochs * steps_per_epoch))
    ends = []
    before, what = _peak_bytes()
    ours = fitting.train_operator(
        model,
        data,
        optimizer=optimizer,
        epochs=epochs,
        batch_size=batch,
        validation=None,
        key=0,
        progress=False,
        callback=lambda epoch, record: ends.append(time.perf_counter()),
    )
    after, _ = _peak_bytes()
    peer = Peer(model, optimizer, data)
    peer_compile = peer.compile(batch, steps_per_epoch)
    peer_run = peer.run(_orders(_as_key(0), len(data), batch, epochs))
    live = int(jnp.sum(jax.vmap(lambda x: _live_edges(x, data.cutoff))(data.positions)))
    return {
        "n_atoms": n_atoms,
        "batch_size": batch,
        "spec": data.spec.method,
        "spec_sized": spec_method is not None,
        "edge_capacity": int(data.spec.capacity),
        "live_edges_per_config": live / len(data),
        "dataset_s": data_s,
        "compile_s": ours.compile_time,
        "steps": ours.steps,
        "steps_per_s": _rate(ends, steps_per_epoch),
        "atoms_per_s": _rate(ends, steps_per_epoch) * batch * n_atoms,
        "peak_bytes": after - before if what.startswith("host") else after,
        "memory_measure": what,
        "peer_compile_s": peer_compile,
        "peer_steps_per_s": _rate(peer_run["epoch_ends"], steps_per_epoch),
        "final_train_loss": ours.history["train_loss"][-1],
    }


def _live_edges(x, cutoff):
    import jax.numpy as jnp

    d = jnp.sqrt(jnp.sum((x[:, None, :] - x[None, :, :]) ** 2, axis=-1))
    return jnp.sum((d < cutoff) & (d > 0))


def _keep_best(row: dict, name: str, run: dict) -> None:
    if name not in row or run["train_s"] < row[name]["train_s"]:
        row[name] = run


def time_to_target(fractions=TARGET_FRACTIONS, max_epochs: int = 150) -> dict:
    """LJ8: epochs and seconds until the validation force RMSE is below each target."""
    import jax.numpy as jnp
    import optax

    import fitting
    from fitting._datasets import _as_key

    data = fitting.lj_cluster_dataset(384, 8, 0)
    train, val = data.split(1 / 6, 1)
    batch = 16
    trivial = float(jnp.sqrt(jnp.mean(val.forces**2)))
    steps_per_epoch = len(train) // batch
    optimizer = optax.adam(
        optax.cosine_decay_schedule(LEARNING_RATE, max_epochs * steps_per_epoch, alpha=0.01)
    )
    model = fitting.energy_model_for(_operator(), train)
    peers = {
        "loop": Peer(model, optimizer, train, val),
        "scan": Peer(model, optimizer, train, val, True),
    }
    compile_s = {k: p.compile(batch, steps_per_epoch) for k, p in peers.items()}
    orders = _orders(_as_key(0), len(train), batch, max_epochs)
    rows = []
    for fraction in fractions:
        target = fraction * trivial
        row = {"fraction": fraction, "target_force_rmse": target}
        for _ in range(REPEATS):  # best of REPEATS: the trajectories repeat exactly
            ours = fitting.train_operator(
                model,
                train,
                optimizer=optimizer,
                epochs=max_epochs,
                batch_size=batch,
                validation=val,
                key=0,
                progress=False,
                callback=lambda epoch, record, target=target: record["val_force_rmse"] < target,
            )
            compile_s.setdefault("ours", ours.compile_time)  # later calls reuse the program
            _keep_best(
                row,
                "ours",
                {
                    "reached": ours.stop_reason == "callback",
                    "epochs": ours.epochs_run,
                    "val_force_rmse": ours.history["val_force_rmse"][-1],
                    "train_s": ours.train_time,
                },
            )
            for name, peer in peers.items():
                r = peer.run(orders, target)
                _keep_best(
                    row,
                    name,
                    {
                        "reached": r["val_force_rmse"] < target,
                        "epochs": r["epochs"],
                        "val_force_rmse": r["val_force_rmse"],
                        "train_s": r["train_s"],
                    },
                )
        rows.append(row)
    return {
        "n_atoms": 8,
        "n_train": len(train),
        "n_val": len(val),
        "batch_size": batch,
        "max_epochs": max_epochs,
        "trivial_force_rmse": trivial,
        "compile_s": compile_s,
        "targets": rows,
    }


def _child(args) -> None:
    if args.child == "target":
        row = time_to_target()
    else:
        row = scaling_row(args.atoms, args.spec)
    print("ROW " + json.dumps(row), flush=True)


def _spawn(extra: list[str]) -> dict:
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), *extra],
        capture_output=True,
        text=True,
        check=False,
    )
    rows = [line[4:] for line in proc.stdout.splitlines() if line.startswith("ROW ")]
    if proc.returncode != 0 or not rows:
        raise RuntimeError(f"bench_train child {extra} failed:\n{proc.stderr[-3000:]}")
    return json.loads(rows[-1])


SCALING_HEADER = (
    "| atoms | batch | neighbour spec (edge capacity) | live edges / config | compile s | "
    "steps/s | atoms/s | peak memory MB | peer steps/s | peer compile s | ours / peer time |"
    "\n|---|---|---|---|---|---|---|---|---|---|---|"
)


def _scaling_line(r: dict) -> str:
    ratio = r["peer_steps_per_s"] / r["steps_per_s"]
    origin = "sized" if r["spec_sized"] else "dataset default"
    return (
        f"| {r['n_atoms']} | {r['batch_size']} | {r['spec']} {origin} ({r['edge_capacity']}) | "
        f"{r['live_edges_per_config']:.0f} | {r['compile_s']:.2f} | {r['steps_per_s']:.2f} | "
        f"{r['atoms_per_s']:.0f} | {r['peak_bytes'] / 1e6:.0f} | {r['peer_steps_per_s']:.2f} | "
        f"{r['peer_compile_s']:.2f} | {ratio:.2f} |"
    )


NAMES = {
    "ours": "train_operator",
    "loop": "jitted step, Python loop",
    "scan": "jitted lax.scan epoch",
}


def _target_lines(t: dict) -> list[str]:
    lines = [
        "| target (x trivial RMSE) | trainer | epochs | val force RMSE | train s | "
        "time / train_operator's | compile s |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in t["targets"]:
        base = r["ours"]["train_s"]
        for name, label in NAMES.items():
            x = r[name]
            reached = "" if x["reached"] else " (not reached)"
            lines.append(
                f"| {r['fraction']} ({r['target_force_rmse']:.3f}) | {label} | {x['epochs']}"
                f"{reached} | {x['val_force_rmse']:.4f} | {x['train_s']:.2f} | "
                f"{x['train_s'] / base:.2f} | {t['compile_s'][name]:.2f} |"
            )
    return lines


def render(results: dict) -> str:
    """The Markdown page of a results dictionary (as written to train.json)."""
    info, rows, target = results["machine"], results["scaling"], results["time_to_target"]
    memory = rows[0]["memory_measure"] if rows else "-"
    md = [
        "## Training a GNO potential (`train_operator`, LJ clusters, float32)",
        "",
        f"Hidden {HIDDEN}, {LAYERS} layers, {N_BASIS} radial basis functions; energy + force "
        f"loss; Adam. Batches of {ATOMS_PER_BATCH} atoms, steps/s over epochs 2-4; peak "
        f"memory: {memory} (compilation included, one fresh process per row). Peer: the same "
        "model and batches, one jitted optax step per batch called from a Python loop.",
        "",
        SCALING_HEADER,
        *[_scaling_line(r) for r in rows],
        "",
    ]
    if target is not None:
        md += [
            "Time to a validation force RMSE below a fraction of the trivial predictor's "
            f"(F = 0: {target['trivial_force_rmse']:.3f}), LJ8, {target['n_train']} training / "
            f"{target['n_val']} validation configurations, batch {target['batch_size']}, the "
            f"schedule set for {target['max_epochs']} epochs, best of {REPEATS} runs (train s "
            "excludes compilation, once per trainer; all three follow the same trajectory):",
            "",
            *_target_lines(target),
            "",
        ]
    md += [
        f"Machine: {info.get('platform')}, {info.get('cpu_count')} CPUs, backend "
        f"{info.get('jax_backend')}, load {info.get('load_avg_1m')} (other processes share "
        f"the cores: ratios are steadier than times); whole run {results['total_s']:.0f} s.",
        "",
    ]
    return "\n".join(md)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[8, 32, 128, 512])
    parser.add_argument("--skip-target", action="store_true")
    parser.add_argument(
        "--render-only", action="store_true", help="rewrite train.md from train.json"
    )
    parser.add_argument("--child", choices=["scaling", "target"], help=argparse.SUPPRESS)
    parser.add_argument("--atoms", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--spec", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(args)
        return
    from _common import RESULTS_DIR, atomic_write_text, machine_info

    if args.render_only:
        results = json.loads((RESULTS_DIR / "train.json").read_text(encoding="utf-8"))
        atomic_write_text(RESULTS_DIR / "train.md", render(results))
        return
    t_start = time.perf_counter()
    info = machine_info()
    print(SCALING_HEADER, flush=True)
    rows = []
    runs = [(n, None) for n in args.sizes]
    if 128 in args.sizes:
        runs.insert(args.sizes.index(128) + 1, (128, "dense"))
    for n, spec in runs:
        extra = ["--child", "scaling", "--atoms", str(n)] + (["--spec", spec] if spec else [])
        rows.append(_spawn(extra))
        print(_scaling_line(rows[-1]), flush=True)
    target = None
    if not args.skip_target:
        target = _spawn(["--child", "target"])
        print()
        print("\n".join(_target_lines(target)), flush=True)
    total = time.perf_counter() - t_start
    print(f"\ntotal {total:.1f} s")
    results = {"machine": info, "scaling": rows, "time_to_target": target, "total_s": total}
    atomic_write_text(RESULTS_DIR / "train.json", json.dumps(results, indent=2))
    atomic_write_text(RESULTS_DIR / "train.md", render(results))


if __name__ == "__main__":
    main()
