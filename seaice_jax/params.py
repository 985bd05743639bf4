"""Physical parameters (dynamic, differentiable, vmappable).

``Params`` carries every coefficient of Table 1 of West et al. (2022) with the paper's values as
defaults, in SI units, named after the paper's symbols.  It is a pytree whose leaves are scalars:
``jax.grad`` and ``jax.vmap`` see every field.  Nothing physical is ever baked into a closure or a
static field.

Sign convention for stresses: **tension positive**, as the paper's eqs. 6-7 and its Table 1.  So
the tensile mean-stress cut-off ``sigma_Nt`` is positive (+80 kPa) and the compressive cut-off
``sigma_Nc`` is negative (-192 kPa).  The caption of the paper's Figure 5c writes both with the
opposite signs (-80 kPa and +192 kPa); we follow Table 1.

Loading from TOML::

    [params]
    E_b = 5.0e8
    c_min = 40e3

Unknown keys and non-physical values are rejected with an error naming the key and the value.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from .errors import ConfigError, read_toml


def _field(default: float, units: str, symbol: str, doc: str, check: str):
    return dataclasses.field(
        default=default, metadata={"units": units, "symbol": symbol, "doc": doc, "check": check}
    )


_CHECKS: dict[str, tuple[Callable[[float], bool], str]] = {
    "positive": (lambda v: v > 0, "must be > 0"),
    "nonnegative": (lambda v: v >= 0, "must be >= 0"),
    "negative": (lambda v: v < 0, "must be < 0 (compressive, tension-positive convention)"),
    "poisson": (lambda v: -1.0 < v < 0.5, "must lie in (-1, 0.5)"),
    "angle": (lambda v: -math.pi / 2 <= v <= math.pi / 2, "must lie in [-pi/2, pi/2] rad"),
    "any": (lambda v: True, ""),
}


@dataclasses.dataclass(frozen=True)
class Params:
    """Every physical coefficient of the model (SI units).  Defaults: the paper's Table 1.

    All fields are scalars (Python floats or 0-d arrays; a leading batch axis under ``vmap``).
    """

    # --- material and geometry (Table 1) ---
    rho_i: float = _field(900.0, "kg m-3", "rho_i", "ice density", "positive")
    rho_a: float = _field(1.3, "kg m-3", "rho_a", "air density", "positive")
    rho_o: float = _field(1027.0, "kg m-3", "rho_o", "ocean density", "positive")
    E_i: float = _field(5.0e8, "Pa", "E_i", "ice Young's modulus (contact stiffness)", "positive")
    nu_i: float = _field(0.3, "1", "nu_i", "ice Poisson's ratio", "poisson")
    thickness: float = _field(1.0, "m", "t_i", "ice thickness", "positive")
    # --- drag (eqs. 11-13) ---
    C_a: float = _field(1.5e-3, "1", "C_a", "wind (air-ice) drag coefficient", "nonnegative")
    C_o: float = _field(5.5e-3, "1", "C_o", "ocean (ice-ocean) drag coefficient", "nonnegative")
    theta_a: float = _field(0.0, "rad", "theta_a", "wind turning angle (eq. 11)", "angle")
    theta_o: float = _field(0.0, "rad", "theta_o", "ocean turning angle (eq. 12)", "angle")
    # --- cohesive beams (André et al. 2012) ---
    beam_radius_ratio: float = _field(
        1.25e-2, "1", "r_b", "beam radius / mean equivalent radius of the two particles", "positive"
    )
    E_b: float = _field(5.0e8, "Pa", "E_b", "beam Young's modulus", "positive")
    nu_b: float = _field(0.3, "1", "nu_b", "beam Poisson's ratio (torsion only; inert in 2D)", "poisson")
    zeta_b: float = _field(0.7, "1", "zeta_b", "beam damping ratio (fraction of critical)", "nonnegative")
    # --- Mohr-Coulomb failure (eqs. 5-9), tension positive ---
    mu: float = _field(0.7, "1", "mu", "Mohr-Coulomb internal friction coefficient", "nonnegative")
    sigma_Nt: float = _field(80.0e3, "Pa", "sigma_N,t", "tensile mean-stress cut-off (eq. 6)", "positive")
    sigma_Nc: float = _field(-192.0e3, "Pa", "sigma_N,c", "compressive mean-stress cut-off (eq. 7)", "negative")
    c_min: float = _field(40.0e3, "Pa", "c_min", "minimum cohesion", "positive")
    c_max: float = _field(56.0e3, "Pa", "c_max", "maximum cohesion", "positive")
    # --- Hopkins ridging contact ---
    k_np: float = _field(928.0, "Pa", "k_np", "ridging plastic hardening", "nonnegative")
    k_r: float = _field(26.1e3, "N m-1", "k_r", "ridging plastic drag", "nonnegative")
    mu_r: float = _field(0.3, "1", "mu_r", "ridging (contact) friction coefficient", "nonnegative")
    zeta_r: float = _field(1.0, "1", "zeta_r", "ridging damping ratio (fraction of critical)", "nonnegative")

    # ------------------------------------------------------------------ construction
    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def info(cls) -> dict[str, dict[str, Any]]:
        """``{name: {default, units, symbol, doc}}`` for documentation and output attributes."""
        return {
            f.name: {"default": f.default, **{k: f.metadata[k] for k in ("units", "symbol", "doc")}}
            for f in dataclasses.fields(cls)
        }

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], *, base: "Params | None" = None, where: str = "params") -> "Params":
        """Build from a mapping, rejecting unknown keys and non-physical values.

        Raises:
          ConfigError: naming ``where.key`` and the offending value.
        """
        base = base or cls()
        known = set(cls.names())
        kw = {}
        for key, value in values.items():
            if key not in known:
                close = [n for n in known if n.lower() == str(key).lower()]
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise ConfigError(f"{where}.{key}: unknown parameter{hint}; known: {', '.join(sorted(known))}")
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{where}.{key} = {value!r}: expected a number")
            kw[key] = float(value)
        out = dataclasses.replace(base, **kw)
        out.validate(where=where)
        return out

    @classmethod
    def from_toml(cls, path: str | Path) -> "Params":
        """Read the ``[params]`` table of a TOML file (or a file holding only parameter keys)."""
        path = Path(path)
        data = read_toml(path, "parameter file")
        table = data.get("params", data)
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: [params] must be a table")
        return cls.from_dict(table, where=f"{path.name}:params")

    def replace(self, **changes) -> "Params":
        """A copy with some fields changed (validated when the values are concrete numbers)."""
        out = dataclasses.replace(self, **changes)
        if all(_is_concrete_scalar(v) for v in changes.values()):
            out.validate()
        return out

    def validate(self, where: str = "params") -> "Params":
        """Check every field against its physical range (host-side, concrete values only)."""
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None or isinstance(v, (str, bytes, bool, np.bool_)):
                raise ConfigError(f"{where}.{f.name} = {v!r}: expected a number [{f.metadata['units']}]")
            if not _is_concrete_scalar(v):
                continue
            v = float(v)
            if not math.isfinite(v):
                raise ConfigError(f"{where}.{f.name} = {v!r}: must be finite")
            ok, msg = _CHECKS[f.metadata["check"]]
            if not ok(v):
                raise ConfigError(f"{where}.{f.name} = {v!r} [{f.metadata['units']}]: {msg}")
        if _is_concrete_scalar(self.c_min) and _is_concrete_scalar(self.c_max):
            if float(self.c_max) < float(self.c_min):
                raise ConfigError(
                    f"{where}.c_max = {float(self.c_max)!r} is below {where}.c_min = {float(self.c_min)!r}"
                )
        return self

    # ------------------------------------------------------------------ conversion
    def astype(self, dtype) -> "Params":
        """Every field as a ``jnp`` array of ``dtype`` (keeps a leading batch axis if present)."""
        return jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype=dtype), self)

    def to_dict(self) -> dict[str, float]:
        """Plain floats (host), for TOML output and netCDF attributes."""
        return {f.name: float(np.asarray(getattr(self, f.name))) for f in dataclasses.fields(self)}

    def to_toml(self) -> str:
        lines = ["[params]"]
        for name, info in self.info().items():
            lines.append(f"{name} = {float(np.asarray(getattr(self, name))):.10g}  # [{info['units']}] {info['doc']}")
        return "\n".join(lines) + "\n"

    # Mohr-Coulomb helpers (eqs. 8-9), valid for any array-valued mu / c
    def q(self):
        """Eq. 8: ``q = [sqrt(mu^2 + 1) + mu]^2`` (dimensionless)."""
        return (jnp.sqrt(self.mu**2 + 1.0) + self.mu) ** 2


def _is_concrete_scalar(v) -> bool:
    if isinstance(v, (int, float)):
        return True
    if isinstance(v, (np.ndarray, np.generic)):
        return np.ndim(v) == 0
    if isinstance(v, jax.Array):
        try:
            return v.ndim == 0 and not isinstance(v, jax.core.Tracer)
        except Exception:
            return False
    return False


jax.tree_util.register_dataclass(Params, data_fields=list(Params.names()), meta_fields=[])


def stack(params: list[Params]) -> Params:
    """Stack a list of ``Params`` into one with a leading batch axis (for ``jax.vmap``)."""
    if not params:
        raise ConfigError("stack: empty list of Params")
    return jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *params)


def unstack(params: Params) -> list[Params]:
    """Inverse of :func:`stack`."""
    n = np.shape(params.E_b)[0]
    return [jax.tree_util.tree_map(lambda x: x[k], params) for k in range(n)]
