"""Polygon geometry: mass properties (host, numpy, float64) and rigid transforms (JAX).

Polygons are ``[V, 2]`` vertex arrays in metres, counter-clockwise, convex.  Padded polygon
arrays are ``[N, V_max, 2]`` with a vertex count ``n_vertices[N]``; the padding vertices repeat
the last real vertex, so that every edge formula sees a zero-length edge there (zero area,
zero moment) instead of garbage.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .errors import SceneError

# Gauss-Legendre rule on [0, 1] for the edge integrals of |x|^3 (smooth along an edge that does
# not pass through the centroid, which holds for a convex polygon and its centroid).
_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W


def signed_area(verts: np.ndarray) -> float:
    """Shoelace signed area [m^2] of a ``[V, 2]`` polygon (positive if counter-clockwise)."""
    x, y = verts[:, 0], verts[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def centroid(verts: np.ndarray) -> np.ndarray:
    """Area centroid ``[2]`` [m] of a simple polygon."""
    x, y = verts[:, 0], verts[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    a = 0.5 * np.sum(cross)
    if a == 0:
        raise SceneError("polygon has zero area")
    cx = np.sum((x + xn) * cross) / (6 * a)
    cy = np.sum((y + yn) * cross) / (6 * a)
    return np.array([cx, cy])


def polar_second_moment(verts: np.ndarray) -> float:
    """``J = integral |x - c|^2 dA`` [m^4] about the centroid (the polar second moment of area).

    The mass moment of inertia of a floe of density ``rho`` and thickness ``h`` is ``rho h J``.
    """
    p = verts - centroid(verts)
    x, y = p[:, 0], p[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    ix = np.sum((y * y + y * yn + yn * yn) * cross) / 12.0
    iy = np.sum((x * x + x * xn + xn * xn) * cross) / 12.0
    return float(abs(ix + iy))


def third_polar_moment(verts: np.ndarray) -> float:
    """``integral |x - c|^3 dA`` [m^5] about the centroid.

    This is the exact lever-arm integral of the quadratic skin drag on a floe spinning in still
    water: the stress ``rho C |omega s| omega s`` at distance ``s`` gives the moment
    ``-rho C |omega| omega integral s^3 dA``.  It is the ``r^3 A`` of the paper's eq. 13 (for a disk
    of radius R it equals ``2 pi R^5 / 5``, i.e. ``r^3 = 2 R^3 / 5``).

    Computed by fanning the polygon into triangles (centroid, p, q): with ``x = t e(s)``,
    ``e(s) = p + s (q - p)``, ``integral_tri |x|^3 dA = |p x q| / 5 * integral_0^1 |e(s)|^3 ds``,
    the last integral by 16-point Gauss-Legendre (exact to round-off for the smooth integrand).
    """
    p = verts - centroid(verts)
    q = np.roll(p, -1, axis=0)
    cross = np.abs(p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0])
    e = p[:, None, :] + _GL_X[None, :, None] * (q - p)[:, None, :]
    line = np.sum(_GL_W[None, :] * np.linalg.norm(e, axis=-1) ** 3, axis=1)
    return float(np.sum(cross * line) / 5.0)


def convexity_defect(verts: np.ndarray) -> float:
    """Most negative ``cross(edge_k, edge_k+1) / |edge_k| |edge_k+1|`` (0 for convex CCW polygons)."""
    e = np.roll(verts, -1, axis=0) - verts
    en = np.roll(e, -1, axis=0)
    cr = e[:, 0] * en[:, 1] - e[:, 1] * en[:, 0]
    norms = np.linalg.norm(e, axis=1) * np.linalg.norm(en, axis=1)
    ok = norms > 0
    if not np.any(ok):
        return -1.0
    return float(min(0.0, np.min(cr[ok] / norms[ok])))


def clean_polygon(verts, *, index: int = 0, tol: float = 1e-9) -> np.ndarray:
    """Validate a polygon and return it counter-clockwise, without repeated or collinear vertices.

    Tolerances are absolute, in metres, scaled by the polygon's own size ``L`` (the larger side of
    its bounding box, at least 1 m) -- never by its coordinates, which reach 1e5-1e6 m in projected
    scenes: two vertices are the same (a repeated vertex, or a repeated closing vertex) when they
    are at most ``tol L`` apart (4e-6 m for a 4 km particle), and a vertex is collinear with its
    neighbours when ``|cross(b - a, c - b)| <= tol L^2``.

    Raises:
      SceneError: if it has fewer than 3 distinct vertices, zero area, or is not convex.
    """
    v = np.asarray(verts, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2:
        raise SceneError(f"polygon {index}: expected a [V, 2] array of vertices, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise SceneError(f"polygon {index}: non-finite vertex coordinates")
    scale = float(np.max(np.ptp(v, axis=0))) if len(v) else 0.0
    tol_len = tol * max(scale, 1.0)  # [m]
    if len(v) > 1 and np.linalg.norm(v[0] - v[-1]) <= tol_len:
        v = v[:-1]
    if signed_area(v) < 0:
        v = v[::-1]
    # drop repeated vertices, then collinear ones (two passes: a duplicate must not make its
    # neighbour look collinear)
    keep = [k for k in range(len(v)) if np.linalg.norm(v[k] - v[k - 1]) > tol_len] if len(v) > 1 else []
    v = v[keep]
    n = len(v)
    keep = []
    for k in range(n):
        a, b, c = v[k - 1], v[k], v[(k + 1) % n]
        cr = (b - a)[0] * (c - b)[1] - (b - a)[1] * (c - b)[0]
        if abs(cr) <= tol * max(scale, 1.0) ** 2:
            continue
        keep.append(k)
    v = v[keep]
    if len(v) < 3:
        raise SceneError(f"polygon {index}: fewer than 3 distinct, non-collinear vertices")
    area = signed_area(v)
    if not area > 0:
        raise SceneError(f"polygon {index}: zero area")
    if convexity_defect(v) < -1e-9:
        raise SceneError(f"polygon {index}: not convex (convexity defect {convexity_defect(v):.3g})")
    return v


def pad_vertices(polys: list[np.ndarray], v_max: int) -> tuple[np.ndarray, np.ndarray]:
    """Pad polygons to ``[N, v_max, 2]`` by repeating each polygon's last vertex."""
    n = len(polys)
    out = np.zeros((n, v_max, 2))
    count = np.zeros(n, dtype=np.int32)
    for k, p in enumerate(polys):
        m = len(p)
        if m > v_max:
            raise SceneError(f"polygon {k} has {m} vertices, above the vertex capacity {v_max}")
        out[k, :m] = p
        out[k, m:] = p[-1]
        count[k] = m
    return out, count


# ---------------------------------------------------------------------------- JAX transforms
def rotate(v, theta):
    """Rotate vectors ``v [..., 2]`` by angles ``theta [...]`` (rad, counter-clockwise)."""
    c, s = jnp.cos(theta), jnp.sin(theta)
    return jnp.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def cross2(a, b):
    """2D cross product ``a_x b_y - a_y b_x`` of ``[..., 2]`` arrays."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def perp(a):
    """``z x a = (-a_y, a_x)`` for ``[..., 2]`` arrays."""
    return jnp.stack([-a[..., 1], a[..., 0]], axis=-1)


def world_vertices(body_vertices, position, theta):
    """Current vertices ``[N, V, 2]`` [m] from body-frame vertices (about the centroid, at the
    reference orientation), centroid positions ``[N, 2]`` and rotations ``theta [N]``."""
    return position[:, None, :] + rotate(body_vertices, theta[:, None])


def polygon_array(polygons) -> np.ndarray:
    """``[V, 2]`` vertex arrays (m) as a numpy array of shapely Polygons (vectorised; host)."""
    import shapely  # a core dependency, imported only by the host-side scene code that needs it

    if len(polygons) == 0:
        return np.zeros(0, dtype=object)
    vs = [np.asarray(p, dtype=np.float64) for p in polygons]
    counts = np.array([len(v) for v in vs])
    rings = shapely.linearrings(np.concatenate(vs), indices=np.repeat(np.arange(len(vs)), counts))
    return np.asarray(shapely.polygons(rings), dtype=object)
