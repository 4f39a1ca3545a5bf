"""Independent truths for the tests: dense boundary parametrisations and inside tests written
directly from each shape's definition (no opifex code), and a brute-force signed distance."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def brute_distance(x: np.ndarray, boundary: np.ndarray) -> np.ndarray:
    """Unsigned distance from each query to the nearest of the dense boundary samples
    (exact nearest neighbour through a k-d tree)."""
    return cKDTree(boundary).query(x)[0]


def covering_radius(boundary: np.ndarray, probes: np.ndarray) -> float:
    """Upper estimate of how far a true boundary point can be from the nearest sample."""
    return float(brute_distance(probes, boundary).max())


def _grid(n):
    return (np.arange(n) + 0.5) / n


def _frame(u):
    u = u / np.linalg.norm(u)
    helper = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1)
    return u, e1, np.cross(u, e1)


def circle(c, r, n=20000):
    t = 2 * np.pi * _grid(n)
    pts = np.asarray(c) + r * np.stack([np.cos(t), np.sin(t)], -1)
    return pts, lambda x: np.linalg.norm(x - c, axis=-1) <= r


def polygon(v, n_per_edge=4000):
    v = np.asarray(v, float)
    w = np.roll(v, -1, axis=0)
    t = _grid(n_per_edge)[:, None, None]
    pts = (v[None] + t * (w - v)[None]).reshape(-1, 2)
    pts = np.concatenate([pts, v])

    def inside(x):
        # even-odd rule with a ray to +x (written independently of the library's kernel)
        x = np.atleast_2d(x)
        res = np.zeros(len(x), bool)
        for a, b in zip(v, w, strict=True):
            cond = (a[1] > x[:, 1]) != (b[1] > x[:, 1])
            with np.errstate(divide="ignore", invalid="ignore"):
                xc = a[0] + (x[:, 1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
            res ^= cond & (x[:, 0] < xc)
        return res

    return pts, inside


def rectangle(c, w, h, n=20000):
    c = np.asarray(c, float)
    v = c + np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2
    pts, _ = polygon(v, n // 4)
    half = np.array([w, h]) / 2
    return pts, lambda x: np.all(np.abs(x - c) <= half, axis=-1)


def ellipse(c, a, b, n=40000):
    t = 2 * np.pi * _grid(n)
    pts = np.asarray(c) + np.stack([a * np.cos(t), b * np.sin(t)], -1)
    return pts, lambda x: ((x[..., 0] - c[0]) / a) ** 2 + ((x[..., 1] - c[1]) / b) ** 2 <= 1


def box(c, size, n=150):
    c, h = np.asarray(c, float), np.asarray(size, float) / 2
    faces = []
    g = 2 * _grid(n) - 1
    uu, vv = np.meshgrid(g, g, indexing="ij")
    for i in range(3):
        j, k = [a for a in range(3) if a != i]
        for s in (-1, 1):
            f = np.zeros((n * n, 3))
            f[:, i] = s * h[i]
            f[:, j] = uu.ravel() * h[j]
            f[:, k] = vv.ravel() * h[k]
            faces.append(f)
    return c + np.concatenate(faces), lambda x: np.all(np.abs(x - c) <= h, axis=-1)


def sphere(c, r, n=40000):
    # Fibonacci lattice: near-uniform, deterministic
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5**0.5) * i
    rho = np.sqrt(1 - z * z)
    pts = np.asarray(c) + r * np.stack([rho * np.cos(phi), rho * np.sin(phi), z], -1)
    return pts, lambda x: np.linalg.norm(x - c, axis=-1) <= r


def cylinder(c, r, height, axis, n=200):
    u, e1, e2 = _frame(np.asarray(axis, float))
    c = np.asarray(c, float)
    t = 2 * np.pi * _grid(n)
    hh = (2 * _grid(n) - 1) * height / 2
    T, H = np.meshgrid(t, hh, indexing="ij")
    side = (
        c
        + H.ravel()[:, None] * u
        + r * (np.cos(T.ravel())[:, None] * e1 + np.sin(T.ravel())[:, None] * e2)
    )
    rr = r * _grid(n // 2)
    R, T2 = np.meshgrid(rr, t, indexing="ij")
    disk = R.ravel()[:, None] * (
        np.cos(T2.ravel())[:, None] * e1 + np.sin(T2.ravel())[:, None] * e2
    )
    caps = [c + s * height / 2 * u + disk for s in (-1, 1)]

    def inside(x):
        rel = x - c
        h = rel @ u
        rho = np.linalg.norm(rel - h[:, None] * u, axis=-1)
        return (np.abs(h) <= height / 2) & (rho <= r)

    return np.concatenate([side, *caps]), inside


def torus(c, big, small, axis, n=300):
    u, e1, e2 = _frame(np.asarray(axis, float))
    c = np.asarray(c, float)
    p = 2 * np.pi * _grid(n)
    P, V = np.meshgrid(p, p, indexing="ij")
    radial = np.cos(P.ravel())[:, None] * e1 + np.sin(P.ravel())[:, None] * e2
    pts = (
        c
        + (big + small * np.cos(V.ravel()))[:, None] * radial
        + small * np.sin(V.ravel())[:, None] * u
    )

    def inside(x):
        rel = x - c
        h = rel @ u
        rho = np.linalg.norm(rel - h[:, None] * u, axis=-1)
        return (rho - big) ** 2 + h**2 <= small**2

    return pts, inside


def capsule(a, b, r, n=40000):
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = len(a)
    rng = np.random.default_rng(0)
    # dense random points on the tube surface: points at distance r from the segment
    g = rng.normal(size=(n * 4, d))
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    t = rng.uniform(-0.3, 1.3, size=(n * 4, 1))
    cand = a + t * (b - a) + r * g

    def seg_dist(x):
        ba = b - a
        s = np.clip(((x - a) @ ba) / max(ba @ ba, 1e-300), 0, 1)  # a point if a == b
        return np.linalg.norm(x - a - s[:, None] * ba, axis=-1)

    # project each candidate radially onto the surface
    ba = b - a
    s = np.clip(((cand - a) @ ba) / max(ba @ ba, 1e-300), 0, 1)
    foot = a + s[:, None] * ba
    dirs = cand - foot
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    pts = foot + r * dirs
    if d == 2:
        # in 2D add an exact arc-length grid for a tight covering
        pts = np.concatenate([pts, circle(a, r, n)[0], circle(b, r, n)[0]])
        perp = np.array([-ba[1], ba[0]]) / max(np.linalg.norm(ba), 1e-300)
        tt = _grid(n)[:, None]
        pts = np.concatenate([pts, a + tt * ba + r * perp, a + tt * ba - r * perp])
        pts = pts[seg_dist(pts) >= r - 1e-12]
    return pts, lambda x: seg_dist(x) <= r
