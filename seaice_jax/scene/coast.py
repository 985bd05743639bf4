"""Coastline masks and the Nares Strait (Kane Basin) scene.

Two layers:

* Building a land mask from the GSHHG full-resolution shoreline (``roaring-landmask``) on a
  polar-stereographic grid (``pyproj``), and placing a traced ice extent on it by a similarity fit
  of its outline to the coast.  These need the optional ``geo`` extra
  (``pip install roaring-landmask pyproj``) and are run once, by
  ``experiments/nares/build_kane_basin.py``.
* Using the small derived masks shipped with the package (``seaice_jax/data/nares/``): the Kane
  Basin land mask and the fitted ice extent on the same 250 m grid.  This needs no extra package
  and no download: :func:`nares_scene`.

Grid convention: a mask ``[H, W]`` with pixel size ``s`` and upper-left corner ``(x_left, y_top)``
in the projection: pixel ``(r, c)`` has its centre at ``(x_left + (c + 1/2) s, y_top - (r + 1/2) s)``.
Pixel coordinates ``(u, v) = (c, r)`` (OpenCV's convention: integer values at pixel centres).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..errors import ConfigError, SceneError
from ..io import atomic_path
from . import image as _image

GEO_HINT = "the optional 'geo' extra: pip install roaring-landmask pyproj"

#: polar stereographic projection with Kane Basin (about 70 W) north-up
KANE_BASIN_PROJ4 = "+proj=stere +lat_0=90 +lat_ts=70 +lon_0=-70 +x_0=0 +y_0=0 +ellps=WGS84 +units=m +no_defs"

#: cells of the default Nares scene: gives about 8,700 ice particles (the paper: 8682 ice + 695 boundary)
NARES_DEFAULT_CELLS = 9280
NARES_WIND_MAX = 22.0
NARES_WIND_RAMP = 24 * 3600.0
NARES_RUN_DURATION = 72 * 3600.0
#: date of the MODIS image the Nares ice extent was traced from (NaresStrait_06_26_2003_Trimmed.jpg)
NARES_IMAGE_DATE = "2003-06-26"


# ================================================================================ GSHHG (geo extra)
def _geo():
    try:
        import pyproj
        import roaring_landmask
    except ImportError as e:
        raise ConfigError(f"building a land mask from GSHHG needs {GEO_HINT} ({e})") from e
    return pyproj, roaring_landmask


def gshhg_landmask(x_left: float, y_top: float, width: int, height: int, pixel_size: float,
                   proj4: str = KANE_BASIN_PROJ4, *, supersample: int = 1) -> np.ndarray:
    """Land mask ``[height, width]`` (True = land) from the GSHHG full-resolution shoreline.

    Each pixel centre (or, with ``supersample = k``, each of ``k x k`` sub-pixel points, majority
    vote) is projected back to longitude/latitude with ``pyproj`` and tested with
    ``roaring_landmask.RoaringLandmask`` (GSHHG provider: level-1 shorelines, full resolution).
    """
    pyproj, rl = _geo()
    crs = pyproj.CRS.from_proj4(proj4)
    inv = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    lm = rl.RoaringLandmask.new_with_provider(rl.LandmaskProvider.Gshhg)
    k = int(supersample)
    off = (np.arange(k) + 0.5) / k
    cols = (np.arange(width)[:, None] + off[None, :]).ravel()
    rows = (np.arange(height)[:, None] + off[None, :]).ravel()
    X, Y = np.meshgrid(x_left + cols * pixel_size, y_top - rows * pixel_size)
    lon, lat = inv.transform(X.ravel(), Y.ravel())
    land = np.asarray(lm.contains_many_par(np.asarray(lon, np.float64), np.asarray(lat, np.float64)), bool)
    land = land.reshape(height * k, width * k)
    if k > 1:
        land = land.reshape(height, k, width, k).mean(axis=(1, 3)) >= 0.5
    return land


def project(lon, lat, proj4: str = KANE_BASIN_PROJ4):
    """Longitude/latitude (deg) -> projected ``(x, y)`` [m]."""
    pyproj, _ = _geo()
    fw = pyproj.Transformer.from_crs("EPSG:4326", pyproj.CRS.from_proj4(proj4), always_xy=True)
    return fw.transform(lon, lat)


def unproject(x, y, proj4: str = KANE_BASIN_PROJ4):
    """Projected ``(x, y)`` [m] -> longitude/latitude (deg)."""
    pyproj, _ = _geo()
    inv = pyproj.Transformer.from_crs(pyproj.CRS.from_proj4(proj4), "EPSG:4326", always_xy=True)
    return inv.transform(x, y)


# ================================================================================ mask files
def save_mask_png(path, mask: np.ndarray) -> None:
    """Write a bool mask as a 1-bit PNG (atomically)."""
    import cv2

    with atomic_path(path, ".png") as tmp:
        if not cv2.imwrite(tmp, np.asarray(mask, bool).astype(np.uint8) * 255, [cv2.IMWRITE_PNG_BILEVEL, 1]):
            raise ConfigError(f"could not write {path}")


def load_mask_png(path) -> np.ndarray:
    """Read a mask PNG written by :func:`save_mask_png` (True where non-zero)."""
    a = _image.read_image(path)
    if a.ndim == 3:
        a = a.max(axis=2)
    return a > 0


# ================================================================================ outline fit
def coast_distance(land: np.ndarray) -> np.ndarray:
    """Distance [px] from each pixel centre to the coastline: positive in water (distance to the
    nearest land pixel), negative on land (minus the distance to the nearest water pixel)."""
    import cv2

    land = np.asarray(land, bool)
    d_w = cv2.distanceTransform((~land).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    d_l = cv2.distanceTransform(land.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.where(land, -d_l, d_w).astype(np.float64)


def similarity(scale: float, theta: float, tx: float, ty: float) -> np.ndarray:
    """``[2, 3]`` matrix mapping source pixel coordinates ``(u, v)`` to destination ones:
    ``p' = scale R(theta) p + (tx, ty)``."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[scale * c, -scale * s, tx], [scale * s, scale * c, ty]])


def warp_mask(mask: np.ndarray, M: np.ndarray, shape) -> np.ndarray:
    """Resample a bool mask with the ``[2, 3]`` source->destination matrix ``M`` onto ``shape``
    (bilinear weights, then the 0.5 level: the area-preserving choice for a binary image)."""
    import cv2

    h, w = shape
    out = cv2.warpAffine(np.asarray(mask, np.float32), np.asarray(M, np.float64), (int(w), int(h)),
                         flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    return out > 0.5


def _boundary_points(mask: np.ndarray) -> np.ndarray:
    """Pixel coordinates ``(u, v)`` of the outline of a mask (points on the pixel edges between
    set and unset pixels), ``[K, 2]``."""
    m = np.asarray(mask, bool)
    pts = []
    dv = m[1:, :] != m[:-1, :]
    r, c = np.nonzero(dv)
    pts.append(np.column_stack([c, r + 0.5]))
    du = m[:, 1:] != m[:, :-1]
    r, c = np.nonzero(du)
    pts.append(np.column_stack([c + 0.5, r]))
    return np.concatenate(pts).astype(np.float64)


def _lookup(field: np.ndarray, uv: np.ndarray, outside: float) -> np.ndarray:
    h, w = field.shape
    c = np.rint(uv[:, 0]).astype(np.int64)
    r = np.rint(uv[:, 1]).astype(np.int64)
    ok = (c >= 0) & (c < w) & (r >= 0) & (r < h)
    out = np.full(len(uv), float(outside))
    out[ok] = field[r[ok], c[ok]]
    return out


def fit_outline(src_ice: np.ndarray, land: np.ndarray, *, scales, angles_deg, centres, cap_px: float = 16.0,
                land_weight: float = 2.0, n_boundary: int = 3000, n_interior: int = 3000, seed: int = 0,
                affine: bool = False, reflect="both") -> dict:
    """Place a traced ice mask on a land mask by a similarity transform (scale, rotation,
    translation), fitted so that the ice outline follows the coast and no ice lies on land.

    Objective (pixels of the land grid), minimised::

        E = mean_b min(|d(b)|, cap) + land_weight * mean_i max(-d(i), 0)

    over outline points ``b`` and interior ice points ``i`` of the traced mask mapped onto the
    grid, ``d`` the signed coast distance (:func:`coast_distance`).  The capped first term lets
    the parts of the outline that are not coast (open water, the trimmed ends of the tracing) cost
    a constant; the second term pushes the ice off land.  A brute-force search over
    ``scales x angles x centres`` (centres: grid pixel positions of the ice centroid) is refined
    by Nelder-Mead on ``(log scale, angle, tx, ty)`` (and, with ``affine=True``, a further
    refinement over the six affine coefficients).  ``reflect``: False (proper similarity), True
    (the source mirrored, ``v -> -v``, before the rotation) or ``"both"`` (search both and keep the
    better; both objectives are reported).

    Returns:
      dict with ``matrix`` (the ``[2, 3]`` source -> grid matrix), ``scale``, ``angle_deg``,
      ``objective`` and the search settings.
    """
    from scipy.optimize import minimize

    rng = np.random.default_rng(seed)
    d = coast_distance(land)
    bpts = _boundary_points(src_ice)
    r, c = np.nonzero(src_ice)
    ipts = np.column_stack([c, r]).astype(np.float64)
    bs = bpts[rng.choice(len(bpts), min(n_boundary, len(bpts)), replace=False)]
    isub = ipts[rng.choice(len(ipts), min(n_interior, len(ipts)), replace=False)]
    c0 = ipts.mean(axis=0)
    far = float(max(land.shape))

    def energy_M(M, bp=bs, ip=isub):
        b = bp @ M[:, :2].T + M[:, 2]
        i = ip @ M[:, :2].T + M[:, 2]
        db = _lookup(d, b, far)
        di = _lookup(d, i, -cap_px)  # ice off the grid counts as ice on land
        return float(np.mean(np.minimum(np.abs(db), cap_px)) + land_weight * np.mean(np.maximum(-di, 0.0)))

    def M_of(p, mirror):
        ls, th, tx, ty = p
        M = similarity(math.exp(ls), th, 0.0, 0.0)
        if mirror:
            M[:, 1] *= -1.0
        M[:, 2] = np.array([tx, ty]) - M[:, :2] @ c0
        return M

    if reflect == "both":
        parities = (False, True)
    elif reflect in (False, True):
        parities = (bool(reflect),)
    else:
        raise ConfigError(f"reflect = {reflect!r}: expected False, True or 'both'")
    results = {}
    coarse = {}
    for mirror in parities:
        best = []
        for sc in scales:
            for ang in angles_deg:
                th = math.radians(ang)
                for (cx, cy) in centres:
                    p = (math.log(sc), th, cx, cy)
                    best.append((energy_M(M_of(p, mirror)), p))
        best.sort(key=lambda t: t[0])
        coarse[mirror] = best[0][0]
        refined = []
        for e0, p0 in best[:8]:
            res = minimize(lambda p: energy_M(M_of(p, mirror)), np.array(p0), method="Nelder-Mead",
                           options={"xatol": 1e-4, "fatol": 1e-4, "maxiter": 3000,
                                    "initial_simplex": np.array(p0) + np.vstack([np.zeros(4),
                                                                                 np.diag([0.03, 0.03, 5.0, 5.0])])})
            refined.append((res.fun, res.x))
        refined.sort(key=lambda t: t[0])
        p_best = refined[0][1]
        results[mirror] = (energy_M(M_of(p_best, mirror), bpts, ipts), p_best)
    mirror = min(results, key=lambda k: results[k][0])
    e_full, p_sim = results[mirror]
    M = M_of(p_sim, mirror)
    out = {
        "model": "similarity",
        "mirrored": bool(mirror),
        "objective_px_by_parity": {("mirrored" if k else "proper"): float(v[0]) for k, v in results.items()},
        "matrix": M.tolist(),
        "scale_grid_px_per_source_px": math.exp(p_sim[0]),
        "angle_deg": math.degrees(p_sim[1]) % 360.0,
        "objective_px": e_full,
        "objective_terms": "mean min(|d_outline|, cap) + land_weight * mean max(-d_ice, 0)",
        "cap_px": cap_px,
        "land_weight": land_weight,
        "search": {"scales": list(map(float, scales)), "angles_deg": list(map(float, angles_deg)),
                   "n_centres": len(centres),
                   "coarse_best": {("mirrored" if k else "proper"): float(v) for k, v in coarse.items()}},
    }
    if affine:
        res = minimize(lambda a: energy_M(a.reshape(2, 3)), M.ravel(), method="Nelder-Mead",
                       options={"xatol": 1e-5, "fatol": 1e-5, "maxiter": 6000})
        Ma = res.x.reshape(2, 3)
        out["affine"] = {"matrix": Ma.tolist(), "objective_px": energy_M(Ma, bpts, ipts),
                         "singular_values": np.linalg.svd(Ma[:, :2], compute_uv=False).tolist()}
    return out


def outline_quality(ice: np.ndarray, land: np.ndarray, pixel_size: float,
                    tolerances_m=(250.0, 500.0, 1000.0, 2000.0)) -> dict:
    """How well an ice mask placed on a land grid matches the coast.

    * ``ice_on_land_fraction``: ice pixels on land / ice pixels (after the fit, before the land is
      removed from the ice);
    * ``outline_within_m``: fraction of the ice outline length within each tolerance of the
      coastline (the rest is the ice edge against open water and the trimmed ends);
    * ``coast_covered_within_m``: fraction of the coastline length *inside the ice's bounding
      box* that lies within each tolerance of the ice outline;
    * ``outline_coast_distance_median_m`` over the coastal part of the outline (within 2 km).
    """
    d = coast_distance(land)
    b = _boundary_points(ice)
    db = np.abs(_lookup(d, b, 1e9)) * pixel_size
    out = {"ice_pixels": int(ice.sum()), "ice_on_land_fraction": float((ice & land).sum() / max(ice.sum(), 1)),
           "outline_length_m": float(len(b) * pixel_size)}
    out["outline_within_m"] = {f"{t:g}": float(np.mean(db <= t)) for t in tolerances_m}
    near = db[db <= 2000.0]
    out["outline_coast_distance_median_m"] = float(np.median(near)) if len(near) else float("nan")
    out["outline_coast_distance_mean_m"] = float(np.mean(near)) if len(near) else float("nan")
    # coastline near the ice: the land outline inside the ice's bounding box (grown by 2 km)
    r, c = np.nonzero(ice)
    g = int(math.ceil(2000.0 / pixel_size))
    r0, r1 = max(r.min() - g, 0), min(r.max() + g + 1, ice.shape[0])
    c0, c1 = max(c.min() - g, 0), min(c.max() + g + 1, ice.shape[1])
    cb = _boundary_points(land[r0:r1, c0:c1]) + np.array([c0, r0])
    di = coast_distance(ice)  # distance to the ice outline
    dc = np.abs(_lookup(di, cb, 1e9)) * pixel_size
    out["coast_covered_within_m"] = {f"{t:g}": float(np.mean(dc <= t)) for t in tolerances_m}
    return out


def snap_to_coast(ice: np.ndarray, land: np.ndarray, gap_px: float) -> np.ndarray:
    """Close the gaps narrower than ``gap_px`` between an ice mask and the coast, and remove land.

    ``ice' = (ice | (dilate(ice, g) & dilate(land, g))) & ~land``: water within ``g`` of both the
    ice and the coast becomes ice (an imperfect fit leaves slivers of water along the coast that
    would detach the ice from it); ice on land is removed.
    """
    ice = np.asarray(ice, bool)
    land = np.asarray(land, bool)
    if gap_px > 0:
        fill = _image.dilate(ice, gap_px) & _image.dilate(land, gap_px)
        ice = ice | fill
    return ice & ~land


# ================================================================================ the Nares scene
def nares_data_dir(data_dir=None) -> Path:
    """Folder of the committed Kane Basin masks (default: ``seaice_jax/data/nares`` in the package,
    or ``$SEAICE_JAX_NARES_DATA``)."""
    import os

    if data_dir is None:
        env = os.environ.get("SEAICE_JAX_NARES_DATA")
        data_dir = Path(env) if env else Path(__file__).resolve().parents[1] / "data" / "nares"
    p = Path(data_dir)
    if not (p / "kane_basin.json").is_file():
        raise ConfigError(f"Nares data: {p / 'kane_basin.json'} not found (run experiments/nares/build_kane_basin.py, "
                          "or point --nares-data / SEAICE_JAX_NARES_DATA at the folder holding kane_basin.json)")
    return p


def load_nares(data_dir=None) -> dict:
    """The committed Kane Basin grid: ``{"land", "ice", "meta"}`` (masks ``[H, W]`` bool)."""
    p = nares_data_dir(data_dir)
    meta = json.loads((p / "kane_basin.json").read_text())
    land = load_mask_png(p / meta["files"]["land"])
    ice = load_mask_png(p / meta["files"]["ice"])
    if land.shape != ice.shape:
        raise SceneError(f"Nares data: land mask {land.shape} and ice mask {ice.shape} differ in shape")
    return {"land": land, "ice": ice, "meta": meta, "dir": p}


def nares_scene(
    n_particles: int = NARES_DEFAULT_CELLS,
    *,
    seed: int = 0,
    data_dir=None,
    lloyd_steps: int | None = None,
    coast_tolerance: float = 0.0,
    boundary_depth: float = 1.0,
    cohesion_seed: int | None = None,
    targets=None,
    figure=None,
    progress=None,
    **options,
):
    """Kane Basin (Nares Strait) as a bonded scene: ``(scene, report)``.

    The ice is the traced extent of 2003-06-26 placed on the GSHHG coast (committed masks, see
    ``experiments/nares/README.md``); cells whose coast-trimmed polygon overlaps the land become
    fixed boundary particles, cells entirely in the ice are ice particles, cells at the open-water
    edges (the Kennedy Channel and Smith Sound ends) follow the edge rule.  Coordinates: metres from
    the lower-left corner of the grid; the provenance records the scene-frame CRS (the Kane Basin
    projection :data:`KANE_BASIN_PROJ4` with the false easting/northing moved to that corner, so
    scene ``x, y`` are its projected coordinates), the grid's geotransform and the image date.

    ``lloyd_steps`` (default: the pipeline's cap) and ``options`` (``lloyd_tol``, ``edge_rule``,
    ``edge_shape``, ``ice_fraction_threshold``, ``keep_floes_apart``, ``bond_dist_tol``,
    ``bond_min_length``, ``border``) are passed to
    :func:`seaice_jax.scene.pipeline.build_scene_from_image`.
    """
    from .pipeline import build_scene_from_image

    d = load_nares(data_dir)
    meta = d["meta"]
    grid = meta["grid"]
    s = float(grid["pixel_size_m"])
    h, w = d["land"].shape
    if lloyd_steps is not None:
        options["lloyd_steps"] = lloyd_steps
    scene, rep = build_scene_from_image(
        d["ice"], n_particles, landmask=d["land"], pixel_size=s, seed=seed,
        coast_tolerance=coast_tolerance, boundary_depth=boundary_depth, cohesion_seed=cohesion_seed,
        targets=targets, figure=figure, progress=progress, clean=False,
        crs=grid["proj4"], geotransform=(float(grid["x_left"]), s, 0.0, float(grid["y_top"]), 0.0, -s),
        image_date=NARES_IMAGE_DATE,
        provenance={"scene": "nares", "crs_proj4": grid["proj4"],
                    "grid_lower_left_projected_m": f"{grid['x_left']:.3f} {grid['y_top'] - h * s:.3f}",
                    "land_source": meta["land"]["source"], "ice_source": meta["ice"]["source"],
                    "recommended_wind": "ramp(0, -22 m/s, 24 h) along the channel"},
        **options)
    rep["nares"] = {"fit": meta.get("fit", {}), "outline_quality": meta.get("outline_quality", {})}
    return scene, rep


def nares_forcing(direction_deg: float | None = None):
    """The paper's Nares forcing: ocean at rest; wind ``0 -> 22 m/s`` over 24 h, then held, blowing
    down the strait (towards ``direction_deg``, counter-clockwise from +x; default: the
    along-strait direction recorded in ``kane_basin.json``, else due south)."""
    from ..forcing import Forcing, ramp

    if direction_deg is None:
        try:
            direction_deg = float(load_nares()["meta"].get("down_strait_direction_deg", -90.0))
        except ConfigError:
            direction_deg = -90.0
    a = math.radians(direction_deg)
    return Forcing(wind=ramp(NARES_WIND_MAX * math.cos(a), NARES_WIND_MAX * math.sin(a), NARES_WIND_RAMP))
