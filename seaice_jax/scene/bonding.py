"""Bonds between particles that share an edge, robust to round-off (host, numpy + shapely).

Two convex polygons *share an edge* over the total length of the parts of their boundaries that
coincide to within a distance tolerance ``dist_tol`` [m]: an edge ``e`` of one and an edge ``f`` of
the other count as one segment when both ends of ``f`` lie within ``dist_tol`` of the line of ``e``
*and* both ends of ``e`` within ``dist_tol`` of the line of ``f`` (so two edges that only meet at a
corner, or diverge from a common vertex, do not count); their common length is the overlap of
their projections on ``e``.  Two particles are bonded when that length exceeds ``min_length`` [m].

Why not the exact intersection of the boundaries: edges of two power cells are computed twice
(once per cell) and, after clipping or trimming, agree only to round-off (1e-12 m and more at
coordinates of 1e5 m); GEOS then finds a point, not a segment, and the bond is lost (issue 14:
13 of 5,400 Baffin bonds, 24 of 26,500 Nares bonds).

Defaults (the pipeline's, in units of the mean cell diameter ``D = 2 sqrt(A_ice / (pi N))``):
``dist_tol = 1e-6 D`` (2 mm for 2 km cells; round-off is 1e-10 m, and perturbing every vertex by
1e-9 of its coordinates -- 1e-4 m at 1e5 m -- still passes) and ``min_length = 1e-4 D`` (0.2 m).
A false match would need two edges at least ``min_length`` long that stay within ``dist_tol`` of
each other's lines, i.e. coincide to 1e-2 rad and 2 mm: a shared edge for every physical purpose.
"""

from __future__ import annotations

import numpy as np

from ..errors import SceneError
from ..geometry import polygon_array  # noqa: F401  (re-exported: the scene modules use it from here)
from .quantize import _shapely

#: default distance tolerance of a shared edge, in mean cell diameters
BOND_DIST_TOL = 1e-6
#: default shortest shared edge that makes a bond, in mean cell diameters
BOND_MIN_LENGTH = 1e-4


def _edges(polygons) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points ``[P, V, 2]`` of the edges of every polygon (padding: zero-length edges)."""
    nv = np.array([len(v) for v in polygons])
    v_max = int(nv.max())
    p0 = np.empty((len(polygons), v_max, 2))
    for k, v in enumerate(polygons):
        p0[k, :nv[k]] = v
        p0[k, nv[k]:] = v[-1]
    col = np.arange(v_max)[None, :]
    nxt = np.where(col + 1 < nv[:, None], col + 1, np.where(col < nv[:, None], 0, col))
    p1 = np.take_along_axis(p0, nxt[..., None], axis=1)
    return p0, p1


def shared_edge_lengths(polygons, pairs, dist_tol: float, *, chunk: int = 4096) -> np.ndarray:
    """Length [m] of the shared boundary of each pair ``(i, j)`` of ``polygons`` (``[V, 2]`` arrays, m).

    See the module doc for the definition; ``dist_tol`` [m] must be > 0.  Vectorised over pairs and
    edge pairs (``chunk`` pairs at a time).
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if not dist_tol > 0:
        raise SceneError(f"dist_tol = {dist_tol!r}: must be > 0 [m]")
    out = np.zeros(len(pairs))
    if len(pairs) == 0:
        return out
    e0, e1 = _edges([np.asarray(v, dtype=np.float64) for v in polygons])
    el = np.linalg.norm(e1 - e0, axis=-1)
    et = (e1 - e0) / np.where(el > 0, el, 1.0)[..., None]

    def dist(p, o, t):  # distance of points p to the lines through o along unit t
        d = p - o
        return np.abs(d[..., 0] * t[..., 1] - d[..., 1] * t[..., 0])

    for c0 in range(0, len(pairs), chunk):
        i, j = pairs[c0:c0 + chunk, 0], pairs[c0:c0 + chunk, 1]
        # [K, Va, Vb]: edge a of polygon i against edge b of polygon j
        A0, A1, TA, LA = e0[i][:, :, None], e1[i][:, :, None], et[i][:, :, None], el[i][:, :, None]
        B0, B1, TB, LB = e0[j][:, None], e1[j][:, None], et[j][:, None], el[j][:, None]
        close = ((dist(B0, A0, TA) <= dist_tol) & (dist(B1, A0, TA) <= dist_tol)
                 & (dist(A0, B0, TB) <= dist_tol) & (dist(A1, B0, TB) <= dist_tol) & (LA > 0) & (LB > 0))
        s0 = np.sum((B0 - A0) * TA, axis=-1)
        s1 = np.sum((B1 - A0) * TA, axis=-1)
        ov = np.minimum(np.maximum(s0, s1), LA) - np.maximum(np.minimum(s0, s1), 0.0)
        out[c0:c0 + chunk] = np.where(close, np.maximum(ov, 0.0), 0.0).sum(axis=(1, 2))
    return out


def candidate_pairs(polygons, dist_tol: float) -> np.ndarray:
    """Pairs ``(i, j)``, ``i < j``, of polygons within ``dist_tol`` [m] of each other (STRtree), sorted."""
    shapely = _shapely()
    if len(polygons) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    g = polygon_array(polygons)
    tree = shapely.STRtree(g)
    a, b = tree.query(g, predicate="dwithin", distance=float(dist_tol))
    keep = a < b
    pairs = np.column_stack([a[keep], b[keep]]).astype(np.int64)
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    return np.unique(pairs, axis=0)


def bond_pairs(polygons, *, dist_tol: float, min_length: float, fixed=None,
               region=None) -> tuple[np.ndarray, np.ndarray]:
    """Bonds between polygons that share an edge longer than ``min_length`` [m] (module doc).

    Args:
      polygons: sequence of convex ``[V, 2]`` vertex arrays [m].
      dist_tol: distance tolerance [m] of a shared edge.
      min_length: shortest shared edge [m] that makes a bond (> 0: never a bond without a shared
        edge of positive length).
      fixed: optional ``[P]`` bool; pairs of two fixed particles are not bonded.
      region: optional ``[P]`` int label (e.g. the connected ice region of each particle, -1 for
        none); pairs with different labels are not bonded.

    Returns:
      ``(pairs [B, 2] int64 sorted with i < j, lengths [B] m)``.
    """
    if not min_length > 0:
        raise SceneError(f"min_length = {min_length!r}: must be > 0 [m]")
    cand = candidate_pairs(polygons, dist_tol)
    if fixed is not None and len(cand):
        f = np.asarray(fixed, dtype=bool)
        cand = cand[~(f[cand[:, 0]] & f[cand[:, 1]])]
    if region is not None and len(cand):
        r = np.asarray(region)
        cand = cand[r[cand[:, 0]] == r[cand[:, 1]]]
    if len(cand) == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0)
    length = shared_edge_lengths(polygons, cand, dist_tol)
    ok = length > min_length
    return cand[ok], length[ok]
