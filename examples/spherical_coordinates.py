"""Curvilinear coordinates and homogeneous transforms, checked against closed forms.

1. Volume element: the Jacobian determinant of `spherical_to_cartesian` (by `jax.jacfwd`)
   at random points against r^2 sin(theta), and cylindrical against rho.
2. Quadrature: the volume of a spherical-shell cap {r1 < r < r2, theta < theta0} by
   Gauss-Legendre quadrature in (r, theta, phi) with that Jacobian, against the closed form
   (2 pi / 3) (r2^3 - r1^3) (1 - cos theta0).
3. Precision near the pole: the polar angle of (sin t, 0, cos t) for t down to 1e-12,
   against t itself; opifex's atan2 form keeps full relative precision where the textbook
   arccos(z / r) form returns 0 below about 1e-8 (printed side by side).
4. Transforms: a chain of random 3D rigid transforms from `homogeneous_transform_3d`,
   composed as matrices and applied with `apply_homogeneous`, against applying each
   rotation and translation to the points in turn; and the rigid matrix equal to the
   `SE3Group` element of the same rotation and translation.

Writes OUT/results.json atomically.

Run: python examples/spherical_coordinates.py [--fast] [--out spherical_coordinates_out]
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np

from opifex.geometry import coordinates as C
from opifex.geometry.algebra import SE3Group, SO3Group

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))  # the examples' helpers
from _results import write_json

jax.config.update("jax_enable_x64", True)

SETTINGS = {"fast": {"points": 200, "nodes": 24, "chain": 4}, "full": {"points": 10_000,
            "nodes": 48, "chain": 16}}  # fmt: skip


def rotation_matrix(v: np.ndarray) -> np.ndarray:
    """Rodrigues' formula R = I + sin(a) K + (1 - cos(a)) K^2 for the rotation vector v."""
    a = np.linalg.norm(v)
    k = v / a
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="fewer points and nodes")
    parser.add_argument(
        "--out", type=pathlib.Path, default=pathlib.Path("spherical_coordinates_out")
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    s = SETTINGS["fast" if args.fast else "full"]
    args.out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)

    # 1. volume elements
    q = np.stack([rng.uniform(0.1, 3.0, s["points"]), rng.uniform(0.01, np.pi - 0.01,
                  s["points"]), rng.uniform(-np.pi, np.pi, s["points"])], axis=1)  # fmt: skip
    det = jax.vmap(lambda p: jnp.linalg.det(jax.jacfwd(C.spherical_to_cartesian)(p)))
    jac_sph = np.asarray(det(jnp.asarray(q)))
    err_sph = float(np.max(np.abs(jac_sph - q[:, 0] ** 2 * np.sin(q[:, 1])) / q[:, 0] ** 2))
    det_cyl = jax.vmap(lambda p: jnp.linalg.det(jax.jacfwd(C.cylindrical_to_cartesian)(p)))
    jac_cyl = np.asarray(det_cyl(jnp.asarray(q)))  # (rho, phi, z) read from the same columns
    err_cyl = float(np.max(np.abs(jac_cyl - q[:, 0])))
    print(f"volume element: spherical det J vs r^2 sin(theta), max error / r^2 {err_sph:.1e}; "
          f"cylindrical det J vs rho {err_cyl:.1e}")  # fmt: skip

    # 2. the volume of a shell cap by Gauss-Legendre quadrature in (r, theta, phi)
    r1, r2, theta0 = 0.5, 1.5, 1.0
    x, w = np.polynomial.legendre.leggauss(s["nodes"])
    r, wr = 0.5 * (r2 - r1) * (x + 1) + r1, 0.5 * (r2 - r1) * w
    t, wt = 0.5 * theta0 * (x + 1), 0.5 * theta0 * w
    grid = np.stack(np.meshgrid(r, t, [0.0], indexing="ij"), axis=-1).reshape(-1, 3)
    weights = np.outer(wr, wt).ravel() * 2 * np.pi  # the integrand does not depend on phi
    volume = float(np.sum(weights * np.asarray(det(jnp.asarray(grid)))))
    exact = 2 * np.pi / 3 * (r2**3 - r1**3) * (1 - np.cos(theta0))
    print(
        f"shell cap volume by quadrature {volume:.15f} vs closed form {exact:.15f} "
        f"(relative error {abs(volume - exact) / exact:.1e})"
    )

    # 3. tiny polar angles: atan2 form vs the arccos form
    rows = []
    for angle in (1e-4, 1e-8, 1e-10, 1e-12):
        p = np.array([np.sin(angle), 0.0, np.cos(angle)])
        ours = float(C.cartesian_to_spherical(jnp.asarray(p))[1])
        textbook = float(np.arccos(p[2] / np.linalg.norm(p)))
        rows.append({"theta": angle, "opifex": ours, "arccos": textbook})
        print(f"theta {angle:.0e}: opifex {ours:.6e} (relative error "
              f"{abs(ours - angle) / angle:.1e}), arccos(z / r) {textbook:.6e}")  # fmt: skip
    worst_polar = max(abs(row["opifex"] - row["theta"]) / row["theta"] for row in rows)

    # 4. a chain of rigid transforms, composed as matrices, against step-by-step application
    pts = rng.normal(size=(s["points"], 3))
    vecs, shifts = rng.normal(size=(s["chain"], 3)), rng.normal(size=(s["chain"], 3))
    total = jnp.eye(4)
    expected = pts.copy()
    for v, t_ in zip(vecs, shifts, strict=True):  # host loop over the few transforms
        total = C.homogeneous_transform_3d(translation=t_, rotation=v) @ total
        expected = expected @ rotation_matrix(v).T + t_
    moved = np.asarray(C.apply_homogeneous(total, jnp.asarray(pts)))
    err_chain = float(np.max(np.abs(moved - expected)))
    se3 = SE3Group().from_rotation_translation(
        SO3Group().exp(jnp.asarray(vecs[0])), jnp.asarray(shifts[0])
    )
    single = C.homogeneous_transform_3d(translation=shifts[0], rotation=vecs[0])
    err_se3 = float(np.max(np.abs(np.asarray(se3) - np.asarray(single))))
    print(
        f"{s['chain']} composed rigid transforms vs step by step: max error {err_chain:.1e}; "
        f"matrix vs SE3Group element: {err_se3:.1e}"
    )

    payload = {
        "jacobian_spherical_error": err_sph,
        "jacobian_cylindrical_error": err_cyl,
        "cap_volume": volume,
        "cap_volume_exact": exact,
        "polar_angles": rows,
        "polar_worst_relative_error": worst_polar,
        "chain_error": err_chain,
        "se3_error": err_se3,
    }
    write_json(args.out / "results.json", payload)
    print(f"wrote {args.out / 'results.json'}")
    return payload


if __name__ == "__main__":
    main()
