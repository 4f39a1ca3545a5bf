"""`FitResult`: the fitted geometry, its residuals and metrics, and what the data determine.

Parameters are written as JSON (one list per leaf path, plus the metrics); whole geometries
with `equinox.tree_serialise_leaves`.  Every file is written atomically (temporary file in the
same directory, then `os.replace`), so a reader never sees half a file.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from opifex.geometry import AbstractGeometry


def _atomic_write(path: str | os.PathLike, write) -> Path:
    """Call `write(fh)` on a fresh temporary file next to `path` (flushed and fsync-ed), then
    rename it onto `path`; on any exception the temporary file is removed and `path` is left
    as it was.  The folder is created if missing.  Returns `path` as a `Path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # mkstemp: a fresh name per call, so two writers never share a temporary file
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        if path.exists():  # keep the permissions of the file being replaced
            os.chmod(tmp, path.stat().st_mode & 0o7777)
        else:  # mkstemp makes 0o600; a new output gets the usual 0o666 & ~umask
            umask = os.umask(0o022)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


_TEMPORARY = re.compile(r"\..+\.[a-z0-9_]{8}\.tmp")  # _atomic_write's mkstemp names


def remove_stale_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Delete the temporary files a killed `_atomic_write` left in `folder` (never a
    finished output: those are renamed into place).  Returns what was removed."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    stale = [p for p in folder.iterdir() if p.is_file() and _TEMPORARY.fullmatch(p.name)]
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


class Identifiability(eqx.Module):
    """Singular values of the residual Jacobian with respect to the fitted parameters.

    Parameters are judged in natural coordinates (the leaf values; a rotation's tangent at the
    solution).  A right singular vector whose singular value is below `rtol * s_max` is a
    direction the data do not determine; a parameter component is listed in `undetermined`
    when at least a quarter of its squared unit vector lies in that null space (so both
    members of an undetermined combination, e.g. a shape's center and its pose's translation,
    are listed) (Golub & Van Loan, *Matrix
    Computations*, 4th ed., sec. 5.5: numerical rank by SVD).
    """

    names: tuple[str, ...]
    singular_values: Float[Array, " p"]
    null_weight: Float[Array, " p"]  # per component: squared norm of its null-space projection
    rtol: float
    undetermined: tuple[str, ...]

    @property
    def rank(self) -> int:
        s = np.asarray(self.singular_values)
        return int(np.sum(s > self.rtol * s.max())) if s.size else 0


def identifiability(names: list[str], jac: Float[Array, "m p"], rtol: float) -> Identifiability:
    """Build the report from the (m, p) Jacobian (host side)."""
    j = np.asarray(jac, dtype=np.float64)
    p = j.shape[1]
    # R of a QR factorisation has J's singular values and right vectors, at p x p cost
    # (a full SVD of a 10^4 x 3 Jacobian would build a 10^4 x 10^4 U)
    small = np.linalg.qr(j, mode="r") if j.shape[0] >= p else j
    _, s, vt = np.linalg.svd(small, full_matrices=True)
    full = np.zeros(p)
    full[: s.size] = s
    null = full <= rtol * (full.max() if p else 0.0)
    weight = np.sum(vt[null] ** 2, axis=0) if p else np.zeros(0)
    undetermined = tuple(n for n, w in zip(names, weight, strict=True) if w >= 0.25)
    return Identifiability(tuple(names), jnp.asarray(full), jnp.asarray(weight), rtol, undetermined)


class StartsReport(eqx.Module):
    """Every start of a `fit_multistart`: its final cost, steps and outcome.

    `feasible[i]` is False for a start that violated a constraint (e.g. a negative radius
    under `Positive`); it was not solved from (start 0 stood in for it) and cannot win.
    """

    costs: Float[Array, " n_starts"]  # inf where the start was infeasible or non-finite
    steps: Array
    converged: Array  # solver reported success and residuals are finite
    feasible: Array
    best: int


class FitResult(eqx.Module):
    """Outcome of `fit_shape`: fitted geometry, residuals, metrics and solver outcome.

    `residuals` are the signed distances of the fitted shape at the boundary points.
    `chamfer` is 0.5 * (mean_i min_j |x_i - s_j| + mean_j min_i |s_j - x_i|) between the data
    x and `sample_boundary` points s of the fitted shape (Barrow et al. 1977, "Parametric
    correspondence and chamfer matching", symmetric form).  `iou` is |pred ∩ in| / |pred ∪ in|
    over the labelled points (None without labels).  Times are seconds: `compile_time` is 0
    when the compiled solve came from the cache.
    """

    geometry: AbstractGeometry
    residuals: Float[Array, " n"]
    success: bool
    message: str
    steps: int
    cost: float  # 0.5 * sum of squared (reweighted) residuals at the solution
    mean_abs_distance: float
    max_abs_distance: float
    chamfer: float
    iou: float | None
    compile_time: float
    solve_time: float
    identifiability: Identifiability
    parameter_names: tuple[str, ...]
    starts: StartsReport | None = None  # fit_multistart only

    def parameters(self) -> dict[str, Any]:
        """Fitted parameters as {leaf path: nested lists}."""
        paths, _ = jax.tree_util.tree_flatten_with_path(self.geometry)
        return {
            jax.tree_util.keystr(p): np.asarray(leaf).tolist()
            for p, leaf in paths
            if jax.tree_util.keystr(p) in self.parameter_names
        }

    def to_json(self) -> str:
        """JSON text with the fitted parameters, the metrics and the solver outcome."""
        return json.dumps(
            {
                "geometry": type(self.geometry).__name__,
                "parameters": self.parameters(),
                "success": self.success,
                "message": self.message,
                "steps": self.steps,
                "cost": self.cost,
                "mean_abs_distance": self.mean_abs_distance,
                "max_abs_distance": self.max_abs_distance,
                "chamfer": self.chamfer,
                "iou": self.iou,
                "compile_time": self.compile_time,
                "solve_time": self.solve_time,
                "singular_values": np.asarray(self.identifiability.singular_values).tolist(),
                "undetermined": list(self.identifiability.undetermined),
            },
            indent=2,
        )

    def save(self, path: str | os.PathLike) -> None:
        """Write `to_json()` to `path` atomically."""
        text = self.to_json().encode("utf-8")
        _atomic_write(path, lambda fh: fh.write(text))

    def save_geometry(self, path: str | os.PathLike) -> None:
        """Serialise the whole fitted geometry (`eqx.tree_serialise_leaves`), atomically."""
        _atomic_write(path, lambda fh: eqx.tree_serialise_leaves(fh, self.geometry))


def load_parameters(path: str | os.PathLike, like: AbstractGeometry) -> AbstractGeometry:
    """`like` with the parameters stored by `FitResult.save` at `path` put back.

    Raises `ValueError` naming the file for malformed JSON, an unknown leaf path or a shape
    that does not match `like`.
    """
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        stored = data["parameters"]
        if not isinstance(stored, dict):
            raise TypeError("'parameters' is not an object")
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: not a fit result file ({err})") from err
    flat, treedef = jax.tree_util.tree_flatten_with_path(like)
    known = {jax.tree_util.keystr(p) for p, _ in flat}
    unknown = sorted(set(stored) - known)
    if unknown:
        raise ValueError(f"{path}: parameters {unknown} are not leaves of {type(like).__name__}")
    leaves = []
    for p, leaf in flat:
        name = jax.tree_util.keystr(p)
        if name in stored:
            value = np.asarray(stored[name], dtype=np.asarray(leaf).dtype)
            if value.shape != np.shape(leaf):
                raise ValueError(
                    f"{path}: parameter {name} has shape {value.shape}, expected {np.shape(leaf)}"
                )
            leaf = jnp.asarray(value)
        leaves.append(leaf)
    return jax.tree_util.tree_unflatten(treedef, leaves)


def load_geometry(path: str | os.PathLike, like: AbstractGeometry) -> AbstractGeometry:
    """A geometry saved by `FitResult.save_geometry`, read into the structure of `like`."""
    return eqx.tree_deserialise_leaves(path, like)
