"""Register a molecule to a noisy, rigidly moved copy of itself by Gauss-Newton on SE(3).

Data: ethanol (a `MolecularGeometry` of 9 atoms, a rough hand-built geometry in Angstrom)
moved by random poses (`SE3Group.sample_uniform`: Haar rotations, translations in [-3, 3]^3),
once exactly and once with Gaussian noise of 0.01 Angstrom on every coordinate.
Method: minimise sum_i |T p_i - q_i|^2 over T in SE(3) from the identity by Gauss-Newton in
the tangent space, T <- exp(d) T with d the least-squares step of the residuals linearised at
d = 0 (Sola, Deray & Atchuthan, "A micro Lie theory for state estimation in robotics", 2018),
using `SE3Group.exp`, `compose` and `apply_transformation`; all poses at once under `vmap`.
Truth: the closed-form optimum of the same cost, the SVD solution of Kabsch (Acta Cryst. A32,
922 (1976)) with Umeyama's reflection fix (IEEE TPAMI 13, 376 (1991)), which Gauss-Newton must
reach to rounding; and the generating pose, which the fit recovers exactly without noise and
to the first-order noise prediction with it.  Writes OUT/results.json atomically.

Run: python examples/lie_group_registration.py [--fast] [--out registration_out]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from opifex.geometry.algebra import SE3Group, SO3Group
from opifex.geometry.molecular import MolecularGeometry

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))  # the examples' helpers
from _results import write_json

jax.config.update("jax_enable_x64", True)

SETTINGS = {"fast": {"poses": 8, "iterations": 20}, "full": {"poses": 256, "iterations": 20}}
NOISE = 0.01  # Angstrom
ETHANOL = [[-0.748, -0.015, 0.024], [0.558, 0.420, -0.645], [1.486, -0.630, -0.367],
           [-1.172, 0.858, 0.526], [-0.544, -0.801, 0.772], [-1.479, -0.380, -0.710],
           [0.385, 0.624, -1.710], [0.969, 1.335, -0.191], [1.612, -0.637, 0.592]]  # fmt: skip
se3, so3 = SE3Group(), SO3Group()


def gauss_newton(p, q, iterations: int):
    """Pose T (4, 4) minimising sum_i |T p_i - q_i|^2 over p, q (n, 3) from the identity,
    and the cost before each step and at the end (iterations + 1,)."""

    def residuals(t):
        return (se3.apply_transformation(t, p) - q).ravel()

    def step(t, _):
        # left perturbation exp(d) T: the Jacobian at d = 0 is finite (exp's Taylor branch)
        jac = jax.jacfwd(lambda d: residuals(se3.compose(se3.exp(d), t)))(jnp.zeros(6))
        r = residuals(t)
        d = -jnp.linalg.lstsq(jac, r)[0]  # the Gauss-Newton step: min |J d + r|
        return se3.compose(se3.exp(d), t), 0.5 * jnp.sum(r**2)

    t, costs = jax.lax.scan(step, se3.identity(dtype=p.dtype), None, length=iterations)
    return t, jnp.concatenate([costs, 0.5 * jnp.sum(residuals(t) ** 2)[None]])


def kabsch(p, q):
    """Closed-form least-squares rotation and translation taking p (n, 3) onto q (n, 3)."""
    pc, qc = jnp.mean(p, axis=0), jnp.mean(q, axis=0)
    u, _, vt = jnp.linalg.svd((p - pc[None, :]).T @ (q - qc[None, :]))
    # det = -1 would be a reflection: flip the axis of the smallest singular value (Umeyama)
    sign = jnp.sign(jnp.linalg.det(vt.T @ u.T))
    r = vt.T @ jnp.diag(jnp.array([1.0, 1.0, 1.0]).at[2].set(sign)) @ u.T
    return r, qc - r @ pc


def predicted_rms(p, sigma: float) -> tuple[float, float]:
    """First-order RMS rotation angle and translation errors from i.i.d. noise sigma.

    A linearised least-squares estimate has covariance sigma^2 (J^T J)^-1 (Bjorck, Numerical
    Methods for Least Squares Problems, 1996); about the centroid J^T J is n I (centroid) and
    the inertia tensor sum_i |c_i|^2 I - c_i c_i^T of the centred points (rotation), and
    t = q_mean - R p_mean adds the rotation error times the lever arm p_mean."""
    mean = jnp.mean(p, axis=0)
    c, lever = p - mean[None, :], so3.hat(mean)
    cov = jnp.linalg.inv(jnp.sum(c**2) * jnp.eye(3) - c.T @ c)
    angle = sigma * jnp.sqrt(jnp.trace(cov))
    translation = sigma * jnp.sqrt(3.0 / p.shape[0] + jnp.trace(lever @ cov @ lever.T))
    return float(angle), float(translation)


def pose_errors(t_fit, r, t) -> dict:
    """Rotation angle |log(R_fit^T R)| (radians) and translation distance, per pose."""
    angle = jnp.linalg.norm(so3.log(so3.between(se3.rotation(t_fit), r)), axis=-1)
    return {"angle": angle, "translation": jnp.linalg.norm(se3.translation(t_fit) - t, axis=-1)}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="8 poses instead of 256")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("registration_out"))
    parser.add_argument("--seed", type=int, default=0)
    args, t0 = parser.parse_args(argv), time.perf_counter()
    s = SETTINGS["fast" if args.fast else "full"]
    p = MolecularGeometry(list("CCOHHHHHH"), jnp.asarray(ETHANOL)).positions
    k_pose, k_noise = jax.random.split(jax.random.PRNGKey(args.seed))
    poses = se3.sample_uniform(s["poses"], k_pose, translation_scale=3.0)
    clean = se3.apply_transformation(poses[:, None], p[None])
    noisy = clean + NOISE * jax.random.normal(k_noise, clean.shape)
    solve = jax.jit(jax.vmap(lambda q: gauss_newton(p, q, s["iterations"])))
    closed_form = jax.jit(jax.vmap(lambda q: kabsch(p, q)))
    true_angle = jnp.linalg.norm(so3.log(se3.rotation(poses)), axis=-1)
    expected, runs = predicted_rms(p, NOISE), {}
    for name, q in (("noise-free", clean), ("noisy", noisy)):
        fit, costs = solve(q)
        vs_kabsch = pose_errors(fit, *closed_form(q))
        vs_truth = pose_errors(fit, se3.rotation(poses), se3.translation(poses))
        pairs = (("kabsch", vs_kabsch), ("truth", vs_truth))
        r = {f"{k}_vs_{ref}": np.asarray(v).tolist() for ref, e in pairs for k, v in e.items()}
        r |= {f"rms_{k}_vs_truth": float(jnp.sqrt(jnp.mean(v**2))) for k, v in vs_truth.items()}
        runs[name] = r | {"costs": np.asarray(costs).tolist()}
    print(
        f"ethanol, {p.shape[0]} atoms; {s['poses']} random poses (angles up to "
        f"{float(true_angle.max()):.3f} rad); {s['iterations']} Gauss-Newton steps from identity"
        "\nGauss-Newton pose errors: max over poses vs Kabsch, RMS vs the true pose\n"
        f"{'data':<10s} {'angle':>9s} {'transl.':>9s} {'angle':>9s} {'transl.':>9s}"
    )
    for name, r in runs.items():
        kab = f"{max(r['angle_vs_kabsch']):9.2e} {max(r['translation_vs_kabsch']):9.2e}"
        print(
            f"{name:<10s} {kab} {r['rms_angle_vs_truth']:9.2e} {r['rms_translation_vs_truth']:9.2e}"
        )
    print(f"{'1st order':<10s} {'':19s} {expected[0]:9.2e} {expected[1]:9.2e} (noise {NOISE} A)")
    payload = {"settings": s, "seed": args.seed, "noise": NOISE, "n_atoms": int(p.shape[0])}
    payload |= {"true_angle": np.asarray(true_angle).tolist(), "runs": runs}
    payload |= {"predicted_rms_angle": expected[0], "predicted_rms_translation": expected[1]}
    payload["total_s"] = time.perf_counter() - t0
    write_json(args.out / "results.json", payload)
    print(f"wrote {args.out / 'results.json'}")
    return payload


if __name__ == "__main__":
    main()
