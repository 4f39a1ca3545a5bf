"""`train_operator`: train a graph neural operator (and geometry parameters) with optax.

The flax model is split (`nnx.split`) into a static graph definition and its weights, and the
weights go into one pytree with the geometry, `{"model": ..., "geometry": ...}`; a filter
(`eqx.partition`) picks the trainable leaves, so one `jax.grad` of the loss reaches network
weights and geometry parameters alike.  An epoch is one compiled function: a `lax.scan` over
the shuffled batches, each step loss -> gradient -> optax update; validation is another.
Both are compiled once, ahead of time (their compile time is reported apart).

Determinism: the only randomness is the validation split and the per-epoch shuffles, drawn
on the host from the key (epoch e's shuffle from (key, e) alone), so a run is a pure
function of its arguments.  A checkpoint holds everything the rest of the run depends on
(weights, optimizer state, best state, epoch, history, key), written atomically, so a
resumed run reproduces the uninterrupted one bit for bit.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx

from opifex.geometry._validation import check_int
from opifex.neural.operators.graph import GraphNeuralOperator

from ._datasets import EnergyDataset, FieldDataset, _as_key, host_rng
from ._result import _atomic_write, remove_stale_temporaries
from ._train_losses import call_loss, resolve_loss
from .energies._operator import GNOEnergy

_FORMAT = "fitting.train_operator/1"
_SHUFFLE_SALT = 1  # the validation split uses host_rng(key) unsalted
LAST, BEST = "last.ckpt", "best.eqx"


@dataclasses.dataclass(frozen=True)
class TrainResult:
    """Outcome of `train_operator`.

    Attributes:
        model: the trained model (the best epoch's by the monitored loss when
            `restore_best`, else the last), of the type trained: a flax module, or a
            `GNOEnergy` when a bare operator was trained on an `EnergyDataset`.
        geometry: the trained geometry (None if none was given).
        history: per-epoch lists: `train_loss`, `train_<metric>` (epoch means over the
            batches, taken while the weights moved) and, with validation, `val_loss` and
            `val_<metric>`; every `<m>_mse` also as `<m>_rmse`.
        best_epoch: index of the epoch with the lowest monitored loss (`val_loss`, or
            `train_loss` without validation); best_loss its value.
        epochs_run: epochs completed (including those of a resumed run).
        stopped_early: True when early stopping or the callback ended training.
        stop_reason: "epochs", "early_stopping", "callback" or "non-finite loss".
        best_checkpoint, last_checkpoint: paths in `checkpoint_dir` (None without one).
        compile_time, train_time: seconds compiling and training (this call).
        steps: optimizer steps taken in this call.
    """

    model: Any
    geometry: Any
    history: dict[str, list[float]]
    best_epoch: int
    best_loss: float
    epochs_run: int
    stopped_early: bool
    stop_reason: str
    best_checkpoint: Path | None
    last_checkpoint: Path | None
    compile_time: float
    train_time: float
    steps: int

    @property
    def steps_per_second(self) -> float:
        """Optimizer steps per second of training time in this call."""
        return self.steps / self.train_time if self.train_time > 0 else math.nan


def _neighbor_scale(dataset: EnergyDataset) -> float:
    """Mean of sum_j f_c(r_ij) over atoms and configurations (host side)."""
    x = np.asarray(dataset.positions)
    d = np.linalg.norm(x[:, :, None] - x[:, None, :], axis=-1)
    d[:, np.arange(x.shape[1]), np.arange(x.shape[1])] = np.inf
    # the same f_c as `cosine_cutoff`, in NumPy: host-side statistics need no compilation
    fc = np.where(
        d < dataset.cutoff,
        0.5 * (np.cos(np.pi * np.minimum(d, dataset.cutoff) / dataset.cutoff) + 1.0),
        0.0,
    )
    return max(float(np.mean(np.sum(fc, axis=2))), 1e-3)


def energy_model_for(operator: GraphNeuralOperator, dataset: EnergyDataset) -> GNOEnergy:
    """Wrap a bare operator as a `GNOEnergy` for a dataset: its cutoff and spec, the edge
    normaliser from its neighbourhoods, the per-atom shift at its mean energy per atom, and
    the scale at its RMS force times the radial-basis width (unit output changes over one
    basis width then give forces of the data's size)."""
    n = dataset.n_atoms
    shift = float(np.mean(np.asarray(dataset.energies))) / n
    width = dataset.cutoff / max(operator.edge_dim - 1, 1)
    scale = float(np.sqrt(np.mean(np.asarray(dataset.forces) ** 2))) * width
    return GNOEnergy(
        operator,
        dataset.cutoff,
        spec=dataset.spec,
        energy_scale=jnp.asarray(scale if scale > 0 else 1.0, dataset.positions.dtype),
        energy_shift=jnp.asarray(shift, dataset.positions.dtype),
        neighbor_scale=_neighbor_scale(dataset),
    )


def _split_model(model):
    """(trainable entry, rebuild key) for a flax module or an equinox module."""
    if isinstance(model, nnx.Module):
        graphdef, state = nnx.split(model)
        return state, ("nnx", graphdef)
    if isinstance(model, eqx.Module):
        return model, ("eqx", None)
    raise ValueError(
        f"model must be a flax nnx.Module or an equinox Module, got {type(model).__name__}"
    )


def _rebuild(rebuild_key, entry):
    kind, graphdef = rebuild_key
    return nnx.merge(graphdef, entry) if kind == "nnx" else entry


@functools.lru_cache(maxsize=64)
def _default_optimizer(learning_rate: float, total_steps: int) -> optax.GradientTransformation:
    # cached: the same settings give the same object, so the compiled epoch is reused
    schedule = optax.cosine_decay_schedule(learning_rate, total_steps, alpha=0.01)
    return optax.adam(schedule)


def _check_number(x, name: str, minimum: float = 0.0) -> float:
    ok = not isinstance(x, bool) and np.ndim(x) == 0
    value = float(x) if ok else math.nan
    if not (math.isfinite(value) and value >= minimum):
        raise ValueError(f"{name} must be a number >= {minimum}, got {x!r}")
    return value


class _Progress:
    """One status line on stderr, rewritten per epoch (one write per update).

    On a terminal the line is redrawn in place; into a file or pipe (no carriage returns in
    logs) a full line is written at most every `LOG_EVERY` seconds, and for the last epoch.
    """

    LOG_EVERY = 5.0

    def __init__(self, enabled: bool, epochs: int):
        self.enabled, self.epochs, self.t0 = enabled, epochs, time.perf_counter()
        self.tty = enabled and sys.stderr.isatty()
        self.last_log = -math.inf

    def update(self, epoch: int, record: dict[str, float], start: int) -> None:
        if not self.enabled:
            return
        done = epoch + 1 - start
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / max(done, 1) * (self.epochs - epoch - 1)
        text = f"epoch {epoch + 1}/{self.epochs} loss {record['train_loss']:.4e}"
        if "val_loss" in record:
            text += f" val {record['val_loss']:.4e}"
        line = f"{text} | {elapsed:.1f}s elapsed, eta {eta:.1f}s"
        if self.tty:
            sys.stderr.write(f"\r{line} ")
        elif elapsed - self.last_log >= self.LOG_EVERY or epoch + 1 == self.epochs:
            self.last_log = elapsed
            sys.stderr.write(f"{line}\n")
        sys.stderr.flush()

    def close(self) -> None:
        if self.tty:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _with_rmse(metrics: dict[str, float]) -> dict[str, float]:
    out = dict(metrics)
    for k, v in metrics.items():
        if k.endswith("_mse"):
            out[k[:-4] + "_rmse"] = math.sqrt(max(v, 0.0))
    return out


_COMPILED: dict[Any, Any] = {}
TRACES = {"epoch": 0}  # incremented at trace time: lets tests prove there was no retrace


def _cache_key(*parts):
    """A hashable key of the static structure and array shapes, or None if unhashable."""
    leaves, treedef = jax.tree_util.tree_flatten(parts, is_leaf=lambda x: x is None)
    key = (
        treedef,
        tuple((np.shape(x), jnp.result_type(x)) if eqx.is_array(x) else x for x in leaves),
    )
    try:
        hash(key)
    except TypeError:
        return None
    return key


class _Programs:
    """The compiled epoch and evaluation functions of one training setup.

    Compiled ahead of time once per structure and cached at module level (keyed by the
    loss, optimizer, static model halves and array shapes), so repeated trainings of the
    same structure, e.g. a resumed run, do not compile again.
    """

    def __init__(self, loss, optimizer, frozen, rebuild_key, train_data, val_data, batch_size):
        frozen_arrays, frozen_static = eqx.partition(frozen, eqx.is_array)
        self.frozen_arrays, self.batch_size = frozen_arrays, batch_size
        self.train_data, self.val_data = train_data, val_data
        self.static = (loss, optimizer, rebuild_key, frozen_static)

        def objective(params, frozen_arrays, batch):
            combined = eqx.combine(params, frozen_arrays, frozen_static)
            model = _rebuild(rebuild_key, combined["model"])
            return call_loss(loss, model, combined["geometry"], batch)

        grad_fn = jax.value_and_grad(objective, has_aux=True)

        def epoch(params, opt_state, frozen_arrays, data, order):
            TRACES["epoch"] += 1

            def step(carry, idx):
                p, s = carry
                (value, metrics), grads = grad_fn(p, frozen_arrays, data.take(idx))
                updates, s = optimizer.update(grads, s, p)
                return (optax.apply_updates(p, updates), s), (value, metrics)

            (params, opt_state), (values, metrics) = jax.lax.scan(step, (params, opt_state), order)
            means = jax.tree.map(lambda v: jnp.mean(v, axis=0), metrics)
            return params, opt_state, jnp.mean(values), means

        def evaluate(params, frozen_arrays, data, order):
            def chunk(_, idx):
                return None, objective(params, frozen_arrays, data.take(idx))

            _, (values, metrics) = jax.lax.scan(chunk, None, order)
            return values, metrics

        self._epoch, self._evaluate = jax.jit(epoch), jax.jit(evaluate)
        self.compile_time = 0.0

    def compile(self, params, opt_state, order):
        t0 = time.perf_counter()
        args = (params, opt_state, self.frozen_arrays, self.train_data, order)
        self.epoch = self._lookup(("epoch", *self.static, args), self._epoch, args)
        self.evals = {}
        if self.val_data is not None:
            for size, count in self._val_chunks():
                dummy = jnp.zeros((count, size), jnp.int32)
                args = (params, self.frozen_arrays, self.val_data, dummy)
                key = ("eval", *self.static, args)
                self.evals[size] = self._lookup(key, self._evaluate, args)
        self.compile_time = time.perf_counter() - t0

    @staticmethod
    def _lookup(parts, fn, args):
        key = _cache_key(*parts)
        hit = None if key is None else _COMPILED.get(key)
        if hit is None:
            hit = fn.lower(*args).compile()
            if key is not None:
                _COMPILED[key] = hit
        return hit

    def _val_chunks(self) -> list[tuple[int, int]]:
        n = len(self.val_data)
        size = min(self.batch_size, n)
        chunks = [(size, n // size)]
        if n % size:
            chunks.append((n % size, 1))
        return chunks

    def validate(self, params) -> tuple[float, dict[str, float]]:
        """Loss and metrics over the whole validation set (size-weighted chunk means)."""
        n, start = len(self.val_data), 0
        total_loss, totals = 0.0, {}
        for size, count in self._val_chunks():
            order = jnp.arange(start, start + size * count, dtype=jnp.int32).reshape(count, size)
            start += size * count
            values, metrics = self.evals[size](params, self.frozen_arrays, self.val_data, order)
            total_loss += float(np.sum(np.asarray(values, np.float64))) * size
            for k, v in metrics.items():
                totals[k] = totals.get(k, 0.0) + float(np.sum(np.asarray(v, np.float64))) * size
        return total_loss / n, {k: v / n for k, v in totals.items()}


def _write_checkpoint(path: Path, header: dict, arrays) -> None:
    def write(fh):
        fh.write(json.dumps(header).encode() + b"\n")
        eqx.tree_serialise_leaves(fh, arrays)

    _atomic_write(path, write)


def _read_checkpoint(path: Path, like) -> tuple[dict, Any]:
    with open(path, "rb") as fh:
        try:
            header = json.loads(fh.readline())
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise ValueError(f"{path}: not a train_operator checkpoint ({err})") from None
        if not isinstance(header, dict) or header.get("format") != _FORMAT:
            raise ValueError(f"{path}: not a {_FORMAT} checkpoint")
        try:
            arrays = eqx.tree_deserialise_leaves(fh, like)
        except Exception as err:  # a cut file or another model's arrays: never a traceback
            raise ValueError(
                f"{path}: a truncated or damaged checkpoint, or one of a model with another "
                f"structure or sizes ({type(err).__name__}); train into a new folder or "
                "restore the file"
            ) from None
        return header, arrays


def load_trained(path, model, geometry=None):
    """Load the weights of a `train_operator` checkpoint into a model of the same structure.

    Args:
        path: `best.eqx` (or a file written the same way) from a training's checkpoint_dir.
        model: a model shaped like the trained one (e.g. `result.model`, or a freshly built
            module of the same sizes): a flax module or an equinox module.
        geometry: a geometry shaped like the trained one, or None.

    Returns:
        (model, geometry) with the stored values.
    """
    entry, rebuild_key = _split_model(model)
    like = {"model": entry, "geometry": geometry}
    _, loaded = _read_checkpoint(Path(path), eqx.filter(like, eqx.is_array))
    combined = eqx.combine(loaded, like)
    return _rebuild(rebuild_key, combined["model"]), combined["geometry"]


def train_operator(
    model,
    dataset: EnergyDataset | FieldDataset | Any,
    *,
    loss: str | Callable = "energy_forces",
    optimizer: optax.GradientTransformation | None = None,
    learning_rate: float = 1e-3,
    epochs: int = 100,
    batch_size: int = 32,
    key=0,
    validation: float | Any | None = 0.1,
    early_stopping: int | None = None,
    min_delta: float = 0.0,
    restore_best: bool = True,
    geometry=None,
    trainable=None,
    checkpoint_dir=None,
    checkpoint_every: int = 1,
    resume: bool = False,
    progress: bool = True,
    callback: Callable[[int, dict[str, float]], bool | None] | None = None,
) -> TrainResult:
    """Train an operator (and optionally geometry leaves) on a dataset.

    Args:
        model: a `GraphNeuralOperator` (or any flax module), a `GNOEnergy` or another
            equinox module.  A bare operator with an `EnergyDataset` is wrapped by
            `energy_model_for` into a `GNOEnergy`.
        dataset: an `EnergyDataset`, a `FieldDataset`, or any equinox module with `take`,
            `split` and `__len__` (with a callable loss).
        loss: "energy_forces" (`EnergyForceLoss()`), "energy" (energies only), "field"
            (`FieldLoss()`), a loss object, or a callable `loss(model, geometry, batch)`
            returning a scalar or (scalar, dict of scalar metrics).
        optimizer: an optax transformation; default Adam with a cosine decay of the
            learning rate from `learning_rate` to 1% of it over all steps (Loshchilov &
            Hutter, SGDR, ICLR 2017) (this default depends on `epochs`).
        learning_rate: peak learning rate of the default optimizer.
        epochs: most epochs (each is len(train) // batch_size steps; the remainder of a
            shuffle is left to later epochs, so every batch has the same static shape).
        batch_size: samples per step, at most the training set's size.
        key: PRNG key or int seed for the validation split and the shuffles.
        validation: a fraction of `dataset` held out, a separate dataset, or None.
        early_stopping: patience: stop after this many epochs without the monitored loss
            improving by more than `min_delta` (None: never).
        min_delta: the smallest decrease that counts as an improvement.
        restore_best: return the best epoch's weights (else the last epoch's).
        geometry: a pytree (e.g. an opifex geometry or an energy term) passed to the loss;
            its array leaves train next to the weights.
        trainable: a filter over `{"model": ..., "geometry": ...}` in the sense of
            `eqx.partition` (a prefix tree of bools / callables); default every inexact
            array.
        checkpoint_dir: directory for `last.ckpt` (the full training state) and `best.eqx`
            (the best weights, see `load_trained`), or None.
        checkpoint_every: epochs between `last.ckpt` writes (it is also written at the end).
        resume: continue from `checkpoint_dir/last.ckpt` if it exists (from scratch if not);
            the other arguments must be the same as in the interrupted run (a larger
            `epochs` extends it when the optimizer is given explicitly).
        progress: print a status line on stderr every epoch.
        callback: `callback(epoch, record)` after every epoch; returning True stops.

    Returns:
        A `TrainResult`.
    """
    epochs = check_int(epochs, "epochs")
    batch_size = check_int(batch_size, "batch_size")
    checkpoint_every = check_int(checkpoint_every, "checkpoint_every")
    patience = None if early_stopping is None else check_int(early_stopping, "early_stopping")
    min_delta = _check_number(min_delta, "min_delta")
    for name in ("take", "split", "__len__"):
        if not hasattr(dataset, name):
            raise ValueError(
                f"dataset must be an EnergyDataset, a FieldDataset or a module with take, "
                f"split and __len__, got {type(dataset).__name__}"
            )
    if resume and checkpoint_dir is None:
        raise ValueError("resume=True needs checkpoint_dir")
    if callback is not None and not callable(callback):
        raise ValueError(f"callback must be callable or None, got {callback!r}")
    key = _as_key(key)
    if validation is None:
        train_data, val_data = dataset, None
    elif isinstance(validation, float | int) and not isinstance(validation, bool):
        train_data, val_data = dataset.split(validation, key)
    elif type(validation) is type(dataset):
        train_data, val_data = dataset, validation
    else:
        raise ValueError(
            f"validation must be a fraction, a dataset like `dataset` or None, got "
            f"{type(validation).__name__}"
        )
    n_train = len(train_data)
    if batch_size > n_train:
        raise ValueError(
            f"batch_size must be at most the {n_train} training samples, got {batch_size}"
        )
    loss = resolve_loss(loss, dataset)
    if isinstance(model, GraphNeuralOperator) and isinstance(train_data, EnergyDataset):
        model = energy_model_for(model, train_data)
    entry, rebuild_key = _split_model(model)
    combined = {"model": entry, "geometry": geometry}
    spec = eqx.is_inexact_array if trainable is None else trainable
    try:
        params, frozen = eqx.partition(combined, spec)
    except (ValueError, TypeError) as err:
        raise ValueError(f"trainable is not a filter over the combined tree: {err}") from None
    if not jax.tree.leaves(params):
        raise ValueError("trainable selects no array leaves: nothing would be trained")

    steps_per_epoch = n_train // batch_size
    default_optimizer = optimizer is None
    if default_optimizer:
        lr = _check_number(learning_rate, "learning_rate")
        optimizer = _default_optimizer(lr, epochs * steps_per_epoch)
    elif not isinstance(optimizer, optax.GradientTransformation):
        raise ValueError(
            f"optimizer must be an optax GradientTransformation, got {type(optimizer).__name__}"
        )
    opt_state = optimizer.init(params)
    programs = _Programs(loss, optimizer, frozen, rebuild_key, train_data, val_data, batch_size)
    config = {
        "n_train": n_train,
        "n_val": 0 if val_data is None else len(val_data),
        "batch_size": batch_size,
        "key": np.asarray(key).tolist(),
        "default_optimizer": default_optimizer,
        "epochs": epochs,
        "data": _fingerprint(train_data, val_data),
    }
    state = {"epoch": 0, "history": {}, "best_loss": math.inf, "best_epoch": -1, "bad": 0}
    best_params, finished = params, None
    ckpt_dir = None if checkpoint_dir is None else Path(checkpoint_dir)
    if ckpt_dir is not None:
        remove_stale_temporaries(ckpt_dir)  # left by a run killed mid-write
    last_path = None if ckpt_dir is None else ckpt_dir / LAST
    best_path = None if ckpt_dir is None else ckpt_dir / BEST
    if resume and last_path.exists():
        like = {"params": params, "opt_state": opt_state, "best_params": params}
        header, arrays = _read_checkpoint(last_path, like)
        _check_resume(header["config"], config, last_path)
        params, opt_state = arrays["params"], arrays["opt_state"]
        best_params = arrays["best_params"]
        state, finished = header["state"], header["finished"]
        if finished == "epochs" and state["epoch"] < epochs:
            finished = None  # a finished run extended to more epochs continues

    def record_checkpoint(finished_reason):
        header = {"format": _FORMAT, "config": config, "state": state, "finished": finished_reason}
        arrays = {"params": params, "opt_state": opt_state, "best_params": best_params}
        _write_checkpoint(last_path, header, arrays)

    order0 = jnp.zeros((steps_per_epoch, batch_size), jnp.int32)
    start, steps, train_time = state["epoch"], 0, 0.0
    if finished is None and start < epochs:
        programs.compile(params, opt_state, order0)
    bar = _Progress(progress and finished is None and start < epochs, epochs)
    reason = finished or "epochs"
    t0 = time.perf_counter()
    for epoch in range(start, epochs if finished is None else start):
        # epoch e's shuffle depends on (key, e) only: a resumed run draws the same batches
        perm = host_rng(key, _SHUFFLE_SALT, epoch).permutation(n_train)
        order = jnp.asarray(perm[: steps_per_epoch * batch_size], jnp.int32)
        order = order.reshape(steps_per_epoch, batch_size)
        params, opt_state, value, metrics = programs.epoch(
            params, opt_state, programs.frozen_arrays, train_data, order
        )
        steps += steps_per_epoch
        record = {"train_loss": float(value)}
        record.update(_with_rmse({f"train_{k}": float(v) for k, v in metrics.items()}))
        if val_data is not None:
            v_loss, v_metrics = programs.validate(params)
            record["val_loss"] = v_loss
            record.update(_with_rmse({f"val_{k}": v for k, v in v_metrics.items()}))
        for k, v in record.items():
            state["history"].setdefault(k, []).append(v)
        monitored = record["val_loss" if val_data is not None else "train_loss"]
        state["epoch"] = epoch + 1
        improved = monitored < state["best_loss"] - min_delta
        if improved:
            state["best_loss"], state["best_epoch"], state["bad"] = monitored, epoch, 0
            best_params = params
        else:
            state["bad"] += 1
        bar.update(epoch, record, start)
        if not math.isfinite(record["train_loss"]):
            reason = "non-finite loss"
        elif patience is not None and state["bad"] >= patience:
            reason = "early_stopping"
        elif callback is not None and callback(epoch, dict(record)) is True:
            reason = "callback"
        stopping = reason != "epochs" or epoch + 1 == epochs
        if ckpt_dir is not None:
            if improved:
                best = eqx.combine(best_params, frozen)
                _write_checkpoint(best_path, _best_header(epoch, monitored), _arrays(best))
            if stopping or (epoch + 1 - start) % checkpoint_every == 0:
                record_checkpoint(reason if stopping else None)
        if stopping:
            break
    train_time = time.perf_counter() - t0
    bar.close()
    final = eqx.combine(best_params if restore_best else params, frozen)
    return TrainResult(
        model=_rebuild(rebuild_key, final["model"]),
        geometry=final["geometry"],
        history={k: list(v) for k, v in state["history"].items()},
        best_epoch=int(state["best_epoch"]),
        best_loss=float(state["best_loss"]),
        epochs_run=int(state["epoch"]),
        stopped_early=reason in ("early_stopping", "callback"),
        stop_reason=reason,
        best_checkpoint=best_path if best_path is not None and best_path.exists() else None,
        last_checkpoint=last_path if last_path is not None and last_path.exists() else None,
        compile_time=programs.compile_time,
        train_time=train_time,
        steps=steps,
    )


def _arrays(tree):
    return eqx.filter(tree, eqx.is_array)


def _best_header(epoch: int, loss: float) -> dict:
    return {"format": _FORMAT, "kind": "best", "epoch": epoch, "loss": loss}


def _fingerprint(*datasets) -> str:
    """SHA-256 of the datasets' arrays (dtype, shape and bytes): a resumed run must see the
    same samples, not only as many."""
    digest = hashlib.sha256()
    for leaf in jax.tree.leaves([d for d in datasets if d is not None]):
        arr = np.ascontiguousarray(np.asarray(leaf))
        digest.update(f"{arr.dtype.str}{arr.shape}".encode())
        digest.update(arr.tobytes())
    return digest.hexdigest()


def _check_resume(saved: dict, now: dict, path: Path) -> None:
    for k in ("n_train", "n_val", "batch_size", "key", "default_optimizer"):
        if saved.get(k) != now[k]:
            raise ValueError(
                f"{path}: cannot resume, {k} was {saved.get(k)!r} and is now {now[k]!r}"
            )
    if "data" in saved and saved["data"] != now["data"]:  # (checkpoints before it: unchecked)
        raise ValueError(
            f"{path}: cannot resume, the training or validation data differ from the saved "
            "run's (same sizes, other values)"
        )
    if now["default_optimizer"] and saved.get("epochs") != now["epochs"]:
        raise ValueError(
            f"{path}: cannot resume with epochs={now['epochs']} (was {saved.get('epochs')}): "
            "the default learning-rate schedule depends on epochs; pass the optimizer"
        )
    if now["epochs"] < saved.get("epochs", 0):
        raise ValueError(f"{path}: epochs={now['epochs']} is below the saved run's")
