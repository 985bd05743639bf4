"""``seaice-jax plot RUN.nc [--frame K] [--out FIG.png]``: a figure of one frame of a run's output."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import ConfigError
from ..io import read_trajectory
from ..plots import frame_figure


def add_plot_parser(sub):
    """Add the ``plot`` sub-command to an argparse sub-parsers object; returns its parser (``func=plot_command``)."""
    p = sub.add_parser("plot", help="figure of one frame of a run's output (speed, damage, stresses)")
    p.add_argument("output", help="a run's netCDF output")
    p.add_argument("--frame", type=int, default=-1, help="frame index (default: the last)")
    p.add_argument("--out", help="PNG file (default: OUTPUT with .png)")
    p.set_defaults(func=plot_command)
    return p


def plot_command(args) -> int:
    """Run ``seaice-jax plot`` from parsed arguments; returns the exit status (0 ok)."""
    traj = read_trajectory(args.output)
    if not -traj.n_frames <= args.frame < traj.n_frames:
        raise ConfigError(f"--frame = {args.frame}: {args.output} has {traj.n_frames} frames "
                          f"(0 to {traj.n_frames - 1}, or -1 for the last)")
    out = args.out or str(Path(args.output).with_suffix(".png"))
    frame_figure(traj, args.frame, out)
    print(f"wrote {out}", file=sys.stderr)
    return 0
