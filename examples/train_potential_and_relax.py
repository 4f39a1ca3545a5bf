"""Train a graph-neural-operator potential on Lennard-Jones clusters, then relax with it.

Data: `fitting.lj_cluster_dataset` clusters of 7 atoms (5 with --fast), labelled with the
Lennard-Jones energy and forces (epsilon = sigma = 1); 20% are held out for validation.
Model: a `GraphNeuralOperator` wrapped as a `GNOEnergy` (radial-basis edge features, cosine
cutoff envelope), trained by `fitting.train_operator` on energies and forces.
Relaxation: held-out clusters are relaxed twice from the same start with
`fitting.relax_batch`, once with the trained potential and once with the true one.  The
judge is the true Lennard-Jones energy where each relaxation ends, printed against the
known global minimum (Wales & Doye, J. Phys. Chem. A 101, 5111 (1997)): LJ5 has one
minimum, the trigonal bipyramid; LJ7 has several, the pentagonal bipyramid lowest, so a start
may lawfully end in another one, and the true relaxation from the same start says which.

Writes OUT/results.json (settings, training history, errors, every relaxation) and
OUT/loss_curve.svg (training and validation loss per epoch), both atomically.

Run: python examples/train_potential_and_relax.py [--fast] [--out train_potential_out]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx

import fitting
from fitting.energies import LennardJones
from opifex.geometry import MolecularGeometry
from opifex.neural.operators.graph import GraphNeuralOperator

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))  # the examples' helpers
from _results import write_json
from _svg import line_chart

jax.config.update("jax_enable_x64", True)

# Lennard-Jones global minima, epsilon = sigma = 1 (Wales & Doye 1997)
LJ_MINIMA = {5: -9.103852, 7: -16.505384}
SETTINGS = {
    "fast": {"atoms": 5, "configs": 256, "hidden": 16, "epochs": 60, "batch": 16, "starts": 4},
    "full": {"atoms": 7, "configs": 1024, "hidden": 32, "epochs": 100, "batch": 32, "starts": 16},
}
AT_MINIMUM = 0.01  # epsilon: a relaxation "reached" a minimum this close to its energy


def train(s: dict, seed: int):
    """Dataset, model and `train_operator` run for the settings `s`."""
    data = fitting.lj_cluster_dataset(s["configs"], s["atoms"], seed)
    train_set, val = data.split(0.2, seed + 1)
    operator = GraphNeuralOperator(
        1, s["hidden"], 2, 8, nnx.Rngs(seed), out_dim=1, kernel_hidden=(s["hidden"],),
        param_dtype=jnp.float64,
    )  # fmt: skip
    steps = s["epochs"] * (len(train_set) // s["batch"])
    optimizer = optax.adam(optax.cosine_decay_schedule(5e-3, steps, alpha=0.01))
    result = fitting.train_operator(
        operator, train_set, validation=val, optimizer=optimizer, epochs=s["epochs"],
        batch_size=s["batch"], key=seed, progress=sys.stderr.isatty(),
    )  # fmt: skip
    return train_set, val, result


def relax_both(model, starts: np.ndarray):
    """Relax every start with the trained and with the true potential (same settings)."""
    lj = LennardJones()
    mol = MolecularGeometry(["Ar"] * starts.shape[1], jnp.asarray(starts[0]))
    # FIRE: its compiled loop is about half the LBFGS one's compile time, which dominates here
    options = {"solver": fitting.FIRE(), "fmax": 1e-3, "max_steps": 2000}
    learned = fitting.relax_batch(mol, jnp.asarray(starts), model, **options)
    true = fitting.relax_batch(mol, jnp.asarray(starts), lj, **options)
    true_at_learned = np.asarray(jax.vmap(lj)(jnp.asarray(learned.positions)))
    return learned, true, true_at_learned


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="LJ5, small model (seconds)")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("train_potential_out"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    s = SETTINGS["fast" if args.fast else "full"]
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    train_set, val, result = train(s, args.seed)
    model = result.model
    h = result.history
    rmse = h["val_force_rmse"][result.best_epoch]
    trivial = float(jnp.sqrt(jnp.mean(val.forces**2)))  # the F = 0 predictor
    print(
        f"LJ{s['atoms']}: {len(train_set)} training / {len(val)} validation clusters, "
        f"{result.epochs_run} epochs, compile {result.compile_time:.1f} s, "
        f"train {result.train_time:.1f} s ({result.steps_per_second:.0f} steps/s)"
    )
    print(f"held-out force RMSE {rmse:.3f} (trivial {trivial:.3f}, ratio {rmse / trivial:.3f})")

    starts = np.asarray(val.positions[: s["starts"]])
    learned, true, true_at_learned = relax_both(model, starts)
    e_min = LJ_MINIMA[s["atoms"]]
    true_e = np.asarray(true.energy)
    print(f"\n{'start':>5s} {'true E at learned min':>22s} {'true relax E':>13s}  global min")
    rows = []
    for i in range(len(starts)):
        print(f"{i:5d} {true_at_learned[i]:22.6f} {true_e[i]:13.6f}  {e_min}")
        rows.append(
            {
                "start": i,
                "learned_success": bool(learned.success[i]),
                "learned_steps": int(learned.steps[i]),
                "learned_energy": float(learned.energy[i]),
                "true_energy_at_learned_minimum": float(true_at_learned[i]),
                "true_relax_success": bool(true.success[i]),
                "true_relax_energy": float(true_e[i]),
            }
        )
    gap = np.abs(true_at_learned - true_e)
    summary = {
        "force_rmse": rmse,
        "trivial_force_rmse": trivial,
        "force_rmse_ratio": rmse / trivial,
        "global_minimum": e_min,
        "learned_at_global_minimum": int(np.sum(np.abs(true_at_learned - e_min) < AT_MINIMUM)),
        "true_at_global_minimum": int(np.sum(np.abs(true_e - e_min) < AT_MINIMUM)),
        "same_minimum_as_true_relax": int(np.sum(gap < AT_MINIMUM)),
        "max_energy_gap_to_true_relax": float(gap.max()),
        "starts": len(starts),
    }
    print(
        f"\nlearned potential: {summary['same_minimum_as_true_relax']} of {len(starts)} "
        f"relaxations end where the true one from the same start does (within {AT_MINIMUM}); "
        f"{summary['learned_at_global_minimum']} at the global minimum "
        f"(true potential: {summary['true_at_global_minimum']})"
    )
    epochs = list(range(1, result.epochs_run + 1))
    line_chart(
        args.out / "loss_curve.svg",
        {"train loss": (epochs, h["train_loss"]), "validation loss": (epochs, h["val_loss"])},
        x_label="epoch",
        y_label="energy + force loss",
        log_y=True,
        title=f"GNO potential on LJ{s['atoms']} clusters",
        vlines={"best": result.best_epoch + 1},
    )
    payload = {
        "settings": s,
        "seed": args.seed,
        "summary": summary,
        "relaxations": rows,
        "history": h,
        "best_epoch": result.best_epoch,
        "compile_s": result.compile_time,
        "train_s": result.train_time,
        "total_s": time.perf_counter() - t0,
    }
    write_json(args.out / "results.json", payload)
    print(f"wrote {args.out / 'results.json'} and {args.out / 'loss_curve.svg'}")
    return payload


if __name__ == "__main__":
    main()
