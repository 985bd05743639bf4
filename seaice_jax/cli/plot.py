"""``seaice-jax plot RUN.nc [--var NAME[,NAME...]] [--vmin A] [--vmax B] [--frame K] [--out FIG.png]``:
a figure of one frame of a run's output."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import ConfigError
from ..io import read_trajectory
from ..plots import DEFAULT_FIELDS, FIELDS, frame_figure

FIELD_HELP = "; ".join(f"{k}: {v[0]}" + (f" [{v[1]}]" if v[1] else "") for k, v in FIELDS.items())


def add_plot_parser(sub):
    """Add the ``plot`` sub-command to an argparse sub-parsers object; returns its parser (``func=plot_command``)."""
    p = sub.add_parser("plot", help="figure of one frame of a run's output (speed, damage, stresses, ...)",
                       description="A figure of one frame of a run's output: one map panel per field.")
    p.add_argument("output", help="a run's netCDF output")
    p.add_argument("--frame", type=int, default=-1, help="frame index (default: -1, the last)")
    p.add_argument("--var", help=f"field(s) to colour by, comma-separated (default: {', '.join(DEFAULT_FIELDS)}, "
                                 f"those the file has). Fields: {FIELD_HELP}")
    p.add_argument("--vmin", type=float, help="lower colour limit, in the field's units (default: from the data)")
    p.add_argument("--vmax", type=float, help="upper colour limit, in the field's units (default: from the data)")
    p.add_argument("--member", type=int, help="ensemble member (for an ensemble's output)")
    p.add_argument("--out", help="PNG file (default: OUTPUT with .png, beside it)")
    p.set_defaults(func=plot_command)
    return p


def parse_fields(text: str | None):
    """``--var`` as a list of field names (None: the defaults); an unknown name is a ConfigError."""
    if text is None:
        return None
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise ConfigError(f"--var = {text!r}: give a field name (one of {', '.join(FIELDS)})")
    for n in names:
        if n not in FIELDS:
            raise ConfigError(f"--var = {n!r}: unknown field (one of {', '.join(FIELDS)})")
    return names


def plot_command(args) -> int:
    """Run ``seaice-jax plot`` from parsed arguments; returns the exit status (0 ok)."""
    fields = parse_fields(args.var)
    if args.vmin is not None and args.vmax is not None and not args.vmax > args.vmin:
        raise ConfigError(f"--vmin = {args.vmin:g}, --vmax = {args.vmax:g}: vmax must be greater than vmin")
    traj = read_trajectory(args.output, member=args.member)
    if not -traj.n_frames <= args.frame < traj.n_frames:
        raise ConfigError(f"--frame = {args.frame}: {args.output} has {traj.n_frames} frames "
                          f"(0 to {traj.n_frames - 1}, or -1 for the last)")
    out = Path(args.out) if args.out else Path(args.output).with_suffix(".png")
    if out.suffix.lower() not in (".png", ".pdf", ".svg", ".jpg", ".jpeg"):
        raise ConfigError(f"--out = {str(out)!r}: a figure is a .png, .pdf, .svg or .jpg")
    if out.is_dir():
        raise ConfigError(f"--out = {str(out)!r}: is a directory, expected a file name")
    frame_figure(traj, args.frame, out, fields=fields, vmin=args.vmin, vmax=args.vmax)
    print(f"wrote {out}", file=sys.stderr)
    return 0
