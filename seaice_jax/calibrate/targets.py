"""Target macroscopic properties: the :class:`Targets` record (from a TOML file) and the residuals.

Targets (SI): ``modulus``, ``poisson_ratio``, ``tensile_strength``, ``compressive_strength``
(strengths as positive magnitudes), each with a relative stop tolerance.  :func:`_residuals`:
log residuals of the predictions (absolute, relative to the target, for the Poisson ratio).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import jax.numpy as jnp

from ..errors import ConfigError, read_toml

#: targets understood in a targets file (``[targets]`` table), SI units
TARGET_KEYS = ("modulus", "poisson_ratio", "tensile_strength", "compressive_strength")


@dataclasses.dataclass(frozen=True)
class Targets:
    """Target macroscopic properties (SI) and relative tolerances; None = not a target."""

    modulus: float | None = None
    poisson_ratio: float | None = None
    tensile_strength: float | None = None
    compressive_strength: float | None = None
    tolerance: dict = dataclasses.field(default_factory=dict)
    sources: dict = dataclasses.field(default_factory=dict)

    def items(self):
        return [(k, getattr(self, k)) for k in TARGET_KEYS if getattr(self, k) is not None]

    def tol(self, key: str) -> float:
        return float(self.tolerance.get(key, DEFAULT_TOLERANCE[key]))

    @classmethod
    def from_dict(cls, d: dict, where: str = "targets") -> "Targets":
        tab = d.get("targets", d)
        if not isinstance(tab, dict):
            raise ConfigError(f"{where}: [targets] must be a table")
        kw = {}
        for k, v in tab.items():
            if k not in TARGET_KEYS:
                raise ConfigError(f"{where}.{k}: unknown target; known: {', '.join(TARGET_KEYS)}")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"{where}.{k} = {v!r}: expected a finite number")
            if k != "poisson_ratio" and not v > 0:
                raise ConfigError(f"{where}.{k} = {v!r}: must be > 0 (strengths are magnitudes) [Pa]")
            if k == "poisson_ratio" and not -1 < v < 1:
                raise ConfigError(f"{where}.{k} = {v!r}: a 2D Poisson ratio lies in (-1, 1)")
            kw[k] = float(v)
        if not kw:
            raise ConfigError(f"{where}: no target given (known: {', '.join(TARGET_KEYS)})")
        tol = d.get("tolerance", {})
        for k, v in tol.items():
            if k not in TARGET_KEYS:
                raise ConfigError(f"{where}: tolerance.{k}: unknown target")
            if not (isinstance(v, (int, float)) and 0 < v < 1):
                raise ConfigError(f"{where}: tolerance.{k} = {v!r}: a relative tolerance in (0, 1)")
        src = d.get("sources", {})
        return cls(**kw, tolerance=dict(tol), sources={k: str(v) for k, v in src.items()})

    @classmethod
    def from_toml(cls, path) -> "Targets":
        path = Path(path)
        return cls.from_dict(read_toml(path, "targets file"), where=path.name)


#: default stop tolerances (relative), tighter than the issue's acceptance (1 % / 2 %)
DEFAULT_TOLERANCE = {"modulus": 2e-3, "poisson_ratio": 5e-3, "tensile_strength": 2e-3, "compressive_strength": 2e-3}


_PRED_KEY = {"modulus": "modulus", "poisson_ratio": "poisson", "tensile_strength": "tensile_strength",
             "compressive_strength": "compressive_strength"}


def _residuals(pred, targets: Targets, soft: bool):
    r = []
    for k, v in targets.items():
        key = _PRED_KEY[k]
        if soft and k in ("tensile_strength", "compressive_strength"):
            key = key + "_soft"
        x = pred[key]
        r.append(jnp.log(x / v) if k != "poisson_ratio" else (x - v) / abs(v))
    return jnp.stack(r)
