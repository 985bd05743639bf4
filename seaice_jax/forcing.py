"""Wind and ocean forcing fields and the quadratic drag laws (paper eqs. 11-13).

A :class:`Field` is a velocity field [m/s] of one of four kinds (the kind is static: it is part of
the pytree structure, so changing it recompiles and a field of kind ``none`` traces no code):

* ``none``     -- zero everywhere (no wind; an ocean at rest);
* ``constant`` -- one vector ``velocity [2]``;
* ``ramp``     -- ``velocity * min(t / ramp_time, 1)``: the paper's storm, 0 to ~22 m/s over 24 h;
* ``grid``     -- gridded ``(time, y, x)`` components read from netCDF, interpolated bilinearly in
  space and linearly in time at the particle centroids (clamped at the grid edges).

:class:`Forcing` bundles the wind, the ocean current and optional prescribed loads.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import safe
from .errors import ConfigError
from .geometry import perp

KINDS = ("none", "constant", "ramp", "grid")


@dataclasses.dataclass(frozen=True)
class Field:
    """A 2D velocity field [m/s].  See the module docstring for the kinds.

      velocity [2] m/s       constant vector, or the final vector of a ramp
      ramp_time [] s         ramp duration
      grid_t [T] s           grid times, relative to the run start
      grid_origin [2] m      (x, y) of grid node [0, 0]
      grid_spacing [2] m     (dx, dy)
      grid_u, grid_v [T, Ny, Nx] m/s
    """

    kind: str = "none"
    velocity: Any = None
    ramp_time: Any = None
    grid_t: Any = None
    grid_origin: Any = None
    grid_spacing: Any = None
    grid_u: Any = None
    grid_v: Any = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ConfigError(f"field kind = {self.kind!r}: expected one of {', '.join(KINDS)}")

    def astype(self, dtype) -> "Field":
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), self)

    def describe(self) -> str:
        if self.kind == "none":
            return "none"
        if self.kind == "constant":
            return f"constant {np.asarray(self.velocity).tolist()} m/s"
        if self.kind == "ramp":
            return (f"ramp to {np.asarray(self.velocity).tolist()} m/s over "
                    f"{float(np.asarray(self.ramp_time)) / 3600:g} h")
        return f"grid {np.shape(self.grid_u)} (time, y, x)"


jax.tree_util.register_dataclass(
    Field,
    data_fields=["velocity", "ramp_time", "grid_t", "grid_origin", "grid_spacing", "grid_u", "grid_v"],
    meta_fields=["kind"],
)


def no_field() -> Field:
    """Zero velocity everywhere (no wind / ocean at rest)."""
    return Field("none")


def _components(u, v, what: str) -> np.ndarray:
    for name, c in (("u", u), ("v", v)):
        if isinstance(c, (str, bytes, bool, np.bool_)) or np.ndim(c) != 0:
            raise ConfigError(f"{what}: {name} = {c!r}: expected a number [m/s]")
    return np.array([u, v], dtype=np.float64)


def constant(u: float, v: float) -> Field:
    """A uniform, steady velocity ``(u, v)`` [m/s]."""
    vel = _components(u, v, "constant field")
    if not np.all(np.isfinite(vel)):
        raise ConfigError(f"constant field: velocity {vel.tolist()} must be finite")
    return Field("constant", velocity=vel)


def ramp(u: float, v: float, duration: float = 86400.0) -> Field:
    """Velocity rising linearly from 0 at ``t = 0`` to ``(u, v)`` [m/s] at ``t = duration`` [s],
    then held.  The paper's storm is ``ramp(0, -22, 24 * 3600)``."""
    vel = _components(u, v, "ramp field")
    if not np.all(np.isfinite(vel)):
        raise ConfigError(f"ramp field: velocity {vel.tolist()} must be finite")
    if isinstance(duration, (str, bytes, bool)) or not (duration > 0 and np.isfinite(duration)):
        raise ConfigError(f"ramp field: duration = {duration!r}: must be a finite number > 0 [s]")
    return Field("ramp", velocity=vel, ramp_time=np.float64(duration))


_TIME_UNITS = {"s": 1.0, "sec": 1.0, "second": 1.0, "seconds": 1.0, "min": 60.0, "minute": 60.0,
               "minutes": 60.0, "h": 3600.0, "hour": 3600.0, "hours": 3600.0, "day": 86400.0, "days": 86400.0}


def from_netcdf(path: str | Path, u: str = "u", v: str = "v", time: str = "time", x: str = "x", y: str = "y") -> Field:
    """Read a gridded field from a netCDF file with variables ``u(time, y, x)`` and ``v(time, y, x)``
    [m/s] and coordinates ``time``, ``y``, ``x`` (regularly spaced, in metres, in the scene's frame).

    The time coordinate's ``units`` attribute may be "seconds", "hours", "days" (optionally
    "... since <date>"); times are taken relative to the first record, which is ``t = 0`` of the run.

    Raises:
      ConfigError: missing file or variable, wrong dimensions, irregular grid, non-increasing time.
    """
    import netCDF4

    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"forcing file {str(path)!r}: is a directory, expected a netCDF file")
    if not path.is_file():
        raise ConfigError(f"forcing file {str(path)!r} does not exist")
    try:
        ds = netCDF4.Dataset(path)
    except OSError as e:
        raise ConfigError(f"forcing file {str(path)!r} is not a readable netCDF file: {e}") from None
    with ds:
        for name in (u, v, time, x, y):
            if name not in ds.variables:
                raise ConfigError(f"{path.name}: variable {name!r} not found (has {sorted(ds.variables)})")
        for name in (u, v):
            dims = ds.variables[name].dimensions
            if dims != (time, y, x):
                raise ConfigError(f"{path.name}: {name} has dimensions {dims}, expected ({time}, {y}, {x})")
        tv = ds.variables[time]
        unit = getattr(tv, "units", "seconds").split(" since ")[0].strip().lower()
        if unit not in _TIME_UNITS:
            raise ConfigError(f"{path.name}: time units {tv.units!r} not understood (seconds, hours or days)")
        t = np.asarray(tv[:], dtype=np.float64) * _TIME_UNITS[unit]
        t = t - t[0]
        xs = np.asarray(ds.variables[x][:], dtype=np.float64)
        ys = np.asarray(ds.variables[y][:], dtype=np.float64)
        gu = np.ma.filled(ds.variables[u][:].astype(np.float64), np.nan)
        gv = np.ma.filled(ds.variables[v][:].astype(np.float64), np.nan)
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        raise ConfigError(f"{path.name}: {time} must be strictly increasing")
    for name, c in ((x, xs), (y, ys)):
        if len(c) < 2:
            raise ConfigError(f"{path.name}: coordinate {name} needs at least 2 points")
        d = np.diff(c)
        if np.any(d <= 0) or np.ptp(d) > 1e-6 * abs(d[0]):
            raise ConfigError(f"{path.name}: coordinate {name} must be increasing and regularly spaced")
    if not (np.all(np.isfinite(gu)) and np.all(np.isfinite(gv))):
        raise ConfigError(f"{path.name}: {u}/{v} contain missing or non-finite values")
    return Field(
        "grid",
        grid_t=t,
        grid_origin=np.array([xs[0], ys[0]]),
        grid_spacing=np.array([xs[1] - xs[0], ys[1] - ys[0]]),
        grid_u=gu,
        grid_v=gv,
    )


def velocity_at(field: Field, t, xy):
    """Field velocity ``[N, 2]`` [m/s] at time ``t`` [s] and positions ``xy [N, 2]`` [m]."""
    if field.kind == "none":
        return jnp.zeros_like(xy)
    if field.kind == "constant":
        return jnp.broadcast_to(field.velocity, xy.shape)
    if field.kind == "ramp":
        return jnp.broadcast_to(field.velocity * jnp.clip(t / field.ramp_time, 0.0, 1.0), xy.shape)
    return _grid_velocity(field, t, xy)


def _grid_velocity(field: Field, t, xy):
    nt, ny, nx = field.grid_u.shape
    # time weights (clamped)
    if nt == 1:
        i0 = i1 = jnp.asarray(0)
        wt = jnp.asarray(0.0, xy.dtype)
    else:
        i1 = jnp.clip(jnp.searchsorted(field.grid_t, t, side="right"), 1, nt - 1)
        i0 = i1 - 1
        wt = jnp.clip((t - field.grid_t[i0]) / (field.grid_t[i1] - field.grid_t[i0]), 0.0, 1.0)
    g = (xy - field.grid_origin[None, :]) / field.grid_spacing[None, :]  # fractional indices (x, y)
    gx = jnp.clip(g[:, 0], 0.0, nx - 1.0)
    gy = jnp.clip(g[:, 1], 0.0, ny - 1.0)
    x0 = jnp.clip(jnp.floor(gx).astype(jnp.int32), 0, nx - 2)
    y0 = jnp.clip(jnp.floor(gy).astype(jnp.int32), 0, ny - 2)
    fx, fy = gx - x0, gy - y0

    def bilinear(a):
        return ((1 - fx) * (1 - fy) * a[y0, x0] + fx * (1 - fy) * a[y0, x0 + 1]
                + (1 - fx) * fy * a[y0 + 1, x0] + fx * fy * a[y0 + 1, x0 + 1])

    out = []
    for comp in (field.grid_u, field.grid_v):
        out.append((1 - wt) * bilinear(comp[i0]) + wt * bilinear(comp[i1]))
    return jnp.stack(out, axis=-1)


# ------------------------------------------------------------------------------- drag laws
def turn(v, angle):
    """``v cos(angle) + (k x v) sin(angle)``: rotate ``v [..., 2]`` counter-clockwise by ``angle``."""
    return v * jnp.cos(angle) + perp(v) * jnp.sin(angle)


def wind_drag(params, area, wind_velocity):
    """Eq. 11: ``F_a = rho_a C_a A |U_a| (U_a cos theta_a + k x U_a sin theta_a)`` [N], ``[N, 2]``.

    As in the paper the air-ice relative velocity is taken as the wind velocity alone.
    """
    speed = safe.norm(wind_velocity)
    return (params.rho_a * params.C_a * area * speed)[:, None] * turn(wind_velocity, params.theta_a)


def ocean_drag(params, area, ocean_velocity, ice_velocity):
    """Eq. 12: ``F_o = rho_o C_o A |U_o - v| ((U_o - v) cos theta_o + k x (U_o - v) sin theta_o)``."""
    rel = ocean_velocity - ice_velocity
    speed = safe.norm(rel)
    return (params.rho_o * params.C_o * area * speed)[:, None] * turn(rel, params.theta_o)


def spin_drag(params, third_moment, omega):
    """Eq. 13: ``M_o = -rho_o C_o r^3 A |omega| omega`` [N m] with ``r^3 A = integral |x - c|^3 dA``
    (``Scene.third_moment``), the exact lever arm of the quadratic skin drag on a spinning floe."""
    return -params.rho_o * params.C_o * third_moment * safe.abs_smooth_at_zero(omega) * omega


# ------------------------------------------------------------------------------- bundle
@dataclasses.dataclass(frozen=True)
class Forcing:
    """Everything that drives a scene from outside.

      wind: :class:`Field` (air velocity).
      ocean: :class:`Field` (ocean current; ``none`` = at rest; drag acts whenever
        ``Config.ocean_drag`` is on).
      body_force [N, 2] N, body_moment [N] N m: optional prescribed loads (tests, calibration).
      boundary_velocity [N, 2] m/s: optional velocity of the fixed particles (calibration).
    """

    wind: Field = dataclasses.field(default_factory=no_field)
    ocean: Field = dataclasses.field(default_factory=no_field)
    body_force: Any = None
    body_moment: Any = None
    boundary_velocity: Any = None

    @property
    def has_external_loads(self) -> bool:
        return self.body_force is not None or self.body_moment is not None

    def astype(self, dtype) -> "Forcing":
        def cast(x):
            x = np.asarray(x) if not isinstance(x, jax.Array) else x
            return jnp.asarray(x, dtype) if jnp.issubdtype(x.dtype, jnp.floating) else jnp.asarray(x)

        return jax.tree_util.tree_map(cast, self)

    def describe(self) -> str:
        parts = [f"wind: {self.wind.describe()}", f"ocean current: {self.ocean.describe()}"]
        if self.has_external_loads:
            parts.append("external loads")
        if self.boundary_velocity is not None:
            parts.append("moving boundary")
        return "; ".join(parts)


jax.tree_util.register_dataclass(
    Forcing, data_fields=["wind", "ocean", "body_force", "body_moment", "boundary_velocity"], meta_fields=[]
)
