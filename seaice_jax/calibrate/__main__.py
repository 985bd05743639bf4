"""``python -m seaice_jax.calibrate CONFIG.toml [--out ...]``: the same as ``seaice-jax calibrate``.

An entry script, run only by ``python -m``: no module imports it, so the package itself still
never imports :mod:`seaice_jax.cli` (which imports the package).
"""

import sys

from seaice_jax.cli import main as cli_main


def main(argv=None) -> int:
    return cli_main(["calibrate", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
