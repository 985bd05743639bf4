"""Run configuration files (TOML): scene, parameters, forcing, physics switches, run settings.

Layout (every table optional except ``[scene]``; unknown tables and keys are errors)::

    [scene]
    builtin = "sheet"            # or: file = "scene.nc" (from `seaice-jax init` or a run's output)
    [scene.sheet]                # options of the built-in sheet (seaice_jax.scene.sheet)
    nx = 30
    ny = 15
    spacing = 2000.0             # m
    wall = "east"

    [params]                     # any seaice_jax.Params field, SI units (Table 1 defaults)
    E_b = 5.0e8

    [wind]                       # kind = none | constant | ramp | netcdf
    kind = "ramp"
    velocity = [22.0, 0.0]       # m/s: the constant vector, or the final vector of the ramp
    ramp_hours = 24.0
    # file = "wind.nc"; u = "u"; v = "v"   (kind = "netcdf")

    [ocean]                      # current: kind = none (at rest) | constant | netcdf
    kind = "none"

    [physics]                    # switches; default: what the scene needs (Config.for_scene)
    spin_drag = true

    [run]
    hours = 6.0
    dt = "auto"                  # s, or "auto" (dt_fraction x the stable estimate)
    dt_fraction = 0.5            # the automatic dt as a fraction of the estimate, in (0, 1]
    output_interval_s = 1800.0
    precision = "float64"
    integrator = "verlet"
    out = "run.nc"

Input paths (scene and forcing files) are resolved against the folder of the TOML file; the output
path ``run.out`` against the current directory.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from . import forcing as forcing_mod
from .config import BEAM_SECTIONS, FRACTURE_MODES, INTEGRATORS, PRECISIONS, Config
from .errors import ConfigError, SeaIceError, read_toml
from .params import Params

_TABLES = {"scene", "params", "wind", "ocean", "physics", "run"}
_SHEET_KEYS = {"nx", "ny", "spacing", "jitter", "seed", "wall", "cohesion_seed"}
_FIELD_KEYS = {"kind", "velocity", "ramp_hours", "file", "u", "v", "time", "x", "y"}
_PHYSICS_KEYS = {"bonds", "wind", "ocean_drag", "spin_drag", "contact", "fracture", "fracture_mode", "beam_section", "max_speed",
                 "contact_capacity", "contact_scan_capacity", "contact_skin", "contact_narrow_capacity",
                 "contact_clip_capacity", "contact_wide_capacity", "contact_rebuild_steps", "contact_narrow_precision"}
_RUN_KEYS = {"hours", "dt", "dt_fraction", "output_interval_s", "precision", "integrator", "out", "force", "frames_per_chunk"}


@dataclasses.dataclass
class RunSpec:
    """A parsed run configuration."""

    scene: Any
    params: Params
    forcing: Any
    physics: dict
    hours: float
    dt: float | None
    dt_fraction: float
    output_interval_s: float | None
    precision: str | None
    integrator: str
    out: str | None
    force: bool
    frames_per_chunk: int
    source: str

    def config(self, precision: str | None = None) -> Config:
        overrides = dict(self.physics)
        overrides["integrator"] = self.integrator
        overrides["frames_per_chunk"] = self.frames_per_chunk
        prec = precision or self.precision
        if prec is not None:
            overrides["precision"] = prec
        return Config.for_scene(self.scene, self.forcing, **overrides)


def default_config_path() -> Path:
    """The default scene shipped with the package (a bonded sheet that breaks off its coast)."""
    return Path(__file__).with_name("scenes") / "default.toml"


def _check_keys(table: dict, allowed: set, where: str):
    for k in table:
        if k not in allowed:
            raise ConfigError(f"{where}.{k}: unknown key; allowed: {', '.join(sorted(allowed))}")


_TYPE_NAMES = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def _typed(value, expected: type, where: str):
    """``value`` if it has the TOML type ``expected`` (bool, int, float -- an integer is a number too --
    or str), else a one-line ConfigError: ``fracture = "no"`` is not silently true."""
    ok = (isinstance(value, bool) if expected is bool else
          isinstance(value, int) and not isinstance(value, bool) if expected is int else
          isinstance(value, (int, float)) and not isinstance(value, bool) if expected is float else
          isinstance(value, expected))
    if not ok:
        raise ConfigError(f"{where} = {value!r}: expected {_TYPE_NAMES.get(expected, expected.__name__)}")
    return float(value) if expected is float else value


def _check_types(table: dict, types: dict, where: str):
    for k, v in table.items():
        if k in types:
            _typed(v, types[k], f"{where}.{k}")


def _defaults_types(fn_or_cls) -> dict:
    """Name -> type of the default value, for the parameters / fields with a bool, int, float or str default."""
    import inspect

    if dataclasses.is_dataclass(fn_or_cls):
        items = [(f.name, f.default) for f in dataclasses.fields(fn_or_cls)]
    else:
        items = [(n, p.default) for n, p in inspect.signature(fn_or_cls).parameters.items()]
    return {n: type(d) for n, d in items if type(d) in (bool, int, float, str)}


_RUN_TYPES = {"force": bool, "frames_per_chunk": int, "precision": str, "integrator": str, "out": str}


def _number(value, where: str, positive: bool = False, nonnegative: bool = False) -> float:
    """``value`` as a float if it is a finite number (> 0 with ``positive``, >= 0 with ``nonnegative``),
    else a one-line ConfigError naming ``where`` and the value."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where} = {value!r}: expected a number")
    if not math.isfinite(value):
        raise ConfigError(f"{where} = {value!r}: must be finite")
    if positive and not value > 0:
        raise ConfigError(f"{where} = {value!r}: must be > 0")
    if nonnegative and not value >= 0:
        raise ConfigError(f"{where} = {value!r}: must be >= 0")
    return float(value)


def _integer(value, where: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{where} = {value!r}: expected an integer")
    if value < minimum:
        raise ConfigError(f"{where} = {value!r}: must be >= {minimum}")
    return value


def _choice(value, choices, where: str) -> str:
    if value not in choices:
        raise ConfigError(f"{where} = {value!r}: expected one of {', '.join(choices)}")
    return value


def _input_file(path: Path, where: str, what: str) -> Path:
    """An input file that exists and is not a folder, else a one-line ConfigError naming ``where``."""
    if path.is_dir():
        raise ConfigError(f"{where} = {str(path)!r}: is a directory, expected a {what}")
    if not path.exists():
        raise ConfigError(f"{where} = {str(path)!r}: does not exist")
    return path


def check_frames(duration_s: float, interval_s: float | None, where: str, hint: str = "") -> None:
    """A given frame interval must divide the run: ``duration / interval`` a whole number >= 1 (to
    1e-6 of a frame), else a one-line ConfigError naming ``where`` with a divisor close to it."""
    if interval_s is None:
        return
    n = duration_s / interval_s
    k = max(1, round(n))
    if abs(n - k) > 1e-6 or n < 1 - 1e-6:
        raise ConfigError(f"{where} = {interval_s!r}: does not divide the run of {duration_s:g} s ({n:.4g} frames); "
                          f"give a divisor of it, e.g. {duration_s / k:g} s ({k} frame{'s' * (k != 1)}){hint}")


def check_output(path, overwrite: bool, where: str) -> Path:
    """Host, before any work: an output file can be created at ``path`` (:func:`io.check_output_path`,
    the one check; one-line ConfigError naming ``where``), else the Path."""
    from .io import check_output_path

    return check_output_path(path, overwrite, where)


def _refuse_run_output(path: Path, where: str):
    """A run's output holds the scene *and* frames; as ``scene.file`` only its reference geometry
    would be used and the run would silently start again at t = 0: refuse it."""
    if not is_netcdf(path):
        return
    import netCDF4

    try:
        with netCDF4.Dataset(path) as ds:
            frames = len(ds.dimensions["time"]) if "time" in ds.dimensions else 0
    except OSError:
        return  # read_scene reports an unreadable file
    if frames:
        raise ConfigError(f"{where} = {str(path)!r}: is a run's output ({frames} frames), not a scene; a scene file "
                          "would start again from the reference geometry at t = 0 -- give the scene it was made "
                          "from, or continue the run with --resume CHECKPOINT")


def _field(table: dict, where: str, base: Path, allow_ramp: bool):
    _check_keys(table, _FIELD_KEYS, where)
    kind = table.get("kind", "none")
    kinds = ("none", "constant", "ramp", "netcdf") if allow_ramp else ("none", "constant", "netcdf")
    if kind not in kinds:
        raise ConfigError(f"{where}.kind = {kind!r}: expected one of {', '.join(kinds)}")
    if kind == "none":
        return forcing_mod.no_field()
    if kind in ("constant", "ramp"):
        vel = table.get("velocity")
        if not (isinstance(vel, list) and len(vel) == 2):
            raise ConfigError(f"{where}.velocity = {vel!r}: expected [u, v] in m/s")
        u, v = (_number(c, f"{where}.velocity") for c in vel)
        if kind == "constant":
            return forcing_mod.constant(u, v)
        hours = _number(table.get("ramp_hours", 24.0), f"{where}.ramp_hours", positive=True)
        return forcing_mod.ramp(u, v, hours * 3600.0)
    if "file" not in table:
        raise ConfigError(f"{where}.file: required for kind = 'netcdf'")
    path = _input_file((base / _typed(table["file"], str, f"{where}.file")).resolve(), f"{where}.file",
                       "netCDF forcing file")
    for k in ("u", "v", "time", "x", "y"):
        if k in table:
            _typed(table[k], str, f"{where}.{k}")
    names = {k: table[k] for k in ("u", "v", "time", "x", "y") if k in table}
    return forcing_mod.from_netcdf(path, **names)


def is_netcdf(path: str | Path) -> bool:
    """True iff ``path`` is a file that starts with a netCDF (classic or HDF5-based) signature."""
    path = Path(path)
    if not path.is_file():
        return False
    with open(path, "rb") as f:
        head = f.read(8)
    return head.startswith(b"CDF") or head.startswith(b"\x89HDF")


# what `seaice-jax run SCENE.nc` runs when no configuration is given: the paper's model (fracture and
# contact) under the paper's storm, 0 -> 22 m/s over 24 h towards +x, for 6 h
SCENE_FILE_WIND = (22.0, 0.0)
SCENE_FILE_HOURS = 6.0


def scene_file_config(path: str | Path, wind: tuple[float, float] | None = None, hours: float | None = None) -> dict:
    """The configuration (as the parsed TOML dict) that runs the scene file ``path`` from the CLI:
    fracture on, a wind ramp to ``wind`` [m/s] over 24 h (default :data:`SCENE_FILE_WIND`), ocean at
    rest, ``hours`` [h] (default :data:`SCENE_FILE_HOURS`), output ``<scene>_run.nc``."""
    path = Path(path).resolve()
    u, v = wind if wind is not None else SCENE_FILE_WIND
    return {"scene": {"file": str(path)},
            "wind": {"kind": "ramp", "velocity": [float(u), float(v)], "ramp_hours": 24.0},
            "physics": {"fracture": True},
            "run": {"hours": float(hours if hours is not None else SCENE_FILE_HOURS),
                    "out": f"{path.stem}_run.nc"}}


def load(path: str | Path) -> RunSpec:
    """Parse a run configuration file (see the module docstring).  A scene file (netCDF, from
    ``seaice-jax init``) is run with :func:`scene_file_config`.

    Raises:
      ConfigError: missing file, malformed TOML, unknown table or key, bad value.
    """
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"configuration {str(path)!r}: is a directory, expected a TOML file or a scene file (.nc)")
    if is_netcdf(path):
        return from_dict(scene_file_config(path), path)
    if path.is_file():
        try:
            path.read_text()
        except UnicodeDecodeError:
            raise ConfigError(f"configuration {str(path)!r}: neither TOML text nor a netCDF scene file") from None
    return from_dict(read_toml(path), path)


def from_dict(data: dict, path: str | Path) -> RunSpec:
    """:func:`load` of an already parsed configuration ``data``; ``path`` names it in errors and is
    the folder that relative input paths are resolved against."""
    from .io import read_scene
    from .scene import sheet

    path = Path(path)
    name = path.name
    _check_keys(data, _TABLES, name)
    for tname in _TABLES - {"scene"}:
        if not isinstance(data.get(tname, {}), dict):
            raise ConfigError(f"{name}:{tname} = {data[tname]!r}: expected a table ([{tname}])")
    base = path.parent

    sc = data.get("scene")
    if not isinstance(sc, dict):
        raise ConfigError(f"{name}: a [scene] table is required (builtin = 'sheet' or file = 'scene.nc')")
    _check_keys(sc, {"builtin", "file", "sheet"}, f"{name}:scene")
    if ("builtin" in sc) == ("file" in sc):
        raise ConfigError(f"{name}:scene: give exactly one of 'builtin' and 'file'")
    if "file" in sc:
        where = f"{name}:scene.file"
        scene_path = _input_file((base / _typed(sc["file"], str, where)).resolve(), where, "scene file (netCDF)")
        _refuse_run_output(scene_path, where)

        def build_scene():
            return read_scene(scene_path)
    else:
        if sc["builtin"] != "sheet":
            raise ConfigError(f"{name}:scene.builtin = {sc['builtin']!r}: the built-in scene is 'sheet'")
        opts = sc.get("sheet", {})
        if not isinstance(opts, dict):
            raise ConfigError(f"{name}:scene.sheet = {opts!r}: expected a table")
        where = f"{name}:scene.sheet"
        _check_keys(opts, _SHEET_KEYS, where)
        _check_types(opts, _defaults_types(sheet), where)
        for k in ("nx", "ny"):
            if k in opts:
                _integer(opts[k], f"{where}.{k}", 1)
        if "spacing" in opts:
            _number(opts["spacing"], f"{where}.spacing", positive=True)
        if "jitter" in opts and not 0 <= _number(opts["jitter"], f"{where}.jitter") < 1:
            raise ConfigError(f"{where}.jitter = {opts['jitter']!r}: must lie in [0, 1)")

        def build_scene():
            try:
                return sheet(**opts)
            except SeaIceError as e:
                raise ConfigError(f"{where}: {e}") from None

    params = Params.from_dict(data.get("params", {}), where=f"{name}:params")
    wind = _field(data.get("wind", {}), f"{name}:wind", base, allow_ramp=True)
    ocean = _field(data.get("ocean", {}), f"{name}:ocean", base, allow_ramp=False)
    physics = data.get("physics", {})
    _check_keys(physics, _PHYSICS_KEYS, f"{name}:physics")
    _check_types(physics, _defaults_types(Config), f"{name}:physics")
    if "fracture_mode" in physics:
        _choice(physics["fracture_mode"], FRACTURE_MODES, f"{name}:physics.fracture_mode")
    if "beam_section" in physics:
        _choice(physics["beam_section"], BEAM_SECTIONS, f"{name}:physics.beam_section")
    if "contact_narrow_precision" in physics:
        _choice(physics["contact_narrow_precision"], PRECISIONS, f"{name}:physics.contact_narrow_precision")
    if "max_speed" in physics:
        _number(physics["max_speed"], f"{name}:physics.max_speed", positive=True)
    if "contact_skin" in physics:
        _number(physics["contact_skin"], f"{name}:physics.contact_skin", nonnegative=True)
    for k in physics:
        if k.startswith("contact_") and k.endswith(("_capacity", "_steps")):
            _integer(physics[k], f"{name}:physics.{k}", 0)

    run = data.get("run", {})
    _check_keys(run, _RUN_KEYS, f"{name}:run")
    _check_types(run, _RUN_TYPES, f"{name}:run")
    hours = _number(run.get("hours", 6.0), f"{name}:run.hours", positive=True)
    dt = run.get("dt", "auto")
    dt = None if dt == "auto" else _number(dt, f"{name}:run.dt", positive=True)
    dt_fraction = _number(run.get("dt_fraction", 0.5), f"{name}:run.dt_fraction", positive=True)
    if dt_fraction > 1.0:
        raise ConfigError(f"{name}:run.dt_fraction = {dt_fraction!r}: must be in (0, 1] (a fraction of the stable "
                          "estimate; to run above it give run.dt and run.force)")
    oi = run.get("output_interval_s")
    oi = None if oi is None else _number(oi, f"{name}:run.output_interval_s", positive=True)
    if "precision" in run:
        _choice(run["precision"], PRECISIONS, f"{name}:run.precision")
    if "integrator" in run:
        _choice(run["integrator"], INTEGRATORS, f"{name}:run.integrator")
    if "frames_per_chunk" in run:
        _integer(run["frames_per_chunk"], f"{name}:run.frames_per_chunk", 1)
    out = run.get("out")
    return RunSpec(
        scene=build_scene(),  # last: every cheap check above runs before the scene is read or built
        params=params,
        forcing=forcing_mod.Forcing(wind=wind, ocean=ocean),
        physics=physics,
        hours=hours,
        dt=dt,
        dt_fraction=dt_fraction,
        output_interval_s=oi,
        precision=run.get("precision"),
        integrator=run.get("integrator", "verlet"),
        out=None if out is None else str(out),
        force=bool(run.get("force", False)),
        frames_per_chunk=int(run.get("frames_per_chunk", 1)),  # progress per frame
        source=str(path),
    )
