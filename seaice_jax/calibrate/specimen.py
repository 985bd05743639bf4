"""The uniaxial specimen: a bonded rectangular block with two grips, and its run configuration.

:func:`build_specimen` -- the bonded block (by the scene pipeline from a rectangular ice mask, or a
jittered Voronoi sheet), with **grips**: the particles touching the two ends of the load axis
``y``, fixed (clamped in ``x`` and ``y``) and moved apart / together.  :func:`specimen_config` --
its Config (a material test: beams, no wind, ocean or spin drag, float64).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ..config import Config
from ..errors import ConfigError, SceneError
from ..scene.build import polygons_of, scene_from_polygons
from ..scene.pipeline import build_scene_from_image
from ..scene.sheet import voronoi_cells_in_box
from ..state import Scene


@dataclasses.dataclass(frozen=True)
class Specimen:
    """A bonded rectangular block with two grips (host data).

      scene: the :class:`~seaice_jax.state.Scene`; ``fixed`` = the grip particles.
      bottom, top: ``[N]`` bool, the grip at ``y = 0`` and at ``y = height``.
      width [m] (lateral, ``x``), height [m] (load axis, ``y``), thickness via Params.
      gauge_length [m]: distance between the grips (mean centroid ``y`` of the top grip minus
        that of the bottom grip); nominal strain = change of grip separation / gauge_length.
      builder: "pipeline" (``scene.pipeline.build_scene_from_image`` on a rectangular mask) or
        "voronoi" (a jittered-grid Voronoi block).
      info: sizes and the builder's report (JSON-able).
    """

    scene: Scene
    bottom: np.ndarray
    top: np.ndarray
    width: float
    height: float
    gauge_length: float
    builder: str
    info: dict

    @property
    def n_particles(self) -> int:
        return self.scene.n_active

    @property
    def mean_cell_area(self) -> float:
        return float(np.mean(np.asarray(self.scene.area)[np.asarray(self.scene.active)]))


def _voronoi_polygons(width, height, n_particles, seed, jitter=0.3):
    s = math.sqrt(width * height / n_particles)
    nx, ny = max(2, round(width / s)), max(3, round(height / s))
    sx, sy = width / nx, height / ny
    rng = np.random.default_rng(seed)
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    seeds = np.stack([(ix.ravel() + 0.5) * sx, (iy.ravel() + 0.5) * sy], 1)
    seeds = seeds + (rng.random(seeds.shape) - 0.5) * jitter * np.array([sx, sy])
    cells = voronoi_cells_in_box(seeds, (0.0, 0.0, width, height))
    out = []
    for c in cells:  # drop repeated consecutive vertices created by the box clip
        keep = [k for k in range(len(c)) if np.linalg.norm(c[k] - c[k - 1]) > 1e-9 * s]
        out.append(c[keep])
    return out, None, {"nx": nx, "ny": ny, "jitter": jitter}


def _pipeline_polygons(width, height, n_particles, seed, pixel_size=None, lloyd_steps=30):
    if pixel_size is None:  # about 36 pixels per cell, a whole number of pixels across the width
        pixel_size = width / math.ceil(width / (math.sqrt(width * height / n_particles) / 6.0))
    nx_px, ny_px = round(width / pixel_size), round(height / pixel_size)
    if abs(nx_px * pixel_size - width) > 1e-6 * width or abs(ny_px * pixel_size - height) > 0.01 * height:
        raise ConfigError(f"specimen: width {width} m (and height {height} m, to 1 %) must be whole multiples "
                          f"of pixel_size {pixel_size} m")
    mask = np.ones((ny_px, nx_px), bool)  # rows = y (top row = y max), columns = x
    scene, report = build_scene_from_image(mask, n_particles, pixel_size=pixel_size, seed=seed,
                                           lloyd_steps=lloyd_steps, clean=False)
    polys = polygons_of(scene)
    s = scene.to_numpy()
    pairs = np.stack([s.bond_i[s.bond_active], s.bond_j[s.bond_active]], 1)
    rep = {"pipeline_" + k: report[k] for k in ("n_cells", "n_ice", "n_bonds", "area_cv_ice_particles",
                                                 "vertices_max") if k in report}
    rep["pixel_size_m"] = pixel_size
    rep["lloyd_steps"] = lloyd_steps
    rep["seconds"] = report.get("seconds", {}).get("total")
    rep["height_m_actual"] = ny_px * pixel_size
    return polys, pairs, rep


def build_specimen(width: float = 154e3, height: float = 308e3, n_particles: int = 4000, *,
                   builder: str = "pipeline", seed: int = 0, cohesion_seed: int = 0,
                   pixel_size: float | None = None, lloyd_steps: int = 30) -> Specimen:
    """The uniaxial specimen: a ``width`` x ``height`` [m] block of about ``n_particles`` bonded
    polygons, load axis ``y``; the grips are the particles that touch ``y = 0`` and ``y = height``.

    Args:
      builder: "pipeline" -- equal-area power-diagram cells of a rectangular ice mask by
        :func:`seaice_jax.scene.pipeline.build_scene_from_image` (the paper's scene pipeline;
        ``pixel_size`` [m] default: cell diameter / 6, ``lloyd_steps``); "voronoi" -- Voronoi
        cells of a jittered grid (fast, for tests).
      seed: seed of the cell generation; cohesion_seed: seed of the per-particle cohesion draw.

    Bonds: every shared edge except grip-grip pairs (they carry nothing that matters).
    """
    if not (width > 0 and height > 0):
        raise ConfigError(f"specimen: width = {width!r}, height = {height!r}: must be > 0 [m]")
    if int(n_particles) < 12:
        raise ConfigError(f"specimen.n_particles = {n_particles!r}: need at least 12")
    t0 = time.perf_counter()
    if builder == "pipeline":
        polys, pairs, rep = _pipeline_polygons(width, height, int(n_particles), seed, pixel_size, lloyd_steps)
    elif builder == "voronoi":
        polys, pairs, rep = _voronoi_polygons(width, height, int(n_particles), seed)
    else:
        raise ConfigError(f"specimen.builder = {builder!r}: expected 'pipeline' or 'voronoi'")
    height = float(rep.get("height_m_actual", height))
    tol = 1e-6 * math.sqrt(width * height / len(polys))
    bottom = np.array([p[:, 1].min() < tol for p in polys])
    top = np.array([p[:, 1].max() > height - tol for p in polys])
    if not bottom.any() or not top.any() or np.any(bottom & top):
        raise SceneError("specimen: could not identify two separate grips at y = 0 and y = height")
    fixed = bottom | top
    if pairs is None:
        scene = scene_from_polygons(polys, fixed=fixed, cohesion_seed=cohesion_seed, bond_fixed_pairs=False,
                                    provenance={"scene": "calibration specimen"})
    else:
        pairs = pairs[~(fixed[pairs[:, 0]] & fixed[pairs[:, 1]])]
        scene = scene_from_polygons(polys, fixed=fixed, bonds=pairs, cohesion_seed=cohesion_seed,
                                    provenance={"scene": "calibration specimen"})
    scene = scene.with_provenance(specimen=f"{builder} {width:g} x {height:g} m, n={len(polys)}, seed={seed}")
    y = np.asarray(scene.x_ref)[:, 1]
    n = len(polys)
    gauge = float(y[:n][top].mean() - y[:n][bottom].mean())
    info = {"builder": builder, "width_m": width, "height_m": height, "n_particles": n,
            "n_bonds": scene.n_active_bonds, "n_grip_bottom": int(bottom.sum()), "n_grip_top": int(top.sum()),
            "gauge_length_m": gauge, "mean_cell_area_m2": float(np.mean(np.asarray(scene.area)[:n])),
            "seed": seed, "cohesion_seed": cohesion_seed, "build_s": time.perf_counter() - t0, **rep}
    return Specimen(scene=scene, bottom=bottom, top=top, width=float(width), height=float(height),
                    gauge_length=gauge, builder=builder, info=info)


def specimen_config(specimen: Specimen, forcing=None, *, fracture: bool = False, contact: bool = False,
                    relaxation_damping: float = 0.0, **kw) -> Config:
    """The specimen's Config: beams (+ fracture), no wind, ocean or spin drag (a material test),
    float64; ``boundary_motion`` on when ``forcing`` carries grip velocities."""
    return Config.for_scene(specimen.scene, forcing, fracture=fracture, contact=contact, wind=False,
                            ocean_drag=False, spin_drag=False, precision="float64",
                            relaxation_damping=float(relaxation_damping), **kw)
