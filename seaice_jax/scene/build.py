"""Build a padded :class:`~seaice_jax.state.Scene` from a list of convex polygons (host, numpy).

This is the one place where polygons become particles: the image pipeline, the channel and the
built-in sheet all end here.
"""

from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np
from scipy.spatial import cKDTree

from .. import geometry
from ..errors import SceneError
from ..state import Scene


def shared_edge_pairs(polygons: Sequence[np.ndarray], *, rel_tol: float = 1e-6, min_overlap: float = 1e-3) -> np.ndarray:
    """Pairs ``(i, j)``, ``i < j``, of polygons that share a boundary segment.

    Two polygons share an edge when an edge of one and an edge of the other are collinear (within
    ``rel_tol`` of the polygon size) and overlap over more than ``min_overlap`` of the shorter
    edge.  This also finds T-junctions (an edge of one cell along part of a longer edge of another).

    Returns:
      ``[P, 2]`` int array, sorted.
    """
    n = len(polygons)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    cents = np.array([p.mean(axis=0) for p in polygons])
    radii = np.array([np.max(np.linalg.norm(p - c, axis=1)) for p, c in zip(polygons, cents)])
    tree = cKDTree(cents)
    cand = tree.query_pairs(r=2.0 * float(radii.max()) * (1 + 1e-9), output_type="ndarray")
    pairs = []
    for i, j in cand:
        if np.linalg.norm(cents[i] - cents[j]) > radii[i] + radii[j] + 1e-9 * (radii[i] + radii[j]):
            continue
        if _share_edge(polygons[i], polygons[j], rel_tol * max(radii[i], radii[j]), min_overlap):
            pairs.append((min(i, j), max(i, j)))
    if not pairs:
        return np.zeros((0, 2), dtype=np.int64)
    return np.array(sorted(set(pairs)), dtype=np.int64)


def _share_edge(a: np.ndarray, b: np.ndarray, tol: float, min_overlap: float) -> bool:
    a0, a1 = a, np.roll(a, -1, axis=0)
    b0, b1 = b, np.roll(b, -1, axis=0)
    for p, q in zip(a0, a1):
        e = q - p
        le = np.linalg.norm(e)
        if le == 0:
            continue
        t = e / le
        nrm = np.array([-t[1], t[0]])
        # distance of b's edge endpoints to the line through (p, q)
        d0 = (b0 - p) @ nrm
        d1 = (b1 - p) @ nrm
        ok = (np.abs(d0) <= tol) & (np.abs(d1) <= tol)
        if not np.any(ok):
            continue
        s0 = (b0[ok] - p) @ t
        s1 = (b1[ok] - p) @ t
        lo = np.maximum(np.minimum(s0, s1), 0.0)
        hi = np.minimum(np.maximum(s0, s1), le)
        lb = np.abs(s1 - s0)
        if np.any(hi - lo > min_overlap * np.minimum(lb, le)):
            return True
    return False


def scene_from_polygons(
    polygons: Iterable,
    *,
    fixed=None,
    bonds="shared_edges",
    cohesion_seed: int = 0,
    particle_capacity: int | None = None,
    bond_capacity: int | None = None,
    vertex_capacity: int | None = None,
    bond_fixed_pairs: bool = True,
    provenance: dict | None = None,
) -> Scene:
    """Turn convex polygons (vertices in metres) into a padded scene.

    Args:
      polygons: sequence of ``[V_k, 2]`` vertex arrays [m], convex; either orientation (stored
        counter-clockwise); repeated closing vertex allowed.
      fixed: optional boolean sequence, True for boundary (coastline) particles that never move.
      bonds: ``"shared_edges"`` (bond every pair of polygons that share an edge), ``"none"``, or an
        explicit ``[P, 2]`` sequence of particle index pairs.
      cohesion_seed: seed of the per-particle uniform draw that sets the cohesion in
        ``[c_min, c_max]`` (recorded in the provenance).
      particle_capacity, bond_capacity, vertex_capacity: pad to these sizes (default: exact).
      bond_fixed_pairs: if False, pairs of two fixed particles are not bonded (they carry no
        load that matters and only cost time).  Default True keeps every shared edge.
      provenance: extra ``key: value`` strings recorded in the scene and its output files.

    Returns:
      a :class:`Scene` (numpy arrays, float64).

    Raises:
      SceneError: for a non-convex or degenerate polygon, overlapping polygons, a bond to itself,
        out of range or between polygons that are apart, a duplicate bond, or a capacity below
        the real size (:func:`check_layout` states the tolerances).
    """
    polys = [geometry.clean_polygon(p, index=k) for k, p in enumerate(polygons)]
    n = len(polys)
    if n == 0:
        raise SceneError("scene_from_polygons: no polygons given")
    fixed_arr = np.zeros(n, dtype=bool) if fixed is None else np.asarray(fixed, dtype=bool).reshape(-1)
    if fixed_arr.shape != (n,):
        raise SceneError(f"fixed: expected {n} flags, got {fixed_arr.shape[0]}")

    if isinstance(bonds, str):
        if bonds == "shared_edges":
            pairs = shared_edge_pairs(polys)
        elif bonds == "none":
            pairs = np.zeros((0, 2), dtype=np.int64)
        else:
            raise SceneError(f"bonds = {bonds!r}: expected 'shared_edges', 'none' or a list of pairs")
    else:
        pairs = np.asarray(bonds, dtype=np.int64).reshape(-1, 2)
        if pairs.size and (pairs.min() < 0 or pairs.max() >= n):
            bad = pairs[(pairs < 0).any(1) | (pairs >= n).any(1)][0]
            raise SceneError(f"bonds: pair {tuple(bad)} refers to a particle outside 0..{n - 1}")
        if np.any(pairs[:, 0] == pairs[:, 1]):
            bad = pairs[pairs[:, 0] == pairs[:, 1]][0]
            raise SceneError(f"bonds: pair {tuple(bad)} bonds a particle to itself")
        key = np.sort(pairs, axis=1)
        uniq, counts = np.unique(key, axis=0, return_counts=True)
        if np.any(counts > 1):
            raise SceneError(f"bonds: pair {tuple(uniq[counts > 1][0])} is listed twice")
    if not bond_fixed_pairs and len(pairs):
        pairs = pairs[~(fixed_arr[pairs[:, 0]] & fixed_arr[pairs[:, 1]])]
    check_layout(polys, pairs)

    v_real = max(len(p) for p in polys)
    v_cap = v_real if vertex_capacity is None else int(vertex_capacity)
    n_cap = n if particle_capacity is None else int(particle_capacity)
    b_cap = len(pairs) if bond_capacity is None else int(bond_capacity)
    if v_cap < v_real:
        raise SceneError(f"vertex_capacity = {v_cap} is below the largest polygon ({v_real} vertices)")
    if n_cap < n:
        raise SceneError(f"particle_capacity = {n_cap} is below the number of polygons ({n})")
    if b_cap < len(pairs):
        raise SceneError(f"bond_capacity = {b_cap} is below the number of bonds ({len(pairs)})")

    cents = np.array([geometry.centroid(p) for p in polys])
    body = [p - c for p, c in zip(polys, cents)]
    verts, nv = geometry.pad_vertices(body, v_cap)
    area = np.array([geometry.signed_area(p) for p in polys])
    j2 = np.array([geometry.polar_second_moment(p) for p in polys])
    j3 = np.array([geometry.third_polar_moment(p) for p in polys])

    def pad(a, size, fill=0):
        out = np.full((size,) + a.shape[1:], fill, dtype=a.dtype)
        out[: len(a)] = a
        return out

    rng = np.random.default_rng(cohesion_seed)
    cohesion_u = rng.random(n)

    bi = pairs[:, 0] if len(pairs) else np.zeros(0, np.int64)
    bj = pairs[:, 1] if len(pairs) else np.zeros(0, np.int64)
    d0 = cents[bj] - cents[bi] if len(pairs) else np.zeros((0, 2))
    L0 = np.linalg.norm(d0, axis=1)
    if np.any(L0 <= 0):
        k = int(np.argmin(L0))
        raise SceneError(f"bond {k} ({bi[k]}, {bj[k]}) joins two particles with the same centroid")

    # padding: particle slots at the origin with unit-size dummy geometry is avoided on purpose --
    # zero area marks them; every division by area goes through seaice_jax.safe.
    prov = {"cohesion_seed": str(int(cohesion_seed)), "n_polygons": str(n)}
    prov.update({k: str(v) for k, v in (provenance or {}).items()})
    return Scene(
        x_ref=pad(cents, n_cap),
        vertices=pad(verts, n_cap),
        n_vertices=pad(nv, n_cap),
        area=pad(area, n_cap),
        second_moment=pad(j2, n_cap),
        third_moment=pad(j3, n_cap),
        radius=pad(np.sqrt(area / np.pi), n_cap),
        active=pad(np.ones(n, bool), n_cap, False),
        fixed=pad(fixed_arr, n_cap, False),
        cohesion_u=pad(cohesion_u, n_cap),
        bond_i=pad(bi.astype(np.int32), b_cap),
        bond_j=pad(bj.astype(np.int32), b_cap),
        bond_active=pad(np.ones(len(pairs), bool), b_cap, False),
        bond_d0=pad(d0, b_cap),
        bond_L0=pad(L0, b_cap, 0.0),
        bond_theta_i0=np.zeros(b_cap),
        bond_theta_j0=np.zeros(b_cap),
        provenance=tuple(sorted(prov.items())),
    )


#: largest overlap depth of two polygons, and largest gap a bond may span, in units of the smaller
#: polygon's equivalent radius ``sqrt(A / pi)``.  Tessellations touch to round-off (1e-10 m); the
#: contact tests start pairs up to 0.5 m into overlap with 564 m radii (9e-4); a bond is a beam
#: across a shared edge, so a gap of a hundredth of a particle is not a shared edge.
LAYOUT_TOL = 1e-2


def check_layout(polygons: Sequence[np.ndarray], pairs: np.ndarray, *, tol: float = LAYOUT_TOL) -> None:
    """Refuse polygons that overlap, and bonds between polygons that are apart (host, shapely).

    The overlap *depth* of two polygons is ``2 A / P`` of their intersection (area ``A``,
    perimeter ``P``): the width of a strip-shaped overlap.  A depth above ``tol`` times the smaller
    polygon's equivalent radius, or a bonded pair whose boundaries are more than that apart, raises.

    Args:
      polygons: convex ``[V, 2]`` vertex arrays [m].
      pairs: ``[B, 2]`` bonded particle indices.
      tol: relative tolerance (see :data:`LAYOUT_TOL`).

    Raises:
      SceneError: naming the first offending pair, its depth or gap [m] and the limit.
    """
    import shapely

    if len(polygons) < 2:
        return
    g = geometry.polygon_array(polygons)
    r_eq = np.sqrt(np.abs(shapely.area(g)) / np.pi)
    a, b = shapely.STRtree(g).query(g, predicate="intersects")
    keep = a < b
    a, b = a[keep], b[keep]
    if len(a):
        # snap-rounded overlay on a grid of 1e-9 of the coordinates' size (1e-3 m for a 1000 km
        # scene: far below ``tol``): GEOS 3.14's floating overlay returned a whole polygon as the
        # intersection of two Voronoi cells that share an edge whose end points differ by 1e-13 m
        # (``sj.sheet(6, 5, seed=3)``, cells 15 and 20: ``tests/test_scene_pipeline.py``)
        grid = 1e-9 * max(1.0, float(np.max(np.abs(np.concatenate([np.asarray(p, float) for p in polygons])))))
        inter = shapely.intersection(g[a], g[b], grid_size=grid)
        area, perim = shapely.area(inter), shapely.length(inter)
        depth = np.where(perim > 0, 2.0 * area / np.where(perim > 0, perim, 1.0), 0.0)
        limit = tol * np.minimum(r_eq[a], r_eq[b])
        bad = np.flatnonzero(depth > limit)
        if len(bad):
            k = bad[np.argmax(depth[bad] / limit[bad])]
            raise SceneError(
                f"polygons {a[k]} and {b[k]} overlap: {area[k]:.4g} m^2, {depth[k]:.4g} m deep "
                f"(limit {limit[k]:.3g} m = {tol:g} of the smaller equivalent radius); ice particles must not overlap")
    if len(pairs):
        i, j = np.asarray(pairs)[:, 0], np.asarray(pairs)[:, 1]
        gap = shapely.distance(g[i], g[j])
        limit = tol * np.minimum(r_eq[i], r_eq[j])
        bad = np.flatnonzero(gap > limit)
        if len(bad):
            k = bad[np.argmax(gap[bad] / limit[bad])]
            raise SceneError(
                f"bond ({i[k]}, {j[k]}): the polygons are {gap[k]:.4g} m apart (limit {limit[k]:.3g} m = {tol:g} "
                f"of the smaller equivalent radius); a bond joins polygons that share an edge")


def polygons_of(scene: Scene) -> list[np.ndarray]:
    """The real polygons of a scene in world coordinates at the reference configuration."""
    s = scene.to_numpy()
    out = []
    for k in range(s.n_particles):
        if not s.active[k]:
            continue
        m = int(s.n_vertices[k])
        out.append(s.vertices[k, :m] + s.x_ref[k])
    return out
