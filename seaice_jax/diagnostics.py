"""Host-side diagnostics of a fractured scene: damage, floes (connected components), floe sizes.

Everything here takes numpy (or device) arrays and returns numpy; nothing is traced.  A *floe* is
a connected component of the graph whose nodes are the active particles and whose edges are the
intact bonds (``scipy.sparse.csgraph.connected_components``).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


def damage(scene, bond_intact) -> np.ndarray:
    """Beam damage: the number of broken (real) bonds of every particle, ``[N]`` int."""
    bi, bj = np.asarray(scene.bond_i), np.asarray(scene.bond_j)
    broken = np.asarray(scene.bond_active, bool) & ~np.asarray(bond_intact, bool)
    n = np.shape(scene.area)[0]
    return np.bincount(bi[broken], minlength=n) + np.bincount(bj[broken], minlength=n)


def n_intact(bond_intact, scene=None) -> int:
    """Number of intact real bonds (``scene`` given: padding bonds are ignored)."""
    m = np.asarray(bond_intact, bool)
    if scene is not None:
        m = m & np.asarray(scene.bond_active, bool)
    return int(m.sum())


def bond_lengths(scene, rel_tol: float = 1e-3) -> np.ndarray:
    """Length [m] of the shared edge of every bond, ``[B]`` (0 for padding bonds), in the reference
    configuration: the beam's width as the scene builder bonds it.

    ``rel_tol`` is the distance tolerance of a shared edge in mean particle sizes (``sqrt`` of the
    mean area): the default, 1e-3, is 1.7 m for the Nares particles, above the float32 round-off of
    a compact scene file (mm) and far below any real gap."""
    from .scene.bonding import shared_edge_lengths

    active = np.asarray(scene.active, bool)
    size = float(np.sqrt(np.mean(np.asarray(scene.area)[active])))
    xr, nv, v = np.asarray(scene.x_ref, np.float64), np.asarray(scene.n_vertices), np.asarray(scene.vertices)
    polygons = [xr[k] + v[k, :int(nv[k])] for k in range(len(nv))]
    real = np.asarray(scene.bond_active, bool)
    pairs = np.column_stack([np.asarray(scene.bond_i), np.asarray(scene.bond_j)])[real]
    out = np.zeros(real.size)
    out[real] = shared_edge_lengths(polygons, pairs, rel_tol * size)
    return out


def crack_length(scene, bond_intact, lengths=None) -> float:
    """Total length [m] of the cracks: the summed shared-edge lengths of the broken real bonds.

    Unlike the broken bond fraction, it does not depend on the particle size for the same cracks
    (a crack of length L breaks about L / d bonds of particles of size d, out of a number of bonds
    that grows as 1 / d^2).  ``lengths``: :func:`bond_lengths` of the scene, if already computed."""
    lengths = bond_lengths(scene) if lengths is None else np.asarray(lengths)
    broken = np.asarray(scene.bond_active, bool) & ~np.asarray(bond_intact, bool)
    return float(np.sum(lengths[broken]))


def floe_labels(scene, bond_intact, *, include_fixed: bool = True) -> tuple[int, np.ndarray]:
    """Floe label of every particle.

    Args:
      scene: the scene (``active``, ``fixed``, bond topology).
      bond_intact: ``[B]`` bool mask (one frame).
      include_fixed: if False, fixed (boundary) particles are left out of the graph (label -1), so
        ice frozen to the coast by bonds to fixed cells still counts as one floe per connected piece.

    Returns:
      ``(n_floes, labels [N])``; labels ``0 .. n_floes - 1`` on the particles in the graph and ``-1``
      on padding (and on fixed particles when ``include_fixed=False``).  Labels are ordered by the
      smallest particle index of each floe (deterministic).
    """
    active = np.asarray(scene.active, bool)
    node = active.copy()
    if not include_fixed:
        node &= ~np.asarray(scene.fixed, bool)
    bi, bj = np.asarray(scene.bond_i), np.asarray(scene.bond_j)
    keep = np.asarray(bond_intact, bool) & np.asarray(scene.bond_active, bool) & node[bi] & node[bj]
    idx = np.flatnonzero(node)
    n_nodes = len(idx)
    labels = np.full(active.shape[0], -1, dtype=np.int64)
    if n_nodes == 0:
        return 0, labels
    remap = np.full(active.shape[0], -1, dtype=np.int64)
    remap[idx] = np.arange(n_nodes)
    g = coo_matrix((np.ones(int(keep.sum())), (remap[bi[keep]], remap[bj[keep]])), shape=(n_nodes, n_nodes))
    n_floes, lab = connected_components(g, directed=False)
    # relabel in order of first appearance (smallest particle index first)
    _, first = np.unique(lab, return_index=True)
    order = np.argsort(first)
    rank = np.empty(n_floes, dtype=np.int64)
    rank[order] = np.arange(n_floes)
    labels[idx] = rank[lab]
    return int(n_floes), labels


def n_fragments(scene, bond_intact, *, include_fixed: bool = True, min_particles: int = 1) -> int:
    """Number of floes with at least ``min_particles`` particles (see :func:`floe_labels`)."""
    n, labels = floe_labels(scene, bond_intact, include_fixed=include_fixed)
    if n == 0:
        return 0
    counts = np.bincount(labels[labels >= 0], minlength=n)
    return int(np.sum(counts >= min_particles))


def floe_areas(scene, bond_intact, *, include_fixed: bool = True) -> np.ndarray:
    """Area [m^2] of every floe, ``[n_floes]``, in label order (see :func:`floe_labels`)."""
    n, labels = floe_labels(scene, bond_intact, include_fixed=include_fixed)
    area = np.asarray(scene.area, np.float64)
    ok = labels >= 0
    return np.bincount(labels[ok], weights=area[ok], minlength=n)


def floe_size_distribution(areas, bins=None) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative floe size distribution: for each size ``d`` (equivalent diameter
    ``2 sqrt(A / pi)`` [m]), the number of floes of size ``>= d``.

    Args:
      areas: floe areas [m^2] (e.g. :func:`floe_areas`).
      bins: sizes [m] at which to evaluate (default: the sorted floe sizes themselves).

    Returns:
      ``(sizes [K] m, counts [K])``: ``counts[k] = #{floes with size >= sizes[k]}``.
    """
    d = 2.0 * np.sqrt(np.asarray(areas, np.float64) / np.pi)
    d_sorted = np.sort(d)
    sizes = d_sorted if bins is None else np.asarray(bins, np.float64)
    counts = len(d_sorted) - np.searchsorted(d_sorted, sizes, side="left")
    return sizes, counts


def _free_ice(scene) -> np.ndarray:
    return np.asarray(scene.active, bool) & ~np.asarray(scene.fixed, bool)


def exported_area(scene, positions, point, normal) -> np.ndarray:
    """Net area [m^2] of free ice carried across a gate, per frame.

    The gate is the straight line through ``point`` [m] perpendicular to ``normal`` (pointing
    downstream); a particle counts as exported once its centroid lies on the downstream side,
    ``(x - point) . normal > 0``.  Multiply by ``rho_i * thickness`` for the exported mass [kg].

    Args:
      scene: the scene (areas, active and fixed masks).
      positions: ``[T, N, 2]`` centroids [m] (or ``[N, 2]`` for one frame).
      point, normal: ``[2]`` each; ``normal`` need not be unit length.

    Returns:
      ``[T]`` area downstream of the gate minus that of the first frame (``[]`` for one frame:
      the area downstream, no subtraction).
    """
    x = np.asarray(positions, np.float64)
    n = np.asarray(normal, np.float64)
    if not np.hypot(*n) > 0:
        raise ValueError(f"exported_area: normal = {normal!r} must be a non-zero vector")
    side = (x - np.asarray(point, np.float64)) @ n > 0
    area = np.where(_free_ice(scene), np.asarray(scene.area, np.float64), 0.0)
    downstream = (side * area).sum(axis=-1)
    return downstream if x.ndim == 2 else downstream - downstream[0]


def transect(scene, positions, values, start, end, width: float, n_bins: int = 20):
    """Mean of a per-particle field along a transect (e.g. a velocity or stress profile across a
    channel).

    Particles (free ice only) whose centroid lies within ``width / 2`` of the segment
    ``start -> end`` [m] are binned by their distance along it.

    Args:
      positions: ``[N, 2]`` centroids of one frame [m]; values: ``[N]`` or ``[N, K]``.
      start, end: ``[2]`` end points [m]; width: band width [m]; n_bins: bins along the segment.

    Returns:
      ``(s [n_bins] m, mean [n_bins] or [n_bins, K], count [n_bins])``: bin centres measured from
      ``start``, the area-weighted mean in each bin (NaN where a bin is empty) and particle counts.
    """
    x = np.asarray(positions, np.float64)
    a, b = np.asarray(start, np.float64), np.asarray(end, np.float64)
    length = float(np.hypot(*(b - a)))
    if not length > 0 or not width > 0 or n_bins < 1:
        raise ValueError(f"transect: need start != end, width > 0 and n_bins >= 1 (got length {length}, "
                         f"width {width}, n_bins {n_bins})")
    t = (b - a) / length
    rel = x - a
    s = rel @ t
    off = rel @ np.array([-t[1], t[0]])
    inside = _free_ice(scene) & (np.abs(off) <= width / 2) & (s >= 0) & (s <= length)
    k = np.minimum((s / length * n_bins).astype(np.int64), n_bins - 1)
    w = np.where(inside, np.asarray(scene.area, np.float64), 0.0)
    v = np.asarray(values, np.float64)
    vv = v.reshape(v.shape[0], -1)
    wsum = np.bincount(k[inside], weights=w[inside], minlength=n_bins)
    sums = np.stack([np.bincount(k[inside], weights=(w * vv[:, c])[inside], minlength=n_bins)
                     for c in range(vv.shape[1])], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = sums / wsum[:, None]
    count = np.bincount(k[inside], minlength=n_bins)
    centres = (np.arange(n_bins) + 0.5) * length / n_bins
    return centres, (mean[:, 0] if v.ndim == 1 else mean), count
