"""From an image (or an ice region) to a bonded scene of polygon particles (the paper's section 4).

    image --Otsu/clean--> ice mask --exact pixel union--> ice region D
          --Lloyd + semi-discrete OT--> equal-ice-area power diagram
          --classification--> ice particles + fixed boundary particles --> bonds --> Scene

Coordinates: metres, ``x`` to the right (image columns), ``y`` up (image rows reversed), origin
at the lower-left corner of the image (``origin`` shifts it): pixel ``(r, c)`` is the square
``[x0 + c s, x0 + (c+1) s] x [y0 + (H-1-r) s, y0 + (H-r) s]`` for pixel size ``s``.

Classification of the cells of the final diagram (:mod:`seaice_jax.scene.classify`): cells inside
the ice are ice particles; cells with ice whose coast-trimmed polygon overlaps the land are fixed
boundary particles; cells at an ice/open-water edge follow ``edge_rule`` (default
``"match_area"``: convex hulls of their ice, best filled first, up to the image's ice area;
``"threshold"``: every hull at least ``ice_fraction_threshold`` ice; ``"paper"``: boundary
particles, as in West et al. 2022).

Bonds (:mod:`seaice_jax.scene.bonding`): every pair of particles sharing an edge longer than
``bond_min_length`` mean cell diameters (edges coinciding to ``bond_dist_tol`` mean cell diameters),
except fixed-fixed pairs; with ``keep_floes_apart``, only within one connected ice region of the
mask (the image's floes start unbonded).

Lloyd (:func:`seaice_jax.scene.quantize.quantize`) runs until the RMS seed move of a step is at
most ``lloyd_tol`` mean cell radii, or ``lloyd_steps`` steps (then a ``LloydWarning``); the steps
and final moves are recorded in the scene's provenance (``lloyd_*``).

Georeferencing (:mod:`seaice_jax.scene.georef`): a GeoTIFF's CRS and geotransform (or the ``crs``
and ``geotransform`` arguments) are recorded in the provenance as ``crs`` (the scene frame: scene
``x, y`` are projected coordinates in it), ``crs_wkt``, ``crs_source``, ``geotransform`` and
``image_date``.  Positions are not changed by it.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from ..errors import ConfigError, SceneError
from ..plots import figure_png  # the build's figure (all figures live in seaice_jax.plots)
from ..state import Scene
from . import georef as _georef
from . import image as _image
from .bonding import BOND_DIST_TOL, BOND_MIN_LENGTH
from .build import scene_from_polygons
from .classify import particles_from_cells, reduce_vertices  # noqa: F401  (re-exported)
from .quantize import LLOYD_MAX_STEPS, LLOYD_TOL, Quantization, _shapely, mask_to_geometry, quantize


# ================================================================================ the scene
def build_scene_from_geometry(
    ice,
    n_particles: int,
    *,
    box,
    land=None,
    seed: int = 0,
    targets=None,
    lloyd_steps: int = LLOYD_MAX_STEPS,
    lloyd_tol: float = LLOYD_TOL,
    ice_fraction_threshold: float = 0.5,
    edge_shape: str = "clip",
    edge_rule: str = "match_area",
    boundary_depth: float = 1.0,
    border: str = "free",
    keep_floes_apart: bool = False,
    bond_dist_tol: float = BOND_DIST_TOL,
    bond_min_length: float = BOND_MIN_LENGTH,
    cohesion_seed: int | None = None,
    provenance: dict | None = None,
    progress=None,
    background: float | None = None,
    ice_area_target: float | None = None,
    region_labels: np.ndarray | None = None,
) -> tuple[Scene, dict, Quantization, dict]:
    """The pipeline from a vector ice region (shapely geometry in metres) to a scene.

    Returns ``(scene, report, quantization, classification)``; see
    :func:`build_scene_from_image` for the arguments and the report.  ``ice_area_target`` [m^2]:
    the ice area the ``"match_area"`` edge rule matches (default: the area of ``ice``);
    ``region_labels``: the ice regions for ``keep_floes_apart`` (default: the polygons of ``ice``).
    """
    _shapely()  # a clear error now if shapely is missing
    t0 = time.perf_counter()
    n_particles = _check_count(n_particles)
    q = quantize(ice, n_particles, box=box, seed=seed, targets=targets, lloyd_steps=lloyd_steps, lloyd_tol=lloyd_tol,
                 progress=progress, background=background)
    t1 = time.perf_counter()
    cl = particles_from_cells(q, land=land, ice_fraction_threshold=ice_fraction_threshold, edge_shape=edge_shape,
                              edge_rule=edge_rule, boundary_depth=boundary_depth, border=border,
                              keep_floes_apart=keep_floes_apart, bond_dist_tol=bond_dist_tol,
                              bond_min_length=bond_min_length, ice_area_target=ice_area_target,
                              region_labels=region_labels)
    if not cl["polygons"]:
        raise SceneError("no particle: every cell was dropped (too few cells for the ice, or a threshold too high)")
    if not np.any(~cl["fixed"]):
        raise SceneError(f"no free ice particle: all {len(cl['polygons'])} particles are fixed boundary cells "
                         "(request more particles)")
    info = q.info
    prov = {
        "builder": "seaice_jax.scene.pipeline",
        "n_particles_requested": n_particles,
        "seed": seed,
        "targets": info["targets"],
        "lloyd_steps": info["lloyd_steps"],
        "lloyd_max_steps": info["lloyd_max_steps"],
        "lloyd_tol": f"{info['lloyd_tol']:g}",
        "lloyd_converged": "yes" if info["lloyd_converged"] else "no",
        "lloyd_rms_move_over_radius": _fmt(info["lloyd_rms_move_over_radius"]),
        "lloyd_max_move_over_radius": _fmt(info["lloyd_max_move_over_radius"]),
        "ice_fraction_threshold": ice_fraction_threshold,
        "edge_shape": edge_shape,
        "edge_rule": edge_rule,
        "boundary_depth": boundary_depth,
        "border": border,
        "keep_floes_apart": "yes" if keep_floes_apart else "no",
        "bond_dist_tol_m": f"{bond_dist_tol * 2 * info['mean_cell_radius_m']:.6g}",
        "bond_min_length_m": f"{bond_min_length * 2 * info['mean_cell_radius_m']:.6g}",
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


def _fmt(v) -> str:
    return "none" if v is None else f"{v:.4g}"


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
        "edge": dict(cl.get("edge_info", {})),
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
    lloyd_steps: int = LLOYD_MAX_STEPS,
    lloyd_tol: float = LLOYD_TOL,
    ice_fraction_threshold: float = 0.5,
    edge_shape: str = "clip",
    edge_rule: str = "match_area",
    boundary_depth: float = 1.0,
    coast_tolerance: float = 0.0,
    border: str = "free",
    keep_floes_apart: bool = False,
    floe_regions: str = "mask",
    bond_dist_tol: float = BOND_DIST_TOL,
    bond_min_length: float = BOND_MIN_LENGTH,
    crs: str | None = None,
    geotransform=None,
    image_date: str | None = None,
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
      lloyd_steps: cap on the Lloyd steps (default 200); ``lloyd_tol``: Lloyd stops when the RMS
        seed move of a step is at most this many mean cell radii (default 0.01).  A
        ``LloydWarning`` says when the cap is reached first.
      ice_fraction_threshold: lowest ice fraction (0-1) of a kept edge particle.
      edge_shape: "clip" (edge particles are the convex hull of their cell's ice) or "cell".
      edge_rule: "match_area" (default), "threshold" or "paper" (see
        :mod:`seaice_jax.scene.classify`).
      boundary_depth: boundary particles reach this many mean cell diameters beyond the ice.
      border: "free" or "fixed" (cells with ice on the image border become boundary particles).
      coast_tolerance: land is dilated by this distance [m] before classification (a cell within
        it of the coast is a boundary particle; for coasts placed by an imperfect fit).
      keep_floes_apart: bond only particles whose ice lies mostly in the same ice region (the
        floes the image shows start as separate bonded floes).  Default False.
      floe_regions: the regions of ``keep_floes_apart`` (:func:`seaice_jax.scene.image.ice_regions`):
        "mask" (default: the connected components of the Otsu mask before cleaning, i.e. ice
        separated by open water) or "floes" (bright floes apart from the greyer ice around them,
        by a second Otsu threshold over the ice).
      bond_dist_tol, bond_min_length: shared-edge tolerance and shortest bonded edge, in mean
        cell diameters (defaults 1e-6 and 1e-4; :mod:`seaice_jax.scene.bonding`).
      crs, geotransform: the image's CRS (PROJ string or ``EPSG:<code>``) and GDAL geotransform;
        default: read from a GeoTIFF file.  ``image_date``: ``YYYY-MM-DD`` (default: an 8-digit
        date in the file name).  Recorded in the provenance (:mod:`seaice_jax.scene.georef`).
      figure: path of a Figure-2-like PNG (image, mask, diagram, particles) to write.
      provenance: extra key/value strings recorded in the scene.

    Returns:
      ``(scene, report)``.  The report holds the threshold, the ice fraction over non-land
      pixels, particle counts, the captured ice fraction ``captured_fraction`` (ice particles ∩
      ice / mask ice area), the area coefficients of variation, bond and vertex counts, the Lloyd
      steps and moves, timings.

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
        gt_file = _georef.read_geotiff(image)
        if gt_file is not None:
            crs = gt_file["crs_source"] if crs is None else crs
            geotransform = gt_file["geotransform"] if geotransform is None else geotransform
        image_date = _georef.date_from_name(image) if image_date is None else image_date
    if isinstance(landmask, (str, Path)):
        prov["landmask"] = Path(landmask).name
    try:
        prov.update(_georef.scene_georeference(crs_source=crs, geotransform=geotransform, shape=(h, w),
                                               pixel_size=s, origin=(x0, y0), image_date=image_date))
    except ValueError as e:
        raise ConfigError(str(e)) from None
    labels = None
    if keep_floes_apart:
        raw, _, _ = _image.ice_mask(img, landmask=landmask, threshold=threshold, invert=invert, clean=False)
        grey = None if img.dtype == bool else _image.to_grey(img)
        if grey is not None and invert:
            grey = 1.0 - grey
        labels, rinfo = _image.ice_regions(raw, grey, method=floe_regions)
        info["floe_regions"] = rinfo
        prov["floe_regions"] = f"{floe_regions} ({rinfo['regions']} regions)"
    prov.update(provenance or {})
    t1 = time.perf_counter()
    scene, report, q, cl = build_scene_from_geometry(
        geom, n_particles, box=box, land=land_geom, seed=seed, targets=targets, lloyd_steps=lloyd_steps,
        lloyd_tol=lloyd_tol, ice_fraction_threshold=ice_fraction_threshold, edge_shape=edge_shape,
        edge_rule=edge_rule, boundary_depth=boundary_depth, border=border, keep_floes_apart=keep_floes_apart,
        bond_dist_tol=bond_dist_tol, bond_min_length=bond_min_length, cohesion_seed=cohesion_seed,
        provenance=prov, progress=progress, ice_area_target=info["ice_pixels_raw"] * s * s, region_labels=labels)
    report = {"mask": info, "pixel_size_m": s, **report}
    report["mask_ice_area_m2"] = n_ice_px * s * s
    report["georeference"] = {k: prov[k] for k in ("crs", "crs_source", "geotransform", "image_date") if k in prov}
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
