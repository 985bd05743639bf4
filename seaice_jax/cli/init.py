"""``seaice-jax init``: build a scene file from an image, or the built-in channel / Nares scenes.

Usage::

    seaice-jax init IMAGE --particles N [--landmask MASK] [--pixel-size M] [--seed S]
                    --out scene.nc [--figure fig.png] [--report report.json] [options]
    seaice-jax init --scene channel [--particles N] --out channel.nc [--figure fig.png]
    seaice-jax init --scene nares   [--particles N] --out nares.nc   [--figure fig.png]

Wire it into the main parser with :func:`add_init_parser` (it sets ``func=init_command``).
The scene building itself is :mod:`seaice_jax.scene` (``pipeline``, ``channel``, ``coast``).
Outputs are written only once everything is built (scene file atomically, then the figure and
the report renamed into place), so a failure leaves nothing half-written.  Every argument, input
file and output path is checked first (:func:`check_args`), before the mask and the Lloyd
iterations; an existing ``--out`` is refused unless ``--overwrite``.  Errors
(:class:`~seaice_jax.errors.SeaIceError`) print one line and return exit status 2.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..errors import ConfigError, SeaIceError
from ..io import write_scene
from ..scene.channel import DEFAULT_PARTICLES, channel_scene
from ..scene.coast import NARES_DEFAULT_CELLS, nares_scene
from ..scene.pipeline import build_scene_from_image, report_summary

SCENES = ("channel", "nares")


def add_init_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``init`` sub-command to an ``argparse`` sub-parsers object; returns its parser."""
    p = subparsers.add_parser(
        "init", help="build a scene file (bonded polygon particles) from an image or a built-in scene",
        description="Build a scene: image -> Otsu ice mask -> equal-area power diagram (Lloyd + semi-discrete "
                    "optimal transport) -> ice particles, fixed boundary particles along land, bonds on shared "
                    "edges.  Or the built-in idealized channel / Nares Strait (Kane Basin) scenes.")
    p.add_argument("image", nargs="?", help="image file (RGB/RGBA/grey, 8/16-bit PNG/JPEG/TIFF) or a binary ice mask")
    p.add_argument("--scene", choices=SCENES, help="a built-in scene instead of an image")
    p.add_argument("--particles", "-n", type=int, default=None,
                   help="cells of the power diagram (ice + boundary + dropped); default: channel 5000, "
                        "nares 9280 (about 8,700 ice particles); required with an image")
    p.add_argument("--landmask", help="land mask on the image's pixel grid (non-zero = land)")
    p.add_argument("--pixel-size", type=float, default=250.0, help="pixel size [m] (default 250, MODIS)")
    p.add_argument("--origin", type=float, nargs=2, metavar=("X0", "Y0"), default=(0.0, 0.0),
                   help="coordinates [m] of the image's lower-left corner (default 0 0)")
    p.add_argument("--seed", type=int, default=0, help="random seed (initial seeds and cohesion draw)")
    p.add_argument("--cohesion-seed", type=int, default=None, help="seed of the cohesion draw (default: --seed)")
    p.add_argument("--out", "-o", required=True, help="scene file to write (netCDF4)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file (default: refuse)")
    p.add_argument("--figure", help="write a Figure-2-like PNG (image, mask, diagram, particles)")
    p.add_argument("--report", help="write the build report as JSON")
    p.add_argument("--threshold", default="otsu", help="'otsu' (default) or a grey level in [0, 1]")
    p.add_argument("--invert", action="store_true", help="ice is dark in the image")
    p.add_argument("--no-clean", action="store_true", help="skip the morphological mask cleaning")
    p.add_argument("--lloyd-steps", type=int, default=None,
                   help="maximum Lloyd steps (default: 200 for images and Nares, stopping earlier when the seeds "
                        "move less than 0.01 mean radii; 30 for the channel, as its committed results were built)")
    p.add_argument("--edge-rule", choices=("match_area", "threshold", "paper"), default="match_area",
                   help="open-water edge cells (images): match_area (default; the ice area matches the image's "
                        "Otsu area), threshold (the earlier rule: kept when ice fills half the cell), paper "
                        "(every edge cell a boundary particle)")
    p.add_argument("--keep-floes-apart", choices=("mask", "floes"), default=None,
                   help="images: bond only within one ice region, so the image's floes start apart -- mask: ice "
                        "separated by open water; floes: bright floes apart from greyer ice (a second Otsu)")
    p.add_argument("--edge", choices=("clip", "cell"), default="clip",
                   help="cells at an ice/open-water edge: convex hull of their ice (clip, default) or whole cell")
    p.add_argument("--ice-fraction", type=float, default=0.5,
                   help="keep an edge cell if ice fills at least this fraction of it (default 0.5)")
    p.add_argument("--coast-tolerance", type=float, default=0.0,
                   help="cells within this distance [m] of land become boundary particles (default 0)")
    p.add_argument("--boundary-depth", type=float, default=1.0,
                   help="boundary particles reach this many mean cell diameters beyond the ice (default 1)")
    p.add_argument("--border", choices=("free", "fixed"), default="free",
                   help="cells cut by the image border: free ice (default) or fixed boundary particles")
    p.add_argument("--fsd", default=None,
                   help="target area distribution: 'powerlaw:EXPONENT:RATIO' or 'lognormal:SIGMA' (default: equal)")
    p.add_argument("--scale", type=float, default=1.0, help="channel: length scale factor (default 1)")
    p.add_argument("--nares-data", default=None,
                   help="nares: folder holding kane_basin.json (default: the masks shipped in seaice_jax/data/nares)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress output")
    p.set_defaults(func=init_command)
    return p


def parse_fsd(text):
    """``'powerlaw:2.0:100'`` -> ``('powerlaw', 2.0, 100.0)``; ``'lognormal:0.5'``; None -> None."""
    if text is None or text in ("", "uniform"):
        return None
    parts = text.split(":")
    try:
        if parts[0] == "powerlaw" and len(parts) == 3:
            return ("powerlaw", float(parts[1]), float(parts[2]))
        if parts[0] == "lognormal" and len(parts) == 2:
            return ("lognormal", float(parts[1]))
    except ValueError:
        pass
    raise ConfigError(f"--fsd = {text!r}: expected 'powerlaw:EXPONENT:RATIO', 'lognormal:SIGMA' or 'uniform'")


def _threshold(text):
    if text is None or str(text).lower() == "otsu":
        return "otsu"
    try:
        return float(text)
    except ValueError:
        raise ConfigError(f"--threshold = {text!r}: expected 'otsu' or a grey level in [0, 1]") from None


def _tmp_beside(path: Path, suffix: str) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=suffix, prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    os.remove(tmp)
    return tmp


def init_command(args) -> int:
    """Run ``seaice-jax init`` from parsed arguments; returns the exit status (0 ok, 2 error)."""
    try:
        return _init(args)
    except SeaIceError as e:
        print(f"seaice-jax init: error: {e}", file=sys.stderr)
        return 2


def check_args(args):
    """Every argument, input file and output path, before the mask and the Lloyd iterations: one-line
    ConfigErrors naming the flag (or the IMAGE) and the value."""
    import math

    from ..runconfig import check_output

    if (args.image is None) == (args.scene is None):
        raise ConfigError("init: give either an IMAGE or --scene channel|nares (not both, not neither)")
    if args.image is not None and args.particles is None:
        raise ConfigError("init IMAGE: --particles N is required")
    if args.particles is not None and args.particles < 1:
        raise ConfigError(f"--particles = {args.particles}: must be >= 1")
    if args.lloyd_steps is not None and args.lloyd_steps < 0:
        raise ConfigError(f"--lloyd-steps = {args.lloyd_steps}: must be >= 0")
    for flag, v, ok, rule in (("--pixel-size", args.pixel_size, lambda x: x > 0, "must be > 0 [m]"),
                              ("--scale", args.scale, lambda x: x > 0, "must be > 0"),
                              ("--boundary-depth", args.boundary_depth, lambda x: x > 0,
                               "must be > 0 (cell diameters)"),
                              ("--coast-tolerance", args.coast_tolerance, lambda x: x >= 0, "must be >= 0 [m]"),
                              ("--ice-fraction", args.ice_fraction, lambda x: 0 < x <= 1, "must lie in (0, 1]")):
        if not (math.isfinite(v) and ok(v)):
            raise ConfigError(f"{flag} = {v!r}: {rule}")
    for x in args.origin:
        if not math.isfinite(x):
            raise ConfigError(f"--origin = {tuple(args.origin)}: must be finite [m]")
    th = _threshold(args.threshold)
    if th != "otsu" and not 0 <= th <= 1:
        raise ConfigError(f"--threshold = {args.threshold!r}: expected 'otsu' or a grey level in [0, 1]")
    parse_fsd(args.fsd)
    for flag, path in (("IMAGE", args.image), ("--landmask", args.landmask), ("--nares-data", args.nares_data)):
        if path is None:
            continue
        p = Path(path)
        if flag == "--nares-data":
            if not p.is_dir():
                raise ConfigError(f"--nares-data = {path!r}: is not a folder (it holds kane_basin.json)")
        elif p.is_dir():
            raise ConfigError(f"{flag} = {path!r}: is a directory, expected an image file")
        elif not p.is_file():
            raise ConfigError(f"{flag} = {path!r}: no such file")
    outs = [("--out", args.out), ("--figure", args.figure), ("--report", args.report)]
    for flag, path in outs:  # an existing scene file is refused (unless --overwrite); a figure or report replaced
        if path is not None:
            check_output(path, args.overwrite or flag != "--out", flag)
    given = [Path(p).resolve() for _, p in outs if p is not None]
    if len(set(given)) < len(given):
        raise ConfigError("init: --out, --figure and --report must be three different files")


def _init(args) -> int:
    t0 = time.perf_counter()
    check_args(args)
    out = Path(args.out)
    fig_tmp = _tmp_beside(Path(args.figure), ".png") if args.figure else None
    rep_tmp = _tmp_beside(Path(args.report), ".json") if args.report else None
    quiet = args.quiet

    def progress(step, info):
        if not quiet:
            print(f"  Lloyd step {step + 1}: largest seed move {info['max_move_over_radius']:.3g} mean radii",
                  file=sys.stderr, flush=True)

    targets = parse_fsd(args.fsd)
    lloyd = {} if args.lloyd_steps is None else {"lloyd_steps": args.lloyd_steps}
    try:
        if args.scene == "channel":
            n = DEFAULT_PARTICLES if args.particles is None else args.particles
            scene, report = channel_scene(n, seed=args.seed, scale=args.scale,
                                          lloyd_steps=30 if args.lloyd_steps is None else args.lloyd_steps,
                                          boundary_depth=args.boundary_depth, cohesion_seed=args.cohesion_seed,
                                          targets=targets, figure=fig_tmp, progress=progress)
        elif args.scene == "nares":
            n = NARES_DEFAULT_CELLS if args.particles is None else args.particles
            scene, report = nares_scene(n, seed=args.seed, data_dir=args.nares_data, **lloyd,
                                        coast_tolerance=args.coast_tolerance, boundary_depth=args.boundary_depth,
                                        cohesion_seed=args.cohesion_seed, targets=targets, figure=fig_tmp,
                                        progress=progress)
        else:
            scene, report = build_scene_from_image(
                args.image, args.particles, landmask=args.landmask, pixel_size=args.pixel_size, seed=args.seed,
                origin=tuple(args.origin), threshold=_threshold(args.threshold), invert=args.invert,
                clean=not args.no_clean, targets=targets, **lloyd,
                edge_rule=args.edge_rule, keep_floes_apart=args.keep_floes_apart is not None,
                floe_regions=args.keep_floes_apart or "mask", ice_fraction_threshold=args.ice_fraction, edge_shape=args.edge, boundary_depth=args.boundary_depth,
                coast_tolerance=args.coast_tolerance, border=args.border, cohesion_seed=args.cohesion_seed,
                figure=fig_tmp, progress=progress)
        report.pop("figure", None)
        head = report_summary(report)
        cmd = "seaice-jax " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv else "seaice-jax init"
        write_scene(out, scene, meta={"command_line": cmd, "scene_report": json.dumps(head, default=float)})
        if rep_tmp:
            Path(rep_tmp).write_text(json.dumps(report, indent=1, default=_jsonable) + "\n")
            os.replace(rep_tmp, args.report)
        if fig_tmp:
            os.replace(fig_tmp, args.figure)
    finally:
        for tmp in (fig_tmp, rep_tmp):
            if tmp and os.path.exists(tmp):
                os.remove(tmp)
    if not quiet:
        t = time.perf_counter() - t0
        th = head.get("threshold")
        print(f"wrote {out}: {head['n_ice']} ice particles ({head.get('n_ice_edge', 0)} at open-water edges) + "
              f"{head['n_fixed']} boundary particles, {head['n_bonds']} bonds; "
              + (f"Otsu threshold {th:.4f}, " if th is not None else "")
              + (f"ice fraction {head['ice_fraction']:.4f}, " if "ice_fraction" in head and args.scene is None else "")
              + f"captured ice {head['captured_fraction']:.4f}, ice-cell area CV {head['area_cv_interior']:.2e}; "
              f"{t:.1f} s", file=sys.stderr)
        if args.figure:
            print(f"wrote {args.figure}", file=sys.stderr)
        print(f"run it (fracture + contact, wind ramp to 22 m/s along +x over 24 h, 6 h): "
              f"seaice-jax run {shlex.quote(str(out))} [--hours H] [--wind U,V]", file=sys.stderr)
    return 0


def _jsonable(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
