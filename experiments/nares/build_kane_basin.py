"""Build the Kane Basin (Nares Strait) land mask from GSHHG and place the traced ice extent on it.

Needs the optional ``geo`` extra (``pip install roaring-landmask pyproj``); run once:

    .venv/bin/python experiments/nares/build_kane_basin.py [--ice PATH] [--out DIR] [--figure FILE.png]
    # regenerate the committed package data and figure:
    .venv/bin/python experiments/nares/build_kane_basin.py --out seaice_jax/data/nares \
        --figure experiments/nares/kane_basin_fit.png

Writes into ``--out`` (default ``out/nares`` at the repository root, git-ignored: the committed
files in ``seaice_jax/data/nares/`` and ``experiments/nares/`` are rewritten only when named):

* ``kane_basin_land.png``  land mask (1-bit PNG, white = land) on a 250 m polar-stereographic grid,
  from the GSHHG full-resolution level-1 shoreline shipped with ``roaring-landmask``;
* ``kane_basin_ice.png``   the traced ice extent of 2003-06-26 resampled onto the same grid by the
  fitted similarity transform, gaps of up to 1 km between ice and coast closed, land removed;
* ``kane_basin.json``      grid (projection, corner, pixel size), the fit and its quality, the
  provenance and licences of both sources, checksums;
* ``kane_basin_fit.png``   the fit: coast, traced ice, ice on land (``--figure``; default: in ``--out``).

The scene itself is built from these files by ``seaice_jax.scene.coast.nares_scene`` (CLI:
``seaice-jax init --scene nares``) and needs neither the extra nor the network.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

from seaice_jax.scene import coast  # noqa: E402
from seaice_jax.scene.image import clean_mask, ice_mask  # noqa: E402

DEFAULT_OUT = HERE.parents[1] / "out" / "nares"  # git-ignored
DEFAULT_ICE = HERE.parents[1].parent / "shared" / "data" / "nares" / "NaresStrait_06_26_2003_Trimmed.jpg"
PIXEL = 250.0                 # m
CENTRE_LONLAT = (-68.5, 79.3)  # Kane Basin
WINDOW_KM = (-190.0, 130.0, -160.0, 200.0)  # x_min, x_max, y_min, y_max around the centre
GAP_M = 1000.0                # ice-coast gaps closed up to this width
MARGIN_M = 6000.0             # crop margin around the ice
# down-strait axis: from the Kennedy Channel entrance to Smith Sound (the wind of the paper blows
# "down channel")
KENNEDY_LONLAT = (-66.5, 80.4)
SMITH_LONLAT = (-73.5, 78.4)


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ice", default=str(DEFAULT_ICE), help="traced ice extent (JPEG/PNG)")
    ap.add_argument("--out", default=str(DEFAULT_OUT),
                    help="output folder (default: out/nares at the repository root; the package data folder "
                         "seaice_jax/data/nares holds the committed masks)")
    ap.add_argument("--figure", default=None, help="the fit figure (default: kane_basin_fit.png in --out; "
                    "the committed one is experiments/nares/kane_basin_fit.png)")
    ap.add_argument("--supersample", type=int, default=2, help="GSHHG test points per pixel side")
    return ap


def output_paths(args) -> list[Path]:
    """Every file a run with these arguments writes: the two masks, their JSON, the fit figure."""
    out = Path(args.out)
    return [out / "kane_basin_land.png", out / "kane_basin_ice.png", out / "kane_basin.json",
            Path(args.figure) if args.figure else out / "kane_basin_fit.png"]


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    figure = output_paths(args)[-1]
    t0 = time.perf_counter()
    import pyproj  # noqa: F401  (the geo extra: fail early if it is missing)
    import roaring_landmask  # noqa: F401

    cx, cy = coast.project(*CENTRE_LONLAT)
    x_left = cx + WINDOW_KM[0] * 1e3
    y_top = cy + WINDOW_KM[3] * 1e3
    W = int(round((WINDOW_KM[1] - WINDOW_KM[0]) * 1e3 / PIXEL))
    H = int(round((WINDOW_KM[3] - WINDOW_KM[2]) * 1e3 / PIXEL))
    land = coast.gshhg_landmask(x_left, y_top, W, H, PIXEL, supersample=args.supersample)
    t_land = time.perf_counter() - t0
    print(f"GSHHG land mask {H} x {W} at {PIXEL:g} m: land fraction {land.mean():.3f} ({t_land:.1f} s)")

    src, _, src_info = ice_mask(args.ice)  # Otsu threshold + default cleaning
    print(f"traced ice: {src.shape}, Otsu threshold {src_info['threshold']:.3f}, "
          f"ice fraction {src_info['ice_fraction']:.3f}")

    u0, v0 = -WINDOW_KM[0] * 1e3 / PIXEL, WINDOW_KM[3] * 1e3 / PIXEL  # grid pixel of the centre
    centres = [(u0 + du, v0 + dv) for du in np.arange(-240, 241, 40) for dv in np.arange(-240, 241, 40)]
    t1 = time.perf_counter()
    fit = coast.fit_outline(src, land, scales=np.arange(0.6, 1.45, 0.1), angles_deg=np.arange(0, 360, 5),
                            centres=centres, affine=True, reflect="both")
    t_fit = time.perf_counter() - t1
    M = np.array(fit["matrix"])
    print(f"fit ({t_fit:.0f} s): mirrored={fit['mirrored']} scale={fit['scale_grid_px_per_source_px']:.4f} "
          f"({PIXEL * fit['scale_grid_px_per_source_px']:.1f} m per source pixel) angle={fit['angle_deg']:.2f} deg "
          f"objective={fit['objective_px']:.3f} px  by parity {fit['objective_px_by_parity']}")
    ice_g = coast.warp_mask(src, M, land.shape)
    cut = (ice_g[0].any() or ice_g[-1].any() or ice_g[:, 0].any() or ice_g[:, -1].any())
    if cut:
        print("warning: the placed ice touches the grid border (enlarge WINDOW_KM)")
    quality = coast.outline_quality(ice_g, land, PIXEL)
    print("outline quality:", json.dumps(quality))
    ice_f = coast.snap_to_coast(ice_g, land, GAP_M / PIXEL)
    ice_f = clean_mask(ice_f, open_radius=0, close_radius=0, min_pixels=16, hole_pixels=0, valid=~land)
    added = int((ice_f & ~ice_g).sum())
    removed = int((ice_g & ~ice_f).sum())

    # crop to the ice + margin
    r, c = np.nonzero(ice_f)
    g = int(math.ceil(MARGIN_M / PIXEL))
    r0, r1 = max(r.min() - g, 0), min(r.max() + g + 1, H)
    c0, c1 = max(c.min() - g, 0), min(c.max() + g + 1, W)
    land_c = land[r0:r1, c0:c1]
    ice_c = ice_f[r0:r1, c0:c1]
    xl = x_left + c0 * PIXEL
    yt = y_top - r0 * PIXEL
    out.mkdir(parents=True, exist_ok=True)
    coast.save_mask_png(out / "kane_basin_land.png", land_c)
    coast.save_mask_png(out / "kane_basin_ice.png", ice_c)

    kx, ky = coast.project(*KENNEDY_LONLAT)
    sx, sy = coast.project(*SMITH_LONLAT)
    down = math.degrees(math.atan2(sy - ky, sx - kx))
    meta = {
        "description": "Kane Basin (Nares Strait): GSHHG land mask and the traced ice extent of 2003-06-26 on one grid",
        "files": {"land": "kane_basin_land.png", "ice": "kane_basin_ice.png"},
        "grid": {"proj4": coast.KANE_BASIN_PROJ4, "pixel_size_m": PIXEL, "x_left": xl, "y_top": yt,
                 "width": int(land_c.shape[1]), "height": int(land_c.shape[0]),
                 "convention": "pixel (r, c) centre at (x_left + (c + 0.5) s, y_top - (r + 0.5) s); row 0 north"},
        "land": {"source": "GSHHG full resolution, level 1 (Wessel & Smith 1996) via roaring-landmask "
                           f"{roaring_landmask_version()} (GSHHG provider); pyproj {pyproj.__version__}",
                 "licence": "GSHHG: GNU LGPL v3 (https://www.soest.hawaii.edu/pwessel/gshhg/); roaring-landmask: MIT",
                 "supersample": args.supersample, "land_fraction": float(land_c.mean())},
        "ice": {"source": "MeasureTransport/sdot2d examples/python/NaresStrait_06_26_2003_Trimmed.jpg "
                          "(commit a3ddfd02f88a7065f0accd34a2858fa7cf0a40d4), traced MODIS ice of 2003-06-26",
                "licence": "BSD 3-Clause, Copyright (c) 2021 Dartmouth College (LICENSE-sdot2d.txt)",
                "sha256": sha256(Path(args.ice)), "otsu_threshold": src_info["threshold"],
                "source_ice_fraction": src_info["ice_fraction"], "source_shape": list(src.shape),
                "gap_closed_m": GAP_M, "pixels_added_by_gap_closing": added,
                "pixels_removed_on_land": removed, "ice_pixels": int(ice_c.sum()),
                "ice_area_km2": float(ice_c.sum() * PIXEL**2 / 1e6)},
        "fit": fit,
        "outline_quality": quality,
        "down_strait_direction_deg": down,
        "down_strait_note": f"direction of the projected segment {KENNEDY_LONLAT} -> {SMITH_LONLAT} (lon, lat), "
                            "counter-clockwise from +x",
        "seconds": {"land": t_land, "fit": t_fit, "total": time.perf_counter() - t0},
    }
    (out / "kane_basin.json").write_text(json.dumps(meta, indent=1) + "\n")
    figure.parent.mkdir(parents=True, exist_ok=True)
    _figure(figure, land, ice_g, ice_f, fit, quality)
    print(f"wrote {out}/kane_basin_land.png, kane_basin_ice.png ({land_c.shape[0]} x {land_c.shape[1]}), "
          f"kane_basin.json, {figure}; ice area {meta['ice']['ice_area_km2']:.0f} km^2; "
          f"total {meta['seconds']['total']:.0f} s")
    return 0


def roaring_landmask_version() -> str:
    from importlib.metadata import version

    return version("roaring-landmask")


def _figure(path, land, ice_g, ice_f, fit, q):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rgb = np.zeros(land.shape + (3,))
    rgb[~land] = (0.05, 0.15, 0.35)
    rgb[land] = (0.55, 0.5, 0.45)
    rgb[ice_f] = (1.0, 1.0, 1.0)
    rgb[ice_g & land] = (0.9, 0.1, 0.1)
    rgb[ice_f & ~ice_g] = (1.0, 0.8, 0.0)
    fig, ax = plt.subplots(figsize=(8, 8.5), constrained_layout=True)
    ax.imshow(rgb, extent=[0, land.shape[1] * PIXEL / 1e3, 0, land.shape[0] * PIXEL / 1e3])
    ax.set_xlabel("x [km]")
    ax.set_ylabel("y [km]")
    ax.set_title(f"traced ice on GSHHG (white); ice on land (red, {100 * q['ice_on_land_fraction']:.1f} %),\n"
                 f"gaps closed (yellow); outline within 1 km of coast: {100 * q['outline_within_m']['1000']:.0f} %; "
                 f"{'mirrored ' if fit['mirrored'] else ''}"
                 f"scale {PIXEL * fit['scale_grid_px_per_source_px']:.0f} m/px, "
                 f"angle {fit['angle_deg']:.1f} deg", fontsize=9)
    fig.savefig(path, dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
