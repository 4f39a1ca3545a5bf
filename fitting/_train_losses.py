"""Built-in training losses of `train_operator`: energies and forces, and fields on a mesh.

A loss is called as `loss(model, geometry, batch) -> (scalar, metrics)` inside the jitted
training step, with the merged model (a flax module or an equinox energy), the current
geometry (or None) and a batch (a dataset of `batch_size` samples).  Metrics are batch means;
`train_operator` averages them over an epoch and adds `<name>_rmse = sqrt(<name>_mse)`.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from opifex.geometry import AbstractGeometry
from opifex.geometry._numerics import safe_div, safe_norm

from ._datasets import EnergyDataset, FieldDataset
from .energies import AbstractEnergy
from .energies._operator import GNOEnergy


def _weight(x, name: str) -> float:
    value = float(x)
    if isinstance(x, bool) or not value >= 0:
        raise ValueError(f"{name} must be a number >= 0, got {x!r}")
    return value


def predict_energies(model, geometry, positions: Array) -> Array:
    """(b,) energies of a model (plus an energy-valued geometry, a baseline) on (b, n, d)."""
    if isinstance(model, GNOEnergy):
        e = model.energies(positions)
    elif isinstance(model, AbstractEnergy):
        e = jax.vmap(lambda x: model(x))(positions)
    else:
        raise ValueError(
            f"the energy loss needs an energy model (GNOEnergy or another AbstractEnergy), "
            f"got {type(model).__name__}"
        )
    if geometry is not None:
        e = e + jax.vmap(lambda x: geometry(x))(positions)
    return e


class EnergyForceLoss(eqx.Module):
    """`w_E mean_b ((E_b - E*_b) / n)^2 + w_F mean_{b,i,k} (F_bik - F*_bik)^2`.

    Forces are F = -dE/dx of the predicted energy (through the model's graph
    construction).  A weighted sum of squared energy and force errors is the loss of
    force-matching neural potentials (SchNet, Schuett et al., J. Chem. Phys. 148, 241722
    (2018)); dividing the energy error by n makes both terms intensive, so the weights do
    not need retuning with the cluster size.
    An `AbstractEnergy` passed as the geometry is added to the prediction (a physical
    baseline whose parameters can be trained next to the network's).

    Args:
        energy_weight: w_E (>= 0).
        force_weight: w_F (>= 0); with 0 no force (second-order) gradient is formed.
    """

    energy_weight: float = eqx.field(default=1.0, static=True, converter=float)
    force_weight: float = eqx.field(default=1.0, static=True, converter=float)

    def __check_init__(self):
        _weight(self.energy_weight, "energy_weight")
        _weight(self.force_weight, "force_weight")
        if self.energy_weight == 0 and self.force_weight == 0:
            raise ValueError("energy_weight and force_weight cannot both be 0")

    def __call__(self, model, geometry, batch: EnergyDataset):
        if not isinstance(batch, EnergyDataset):
            raise ValueError(f"EnergyForceLoss needs an EnergyDataset, got {type(batch).__name__}")
        if geometry is not None and not isinstance(geometry, AbstractEnergy):
            raise ValueError(
                "with the energy loss a geometry must be an AbstractEnergy baseline; pass a "
                f"callable loss(model, geometry, batch) for a {type(geometry).__name__}"
            )
        x, n = batch.positions, batch.positions.shape[1]

        def total(x):
            e = predict_energies(model, geometry, x)
            return jnp.sum(e), e  # E_b depends on x_b only: its gradient is -F_b

        g, e = jax.grad(total, has_aux=True)(x)
        de, df = e - batch.energies, -g - batch.forces
        e_mse, f_mse = jnp.mean((de / n) ** 2), jnp.mean(df * df)
        loss = self.energy_weight * e_mse + self.force_weight * f_mse
        metrics = {
            "energy_mae": jnp.mean(jnp.abs(de)),
            "energy_mse": jnp.mean(de * de),
            "force_mae": jnp.mean(jnp.abs(df)),
            "force_mse": f_mse,
        }
        return loss, metrics


class FieldLoss(eqx.Module):
    """Mean squared error of an operator's output fields on a mesh.

    Node features are the input fields and the domain's signed distance at the nodes,
    [f, sdf] (b, n, c + 1).  With a geometry the SDF is recomputed from it, so the loss is
    differentiable in its shape parameters; without one the dataset's stored SDF is used.
    Metrics: `mse` and `relative_l2`, the mean over samples of `|u - u*| / |u*|` (vector
    norms over the nodes).
    """

    def __call__(self, model, geometry, batch: FieldDataset):
        if not isinstance(batch, FieldDataset):
            raise ValueError(f"FieldLoss needs a FieldDataset, got {type(batch).__name__}")
        if geometry is not None and not isinstance(geometry, AbstractGeometry):
            raise ValueError(
                f"FieldLoss: geometry must be an opifex geometry, got {type(geometry).__name__}"
            )
        sdf = batch.sdf if geometry is None else geometry.distance(batch.coords)
        b, n = batch.inputs.shape[:2]
        e = batch.edges.shape[0]
        column = jnp.broadcast_to(sdf.astype(batch.inputs.dtype)[None, :, None], (b, n, 1))
        nodes = jnp.concatenate([batch.inputs, column], axis=-1)
        edges = jnp.broadcast_to(batch.edges[None], (b, e, 2))
        feats = jnp.broadcast_to(batch.edge_features[None], (b, *batch.edge_features.shape))
        err = model(nodes, edges, feats) - batch.targets
        mse = jnp.mean(err * err)
        rel = safe_div(safe_norm(err.reshape(b, -1)), safe_norm(batch.targets.reshape(b, -1)))
        return mse, {"mse": mse, "relative_l2": jnp.mean(rel)}


def resolve_loss(loss, dataset):
    """A loss object from a name or a callable (checked against the dataset's type)."""
    if loss == "energy_forces":
        loss = EnergyForceLoss()
    elif loss == "energy":
        loss = EnergyForceLoss(force_weight=0.0)
    elif loss == "field":
        loss = FieldLoss()
    elif isinstance(loss, str) or not callable(loss):
        raise ValueError(
            "loss must be 'energy_forces', 'energy', 'field', an EnergyForceLoss / FieldLoss "
            f"or a callable loss(model, geometry, batch), got {loss!r}"
        )
    if isinstance(loss, EnergyForceLoss) and not isinstance(dataset, EnergyDataset):
        raise ValueError(f"the energy loss needs an EnergyDataset, got {type(dataset).__name__}")
    if isinstance(loss, FieldLoss) and not isinstance(dataset, FieldDataset):
        raise ValueError(f"the field loss needs a FieldDataset, got {type(dataset).__name__}")
    return loss


def call_loss(loss, model, geometry, batch) -> tuple[Array, dict[str, Array]]:
    """(scalar loss, metrics) from a loss returning a scalar or (scalar, dict)."""
    out = loss(model, geometry, batch)
    value, metrics = out if isinstance(out, tuple) else (out, {})
    value = jnp.asarray(value)
    if value.shape != ():
        raise ValueError(f"the loss must return a scalar, got shape {value.shape}")
    if not isinstance(metrics, dict):
        raise ValueError(f"a loss's metrics must be a dict, got {type(metrics).__name__}")
    return value, {str(k): jnp.asarray(v) for k, v in metrics.items()}
