"""The pipelines behind `opifex-fit fit-shape`, `relax` and `train`.

Each `run_*` takes the parsed command-line namespace, reads and checks its inputs (raising
`CliError` with one line for anything malformed), runs the library call, prints a short
report on stdout, writes its outputs atomically into the output folder and returns the exit
status (0 when the solver succeeded, 1 when it ran but did not converge).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._cli_io import (
    CliError,
    check_keys,
    one_line,
    progress,
    read_config,
    read_points,
    write_json,
)
from ._cli_model import ModelFile
from ._cli_plot import lines, loss_curves, scatter

# ---------------------------------------------------------------- fit-shape


def _match_dim(points: np.ndarray, dim: int, path: Path) -> np.ndarray:
    if points.shape[1] == dim:
        return points
    if dim == 2 and points.shape[1] == 3 and np.all(points[:, 2] == 0.0):
        return points[:, :2]  # a planar cloud stored with z = 0 (PLY and XYZ are 3D)
    raise CliError(
        f"{path}: the points are {points.shape[1]}-D but the model is {dim}-D "
        f"(expected {dim} coordinates per point)"
    )


def run_fit_shape(args: argparse.Namespace) -> int:
    """`opifex-fit fit-shape POINTS MODEL`: fit the model's parameters to the points."""
    from ._fit import fit_shape
    from ._multistart import fit_multistart

    model = ModelFile(read_config(args.model, "model file"), str(args.model))
    points = _match_dim(read_points(args.points), model.dim, Path(args.points))
    constraints = model.constraints()
    if not any(not p.fixed for p in model.parameters):
        raise CliError(f"{args.model}: every parameter is fixed: nothing to fit")
    options: dict[str, Any] = {
        "params": model.fit_mask(),
        "constraints": constraints,
        "loss": args.loss,
        "loss_scale": args.loss_scale,
        "max_steps": args.max_steps,
    }
    progress(f"fitting {len(model.parameters)} parameters to {len(points)} points")
    data = jnp.asarray(points)
    try:
        if args.starts > 1:
            result = fit_multistart(
                model.geometry,
                data,
                jax.random.PRNGKey(args.seed),
                n_starts=args.starts,
                perturbation=args.perturbation,
                **options,
            )
        else:
            result = fit_shape(model.geometry, data, **options)
    except ValueError as err:
        raise CliError(f"{args.model}: {one_line(err)}") from None
    residuals = np.asarray(result.residuals)
    initial, fitted = model.values(model.geometry), model.values(result.geometry)
    report = {
        "points": str(args.points),
        "model": str(args.model),
        "n_points": len(points),
        "dim": model.dim,
        "success": bool(result.success),
        "message": result.message,
        "steps": int(result.steps),
        "cost": float(result.cost),
        "residual_rms": float(np.sqrt(np.mean(residuals**2))),
        "mean_abs_distance": float(result.mean_abs_distance),
        "max_abs_distance": float(result.max_abs_distance),
        "chamfer": float(result.chamfer),
        "compile_s": float(result.compile_time),
        "solve_s": float(result.solve_time),
        "loss": args.loss,
        "starts": args.starts,
        "undetermined": list(result.identifiability.undetermined),
        "parameters": {
            p.label: {"initial": initial[p.label], "fitted": fitted[p.label], "fixed": p.fixed}
            for p in model.parameters
        },
    }
    out = Path(args.out)
    files = [
        write_json(out / "fitted_model.json", model.to_spec(result.geometry)),
        write_json(out / "fit_report.json", report),
    ]
    if not args.no_plot:
        key = jax.random.PRNGKey(0)
        files.append(
            scatter(
                out / "fit",
                points,
                [
                    ("initial", np.asarray(model.geometry.sample_boundary(2000, key))),
                    ("fitted", np.asarray(result.geometry.sample_boundary(2000, key))),
                ],
                title=f"fit-shape: {Path(args.points).name}",
            )
        )
    print(f"fit-shape: {result.message}; {result.steps} steps")
    print(f"  {'parameter':<28s} {'initial':>34s} {'fitted':>34s}")
    for p in model.parameters:
        tag = " (fixed)" if p.fixed else ""
        print(
            f"  {p.label + tag:<28s} {_short(initial[p.label]):>34s} {_short(fitted[p.label]):>34s}"
        )
    print(
        f"  residual RMS {report['residual_rms']:.3e}, max |d| {report['max_abs_distance']:.3e}, "
        f"chamfer {report['chamfer']:.3e}; compile {result.compile_time:.2f} s, "
        f"solve {result.solve_time * 1e3:.1f} ms"
    )
    if report["undetermined"]:
        print(f"  not determined by the data: {', '.join(report['undetermined'])}")
    print("wrote " + ", ".join(str(f) for f in files))
    return 0 if result.success else 1


def _short(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    flat = np.ravel(np.asarray(value, dtype=float))
    text = "[" + ", ".join(f"{v:.4g}" for v in flat[:4]) + (", ...]" if flat.size > 4 else "]")
    return text


# ---------------------------------------------------------------- relax


def _energy(args: argparse.Namespace):
    from .energies import LennardJones, Morse

    try:
        if args.energy == "lj":
            return LennardJones(epsilon=args.epsilon, sigma=args.sigma, cutoff=args.cutoff)
        return Morse(D_e=args.morse_de, a=args.morse_a, r_e=args.morse_re, cutoff=args.cutoff)
    except ValueError as err:
        raise CliError(f"--energy {args.energy}: {one_line(err)}") from None


def _fmax_per_step(energy, positions: np.ndarray, cell, fixed) -> list[float] | None:
    """The largest per-atom force norm at every iterate (fixed atoms feel none).

    Only for runs whose constraints are at most `FixAtoms`: a wall's projection of the
    forces is the solver's, not recomputed here.  None if the energy needs a neighbour graph
    (a periodic cell narrower than the cutoff).
    """
    try:
        grads = jax.jit(jax.vmap(jax.grad(lambda x: energy(x, cell))))(jnp.asarray(positions))
    except ValueError:
        return None
    norms = np.linalg.norm(np.asarray(grads, dtype=np.float64), axis=-1)
    if fixed:
        norms[:, fixed] = 0.0
    return norms.max(axis=1).tolist()


# a calculator's results that an input file (ASE's, with a SinglePointCalculator) may carry:
# they describe the input structure, not the relaxed one, so relaxed.xyz does not repeat them
# ("energy" and the "forces" column are replaced by the relaxed values)
_STALE_INFO = ("free_energy", "stress", "virial", "dipole", "magmom")
_STALE_ARRAYS = ("energies", "stresses", "magmoms", "charge", "charges")


def _periodicity(cell, info: dict) -> tuple[list[bool], str]:
    """The structure's pbc flags and a sentence for the report."""
    if cell is None:
        flags = [bool(p) for p in info.get("pbc", (False, False, False))]
        box = "; its Lattice is kept as a box in the output" if "lattice" in info else ""
        return flags, f'open system, no periodic axis (pbc="F F F"{box})'
    flags = [bool(p) for p in cell.pbc]
    text = " ".join("T" if p else "F" for p in flags)
    periodic = [f"a{k + 1}" for k in range(3) if flags[k]]
    kind = {3: "fully periodic", 2: "slab", 1: "wire"}[len(periodic)]
    open_axes = [f"a{k + 1}" for k in range(3) if not flags[k]]
    tail = f", open along {' '.join(open_axes)}" if open_axes else ""
    return flags, f'{kind}: periodic along {" ".join(periodic)}{tail} (pbc="{text}")'


def run_relax(args: argparse.Namespace) -> int:
    """`opifex-fit relax STRUCTURE`: relax an XYZ structure, write it and a log."""
    from opifex.geometry import Sphere
    from opifex.geometry.molecular import read_xyz, write_xyz

    from ._relax import relax
    from ._relax_solvers import FIRE, LBFGS
    from .constraints import FixAtoms, KeepInside

    path = Path(args.structure)
    if path.suffix.lower() not in (".xyz", ".extxyz"):
        raise CliError(f"{path}: expected an XYZ / extended XYZ file (.xyz or .extxyz)")
    if not path.is_file():
        raise CliError(f"{path}: structure file not found")
    try:
        molecule, cell, info = read_xyz(path, index=args.frame)
    except (ValueError, IndexError) as err:
        text = one_line(err)  # read_xyz's messages start with "file:line:"
        raise CliError(text if str(path) in text else f"{path}: {text}") from None
    energy = _energy(args)
    pbc, periodicity = _periodicity(cell, info)
    x0 = np.asarray(molecule.positions, dtype=np.float64)
    constraints = []
    if args.fix:
        bad = [i for i in args.fix if not 0 <= i < len(x0)]
        if bad:
            raise CliError(f"--fix: atom index {bad[0]} is outside 0..{len(x0) - 1}")
        constraints.append(FixAtoms(args.fix))
    sphere = None
    if args.inside_sphere is not None:
        if not args.inside_sphere > 0:
            raise CliError(f"--inside-sphere: expected a positive radius, got {args.inside_sphere}")
        center = x0.mean(axis=0) if args.sphere_center is None else np.asarray(args.sphere_center)
        sphere = Sphere(center=jnp.asarray(center), radius=args.inside_sphere)
        constraints.append(KeepInside(sphere, margin=args.margin))
    solver = FIRE() if args.solver == "fire" else LBFGS()
    progress(
        f"relaxing {len(x0)} atoms ({args.energy}, {args.solver}, fmax {args.fmax}; {periodicity})"
    )
    try:
        result = relax(
            molecule,
            energy,
            constraints=constraints,
            cell=cell,
            solver=solver,
            fmax=args.fmax,
            max_steps=args.max_steps,
            trajectory=True,
        )
    except ValueError as err:
        raise CliError(f"{path}: {one_line(err)}") from None
    energies = np.asarray(result.trajectory.energies, dtype=np.float64)
    e0 = float(energies[0])  # at the start projected onto the constraints
    positions = np.asarray(result.positions, dtype=np.float64)
    summary = {
        "structure": str(path),
        "n_atoms": len(x0),
        "pbc": pbc,
        "periodicity": periodicity,
        "energy_term": repr(energy).split("(")[0],
        "solver": args.solver,
        "fmax_target": args.fmax,
        "success": bool(result.success),
        "message": result.message,
        "steps": int(result.steps),
        "initial_energy": e0,
        "final_energy": float(result.energy),
        "final_fmax": float(result.fmax),
        "violations": {k: float(v) for k, v in result.violations.items()},
        "constraint_tol": float(result.constraint_tol),
        "compile_s": float(result.compile_time),
        "solve_s": float(result.solve_time),
        "max_displacement": float(np.max(np.linalg.norm(positions - x0, axis=1))),
    }
    if sphere is not None:
        radii = np.linalg.norm(positions - np.asarray(sphere.center), axis=1)
        summary["sphere"] = {
            "center": np.asarray(sphere.center).tolist(),
            "radius": args.inside_sphere,
            "margin": args.margin,
            "largest_atom_radius": float(radii.max()),
        }
    out = Path(args.out)
    # the input's Lattice and pbc travel with the cell (or, for an open system, with
    # info["lattice"] / info["pbc"]), so relaxed.xyz has the same header cell as the input
    keep = {k: v for k, v in info.items() if k not in ("comment", *_STALE_INFO)}
    if "arrays" in keep:
        keep["arrays"] = {k: v for k, v in keep["arrays"].items() if k not in _STALE_ARRAYS}
    xyz_info = {
        **keep,
        "energy": float(result.energy),
        "fmax": float(result.fmax),
        "steps": int(result.steps),
        "converged": bool(result.success),
    }
    relaxed = out / "relaxed.xyz"
    out.mkdir(parents=True, exist_ok=True)
    log = {**summary, "energies": energies.tolist()}
    finite = np.all(np.isfinite(positions)) and np.isfinite(float(result.energy))
    if not finite:  # no structure to write: keep the log (non-finite values become null)
        written = write_json(out / "relax_log.json", log)
        raise CliError(
            f"{path}: non-finite energy after {int(result.steps)} steps (the relaxation blew "
            f"up; overlapping atoms?); wrote {written}"
        )
    forces = np.asarray(result.forces, dtype=np.float64)
    write_xyz(relaxed, result.molecule, cell=cell, info=xyz_info, arrays={"forces": forces})
    if sphere is None:
        log["fmax_per_step"] = _fmax_per_step(energy, result.trajectory.positions, cell, args.fix)
    files = [relaxed, write_json(out / "relax_log.json", log)]
    if not args.no_plot:
        files.append(
            lines(
                out / "relax_energy",
                {"energy": (np.arange(len(energies)), energies)},
                x_label="step",
                y_label="energy",
                title=f"relax: {path.name}",
            )
        )
    print(f"relax: {result.message}")
    print(f"  {periodicity}")
    print(f"  energy {e0:.8f} -> {result.energy:.8f} in {result.steps} steps")
    for name, value in summary["violations"].items():
        print(f"  constraint {name}: violation {value:.3g} (tolerance {result.constraint_tol:.3g})")
    print("wrote " + ", ".join(str(f) for f in files))
    return 0 if result.success else 1


# ---------------------------------------------------------------- train

TRAIN_SECTIONS = {"dataset", "model", "training", "checkpoint_dir"}
DATASET_KEYS = {
    "lj_cluster": {"kind", "n_configs", "n_atoms", "seed", "noise", "max_steps", "validation"},
    "morse_cluster": {
        "kind",
        "n_configs",
        "n_atoms",
        "seed",
        "noise",
        "max_steps",
        "validation",
        "D_e",
        "a",
        "r_e",
    },
    "mesh_field": {"kind", "n_samples", "seed", "resolution", "n_modes", "validation"},
}
MODEL_KEYS = {"hidden", "layers", "n_basis", "kernel_hidden", "seed"}
TRAINING_KEYS = {
    "epochs",
    "batch_size",
    "learning_rate",
    "seed",
    "early_stopping",
    "checkpoint_every",
}
DEFAULT_TRAIN = {
    "dataset": {"kind": "lj_cluster", "n_configs": 256, "n_atoms": 5, "seed": 0, "validation": 0.2},
    "model": {"hidden": 16, "layers": 2, "n_basis": 8, "kernel_hidden": [16], "seed": 0},
    "training": {"epochs": 40, "batch_size": 16, "learning_rate": 5e-3, "seed": 0},
}


def _integer(section: dict, key: str, where: str, minimum: int = 1) -> int:
    value = section[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise CliError(f"{where}.{key}: expected an integer >= {minimum}, got {value!r}")
    return value


def _number(section: dict, key: str, where: str, positive: bool = True) -> float:
    value = section[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise CliError(f"{where}.{key}: expected a number, got {value!r}")
    if positive and value <= 0:
        raise CliError(f"{where}.{key}: expected a positive number, got {value!r}")
    return float(value)


def train_config(raw: dict, source: str) -> dict:
    """The train config with defaults filled in and every value checked (one-line errors)."""
    check_keys(raw, TRAIN_SECTIONS, source)
    cfg: dict[str, Any] = {}
    for name in ("dataset", "model", "training"):
        section = raw.get(name, {})
        if not isinstance(section, dict):
            raise CliError(f"{source}: {name}: expected a mapping, got {type(section).__name__}")
        cfg[name] = {**DEFAULT_TRAIN[name], **section}
    ds = cfg["dataset"]
    kind = ds["kind"]
    if kind not in DATASET_KEYS:
        raise CliError(
            f"{source}: dataset.kind: unknown dataset {kind!r}; expected one of "
            f"{', '.join(DATASET_KEYS)}"
        )
    if kind == "mesh_field":
        ds.pop("n_configs", None)
        ds.pop("n_atoms", None)
        ds.setdefault("n_samples", 32)
    check_keys(ds, DATASET_KEYS[kind], f"{source}: dataset")
    check_keys(cfg["model"], MODEL_KEYS, f"{source}: model")
    check_keys(cfg["training"], TRAINING_KEYS, f"{source}: training")
    where = f"{source}: dataset"
    for key in ("n_configs", "n_samples", "max_steps", "resolution", "n_modes"):
        if key in ds:
            _integer(ds, key, where)
    if "n_atoms" in ds:
        _integer(ds, "n_atoms", where, minimum=2)
    for key in ("noise", "D_e", "a", "r_e"):
        if key in ds:
            _number(ds, key, where)
    _integer(ds, "seed", where, minimum=0)
    fraction = _number(ds, "validation", where)
    if not fraction < 1:
        raise CliError(f"{where}.validation: expected a fraction in (0, 1), got {fraction}")
    m = cfg["model"]
    for key in ("hidden", "layers", "n_basis"):
        _integer(m, key, f"{source}: model")
    _integer(m, "seed", f"{source}: model", minimum=0)
    widths = m["kernel_hidden"]
    if not (
        isinstance(widths, list) and widths and all(isinstance(w, int) and w > 0 for w in widths)
    ):
        raise CliError(f"{source}: model.kernel_hidden: expected a list of positive integers")
    t = cfg["training"]
    for key in ("epochs", "batch_size"):
        _integer(t, key, f"{source}: training")
    _integer(t, "seed", f"{source}: training", minimum=0)
    _number(t, "learning_rate", f"{source}: training")
    if t.get("early_stopping") is not None:
        _integer(t, "early_stopping", f"{source}: training")
    if "checkpoint_every" in t:
        _integer(t, "checkpoint_every", f"{source}: training")
    cfg["checkpoint_dir"] = raw.get("checkpoint_dir")
    if cfg["checkpoint_dir"] is not None and not isinstance(cfg["checkpoint_dir"], str):
        raise CliError(f"{source}: checkpoint_dir: expected a folder name (a string)")
    return cfg


def build_training(cfg: dict):
    """(dataset, model, loss name) for a checked config."""
    from flax import nnx

    from opifex.neural.operators.graph import GraphNeuralOperator

    from ._datasets import lj_cluster_dataset, mesh_field_dataset
    from .energies import Morse

    ds, m = cfg["dataset"], cfg["model"]
    dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    if ds["kind"] == "mesh_field":
        extra = {k: ds[k] for k in ("resolution", "n_modes") if k in ds}
        data = mesh_field_dataset(ds["n_samples"], ds["seed"], **extra)
        node_dim, edge_dim, loss = 2, int(data.edge_features.shape[-1]), "field"
    else:
        extra = {k: ds[k] for k in ("noise", "max_steps") if k in ds}
        if ds["kind"] == "morse_cluster":
            morse = Morse(D_e=ds.get("D_e", 1.0), a=ds.get("a", 6.0), r_e=ds.get("r_e", 1.0))
            extra.update(energy=morse, spacing=float(ds.get("r_e", 1.0)))
        data = lj_cluster_dataset(ds["n_configs"], ds["n_atoms"], ds["seed"], **extra)
        node_dim, edge_dim, loss = 1, m["n_basis"], "energy_forces"
    operator = GraphNeuralOperator(
        node_dim,
        m["hidden"],
        m["layers"],
        edge_dim,
        nnx.Rngs(m["seed"]),
        out_dim=1,
        kernel_hidden=tuple(m["kernel_hidden"]),
        param_dtype=dtype,
    )
    return data, operator, loss


def _flat(tree: Any, prefix: str = "") -> dict[str, Any]:
    """{"a.b": leaf} for a nested dict (lists are leaves)."""
    if not isinstance(tree, dict):
        return {prefix: tree}
    out: dict[str, Any] = {}
    for k, v in tree.items():
        out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def _resume_changes(args: argparse.Namespace, out: Path, cfg: dict) -> list[str]:
    """The config keys that differ from the run being resumed (OUT/config.json).

    A checkpoint continued under another configuration would mix two runs in one history
    (another dataset seed trains on other data; other epochs change the schedule), so
    `--resume` refuses it unless `--resume-changed` says so explicitly.
    """
    saved_path = out / "config.json"
    if not args.resume or not (out / "last.ckpt").exists() or not saved_path.exists():
        if getattr(args, "resume_changed", False) and not args.resume:
            raise CliError("--resume-changed: only meaningful with --resume")
        return []
    try:
        saved = json.loads(saved_path.read_text())
    except (OSError, ValueError) as err:
        raise CliError(f"{saved_path}: cannot read the saved config to resume: {err}") from None
    before, now = _flat(saved), _flat(json.loads(json.dumps(cfg)))
    changed = sorted(k for k in before.keys() | now.keys() if before.get(k) != now.get(k))
    changed = [k for k in changed if k != "checkpoint_dir"]  # --out may move the folder
    if changed and not args.resume_changed:
        shown = ", ".join(
            f"{k} ({before.get(k, 'unset')!r} -> {now.get(k, 'unset')!r})" for k in changed[:6]
        )
        more = f" and {len(changed) - 6} more" if len(changed) > 6 else ""
        raise CliError(
            f"{saved_path}: cannot resume, the config changed: {shown}{more}; pass "
            "--resume-changed to continue anyway, or train into a new --out"
        )
    return changed


def run_train(args: argparse.Namespace) -> int:
    """`opifex-fit train CONFIG`: train a graph operator, write checkpoints and history."""
    import optax

    from ._train import train_operator

    cfg = train_config(read_config(args.config, "config file"), str(args.config))
    out = Path(args.out or cfg["checkpoint_dir"] or "opifex_train_out")
    ds, t = cfg["dataset"], cfg["training"]
    progress(f"building the {ds['kind']} dataset")
    try:
        data, operator, loss = build_training(cfg)
        train_set, val = data.split(ds["validation"], ds["seed"] + 1)
    except ValueError as err:
        raise CliError(f"{args.config}: {one_line(err)}") from None
    if t["batch_size"] > len(train_set):
        raise CliError(
            f"{args.config}: training.batch_size {t['batch_size']} exceeds the "
            f"{len(train_set)} training samples"
        )
    steps = t["epochs"] * (len(train_set) // t["batch_size"])
    optimizer = optax.adam(optax.cosine_decay_schedule(t["learning_rate"], steps, alpha=0.01))
    changes = _resume_changes(args, out, cfg)
    resuming = args.resume and (out / "last.ckpt").exists()
    if not resuming:  # what produced the checkpoints, beside them
        write_json(out / "config.json", cfg)
    progress(f"training on {len(train_set)} samples, validating on {len(val)}")
    started = time.perf_counter()
    try:
        result = train_operator(
            operator,
            train_set,
            loss=loss,
            validation=val,
            optimizer=optimizer,
            epochs=t["epochs"],
            batch_size=t["batch_size"],
            key=t["seed"],
            early_stopping=t.get("early_stopping"),
            checkpoint_dir=out,
            checkpoint_every=t.get("checkpoint_every", 1),
            resume=args.resume,
            progress=not args.quiet,
        )
    except ValueError as err:
        raise CliError(f"{args.config}: {one_line(err)}") from None
    h = result.history
    report: dict[str, Any] = {
        "config": str(args.config),
        "dataset": ds["kind"],
        "n_train": len(train_set),
        "n_validation": len(val),
        "epochs_run": result.epochs_run,
        "best_epoch": result.best_epoch,
        "best_loss": result.best_loss,
        "stop_reason": result.stop_reason,
        "compile_s": result.compile_time,
        "train_s": result.train_time,
        "wall_s": time.perf_counter() - started,
        "best_checkpoint": str(result.best_checkpoint),
        "last_checkpoint": str(result.last_checkpoint),
    }
    if changes:  # the checkpoint accepted the changed config: it describes the run now
        report["resumed_with_changes"] = changes
        write_json(out / "config.json", cfg)
    if loss == "energy_forces":
        trivial = float(jnp.sqrt(jnp.mean(val.forces**2)))  # the F = 0 predictor
        rmse = h["val_force_rmse"][result.best_epoch]
        report.update(
            val_force_rmse=rmse, trivial_force_rmse=trivial, force_rmse_ratio=rmse / trivial
        )
        summary = (
            f"held-out force RMSE {rmse:.4g} (F = 0 baseline {trivial:.4g}, "
            f"ratio {rmse / trivial:.3f})"
        )
    else:
        rel = h["val_relative_l2"][result.best_epoch]
        report.update(val_relative_l2=rel)
        summary = f"held-out relative L2 error {rel:.4g}"
    files = [
        write_json(out / "history.json", h),
        write_json(out / "train_report.json", report),
    ]
    if not args.no_plot:
        files.append(loss_curves(out / "loss", h, y_label="loss", title=f"train: {ds['kind']}"))
    print(
        f"train: {result.epochs_run} epochs ({result.stop_reason}), best epoch "
        f"{result.best_epoch + 1}, compile {result.compile_time:.1f} s, "
        f"train {result.train_time:.1f} s"
    )
    print(f"  {summary}")
    print(
        f"wrote {result.best_checkpoint}, {result.last_checkpoint}, " + ", ".join(map(str, files))
    )
    return 0 if math.isfinite(result.best_loss) else 1
