"""The fit's parametrisation: log-space coordinates of the fitted variables and their bounds.

:func:`to_params` / :func:`from_params` map log-space values ``z`` to :class:`Params` and back
(``sigma_Nc`` through ``log(-sigma_Nc)``, a cohesion scale multiplying ``c_min`` and ``c_max``);
:func:`coordinate_matrix` gives the optimiser's coordinates ``y = A z`` (``log(E_b r^2)`` when
``beam_radius_ratio`` is fitted too); :data:`BOUNDS` the box the fit projects on.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import jax.numpy as jnp
import numpy as np

from ..params import Params

#: names of the fitted variables and how they map onto Params (all fitted in log space)
FIT_VARIABLES = ("E_b", "beam_radius_ratio", "cohesion_scale", "sigma_Nt", "sigma_Nc", "mu")


def to_params(base: Params, names: Sequence[str], z) -> Params:
    """``base`` with the fitted variables set from log-space values ``z [len(names)]``.

    ``E_b``, ``beam_radius_ratio``, ``sigma_Nt``, ``mu``: ``exp(z)``; ``sigma_Nc``: ``-exp(z)``;
    ``cohesion_scale``: ``c_min = exp(z) c_min(base)``, ``c_max = exp(z) c_max(base)``.
    """
    kw = {}
    for k, name in enumerate(names):
        v = jnp.exp(z[k])
        if name == "sigma_Nc":
            kw["sigma_Nc"] = -v
        elif name == "cohesion_scale":
            kw["c_min"] = v * base.c_min
            kw["c_max"] = v * base.c_max
        else:
            kw[name] = v
    return dataclasses.replace(base, **kw)


def from_params(p: Params, names: Sequence[str], base: Params | None = None) -> np.ndarray:
    """Inverse of :func:`to_params` (``cohesion_scale`` relative to ``base``; 1 if base is None)."""
    out = []
    for name in names:
        if name == "sigma_Nc":
            out.append(math.log(-float(p.sigma_Nc)))
        elif name == "cohesion_scale":
            out.append(0.0 if base is None else math.log(float(p.c_min) / float(base.c_min)))
        else:
            out.append(math.log(float(getattr(p, name))))
    return np.array(out)


def coordinate_matrix(names: Sequence[str]) -> np.ndarray:
    """The optimiser's coordinates ``y = A z`` from the log-space values ``z`` of :func:`to_params`.

    The identity, except that when both ``E_b`` and ``beam_radius_ratio`` are fitted the ``E_b``
    coordinate is ``log(E_b r^2)`` (``z_E + 2 z_r``): the beam's axial stiffness scale, which the
    modulus follows almost alone (``k_n = E_b pi r_b^2 / L0``), while the Poisson ratio follows ``r``
    alone.  In ``(log E_b, log r)`` the two targets form a narrow curved valley (the modulus moves
    twice as fast with ``log r`` as with ``log E_b``, the Poisson ratio barely with either) in which
    Adam's per-coordinate steps zig-zag; in these coordinates the Jacobian is nearly diagonal.
    """
    A = np.eye(len(names))
    if "E_b" in names and "beam_radius_ratio" in names:
        A[names.index("E_b"), names.index("beam_radius_ratio")] = 2.0
    return A


#: log-space box bounds of the fitted variables (values, not logs)
BOUNDS = {"E_b": (1e4, 1e14), "beam_radius_ratio": (1e-4, 1.0), "cohesion_scale": (1e-6, 1e6),
          "sigma_Nt": (1.0, 1e10), "sigma_Nc": (1.0, 1e10), "mu": (1e-3, 10.0)}
