"""``python -m seaice_jax.cli``: the same as the ``seaice-jax`` command."""

import sys

from seaice_jax.cli import main

if __name__ == "__main__":
    sys.exit(main())
