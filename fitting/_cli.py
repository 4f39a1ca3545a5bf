"""The `opifex-fit` command line: argument parsing, dispatch and one-line errors.

Subcommands: `demo` (the built-in demonstration), `fit-shape` (point cloud + CSG model file
to fitted parameters), `relax` (XYZ structure to relaxed structure) and `train` (config to a
trained graph-operator checkpoint).  Every subcommand's ``--help`` lists its options.

Errors from user input (a missing or malformed file, a bad value) are printed as one line,
``opifex-fit: error: <file or option>: <what was expected>``, with exit status 2; set
``OPIFEX_DEBUG=1`` to get the traceback instead.  A run that completes but whose solver did
not converge exits with status 1.  Computation is in float64 unless ``--float32`` is given.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from ._cli_io import CliError, one_line

PROG = "opifex-fit"

_MODEL_EPILOG = """\
POINTS: .npy (an (n, 2) or (n, 3) array), .csv (comma-separated, optional header naming
x, y, z), .xyz (molecular XYZ, or plain "x y [z]" rows) or .ply (ASCII or binary; the vertex
x, y, z).  The points are samples of the shape's surface (its zero level set).

MODEL (JSON, or YAML when pyyaml is installed): a tree of nodes,
  shape node  {"shape": NAME, PARAM: value, ..., "fixed": [names] | true,
               "bounds": {PARAM: [lower, upper]}}
  op node     {"op": "union" | "intersection" | "difference", "a": node, "b": node}
              {"op": "union" | "intersection" | "difference", "children": [node, ...]}
              {"op": "smooth_union" | "smooth_intersection" | "smooth_difference",
               "a": node, "b": node, "k": blend radius (held fixed)}
              {"op": "posed", "shape": node, "rotation": angle | rotation vector | matrix,
               "translation": [...]}
              {"op": "scaled", "shape": node, "factor": s}
shapes and parameters:
  circle center radius        rectangle center width height     ellipse center semi_axes
  polygon vertices            capsule start end radius          sphere center radius
  box center size             cylinder center radius height [axis]
  torus center major_radius minor_radius [axis]
Sizes are kept positive unless bounded; "fixed": true on an op node fixes everything below.

example:
  {"op": "difference",
   "a": {"shape": "circle", "center": [0, 0], "radius": 1.5},
   "b": {"shape": "circle", "center": [0, 0], "radius": 0.5, "fixed": ["center"]}}

OUTPUT (in --out): fitted_model.json (the model with fitted values: a model file for the
next fit), fit_report.json (residual RMS, steps, success, timings, each parameter's initial
and fitted value) and fit.png (fit.svg without matplotlib).
"""

_RELAX_EPILOG = """\
STRUCTURE: an XYZ or extended XYZ file (a Lattice= header with its pbc flags, default T T T,
makes the system periodic along those axes; pbc="F F F" is an open system).
OUTPUT (in --out): relaxed.xyz (extended XYZ with energy, fmax, steps, converged and a forces
column), relax_log.json (the energy at every step, the largest atom force at every step
unless a wall constrains the atoms, and the run summary: start and final energy, final
fmax, constraint violations, timings) and relax_energy.png (.svg).
Units are those of the energy's parameters (Lennard-Jones defaults epsilon = sigma = 1).
"""

_TRAIN_EPILOG = """\
CONFIG (JSON or YAML), every section optional (defaults shown):
  {"dataset": {"kind": "lj_cluster", "n_configs": 256, "n_atoms": 5, "seed": 0,
               "validation": 0.2, "noise": 0.05, "max_steps": 120},
   "model": {"hidden": 16, "layers": 2, "n_basis": 8, "kernel_hidden": [16], "seed": 0},
   "training": {"epochs": 40, "batch_size": 16, "learning_rate": 0.005, "seed": 0,
                "early_stopping": null, "checkpoint_every": 1},
   "checkpoint_dir": "opifex_train_out"}
dataset kinds: lj_cluster (Lennard-Jones clusters, energies and forces), morse_cluster
(the same with a Morse pair; keys D_e, a, r_e), mesh_field (Poisson fields on a plate with a
hole; keys n_samples, resolution, n_modes).  The model is a graph neural operator (a
GNOEnergy potential for the cluster kinds).  Adam with a cosine-decayed learning rate.
OUTPUT (in --out, else checkpoint_dir): best.eqx (best weights), last.ckpt (full state, for
--resume), config.json, history.json (per-epoch losses and metrics), train_report.json
(held-out error against the trivial baseline) and loss.png (.svg).
"""


class _Parser(argparse.ArgumentParser):
    """argparse with the command line's error contract: one line on stderr, exit status 2
    (argparse's default prints the whole usage block first)."""

    def error(self, message: str):
        self.exit(2, f"opifex-fit: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of `opifex-fit` (all subcommands)."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--no-plot", action="store_true", help="write no plot (only the JSON/XYZ outputs)"
    )
    common.add_argument(
        "--float32", action="store_true", help="compute in float32 (default float64)"
    )
    parser = _Parser(
        prog=PROG,
        description="opifex geometry and differentiable fitting: demo and pipelines",
        epilog="Run 'opifex-fit COMMAND --help' for each command's options.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    fmt = argparse.RawDescriptionHelpFormatter

    demo = sub.add_parser(
        "demo",
        parents=[common],
        help="built-in demonstration on generated data (no download)",
        description=(
            "Exact-geometry checks, a CSG fit to a noisy point cloud, an LJ13 relaxation "
            "inside a sphere and a small graph-operator potential trained on LJ5 clusters; "
            "every number printed beside its truth."
        ),
    )
    demo.add_argument("--fast", action="store_true", help="small sizes (well under a minute)")
    demo.add_argument(
        "--points",
        type=int,
        default=None,
        help="points per measurement (default 100000, fast 4000)",
    )
    demo.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    demo.add_argument(
        "--out", default="opifex_demo_out", help="output folder (default opifex_demo_out)"
    )

    fit = sub.add_parser(
        "fit-shape",
        parents=[common],
        help="fit a CSG model file to a point cloud",
        description="Fit the parameters of a CSG model (JSON/YAML) to surface points.",
        epilog=_MODEL_EPILOG,
        formatter_class=fmt,
    )
    fit.add_argument("points", help="point cloud: .npy, .csv, .xyz or .ply")
    fit.add_argument("model", help="model file: .json, .yaml or .yml (schema below)")
    fit.add_argument(
        "--out", default="opifex_fit_out", help="output folder (default opifex_fit_out)"
    )
    fit.add_argument(
        "--loss",
        default="linear",
        choices=["linear", "huber", "soft_l1", "cauchy", "arctan"],
        help="robust loss on the distances (default linear; cauchy/huber for outliers)",
    )
    fit.add_argument(
        "--loss-scale",
        type=float,
        default=1.0,
        help="distance where the robust loss starts to down-weight (about the noise; default 1)",
    )
    fit.add_argument(
        "--max-steps", type=int, default=200, help="Levenberg-Marquardt step budget (default 200)"
    )
    fit.add_argument(
        "--starts",
        type=int,
        default=1,
        help="solve from this many perturbed starts at once and keep the best (default 1)",
    )
    fit.add_argument(
        "--perturbation",
        type=float,
        default=0.1,
        help="standard deviation of the start perturbations, unconstrained units (default 0.1)",
    )
    fit.add_argument("--seed", type=int, default=0, help="seed of the perturbations (default 0)")

    rel = sub.add_parser(
        "relax",
        parents=[common],
        help="relax an XYZ structure (optionally inside a sphere)",
        description="Relax atomic positions to a local energy minimum.",
        epilog=_RELAX_EPILOG,
        formatter_class=fmt,
    )
    rel.add_argument("structure", help="XYZ / extended XYZ file")
    rel.add_argument(
        "--out", default="opifex_relax_out", help="output folder (default opifex_relax_out)"
    )
    rel.add_argument(
        "--frame", type=int, default=0, help="frame of a multi-frame file (default 0; -1 the last)"
    )
    rel.add_argument(
        "--energy", choices=["lj", "morse"], default="lj", help="pair energy (default lj)"
    )
    rel.add_argument(
        "--epsilon", type=float, default=1.0, help="Lennard-Jones well depth (default 1)"
    )
    rel.add_argument("--sigma", type=float, default=1.0, help="Lennard-Jones size (default 1)")
    rel.add_argument("--morse-de", type=float, default=1.0, help="Morse well depth D_e (default 1)")
    rel.add_argument(
        "--morse-a", type=float, default=6.0, help="Morse width a, 1/length (default 6)"
    )
    rel.add_argument(
        "--morse-re", type=float, default=1.0, help="Morse equilibrium distance (default 1)"
    )
    rel.add_argument(
        "--cutoff",
        type=float,
        default=None,
        help="pair cutoff, energy shifted to 0 there (default none)",
    )
    rel.add_argument(
        "--fmax",
        type=float,
        default=1e-3,
        help="stop when every atom's force is below this (default 1e-3)",
    )
    rel.add_argument("--max-steps", type=int, default=1000, help="step budget (default 1000)")
    rel.add_argument(
        "--solver",
        choices=["fire", "lbfgs"],
        default="fire",
        help="FIRE (robust to rough starts; default) or LBFGS (fewest steps on smooth "
        "energies, walls included)",
    )
    rel.add_argument(
        "--inside-sphere",
        type=float,
        default=None,
        metavar="R",
        help="keep every atom inside a sphere of radius R (an exclusion domain)",
    )
    rel.add_argument(
        "--sphere-center",
        type=float,
        nargs=3,
        default=None,
        metavar=("X", "Y", "Z"),
        help="the sphere's centre (default: the starting structure's centroid)",
    )
    rel.add_argument(
        "--margin",
        type=float,
        default=0.0,
        help="keep atoms this far inside the sphere (default 0)",
    )
    rel.add_argument(
        "--fix", type=int, nargs="+", default=None, metavar="I", help="atom indices held fixed"
    )

    tr = sub.add_parser(
        "train",
        parents=[common],
        help="train a graph operator from a config file",
        description="Train a graph neural operator on a generated dataset; write checkpoints.",
        epilog=_TRAIN_EPILOG,
        formatter_class=fmt,
    )
    tr.add_argument("config", help="config file: .json, .yaml or .yml (keys below)")
    tr.add_argument(
        "--out", default=None, help="checkpoint/output folder (overrides checkpoint_dir)"
    )
    tr.add_argument(
        "--resume",
        action="store_true",
        help="continue from OUT/last.ckpt; refused if the config differs from OUT/config.json",
    )
    tr.add_argument(
        "--resume-changed",
        action="store_true",
        help="with --resume: continue even though the config changed (recorded in "
        "train_report.json as resumed_with_changes)",
    )
    tr.add_argument("--quiet", action="store_true", help="no per-epoch progress line on stderr")
    return parser


def _check_positive(args: argparse.Namespace) -> None:
    """Option values the parser's types cannot check (one line each)."""
    integers = (
        ("points", "max_steps", "starts") if args.command == "demo" else ("max_steps", "starts")
    )
    for name in integers:
        value = getattr(args, name, None)
        if value is not None and value < 1:
            raise CliError(f"--{name.replace('_', '-')}: expected a positive integer, got {value}")
    for name, value in sorted(vars(args).items()):  # every float option, and float lists
        values = value if isinstance(value, list) else [value]
        if any(isinstance(v, float) and not math.isfinite(v) for v in values):
            shown = " ".join(map(str, values))
            raise CliError(f"--{name.replace('_', '-')}: expected finite numbers, got {shown}")
    for name in ("fmax", "loss_scale", "sigma", "morse_a", "morse_re", "cutoff", "inside_sphere"):
        value = getattr(args, name, None)
        if value is not None and not value > 0:
            raise CliError(f"--{name.replace('_', '-')}: expected a positive number, got {value}")
    for name in ("perturbation", "margin"):
        value = getattr(args, name, None)
        if value is not None and not value >= 0:
            raise CliError(f"--{name}: expected a number >= 0, got {value}")


def _dispatch(args: argparse.Namespace) -> int:
    _check_positive(args)
    if getattr(args, "out", None):
        from ._result import remove_stale_temporaries

        remove_stale_temporaries(args.out)  # left by an earlier run killed mid-write
    if args.command == "demo":
        from ._demo import run_demo

        return run_demo(
            n_points=args.points,
            seed=args.seed,
            fast=args.fast,
            out=Path(args.out),
            plots=not args.no_plot,
        )
    from . import _cli_commands as commands

    handler = {
        "fit-shape": commands.run_fit_shape,
        "relax": commands.run_relax,
        "train": commands.run_train,
    }[args.command]
    return handler(args)


def main(argv: Sequence[str] | None = None) -> int:
    """Run `opifex-fit` with `argv` (default `sys.argv[1:]`); return the exit status.

    Usage errors (unknown options) exit through argparse with status 2; input errors print
    one line on stderr and return 2; a non-converged solve returns 1.
    """
    args = build_parser().parse_args(argv)
    import jax

    was_x64 = bool(jax.config.jax_enable_x64)
    jax.config.update("jax_enable_x64", not args.float32)
    try:
        return _dispatch(args)
    except (CliError, ValueError, OSError) as err:
        if os.environ.get("OPIFEX_DEBUG"):
            raise
        if isinstance(err, OSError) and err.filename is not None:
            text = f"{err.filename}: {err.strerror or err}"
        else:
            text = str(err)
        print(f"{PROG}: error: {one_line(text)}", file=sys.stderr)
        return 2
    finally:
        # an in-process caller (a test, a notebook) gets its precision setting back
        jax.config.update("jax_enable_x64", was_x64)
