"""How faithful a scene is to its image and its coast (host; shapely, optional pyproj/roaring-landmask).

* :func:`mask_agreement`: area fractions and intersection-over-union of the particles against an
  ice mask (the Otsu mask of the image), over the non-land part of the image;
* :func:`land_distance`: distance of each particle to the nearest land pixel of a land mask;
* :func:`gshhg_distance`: distance of each particle to the GSHHG shoreline itself
  (``roaring-landmask`` + ``pyproj``, the ``geo`` extra), through the scene's ``crs``;
* :func:`floe_count`: connected bonded components of a scene (``seaice_jax.diagnostics``).
"""

from __future__ import annotations

import numpy as np

from .bonding import polygon_array
from .quantize import _shapely, mask_to_geometry


def mask_agreement(polygons, fixed, ice_mask, land_mask=None, *, pixel_size: float, origin=(0.0, 0.0)) -> dict:
    """Particles against an ice mask, over the non-land part of the image box.

    Args:
      polygons: ``[V, 2]`` vertex arrays [m] in the image frame; ``fixed``: ``[P]`` bool.
      ice_mask, land_mask: ``[H, W]`` bool masks on the image grid (pixel ``pixel_size`` m,
        lower-left corner at ``origin``).

    Returns:
      ``mask_fraction`` (ice / non-land area), ``ice_fraction`` and ``all_fraction`` (area of the
      free particles, and of all particles, inside the non-land area, over that area),
      ``ice_rel_error`` (``ice_fraction / mask_fraction - 1``), ``iou_ice`` and ``iou_all``
      (intersection over union with the mask, on the non-land area).
    """
    shapely = _shapely()
    ice_mask = np.asarray(ice_mask, bool)
    h, w = ice_mask.shape
    s = float(pixel_size)
    x0, y0 = float(origin[0]), float(origin[1])
    box = shapely.box(x0, y0, x0 + w * s, y0 + h * s)
    nonland = box
    if land_mask is not None and np.asarray(land_mask).any():
        nonland = shapely.difference(box, mask_to_geometry(np.asarray(land_mask, bool), s, (x0, y0)))
    a_nl = nonland.area
    m = mask_to_geometry(ice_mask, s, (x0, y0))
    g = polygon_array(polygons)
    f = np.asarray(fixed, bool)
    out = {"mask_fraction": float(shapely.intersection(m, nonland).area / a_nl)}
    for name, sel in (("ice", ~f), ("all", np.ones(len(g), bool))):
        u = shapely.intersection(shapely.union_all(g[sel]), nonland)
        inter = shapely.intersection(u, m).area
        union = shapely.union(u, m).area
        out[f"{name}_fraction"] = float(u.area / a_nl)
        out[f"iou_{name}"] = float(inter / union) if union > 0 else float("nan")
    out["ice_rel_error"] = out["ice_fraction"] / out["mask_fraction"] - 1.0
    return out


def land_distance(polygons, land_mask, *, pixel_size: float, origin=(0.0, 0.0)) -> np.ndarray:
    """Distance [m] from each polygon to the nearest land pixel of ``land_mask`` (0 if it overlaps)."""
    shapely = _shapely()
    from .quantize import _split

    land = mask_to_geometry(np.asarray(land_mask, bool), float(pixel_size), origin)
    pieces = np.array(_split(land, 64), dtype=object)
    tree = shapely.STRtree(pieces)
    g = polygon_array(polygons)
    (ig, _), dist = tree.query_nearest(g, return_distance=True, all_matches=False)
    out = np.full(len(g), np.inf)
    np.minimum.at(out, ig, dist)
    return out


def gshhg_distance(polygons, crs: str, *, step: float = 50.0, margin: float = 1500.0, far_margin: float = 6000.0,
                   far_step: float = 100.0) -> np.ndarray:
    """Distance [m] from each polygon (scene frame, ``crs`` the scene's CRS) to GSHHG land.

    GSHHG (full resolution, level 1, ``roaring-landmask``) is sampled on a ``step`` m grid over each
    polygon's bounding box grown by ``margin`` m; a polygon with no land point there is tried again
    with ``far_margin`` at ``far_step``; beyond that the distance is ``inf``.  The distance is the
    shortest one from the polygon to a land sample (0 when a sample inside the polygon is land):
    accurate to about ``step / sqrt(2)``.
    """
    from .coast import _geo

    shapely = _shapely()
    pyproj, rl = _geo()
    inv = pyproj.Transformer.from_crs(pyproj.CRS(crs), "EPSG:4326", always_xy=True)
    lm = rl.RoaringLandmask.new_with_provider(rl.LandmaskProvider.Gshhg)
    g = polygon_array(polygons)
    out = np.full(len(g), np.inf)
    for k, poly in enumerate(g):
        for mg, st in ((margin, step), (far_margin, far_step)):
            bx0, by0, bx1, by1 = poly.bounds
            xs = np.arange(bx0 - mg, bx1 + mg + st, st)
            ys = np.arange(by0 - mg, by1 + mg + st, st)
            X, Y = np.meshgrid(xs, ys)
            lon, lat = inv.transform(X.ravel(), Y.ravel())
            land = np.asarray(lm.contains_many_par(np.asarray(lon, np.float64), np.asarray(lat, np.float64)), bool)
            if land.any():
                out[k] = float(np.min(shapely.distance(poly, shapely.points(X.ravel()[land], Y.ravel()[land]))))
                break
    return out


def floe_count(scene, *, include_fixed: bool = True, min_particles: int = 1) -> int:
    """Connected components of the bonded particles of a scene (its floes at t = 0)."""
    from ..diagnostics import floe_labels

    s = scene.to_numpy()
    n, lab = floe_labels(s, np.asarray(s.bond_active, bool), include_fixed=include_fixed)
    if min_particles <= 1:
        return n
    sizes = np.bincount(lab[lab >= 0], minlength=n)
    return int(np.sum(sizes >= min_particles))


def mask_components(ice_mask, *, min_pixels: int = 1) -> int:
    """4-connected components of an ice mask with at least ``min_pixels`` pixels (the floes of
    the image at its resolution)."""
    import cv2

    n, lab, stats, _ = cv2.connectedComponentsWithStats(np.asarray(ice_mask, np.uint8), connectivity=4)
    return int(np.sum(stats[1:, cv2.CC_STAT_AREA] >= int(min_pixels)))
