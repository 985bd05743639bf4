"""The idealized channel (Dansereau et al. 2017; the paper's section 5), built in code.

Geometry: ``docs/model.md`` section 8.1 (the "canonical Nares" channel of ARLEN's LAMMPS input,
a documented public version of Dansereau's; all lengths in km, ``y`` along the channel, the ice
moving towards ``-y``, ``x`` across).  Box ``0 <= x <= 140``, ``0 <= y <= 240``; side walls 10 km
wide; the ice region is

* upstream basin   ``10 <= x <= 130``, ``160 <= y <= 240`` (120 km wide, 80 km long);
* funnel           ``120 <= y <= 160``, walls at 45 deg: ``10 + (160 - y) <= x <= 130 - (160 - y)``;
* straight channel ``50 <= x <= 90``, ``80 <= y <= 120`` (40 km wide, 40 km long);
* outlet           ``0 <= y <= 80``, walls ``x = 10 + y/2`` and ``x = 130 - y/2`` (widening
  from 40 km back to 120 km).

Everything else in the box is wall (land).  The ice is one region (exact polygon, no pixels);
the particles come from the same pipeline as the images
(:func:`seaice_jax.scene.pipeline.build_scene_from_geometry`): equal-area power cells over the
ice, cells cut by the walls become fixed boundary particles, bonded to the ice (the ice starts
attached to the coast).  The top (``y = 240 km``) and bottom (``y = 0``) edges are open.

Forcing: ocean at rest; a uniform southward wind ramped linearly from 0 to 22 m/s over 24 h, then
held (the paper's section 5; ``docs/model.md`` 5.3): :func:`recommended_forcing`.
"""

from __future__ import annotations

import numpy as np

from ..forcing import Forcing, ramp
from ..plots import figure_png
from ..state import Scene
from .quantize import _shapely

KM = 1000.0

#: the channel outline (km), counter-clockwise, from the lower-left corner of the outlet
CHANNEL_OUTLINE_KM = np.array([
    [10.0, 0.0], [130.0, 0.0],          # open bottom edge (outlet)
    [90.0, 80.0],                       # right outlet wall x = 130 - y/2
    [90.0, 120.0],                      # right channel wall
    [130.0, 160.0],                     # right funnel wall x = 130 - (160 - y)
    [130.0, 240.0],                     # right basin wall
    [10.0, 240.0],                      # open top edge
    [10.0, 160.0],                      # left basin wall
    [50.0, 120.0],                      # left funnel wall x = 10 + (160 - y)
    [50.0, 80.0],                       # left channel wall
])
BOX_KM = (0.0, 0.0, 140.0, 240.0)

#: default number of cells: about 4 km^2 particles (2 km across) over the 20 800 km^2 of ice
DEFAULT_PARTICLES = 5000
WIND_MAX = 22.0  # m/s, southward
WIND_RAMP = 24 * 3600.0  # s
RUN_DURATION = 36 * 3600.0  # s (ARLEN's run length; the paper does not give one for the channel)


def channel_geometry(scale: float = 1.0):
    """``(ice, walls, box)``: the ice region and the walls as shapely polygons [m], and the box.

    ``scale`` multiplies every length (e.g. 0.1 for a 14 x 24 km test channel).
    """
    shapely = _shapely()
    s = KM * float(scale)
    ice = shapely.Polygon(CHANNEL_OUTLINE_KM * s)
    box = tuple(v * s for v in BOX_KM)
    walls = shapely.difference(shapely.box(*box), ice)
    return ice, walls, box


def channel_area_m2(scale: float = 1.0) -> float:
    """Ice area of the channel [m^2] (20 800 km^2 at scale 1)."""
    return float(channel_geometry(scale)[0].area)


def channel_scene(
    n_particles: int = DEFAULT_PARTICLES,
    *,
    seed: int = 0,
    scale: float = 1.0,
    lloyd_steps: int = 30,
    boundary_depth: float = 1.0,
    cohesion_seed: int | None = None,
    targets=None,
    figure=None,
    progress=None,
) -> tuple[Scene, dict]:
    """The idealized channel as a bonded scene: ``(scene, report)``.

    Args:
      n_particles: cells of the power diagram over the ice (ice particles are those entirely in
        the channel; the cells cut by the walls become the fixed boundary particles).
      seed: seed of the Lloyd initialisation and of the cohesion draw.
      scale: length scale factor (1 = the 140 x 240 km geometry).
      lloyd_steps, boundary_depth, cohesion_seed, targets: see
        :func:`seaice_jax.scene.pipeline.build_scene_from_image`.
      figure: optional path of a PNG of the diagram and the particles.
    """
    import time

    from .pipeline import build_scene_from_geometry, report_title

    ice, walls, box = channel_geometry(scale)
    scene, report, q, cl = build_scene_from_geometry(
        ice, n_particles, box=box, land=walls, seed=seed, lloyd_steps=lloyd_steps, boundary_depth=boundary_depth,
        cohesion_seed=cohesion_seed, targets=targets, progress=progress,
        provenance={"scene": "channel", "geometry": "docs/model.md 8.1 (ARLEN canonical Nares channel)",
                    "scale": scale, "recommended_wind": "ramp(0, -22 m/s, 24 h)"})
    report["geometry"] = {"box_m": box, "ice_area_m2": float(ice.area)}
    if figure is not None:
        t = time.perf_counter()
        figure_png(figure, q, cl, title="idealized channel: " + report_title(report))
        report["figure"] = str(figure)
        report["seconds"]["figure"] = time.perf_counter() - t
    return scene, report


def recommended_forcing() -> Forcing:
    """The paper's channel forcing: ocean at rest, wind ``0 -> 22 m/s`` southward (``-y``) linearly
    over 24 h, then held."""
    return Forcing(wind=ramp(0.0, -WIND_MAX, WIND_RAMP))
