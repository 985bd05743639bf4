"""``seaice-jax extract RUN.nc --out POINT.nc [--frames -1] [--overwrite]``: a compact copy of a run's
output (single or ensemble) with only some frames, e.g. the last one as a restart point to keep:
``seaice-jax run CONFIG --restart POINT.nc --out NEXT.nc`` continues the run from it exactly."""

from __future__ import annotations

import sys

from ..errors import ConfigError
from ..io import extract_frames


def parse_frames(text: str) -> list[int]:
    """``--frames`` as frame indices: comma-separated integers, negative from the end."""
    try:
        frames = [int(t) for t in str(text).split(",") if t.strip()]
    except ValueError:
        frames = []
    if not frames:
        raise ConfigError(f"--frames = {text!r}: expected comma-separated frame indices, e.g. -1 or 0,12,-1")
    return frames


def add_extract_parser(sub):
    """Add the ``extract`` sub-command; returns its parser (``func=extract_command``)."""
    p = sub.add_parser("extract", help="copy a run's output keeping only some frames (a compact restart point)",
                       description="Copy a run's output (single or ensemble) keeping only the given frames, "
                                   "their restart fields and contact history: a compact, exact restart point.")
    p.add_argument("output", help="a run's netCDF output")
    p.add_argument("--frames", default="-1", help="frame indices to keep, comma-separated, negative from the end "
                                                  "(default: -1, the last)")
    p.add_argument("--out", required=True, help="the new netCDF file")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.set_defaults(func=extract_command)
    return p


def extract_command(args) -> int:
    dst = extract_frames(args.output, args.out, parse_frames(args.frames), overwrite=args.overwrite)
    print(f"wrote {dst} ({dst.stat().st_size / 1e6:.1f} MB): frames {args.frames} of {args.output}", file=sys.stderr)
    return 0
