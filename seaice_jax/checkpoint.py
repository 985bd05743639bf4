"""Exact restart points of a run (host side): the whole ``State`` with its contact and fracture
history, the grown ``Config`` (buffer capacities, skin) and the run's schedule.

A netCDF frame (``io.read_state``) holds the kinematics and the bond mask only; a contact run
restarted from it forgets the ridged areas, the stored bond-break overlaps and the tangential
springs, so it is not the same run.  A checkpoint keeps everything, so a run resumed from one
continues bit for bit as if it had not stopped (``tests/test_checkpoint.py``): it is written at
the end of a chunk, where the broad-phase rebuild schedule restarts anyway.

The file is a pickle of numpy arrays and plain dataclasses (``State``, ``ContactHistory``,
``Config``), written atomically; it is meant for the same version of seaice_jax, not for archiving
(use the netCDF output for that).
"""

from __future__ import annotations

import pickle
from pathlib import Path

import jax
import numpy as np

from .errors import ConfigError

FORMAT = "seaice_jax-checkpoint-1"


def save(path, state, config, schedule: dict) -> None:
    """Write ``state`` (device or host), ``config`` and the ``schedule`` dict (``dt`` [s],
    ``output_interval`` [s], ``t_end`` [s], ``out``, ...) to ``path`` atomically."""
    from .io import atomic_path

    host = jax.tree_util.tree_map(np.asarray, jax.device_get(state))
    with atomic_path(path, suffix=".ckpt.part") as tmp:
        with open(tmp, "wb") as f:
            pickle.dump({"format": FORMAT, "state": host, "config": config, "schedule": dict(schedule)}, f,
                        protocol=pickle.HIGHEST_PROTOCOL)


def load(path) -> tuple:
    """``(state, config, schedule)`` from a checkpoint written by :func:`save`.

    Raises:
      ConfigError: the file is missing or not a seaice_jax checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"checkpoint {str(path)!r}: no such file")
    try:
        with open(path, "rb") as f:
            rec = pickle.load(f)
    except Exception as e:  # truncated or foreign file
        raise ConfigError(f"checkpoint {str(path)!r}: not a readable seaice_jax checkpoint ({e})") from e
    if not isinstance(rec, dict) or rec.get("format") != FORMAT:
        raise ConfigError(f"checkpoint {str(path)!r}: not a seaice_jax checkpoint (format {rec.get('format')!r} "
                          f"if a dict), expected {FORMAT!r}")
    host = _upgrade(rec["state"])
    state = jax.tree_util.tree_map(jax.numpy.asarray, host)
    return state, rec["config"], rec["schedule"]


def _upgrade(state):
    """A state pickled before the slab clip (no ``n_wide`` count, no full-clip slots) made current:
    the missing count is 0 and the full clip gets its default share of the clip slots."""
    from . import contact

    h = state.extra.get("contact") if state.extra else None
    if h is not None and "n_wide" not in vars(h):
        object.__setattr__(h, "n_wide", np.zeros((), np.int32))
    if h is not None and not h.wide_capacity:
        object.__setattr__(h, "wide_capacity", contact._default_wide(h.clip_capacity))
    return state
