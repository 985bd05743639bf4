"""From the cells of a power diagram to particles: ice, fixed boundary, dropped (host, numpy + shapely).

Each cell of the final diagram (clipped to the image box) is classified:

* a cell that holds no ice is dropped;
* **boundary particle** (fixed): a cell with ice whose *particle polygon* overlaps the land (the
  land mask, dilated by ``coast_tolerance`` m upstream) -- and, with ``border="fixed"``, a cell
  with ice that touches the image border.  The polygon is the convex hull of the cell within
  ``boundary_depth`` mean cell diameters of the cell's ice (a boundary cell over land can be huge;
  the trim keeps a band along the coast, inside the cell, so it still tiles without overlap).  The
  land test is made on this trimmed polygon, not on the whole cell: a large open-water cell that
  reaches a distant coast, but whose ice lies more than ``2 boundary_depth`` mean cell radii from
  it, is not fixed (issue 14: such cells made fixed particles 3.9 km out in the Kennedy Channel);
* **ice particle**: a cell entirely inside the ice (kept whole);
* **edge cell** (ice and open water, not fixed): handled by ``edge_rule``:

  - ``"match_area"`` (default): the candidate particle is the convex hull of the cell's ice
    (``edge_shape="clip"``; or the whole cell, ``"cell"``), scored by the fraction of it that is
    ice.  Candidates scoring at least ``ice_fraction_threshold`` are kept in decreasing score
    order while the ice particles' total area stays within the ice area the mask leaves to them
    (the image's ice area minus the ice inside the boundary particles): the hulls add the water of the
    ice edges' bays, so a fixed score threshold overshoots the image's ice area (issue 14: +2.7 %
    on Baffin, +12 % on the Greenland Sea at threshold 0.5); matching the area keeps the best-
    filled hulls and no more.  The one candidate that crosses the target is kept if that brings
    the total closer to it.
  - ``"threshold"``: every candidate scoring at least ``ice_fraction_threshold`` is kept (the
    rule before issue 14).
  - ``"paper"``: the paper's rule (West et al. 2022, section 4: "we define our ice particle
    geometries with the diagram cells that fall entirely within the ice extent, and take the cells
    that intersect the ice extent as our boundary particles"): every edge cell becomes a fixed
    boundary particle (trimmed like those on land).  Only interior cells move.

  With ``edge_shape="clip"``, when a cell's ice is scattered (its hull scores below the threshold)
  the hull of its largest ice piece is the candidate instead if that piece passes the threshold
  and holds at least ``min_piece_fraction`` of the cell's ice.

Every polygon is cleaned (:func:`seaice_jax.geometry.clean_polygon`) before the bonds are found,
so the bonds are made on exactly the vertices the scene stores.  Bonds: see
:mod:`seaice_jax.scene.bonding` (every pair sharing an edge longer than ``bond_min_length`` mean
cell diameters, except fixed-fixed pairs; with ``keep_floes_apart``, only pairs whose ice lies
mostly in the same connected ice region of the mask -- the floes of the image start unbonded).
"""

from __future__ import annotations

import math

import numpy as np

from .. import geometry
from ..errors import ConfigError, SceneError
from .bonding import BOND_DIST_TOL, BOND_MIN_LENGTH, bond_pairs, polygon_array
from .quantize import Density, Quantization, _shapely

BORDERS = ("free", "fixed")
EDGE_SHAPES = ("cell", "clip")
EDGE_RULES = ("match_area", "threshold", "paper")


def particles_from_cells(
    q: Quantization,
    *,
    land=None,
    ice_fraction_threshold: float = 0.5,
    edge_shape: str = "clip",
    edge_rule: str = "match_area",
    boundary_depth: float = 1.0,
    border: str = "free",
    max_vertices: int = 12,
    min_piece_fraction: float = 0.25,
    keep_floes_apart: bool = False,
    bond_dist_tol: float = BOND_DIST_TOL,
    bond_min_length: float = BOND_MIN_LENGTH,
    ice_area_target: float | None = None,
    region_labels: np.ndarray | None = None,
) -> dict:
    """Classify the cells of a quantization into ice / fixed / dropped and make their polygons.

    Args:
      q: the :class:`Quantization` of the ice region.
      land: shapely geometry of the land (m) or None.
      ice_fraction_threshold: lowest ice fraction (dimensionless, in (0, 1]) of a kept edge
        particle (module doc).
      edge_shape, edge_rule, boundary_depth, border, min_piece_fraction: see the module doc.
      max_vertices: trimmed and clipped polygons (boundary particles, clipped edge cells) are
        reduced to at most this many vertices (cells kept whole are never changed).
      keep_floes_apart: bond only particles of the same connected ice region (module doc).
      bond_dist_tol, bond_min_length: the shared-edge distance tolerance and the shortest bonded
        edge, in mean cell diameters (:mod:`seaice_jax.scene.bonding`).
      region_labels: optional ``[H, W]`` int image of the ice regions over the box (-1: none; see
        :func:`seaice_jax.scene.image.ice_regions`); default: the polygons of the ice region.
      ice_area_target: the ice area [m^2] ``edge_rule="match_area"`` matches (ice particles plus
        the ice inside boundary particles); default: the area of the ice region of ``q``.  The
        image builder passes the Otsu mask's area *before* cleaning (the morphological cleaning
        seals narrow leads; it should shape the outline, not add ice: +2.5 % on the Greenland Sea).

    Returns:
      dict with ``polygons`` (list of ``[V, 2]`` arrays, CCW, m), ``fixed`` [P] bool, ``cell``
      [P] index of the source cell, ``bonds`` [B, 2] pairs into ``polygons``, ``bond_length``
      [B] m, ``kind`` [N cells] str array ('ice', 'edge_ice', 'fixed', 'dropped_water',
      'dropped_empty', 'dropped_degenerate'), ``ice_area`` [P] m^2 (particle ∩ ice), ``region``
      [P] (dominant ice region of each particle), ``edge_info``.
    """
    shapely = _shapely()
    if not 0.0 < ice_fraction_threshold <= 1.0:
        raise ConfigError(f"ice_fraction_threshold = {ice_fraction_threshold!r}: must lie in (0, 1]")
    if edge_shape not in EDGE_SHAPES:
        raise ConfigError(f"edge_shape = {edge_shape!r}: expected one of {', '.join(EDGE_SHAPES)}")
    if edge_rule not in EDGE_RULES:
        raise ConfigError(f"edge_rule = {edge_rule!r}: expected one of {', '.join(EDGE_RULES)}")
    if border not in BORDERS:
        raise ConfigError(f"border = {border!r}: expected one of {', '.join(BORDERS)}")
    if not boundary_depth > 0:
        raise ConfigError(f"boundary_depth = {boundary_depth!r}: must be > 0 (mean cell diameters)")
    if not (bond_dist_tol > 0 and bond_min_length > 0):
        raise ConfigError(f"bond_dist_tol = {bond_dist_tol!r}, bond_min_length = {bond_min_length!r}: "
                          "must be > 0 (mean cell diameters)")
    dens: Density = q.density
    n = len(q.cells)
    x0, y0, x1, y1 = dens.box
    scale = max(x1 - x0, y1 - y0)
    cells = np.empty(n, dtype=object)
    nonempty = np.array([len(c) >= 3 for c in q.cells])
    for i in range(n):
        cells[i] = shapely.Polygon(q.cells[i]) if nonempty[i] else shapely.Polygon()
    a_cell = shapely.area(cells)
    a_ice, _, _ = dens.ice_moments(cells)
    has_ice = a_ice > 1e-9 * np.maximum(a_cell, 1e-300)
    land_d = None
    if land is not None and not land.is_empty and not _is_empty_in_box(land, dens.box):
        land_d = Density(land, dens.box, background=0.0)
    a_land = land_d.ice_moments(cells)[0] if land_d is not None else np.zeros(n)
    frac = np.where(a_cell > 0, a_ice / np.maximum(a_cell, 1e-300), 0.0)
    interior = frac >= 1.0 - 1e-9
    r_mean = math.sqrt(dens.ice_area / (math.pi * max(n, 1)))
    geoms = cells.copy()

    # boundary particles: the trimmed polygon of every candidate, fixed if it overlaps the land
    cand = has_ice & ~interior & (a_land > 1e-7 * np.maximum(a_cell, 1e-300))
    if border == "fixed":
        eps = 1e-9 * scale
        on_border = np.array([
            len(c) >= 3 and (c[:, 0].min() <= x0 + eps or c[:, 0].max() >= x1 - eps
                             or c[:, 1].min() <= y0 + eps or c[:, 1].max() >= y1 - eps) for c in q.cells])
        cand |= has_ice & on_border
    edge_all = has_ice & ~interior
    if edge_rule == "paper":
        cand = edge_all | cand
    trimmed = np.empty(n, dtype=object)
    idx = np.nonzero(cand)[0]
    if len(idx):
        band = shapely.buffer(_intersect_pieces(cells[idx], dens), 2.0 * boundary_depth * r_mean, quad_segs=2)
        trimmed[idx] = shapely.convex_hull(shapely.intersection(cells[idx], band))
    fixed = np.zeros(n, bool)
    if len(idx):
        if edge_rule == "paper":
            fixed[idx] = True
        else:
            t_land = land_d.ice_moments(trimmed[idx])[0] if land_d is not None else np.zeros(len(idx))
            fixed[idx] = t_land > 1e-7 * np.maximum(shapely.area(trimmed[idx]), 1e-300)
            if border == "fixed":
                fixed[idx] |= on_border[idx]
    geoms[fixed] = trimmed[fixed]
    edge = edge_all & ~fixed
    ice = ~fixed & has_ice & interior

    # edge cells: candidate polygons and their ice fraction (score)
    score = np.zeros(n)
    eidx = np.nonzero(edge)[0]
    if edge_shape == "clip" and len(eidx):
        parts = _intersect_pieces(cells[eidx], dens)
        hulls = shapely.convex_hull(parts)
        ah = shapely.area(hulls)
        score[eidx] = np.where(ah > 0, a_ice[eidx] / np.maximum(ah, 1e-300), 0.0)
        for k in np.nonzero(score[eidx] < ice_fraction_threshold)[0]:
            pieces = shapely.get_parts(parts[k])
            if len(pieces) < 2:
                continue
            big = pieces[int(np.argmax(shapely.area(pieces)))]
            hb = shapely.convex_hull(big)
            sb = big.area / hb.area if hb.area > 0 else 0.0
            if sb >= ice_fraction_threshold and big.area >= min_piece_fraction * a_ice[eidx[k]]:
                hulls[k] = hb
                score[eidx[k]] = sb
        geoms[eidx] = hulls
    elif len(eidx):
        score[eidx] = frac[eidx]
    ok = edge & (score >= ice_fraction_threshold)
    edge_info = {"rule": edge_rule, "candidates": int(ok.sum()), "edge_cells": int(edge.sum())}
    if edge_rule == "match_area" and ok.any():
        a_geom = shapely.area(geoms)
        a_fixed_ice = dens.ice_moments(geoms[fixed])[0].sum() if fixed.any() else 0.0
        total = dens.ice_area if ice_area_target is None else float(ice_area_target)
        target = total - a_fixed_ice - a_cell[ice].sum()
        c_idx = np.nonzero(ok)[0]
        order = c_idx[np.lexsort((c_idx, -score[c_idx]))]
        cum = np.cumsum(a_geom[order])
        m = int(np.searchsorted(cum, target, side="right"))  # candidates fully within the target
        if m < len(order) and abs(cum[m] - target) < abs(target - (cum[m - 1] if m > 0 else 0.0)):
            m += 1
        ok = np.zeros(n, bool)
        ok[order[:m]] = True
        edge_info.update(target_area_m2=float(target), kept_area_m2=float(cum[m - 1]) if m else 0.0,
                         lowest_kept_score=float(score[order[m - 1]]) if m else None)
    edge_kept = ok
    kind = np.full(n, "dropped_empty", dtype=object)
    kind[has_ice] = "dropped_water"
    kind[ice] = "ice"
    kind[edge_kept] = "edge_ice"
    kind[fixed] = "fixed"

    keep = ice | edge_kept | fixed
    polygons, cell_index, fixed_flags = [], [], []
    for i in np.nonzero(keep)[0]:
        g = geoms[i]
        if g.is_empty or g.geom_type != "Polygon" or g.area <= 1e-9 * a_cell[i]:
            kind[i] = "dropped_degenerate"
            continue
        v = q.cells[i] if g is cells[i] else reduce_vertices(np.asarray(g.exterior.coords)[:-1], max_vertices)
        try:
            v = geometry.clean_polygon(v, index=int(i))
        except SceneError:
            kind[i] = "dropped_degenerate"
            continue
        polygons.append(v)
        cell_index.append(i)
        fixed_flags.append(bool(fixed[i]))
    cell_index = np.array(cell_index, dtype=np.int64)
    fixed_flags = np.array(fixed_flags, dtype=bool)
    pg = polygon_array(polygons)
    ice_area_p = dens.ice_moments(pg)[0] if len(pg) else np.zeros(0)
    if not len(pg):
        region = np.zeros(0, np.int64)
    elif region_labels is not None:
        region = dominant_label(pg, region_labels, dens.box)
    else:
        region = dominant_region(pg, dens)
    d = 2.0 * r_mean
    bonds, blen = (bond_pairs(polygons, dist_tol=bond_dist_tol * d, min_length=bond_min_length * d,
                              fixed=fixed_flags, region=region if keep_floes_apart else None)
                   if polygons else (np.zeros((0, 2), np.int64), np.zeros(0)))
    return {
        "polygons": polygons,
        "fixed": fixed_flags,
        "cell": cell_index,
        "bonds": bonds,
        "bond_length": blen,
        "kind": kind.astype(str),
        "ice_area": ice_area_p,
        "region": region,
        "cell_ice_area": a_ice,
        "cell_area": a_cell,
        "cell_land_area": a_land,
        "cell_solidity": score,
        "edge_info": edge_info,
    }


def ice_regions(dens: Density) -> np.ndarray:
    """Connected ice region of each piece of ``dens`` (``[pieces]`` int; regions are the
    polygons of the ice domain, i.e. the 4-connected components of a pixel mask)."""
    shapely = _shapely()
    regions = shapely.get_parts(dens.domain)
    pts = shapely.point_on_surface(dens.pieces)
    ri, pi = shapely.STRtree(regions).query(pts, predicate="within")
    lab = np.full(len(dens.pieces), -1, dtype=np.int64)
    lab[ri] = pi
    return lab


def dominant_region(polys, dens: Density) -> np.ndarray:
    """For each polygon, the ice region holding most of its ice (-1 without ice)."""
    shapely = _shapely()
    lab = ice_regions(dens)
    out = np.full(len(polys), -1, dtype=np.int64)
    ci, pj = dens.tree.query(polys, predicate="intersects")
    if len(ci) == 0:
        return out
    a = shapely.area(shapely.intersection(polys[ci], dens.pieces[pj]))
    key = ci * (int(lab.max()) + 2) + (lab[pj] + 1)
    uk, inv = np.unique(key, return_inverse=True)
    tot = np.bincount(inv, weights=a)
    pc, rg = uk // (int(lab.max()) + 2), uk % (int(lab.max()) + 2) - 1
    order = np.lexsort((-tot, pc))  # per polygon, largest area first
    first = np.r_[True, pc[order][1:] != pc[order][:-1]]
    sel = order[first]
    has = tot[sel] > 0
    out[pc[sel][has]] = rg[sel][has]
    return out


def dominant_label(polys, labels: np.ndarray, box) -> np.ndarray:
    """For each polygon, the most frequent label >= 0 of ``labels [H, W]`` (an image over ``box``,
    row 0 at the top) among the pixel centres inside it (-1 if none)."""
    shapely = _shapely()
    labels = np.asarray(labels)
    h, w = labels.shape
    x0, y0, x1, y1 = box
    r, c = np.nonzero(labels >= 0)
    px = x0 + (c + 0.5) * (x1 - x0) / w
    py = y1 - (r + 0.5) * (y1 - y0) / h
    out = np.full(len(polys), -1, dtype=np.int64)
    if len(r) == 0:
        return out
    pi, gi = shapely.STRtree(polys).query(shapely.points(px, py), predicate="within")
    if len(pi) == 0:
        return out
    lab = labels[r[pi], c[pi]].astype(np.int64)
    m = int(lab.max()) + 1
    uk, cnt = np.unique(gi * m + lab, return_counts=True)
    g, lb = uk // m, uk % m
    order = np.lexsort((-cnt, g))
    first = np.r_[True, g[order][1:] != g[order][:-1]]
    out[g[order][first]] = lb[order][first]
    return out


def reduce_vertices(v: np.ndarray, max_vertices: int = 12, rel_area: float = 1e-4) -> np.ndarray:
    """Drop vertices of a convex polygon ``[V, 2]``: first those whose removal costs less than
    ``rel_area`` of its area (near-collinear points), then the cheapest ones until at most
    ``max_vertices`` remain.  Removing a vertex of a convex polygon leaves a convex polygon inside
    it, so a reduced particle never overlaps its neighbours."""
    v = np.asarray(v, dtype=np.float64)
    if len(v) < 4:
        return v
    total = geometry.signed_area(v) if geometry.signed_area(v) > 0 else -geometry.signed_area(v)

    def costs(p):
        a, b, c = np.roll(p, 1, axis=0), p, np.roll(p, -1, axis=0)
        return 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))

    while len(v) > 3:
        cst = costs(v)
        k = int(np.argmin(cst))
        if len(v) > max_vertices or cst[k] < rel_area * total:
            v = np.delete(v, k, axis=0)
        else:
            break
    return v


def _is_empty_in_box(geom, box) -> bool:
    shapely = _shapely()
    return shapely.intersection(geom, shapely.box(*box)).area <= 0


def _intersect_pieces(cells, dens: Density):
    """``cells ∩ ice`` as geometries (union of the intersections with the ice pieces)."""
    shapely = _shapely()
    ci, pj = dens.tree.query(cells, predicate="intersects")
    out = np.empty(len(cells), dtype=object)
    out[:] = [shapely.Polygon()] * len(cells)
    if len(ci) == 0:
        return out
    inter = shapely.intersection(cells[ci], dens.pieces[pj])
    order = np.argsort(ci, kind="stable")
    ci, inter = ci[order], inter[order]
    starts = np.flatnonzero(np.r_[True, ci[1:] != ci[:-1]])
    for a, b in zip(starts, np.r_[starts[1:], len(ci)]):
        parts = inter[a:b]
        out[ci[a]] = parts[0] if len(parts) == 1 else shapely.union_all(parts)
    return out
