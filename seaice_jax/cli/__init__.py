"""The ``seaice-jax`` command line.

    seaice-jax run [CONFIG.toml | SCENE.nc] [--out FILE.nc [--overwrite]] [--hours H] [--output-interval S]
                   [--dt S] [--precision float32|float64] [--force] [--quiet]

    seaice-jax run CONFIG.toml --restart RUN.nc[:FRAME] --out PART2.nc
    seaice-jax ensemble CONFIG.toml --vary c_min,c_max=32e3:48e3,40e3:56e3 [--seeds K] [--out FILE.nc]
    seaice-jax init IMAGE --particles N [--landmask MASK] [--pixel-size M] --out scene.nc [--overwrite]
    seaice-jax init --scene channel|nares --out scene.nc
    seaice-jax calibrate calibration/CONFIG.toml [--out fitted.toml]
    seaice-jax plot RUN.nc [--frame K] [--out FIG.png]
    seaice-jax extract RUN.nc --out POINT.nc [--frames -1]   (a compact restart point)

Without CONFIG, ``run`` runs the default scene shipped with the package (a bonded sheet that breaks
off its coast under a wind along it; ``seaice_jax/scenes/default.toml``).

One module per sub-command: :mod:`.run`, :mod:`.ensemble`, :mod:`.plot`, :mod:`.init`, :mod:`.calibrate`, :mod:`.extract`; this
package builds the parser (:func:`build_parser`) and is the console entry point (:func:`main`).
A :class:`~seaice_jax.errors.SeaIceError` (or an ``OSError`` the checks could not foresee) prints one
line and gives exit status 2; Ctrl-C before a run's chunk loop prints one line and gives 130.
"""

from __future__ import annotations

import argparse
import sys

from .. import __version__
from ..errors import RunInterrupted, SeaIceError
from . import calibrate as calibrate_cmd
from . import extract as extract_cmd
from . import ensemble as ensemble_cmd
from . import init as init_cmd
from . import plot as plot_cmd
from . import run as run_cmd


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="seaice-jax",
        description="Differentiable bonded discrete-element sea-ice model (West et al. 2022) in JAX.",
    )
    parser.add_argument("--version", action="version", version=f"seaice-jax {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    # each sets its own func: run_command, plot_command, init_command, calibrate_command
    run_cmd.add_run_parser(sub)
    ensemble_cmd.add_ensemble_parser(sub)
    plot_cmd.add_plot_parser(sub)
    from . import animate as animate_cmd  # seaice-jax animate
    animate_cmd.add_animate_parser(sub)
    init_cmd.add_init_parser(sub)
    calibrate_cmd.add_calibrate_parser(sub)
    extract_cmd.add_extract_parser(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except RunInterrupted as e:  # a library call outside run/ensemble's own handling
        print(f"seaice-jax: {e}", file=sys.stderr)
        return 130
    except SeaIceError as e:
        print(f"seaice-jax: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C outside the chunk loop's own handler (setup, compile, init)
        print("seaice-jax: interrupted (Ctrl-C) during setup, before the first chunk ran", file=sys.stderr)
        return 130
    except OSError as e:  # a file system refusal the checks before the run could not foresee (disk full, ...)
        where = f": {e.filename!r}" if getattr(e, "filename", None) else ""
        print(f"seaice-jax: error: {e.strerror or e}{where}", file=sys.stderr)
        return 2
