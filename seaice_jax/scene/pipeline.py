"""From an image (or an ice region) to a bonded scene of polygon particles (the paper's section 4).

    image --Otsu/clean--> ice mask --exact pixel union--> ice region D
          --Lloyd + semi-discrete OT--> equal-ice-area power diagram
          --classification--> ice particles + fixed boundary particles --> bonds --> Scene

Coordinates: metres, ``x`` to the right (image columns), ``y`` up (image rows reversed), origin
at the lower-left corner of the image (``origin`` shifts it): pixel ``(r, c)`` is the square
``[x0 + c s, x0 + (c+1) s] x [y0 + (H-1-r) s, y0 + (H-r) s]`` for pixel size ``s``.

Classification of the cells of the final diagram (each cell clipped to the image box):

* a cell that holds no ice is dropped;
* **boundary particle** (fixed): a cell that overlaps both the ice and the land (the land mask,
  dilated by ``coast_tolerance`` m) -- the paper's rule "cells that intersect the ice extent"
  for consolidated ice against land; also, with ``border="fixed"``, a cell with ice that touches
  the image border.  Its polygon is the convex hull of the cell within ``boundary_depth`` mean
  cell diameters of the ice (a boundary cell over land can be huge; the trim keeps a band along
  the coast, inside the cell, so it still tiles without overlap);
* **ice particle**: a cell entirely inside the ice;
* **ice/open-water edge** (a cell overlapping the ice and open water, not land).  With
  ``edge_shape="clip"`` (default) the particle is the convex hull of the cell's ice part (inside
  the cell, so it overlaps nothing), kept if the ice fills at least ``ice_fraction_threshold``
  (default 0.5) of that hull, else dropped (an ice part made of scattered floes is not one
  particle; but see the fallback below).  Every cell holds the same ice area (the OT
  constraint), so a clipped edge particle has the ice area of an interior one.  When the ice of a cell is scattered (the hull test fails),
  the hull of its largest ice piece is kept instead if that piece passes the same test and holds
  at least ``min_piece_fraction`` (0.25) of the cell's ice.  With ``edge_shape="cell"`` the whole cell is kept if its
  ice fraction (ice area / cell area) reaches the threshold (cells at a water edge reach far into
  the water, where the density is nearly 0, so this keeps spiky cells: for comparison only).

Bonds: every pair of kept cells whose common power-diagram edge survives in both polygons
(length > 1e-6 of the mean cell diameter), except fixed-fixed pairs.  They are found exactly from
the diagram's adjacency and passed to :func:`~seaice_jax.scene.build.scene_from_polygons`.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from ..errors import ConfigError, SceneError
from ..plots import figure_png  # the build's figure (all figures live in seaice_jax.plots)
from ..state import Scene
from . import image as _image
from .build import scene_from_polygons
from .quantize import Density, Quantization, _shapely, mask_to_geometry, quantize

_BORDERS = ("free", "fixed")
_EDGE_SHAPES = ("cell", "clip")


# ================================================================================ classification
def particles_from_cells(
    q: Quantization,
    *,
    land=None,
    ice_fraction_threshold: float = 0.5,
    edge_shape: str = "clip",
    boundary_depth: float = 1.0,
    border: str = "free",
    max_vertices: int = 12,
    min_piece_fraction: float = 0.25,
) -> dict:
    """Classify the cells of a quantization into ice / fixed / dropped and make their polygons.

    Args:
      q: the :class:`Quantization` of the ice region.
      land: shapely geometry of the land (m) or None.
      ice_fraction_threshold, edge_shape, boundary_depth, border: see the module doc.
      min_piece_fraction: see the module doc (the largest-piece fallback of scattered edge ice).
      max_vertices: trimmed and clipped polygons (boundary particles, clipped edge cells) are
        reduced to at most this many vertices (cells kept whole are never changed).

    Returns:
      dict with ``polygons`` (list of ``[V, 2]`` arrays, CCW, m), ``fixed`` [P] bool, ``cell``
      [P] index of the source cell, ``bonds`` [B, 2] pairs into ``polygons``, ``kind`` [N cells]
      str array ('ice', 'edge_ice', 'fixed', 'dropped_water', 'dropped_empty'), ``ice_area``
      [P] m^2 (particle ∩ ice).
    """
    shapely = _shapely()
    if not 0.0 < ice_fraction_threshold <= 1.0:
        raise ConfigError(f"ice_fraction_threshold = {ice_fraction_threshold!r}: must lie in (0, 1]")
    if edge_shape not in _EDGE_SHAPES:
        raise ConfigError(f"edge_shape = {edge_shape!r}: expected one of {', '.join(_EDGE_SHAPES)}")
    if border not in _BORDERS:
        raise ConfigError(f"border = {border!r}: expected one of {', '.join(_BORDERS)}")
    if not boundary_depth > 0:
        raise ConfigError(f"boundary_depth = {boundary_depth!r}: must be > 0 (mean cell diameters)")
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
    tol = 1e-9
    has_ice = a_ice > tol * np.maximum(a_cell, 1e-300)
    if land is not None and not land.is_empty:
        land_d = Density(land, dens.box, background=0.0) if not _is_empty_in_box(land, dens.box) else None
    else:
        land_d = None
    a_land = land_d.ice_moments(cells)[0] if land_d is not None else np.zeros(n)
    touches_land = a_land > 1e-7 * np.maximum(a_cell, 1e-300)
    frac = np.where(a_cell > 0, a_ice / np.maximum(a_cell, 1e-300), 0.0)
    interior = frac >= 1.0 - 1e-9
    fixed = has_ice & touches_land
    if border == "fixed":
        eps = 1e-9 * scale
        on_border = np.array([
            len(c) >= 3 and (c[:, 0].min() <= x0 + eps or c[:, 0].max() >= x1 - eps
                             or c[:, 1].min() <= y0 + eps or c[:, 1].max() >= y1 - eps) for c in q.cells])
        fixed |= has_ice & on_border
    edge = ~fixed & has_ice & ~interior
    ice = ~fixed & has_ice & interior
    geoms = cells.copy()
    r_mean = math.sqrt(dens.ice_area / (math.pi * max(n, 1)))
    solidity = np.zeros(n)
    if edge_shape == "clip":
        idx = np.nonzero(edge)[0]
        if len(idx):
            parts = _intersect_pieces(cells[idx], dens)
            hulls = shapely.convex_hull(parts)
            ah = shapely.area(hulls)
            solidity[idx] = np.where(ah > 0, a_ice[idx] / np.maximum(ah, 1e-300), 0.0)
            # scattered ice: fall back on the hull of the largest piece if that one is solid and big enough
            for k in np.nonzero(solidity[idx] < ice_fraction_threshold)[0]:
                pieces = shapely.get_parts(parts[k])
                if len(pieces) < 2:
                    continue
                big = pieces[int(np.argmax(shapely.area(pieces)))]
                hb = shapely.convex_hull(big)
                sb = big.area / hb.area if hb.area > 0 else 0.0
                if sb >= ice_fraction_threshold and big.area >= min_piece_fraction * a_ice[idx[k]]:
                    hulls[k] = hb
                    solidity[idx[k]] = sb
            geoms[idx] = hulls
        edge_kept = edge & (solidity >= ice_fraction_threshold)
    else:
        edge_kept = edge & (frac >= ice_fraction_threshold)
    kind = np.full(n, "dropped_empty", dtype=object)
    kind[has_ice] = "dropped_water"
    kind[ice] = "ice"
    kind[edge_kept] = "edge_ice"
    kind[fixed] = "fixed"

    keep = ice | edge_kept | fixed
    if np.any(fixed):
        idx = np.nonzero(fixed)[0]
        band = shapely.buffer(_intersect_pieces(cells[idx], dens), 2.0 * boundary_depth * r_mean, quad_segs=2)
        geoms[idx] = shapely.convex_hull(shapely.intersection(cells[idx], band))
    polygons, cell_index, fixed_flags = [], [], []
    for i in np.nonzero(keep)[0]:
        g = geoms[i]
        if g.is_empty or g.geom_type != "Polygon" or g.area <= 1e-9 * a_cell[i]:
            kind[i] = "dropped_degenerate"
            continue
        if g is cells[i]:
            v = q.cells[i]
        else:
            v = reduce_vertices(np.asarray(g.exterior.coords)[:-1], max_vertices)
        polygons.append(_ccw(v))
        cell_index.append(i)
        fixed_flags.append(bool(fixed[i]))
    cell_index = np.array(cell_index, dtype=np.int64)
    fixed_flags = np.array(fixed_flags, dtype=bool)
    bonds = _bonds(q, cell_index, fixed_flags, polygons, r_mean)
    pg = np.array([shapely.Polygon(p) for p in polygons], dtype=object)
    ice_area_p = dens.ice_moments(pg)[0] if len(pg) else np.zeros(0)
    return {
        "polygons": polygons,
        "fixed": fixed_flags,
        "cell": cell_index,
        "bonds": bonds,
        "kind": kind.astype(str),
        "ice_area": ice_area_p,
        "cell_ice_area": a_ice,
        "cell_area": a_cell,
        "cell_land_area": a_land,
        "cell_solidity": solidity,
    }


def reduce_vertices(v: np.ndarray, max_vertices: int = 12, rel_area: float = 1e-4) -> np.ndarray:
    """Drop vertices of a convex polygon ``[V, 2]``: first those whose removal costs less than
    ``rel_area`` of its area (near-collinear points), then the cheapest ones until at most
    ``max_vertices`` remain.  Removing a vertex of a convex polygon leaves a convex polygon inside
    it, so a reduced particle never overlaps its neighbours."""
    v = np.asarray(v, dtype=np.float64)
    if len(v) < 4:
        return v
    total = _area(v)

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


def _ccw(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    x, y = v[:, 0], v[:, 1]
    a = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    return v if a > 0 else v[::-1].copy()


def _bonds(q: Quantization, cell_index, fixed_flags, polygons, r_mean) -> np.ndarray:
    """Bonds from the diagram's adjacency: kept pairs whose common edge survives in both polygons."""
    shapely = _shapely()
    n = len(q.cells)
    pos = np.full(n, -1, dtype=np.int64)
    pos[cell_index] = np.arange(len(cell_index))
    e = q.edges
    if len(e) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    a, b = pos[e[:, 0]], pos[e[:, 1]]
    ok = (a >= 0) & (b >= 0)
    a, b, e = a[ok], b[ok], e[ok]
    ok = ~(fixed_flags[a] & fixed_flags[b])
    a, b, e = a[ok], b[ok], e[ok]
    if len(a) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    pg = np.array([shapely.Polygon(p) for p in polygons], dtype=object)
    # common boundary of the two final polygons (robust to clipping and trimming)
    common = shapely.intersection(shapely.boundary(pg[a]), shapely.boundary(pg[b]), grid_size=None)
    length = shapely.length(common)
    ok = length > 1e-6 * 2 * r_mean
    pairs = np.column_stack([np.minimum(a, b), np.maximum(a, b)])[ok]
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    pairs = np.unique(pairs, axis=0)
    return pairs


# ================================================================================ the scene
def build_scene_from_geometry(
    ice,
    n_particles: int,
    *,
    box,
    land=None,
    seed: int = 0,
    targets=None,
    lloyd_steps: int = 30,
    ice_fraction_threshold: float = 0.5,
    edge_shape: str = "clip",
    boundary_depth: float = 1.0,
    border: str = "free",
    cohesion_seed: int | None = None,
    provenance: dict | None = None,
    progress=None,
    background: float | None = None,
) -> tuple[Scene, dict, Quantization, dict]:
    """The pipeline from a vector ice region (shapely geometry in metres) to a scene.

    Returns ``(scene, report, quantization, classification)``; see
    :func:`build_scene_from_image` for the arguments and the report.
    """
    _shapely()  # a clear error now if shapely is missing
    t0 = time.perf_counter()
    n_particles = _check_count(n_particles)
    q = quantize(ice, n_particles, box=box, seed=seed, targets=targets, lloyd_steps=lloyd_steps,
                 progress=progress, background=background)
    t1 = time.perf_counter()
    cl = particles_from_cells(q, land=land, ice_fraction_threshold=ice_fraction_threshold, edge_shape=edge_shape,
                              boundary_depth=boundary_depth, border=border)
    if not cl["polygons"]:
        raise SceneError("no particle: every cell was dropped (too few cells for the ice, or a threshold too high)")
    if not np.any(~cl["fixed"]):
        raise SceneError(f"no free ice particle: all {len(cl['polygons'])} particles are fixed boundary cells "
                         "(request more particles)")
    prov = {
        "builder": "seaice_jax.scene.pipeline",
        "n_particles_requested": n_particles,
        "seed": seed,
        "targets": q.info["targets"],
        "lloyd_steps": q.info["lloyd_steps"],
        "ice_fraction_threshold": ice_fraction_threshold,
        "edge_shape": edge_shape,
        "boundary_depth": boundary_depth,
        "border": border,
        "box_m": " ".join(f"{v:.6g}" for v in box),
    }
    prov.update(provenance or {})
    scene = scene_from_polygons(cl["polygons"], fixed=cl["fixed"], bonds=cl["bonds"],
                                cohesion_seed=seed if cohesion_seed is None else cohesion_seed,
                                provenance=prov)
    t2 = time.perf_counter()
    report = _report(q, cl, scene, targets)
    report["seconds"] = {"quantize": t1 - t0, "classify_and_scene": t2 - t1, "total": t2 - t0}
    return scene, report, q, cl


def _check_count(n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or int(n) < 1:
        raise ConfigError(f"n_particles = {n!r}: must be a positive integer")
    return int(n)


def _cv(a) -> float:
    a = np.asarray(a, dtype=np.float64)
    return float(a.std() / a.mean()) if len(a) > 1 and a.mean() > 0 else float("nan")


def _report(q: Quantization, cl: dict, scene: Scene, targets) -> dict:
    kind = cl["kind"]
    dens = q.density
    ice_p = ~cl["fixed"]
    cell_of = cl["cell"]
    areas = np.array([_area(p) for p in cl["polygons"]])
    interior = np.array([kind[c] == "ice" for c in cell_of], dtype=bool)
    rel = np.abs(q.masses - q.targets) / q.targets
    nv = np.array([len(p) for p in cl["polygons"]])
    rep = {
        "n_cells": int(len(q.cells)),
        "n_particles": int(len(cl["polygons"])),
        "n_ice": int(ice_p.sum()),
        "n_ice_interior": int(interior.sum()),
        "n_ice_edge": int((ice_p & ~interior).sum()),
        "n_fixed": int(cl["fixed"].sum()),
        "n_dropped": int(np.sum(np.char.startswith(kind.astype(str), "dropped"))),
        "n_bonds": int(scene.n_active_bonds),
        "bonds_per_ice_particle": float(2 * len(cl["bonds"]) / max(int(ice_p.sum()), 1)),
        "ice_area_m2": float(dens.ice_area),
        "captured_fraction": float(cl["ice_area"][ice_p].sum() / dens.ice_area),
        "captured_fraction_with_fixed": float(cl["ice_area"].sum() / dens.ice_area),
        "ice_particle_area_m2_mean": float(areas[ice_p].mean()) if ice_p.any() else float("nan"),
        "area_cv_interior": _cv(areas[ice_p & interior]),
        "area_cv_ice_particles": _cv(areas[ice_p]),
        "ice_area_cv_ice_particles": _cv(cl["ice_area"][ice_p]),
        "cell_ice_area_rel_error_max": float(rel.max()),
        "cell_ice_area_rel_error_median": float(np.median(rel)),
        "vertices_max": int(nv.max()),
        "vertices_mean": float(nv.mean()),
        "background_density": dens.background,
        "quantize": dict(q.info),
    }
    if targets is not None and not (isinstance(targets, str) and targets == "uniform"):
        rep["fsd_fit"] = fsd_fit(q, cl, targets)
    return rep


def _area(v) -> float:
    x, y = v[:, 0], v[:, 1]
    return float(0.5 * abs(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))


def fsd_fit(q: Quantization, cl: dict, targets) -> dict:
    """How well the requested area distribution is reproduced.

    * ``per_cell``: relative error of each cell's ice area against its target (the OT solve);
    * ``ks_ice_areas``: Kolmogorov-Smirnov distance between the distribution of the cells' ice
      areas and the requested distribution (scaled to the same total);
    * ``ks_interior``: the same for the ice particles entirely inside the ice (the particles
      that keep their cell; biased against large cells, which are cut by edges more often);
    * for a power law, the maximum-likelihood exponent of the cells' ice areas and of the
      interior particles' areas against the requested one.
    """
    from scipy.stats import kstest

    from .quantize import fit_powerlaw_exponent, powerlaw_cdf

    n = len(q.cells)
    e = q.density.background
    ice_areas = q.ice_areas
    rel = np.abs(q.masses - q.targets) / q.targets
    out = {"per_cell_rel_error_max": float(rel.max()), "per_cell_rel_error_median": float(np.median(rel))}
    interior = np.array([cl["kind"][c] == "ice" for c in cl["cell"]], dtype=bool)
    areas_int = np.array([_area(p) for p, k in zip(cl["polygons"], interior) if k])
    if isinstance(targets, (tuple, list)) and targets and targets[0] == "powerlaw":
        a, r = float(targets[1]), float(targets[2])
        from .quantize import powerlaw_ppf

        z = powerlaw_ppf((np.arange(n) + 0.5) / n, a, 1.0, r)
        c = q.density.total_mass / z.sum() / (1 - e)  # target ice area of a unit draw
        lo, hi = c, c * r
        cdf = lambda x: powerlaw_cdf(x, a, lo, hi)  # noqa: E731
        out.update(kind="powerlaw", exponent_requested=a, ratio_requested=r, a_min_m2=lo, a_max_m2=hi,
                   ks_ice_areas=float(kstest(ice_areas, cdf).statistic),
                   exponent_fit_ice_areas=fit_powerlaw_exponent(ice_areas, lo * 0.98, hi * 1.02))
        if len(areas_int) > 10:
            out.update(ks_interior=float(kstest(areas_int, cdf).statistic),
                       exponent_fit_interior=fit_powerlaw_exponent(areas_int, lo * 0.98, hi * 1.02))
    elif isinstance(targets, (tuple, list)) and targets and targets[0] == "lognormal":
        from scipy.stats import norm

        sg = float(targets[1])
        z = np.exp(sg * norm.ppf((np.arange(n) + 0.5) / n))
        c = q.density.total_mass / z.sum() / (1 - e)
        cdf = lambda x: norm.cdf(np.log(np.maximum(x, 1e-300) / c) / sg)  # noqa: E731
        out.update(kind="lognormal", sigma_requested=sg, ks_ice_areas=float(kstest(ice_areas, cdf).statistic),
                   sigma_fit_ice_areas=float(np.std(np.log(ice_areas))))
        if len(areas_int) > 10:
            out.update(ks_interior=float(kstest(areas_int, cdf).statistic),
                       sigma_fit_interior=float(np.std(np.log(areas_int))))
    return out


def build_scene_from_image(
    image,
    n_particles: int,
    landmask=None,
    pixel_size: float = 250.0,
    seed: int = 0,
    *,
    origin=(0.0, 0.0),
    threshold="otsu",
    invert: bool = False,
    clean=True,
    targets=None,
    lloyd_steps: int = 30,
    ice_fraction_threshold: float = 0.5,
    edge_shape: str = "clip",
    boundary_depth: float = 1.0,
    coast_tolerance: float = 0.0,
    border: str = "free",
    cohesion_seed: int | None = None,
    figure: str | Path | None = None,
    provenance: dict | None = None,
    progress=None,
) -> tuple[Scene, dict]:
    """Build a bonded particle scene from a sea-ice image (the paper's section 4, Figure 2).

    Args:
      image: path of an image file (RGB/RGBA/grey, 8/16-bit, PNG/JPEG/TIFF) or an array; a bool
        array is a ready ice mask.
      n_particles: number of cells of the power diagram (ice particles + boundary particles +
        dropped cells; the report gives the split).
      landmask: optional path/array on the same pixel grid, True/non-zero = land (see
        :func:`seaice_jax.scene.image.to_mask`).
      pixel_size: pixel size [m] (default 250 m, MODIS).
      seed: seed of the initial seeds (and of the per-particle cohesion draw unless
        ``cohesion_seed`` is given).
      origin: ``(x0, y0)`` [m] of the lower-left image corner.
      threshold: "otsu" (default) or a grey level in [0, 1]; ``invert``: ice is dark.
      clean: mask cleaning (see :func:`seaice_jax.scene.image.clean_mask`): True, False or kwargs.
      targets: None (equal ice areas) or an area distribution (see
        :func:`seaice_jax.scene.quantize.area_fractions`).
      lloyd_steps: maximum Lloyd steps.
      ice_fraction_threshold, edge_shape, boundary_depth, border: the classification (module doc).
      coast_tolerance: land is dilated by this distance [m] before classification (a cell within
        it of the coast is a boundary particle; for coasts placed by an imperfect fit).
      figure: path of a Figure-2-like PNG (image, mask, diagram, particles) to write.
      provenance: extra key/value strings recorded in the scene.

    Returns:
      ``(scene, report)``.  The report holds the threshold, the ice fraction over non-land
      pixels, particle counts, the captured ice fraction ``captured_fraction`` (ice particles ∩
      ice / mask ice area), the area coefficients of variation, bond and vertex counts, timings.

    Raises:
      ConfigError: unreadable file, bad argument.  SceneError: no ice, mask of another size,
      more particles than ice pixels.
    """
    t0 = time.perf_counter()
    n_particles = _check_count(n_particles)
    if not (isinstance(pixel_size, (int, float)) and math.isfinite(pixel_size) and pixel_size > 0):
        raise ConfigError(f"pixel_size = {pixel_size!r}: must be a positive number of metres")
    if not coast_tolerance >= 0:
        raise ConfigError(f"coast_tolerance = {coast_tolerance!r}: must be >= 0 [m]")
    img = _image.as_array(image, what="image")
    ice, land, info = _image.ice_mask(img, landmask=landmask, threshold=threshold, invert=invert, clean=clean)
    if isinstance(image, (str, Path)):
        info["image"] = str(image)
    n_ice_px = int(ice.sum())
    if n_particles > n_ice_px:
        raise SceneError(f"n_particles = {n_particles} is more than the {n_ice_px} ice pixels of the mask "
                         f"(at most one particle per ice pixel; use fewer particles or a finer image)")
    s = float(pixel_size)
    h, w = ice.shape
    x0, y0 = float(origin[0]), float(origin[1])
    box = (x0, y0, x0 + w * s, y0 + h * s)
    geom = mask_to_geometry(ice, s, (x0, y0))
    land_geom = None
    if land.any():
        land_c = _image.dilate(land, coast_tolerance / s) if coast_tolerance > 0 else land
        land_geom = mask_to_geometry(land_c, s, (x0, y0))
    prov = {"pixel_size_m": s, "origin_m": f"{x0:.6g} {y0:.6g}", "image_shape": f"{h} {w}",
            "threshold": info.get("threshold"), "ice_fraction": f"{info['ice_fraction']:.6f}",
            "coast_tolerance_m": coast_tolerance}
    if isinstance(image, (str, Path)):
        prov["image"] = Path(image).name
    if isinstance(landmask, (str, Path)):
        prov["landmask"] = Path(landmask).name
    prov.update(provenance or {})
    t1 = time.perf_counter()
    scene, report, q, cl = build_scene_from_geometry(
        geom, n_particles, box=box, land=land_geom, seed=seed, targets=targets, lloyd_steps=lloyd_steps,
        ice_fraction_threshold=ice_fraction_threshold, edge_shape=edge_shape, boundary_depth=boundary_depth,
        border=border, cohesion_seed=cohesion_seed, provenance=prov, progress=progress)
    report = {"mask": info, "pixel_size_m": s, **report}
    report["mask_ice_area_m2"] = n_ice_px * s * s
    report["seconds"]["mask"] = t1 - t0
    report["seconds"]["total"] = time.perf_counter() - t0
    if figure is not None:
        t2 = time.perf_counter()
        figure_png(figure, q, cl, image=img, ice=ice, land=land, box=box, title=report_title(report))
        report["figure"] = str(figure)
        report["seconds"]["figure"] = time.perf_counter() - t2
    return scene, report


def report_title(report: dict) -> str:
    m = report.get("mask", {})
    t = m.get("threshold")
    parts = []
    if t is not None:
        parts.append(f"Otsu threshold {t:.3f}")
    if "ice_fraction" in m:
        parts.append(f"ice fraction {m['ice_fraction']:.3f}")
    parts.append(f"{report['n_ice']} ice + {report['n_fixed']} boundary particles")
    parts.append(f"captured {report['captured_fraction']:.3f}")
    return ", ".join(parts)


def report_summary(report: dict) -> dict:
    """The headline figures of a build report (JSON-serialisable)."""
    keys = ("n_cells", "n_particles", "n_ice", "n_ice_interior", "n_ice_edge", "n_fixed", "n_dropped", "n_bonds",
            "captured_fraction", "captured_fraction_with_fixed", "area_cv_interior", "area_cv_ice_particles",
            "ice_area_cv_ice_particles",
            "cell_ice_area_rel_error_max", "vertices_max", "ice_area_m2")
    out = {k: report[k] for k in keys if k in report}
    m = report.get("mask", {})
    for k in ("threshold", "ice_fraction", "ice_pixels"):
        if k in m:
            out[k] = m[k]
    if "fsd_fit" in report:
        out["fsd_fit"] = report["fsd_fit"]
    out["seconds_total"] = report.get("seconds", {}).get("total")
    return out
