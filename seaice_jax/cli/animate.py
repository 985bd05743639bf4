"""``seaice-jax animate RUN.nc [--out FILE.gif|FILE.mp4] [--var damage] [--fps N] [--every K]``:
an animation of one field (default: the beam damage) over the frames of a run's output."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ..errors import ConfigError
from ..io import read_trajectory
from ..plots import FIELDS, animate
from .plot import FIELD_HELP


def add_animate_parser(sub):
    """Add the ``animate`` sub-command; returns its parser (``func=animate_command``)."""
    p = sub.add_parser("animate", help="GIF or MP4 of a field (default: damage) over a run's frames",
                       description="An animation of one field over the frames of a run's output: a GIF "
                                   "(Pillow, always there with matplotlib) or an MP4 (needs ffmpeg).")
    p.add_argument("output", help="a run's netCDF output")
    p.add_argument("--out", help="FILE.gif or FILE.mp4 (default: OUTPUT_<var>.gif, beside OUTPUT)")
    p.add_argument("--var", default="damage", help=f"field to colour by (default: damage). Fields: {FIELD_HELP}")
    p.add_argument("--fps", type=float, default=4.0, help="frames per second (default: 4)")
    p.add_argument("--every", type=int, default=1, help="use every K-th frame (the last one always; default: 1)")
    p.add_argument("--vmin", type=float, help="lower colour limit (default: from all frames)")
    p.add_argument("--vmax", type=float, help="upper colour limit (default: from all frames)")
    p.add_argument("--member", type=int, help="ensemble member (for an ensemble's output)")
    p.set_defaults(func=animate_command)
    return p


class _Progress:
    """One progress line on stderr: rewritten in place on a terminal, a line per 10 % otherwise."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self.last = -1

    def __call__(self, k, n):
        pct = int(100 * k / max(n, 1))
        if self.tty:
            end = "\n" if k == n else ""
            print(f"\ranimate: frame {k}/{n} ({pct} %), {time.perf_counter() - self.t0:.0f} s", end=end,
                  file=self.stream, flush=True)
        elif pct // 10 > self.last or k == n:
            self.last = pct // 10
            print(f"animate: frame {k}/{n} ({pct} %), {time.perf_counter() - self.t0:.0f} s", file=self.stream,
                  flush=True)


def animate_command(args) -> int:
    """Run ``seaice-jax animate`` from parsed arguments; returns the exit status (0 ok)."""
    if args.var not in FIELDS:
        raise ConfigError(f"--var = {args.var!r}: unknown field (one of {', '.join(FIELDS)})")
    if not args.fps > 0:
        raise ConfigError(f"--fps = {args.fps:g}: must be > 0")
    if args.every < 1:
        raise ConfigError(f"--every = {args.every}: must be >= 1")
    if args.vmin is not None and args.vmax is not None and not args.vmax > args.vmin:
        raise ConfigError(f"--vmin = {args.vmin:g}, --vmax = {args.vmax:g}: vmax must be greater than vmin")
    src = Path(args.output)
    out = Path(args.out) if args.out else src.with_name(f"{src.stem}_{args.var}.gif")
    if out.suffix.lower() not in (".gif", ".mp4"):
        raise ConfigError(f"--out = {str(out)!r}: an animation is a .gif or an .mp4")
    if out.is_dir():
        raise ConfigError(f"--out = {str(out)!r}: is a directory, expected a file name")
    if out.suffix.lower() == ".mp4":
        from matplotlib import animation

        if not animation.writers.is_available("ffmpeg"):
            raise ConfigError(f"--out = {str(out)!r}: an MP4 needs ffmpeg, which is not installed; write a .gif")
    traj = read_trajectory(src, member=args.member)
    frames = len(range(0, traj.n_frames, args.every)) + ((traj.n_frames - 1) % args.every != 0)
    print(f"animate: {args.var} over {frames} of the {traj.n_frames} frames of {src} -> {out}", file=sys.stderr)
    animate(traj, out, field=args.var, fps=args.fps, every=args.every, vmin=args.vmin, vmax=args.vmax,
            progress=_Progress())
    print(f"wrote {out}", file=sys.stderr)
    return 0
