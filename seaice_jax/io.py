"""netCDF4 input and output: scenes, streamed trajectories, restarts.

One file per run, following the CF conventions (``Conventions = "CF-1.11"``: the netCDF-4 types
``ubyte``, ``int64`` and ``string`` it uses need CF >= 1.9; checked with the IOOS compliance checker's
``cf:1.11`` suite, ``tests/test_cf.py``): dimensions ``time`` (unlimited), ``particle``, ``bond``,
``vertex`` (each with an index coordinate variable; ``member`` too for an ensemble); the static
geometry once; per frame ``x``, ``y`` (absolute centroid positions, float64), ``theta``, ``u``, ``v``
(velocity components), ``omega``, ``bond_intact`` and the diagnostics of the traced terms
(``damage``, ...).  Every variable has ``units`` and ``long_name``, a ``standard_name`` where the CF
table has one (``time``, ``sea_ice_x_velocity``, ...), the 0/1 variables ``flag_values`` /
``flag_meanings``; the global attributes hold every parameter (``param_<name>`` and the whole table
as ``params_toml``), the Config (``config_json``), the package version, the scene's provenance
(``scene_<key>``) and the command line (``history``).

Time: ``time`` is in ``seconds since <reference date>``, where the reference date is the start of
the run (t = 0; a restarted segment continues its run's clock).  The reference date is the
``start_time`` given in the run's metadata or the scene's provenance (an ISO 8601 date-time, UTC),
else the scene's ``image_date`` (:func:`run_start`); without one it is the placeholder
``1970-01-01 00:00:00`` (:data:`DEFAULT_EPOCH`), so that
``xarray.open_dataset`` decodes ``time`` to datetimes whose offset from 1970-01-01 is the simulated
time.  The readers here take the numbers as seconds from the start, and also read older files
(``units = "s"``).

CRS: when the scene's provenance has ``crs`` (any string ``pyproj.CRS`` accepts: the scene frame,
:mod:`seaice_jax.scene.georef`) or ``crs_wkt``, the file gets a CF grid-mapping variable ``crs`` (its
attributes from ``pyproj.CRS.to_cf()``; without pyproj, only ``crs_wkt`` / ``spatial_ref`` from a
``crs_wkt``), and the positions (``x``, ``y``, ``x_ref``, ``y_ref``) get ``grid_mapping = "crs"``; the
positions of a run's frames (``x_ref``, ``y_ref`` in a scene file) get the standard names
``projection_x_coordinate`` / ``projection_y_coordinate``.  The scene's x, y are the CRS's
coordinates, unless the provenance gives ``crs_origin`` = "X0 Y0", the projected coordinates of the
scene's origin, which then shift the CRS's false easting / northing (needs pyproj).  Older Nares
scene files (``crs_proj4`` and ``grid_lower_left_projected_m``, no ``crs``) are read the same way.

A scene file (``seaice-jax init``) is the same without frames, so a run's output is also a valid
scene, and any frame of an output can seed a restart (:func:`read_state`).
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import ConfigError
from .state import Scene, State

_STATIC = {
    # name: (dims, dtype, units, long_name, getter)
    "x_ref": (("particle",), "f8", "m", "reference centroid x", lambda s: s.x_ref[:, 0]),
    "y_ref": (("particle",), "f8", "m", "reference centroid y", lambda s: s.x_ref[:, 1]),
    "vertex_x": (("particle", "vertex"), "f8", "m", "body-frame vertex x (about the centroid)", lambda s: s.vertices[..., 0]),
    "vertex_y": (("particle", "vertex"), "f8", "m", "body-frame vertex y (about the centroid)", lambda s: s.vertices[..., 1]),
    "n_vertices": (("particle",), "i4", "1", "number of real vertices", lambda s: s.n_vertices),
    "area": (("particle",), "f8", "m2", "particle area", lambda s: s.area),
    "second_moment": (("particle",), "f8", "m4", "polar second moment of area about the centroid", lambda s: s.second_moment),
    "third_moment": (("particle",), "f8", "m5", "integral of |x - c|^3 over the particle (spin drag)", lambda s: s.third_moment),
    "radius": (("particle",), "f8", "m", "equivalent radius sqrt(area/pi)", lambda s: s.radius),
    "active": (("particle",), "u1", "1", "real particle (0: padding)", lambda s: s.active),
    "fixed": (("particle",), "u1", "1", "fixed boundary particle", lambda s: s.fixed),
    "cohesion_u": (("particle",), "f8", "1", "uniform draw setting cohesion = c_min + u (c_max - c_min)", lambda s: s.cohesion_u),
    "bond_i": (("bond",), "i4", "1", "first particle of the bond", lambda s: s.bond_i),
    "bond_j": (("bond",), "i4", "1", "second particle of the bond", lambda s: s.bond_j),
    "bond_active": (("bond",), "u1", "1", "real bond (0: padding)", lambda s: s.bond_active),
    "bond_d0_x": (("bond",), "f8", "m", "reference chord x (j - i)", lambda s: s.bond_d0[:, 0]),
    "bond_d0_y": (("bond",), "f8", "m", "reference chord y (j - i)", lambda s: s.bond_d0[:, 1]),
    "bond_L0": (("bond",), "f8", "m", "reference bond length", lambda s: s.bond_L0),
    "bond_theta_i0": (("bond",), "f8", "rad", "rotation of particle i at bond creation", lambda s: s.bond_theta_i0),
    "bond_theta_j0": (("bond",), "f8", "rad", "rotation of particle j at bond creation", lambda s: s.bond_theta_j0),
}

_FRAME = {
    # name in file: (dims, dtype, units, long_name)
    "x": (("time", "particle"), "f8", "m", "centroid x"),
    "y": (("time", "particle"), "f8", "m", "centroid y"),
    "theta": (("time", "particle"), "f8", "rad", "rotation from the reference orientation (counter-clockwise)"),
    "u": (("time", "particle"), "f8", "m s-1", "centroid velocity x"),
    "v": (("time", "particle"), "f8", "m s-1", "centroid velocity y"),
    "omega": (("time", "particle"), "f8", "rad s-1", "spin (counter-clockwise)"),
    "bond_intact": (("time", "bond"), "u1", "1", "intact beam bond"),
}

#: CF standard names (every one in the CF standard name table, version 93); the positions get
#: projection_x/y_coordinate only with a CRS (see the module docstring)
_STANDARD_NAMES = {"time": "time", "u": "sea_ice_x_velocity", "v": "sea_ice_y_velocity",
                   "restart_dx": "sea_ice_x_displacement", "restart_dy": "sea_ice_y_displacement"}
_POSITIONS = {"x": "projection_x_coordinate", "y": "projection_y_coordinate",
              "x_ref": "projection_x_coordinate", "y_ref": "projection_y_coordinate"}

#: reference date of ``time`` when no start date of the run is known (a placeholder: see the docstring)
DEFAULT_EPOCH = "1970-01-01 00:00:00"

#: CF flag meanings of the 0/1 variables (static and per frame)
_FLAGS = {"active": "padding real_particle", "fixed": "free fixed", "bond_active": "padding real_bond",
          "bond_intact": "broken_or_padding intact"}

_DIAG_UNITS = {
    # name: (dims after time, dtype, units, long_name)
    "damage": (("particle",), "i4", "1", "beam damage: number of broken bonds of the particle"),
    "sigma_1": (("particle",), "f8", "Pa", "most tensile principal non-local stress (tension positive)"),
    "sigma_2": (("particle",), "f8", "Pa", "most compressive principal non-local stress (tension positive)"),
    "floe_id": (("particle",), "i4", "1",
                "floe label: connected component of intact bonds among free particles (-1: fixed or padding)"),
    "n_intact": ((), "i4", "1", "number of intact bonds"),
}


def _version() -> str:
    from ._version import __version__

    return __version__


_TIME_FACTORS = {"s": 1.0, "sec": 1.0, "secs": 1.0, "second": 1.0, "seconds": 1.0, "min": 60.0,
                 "minute": 60.0, "minutes": 60.0, "h": 3600.0, "hr": 3600.0, "hour": 3600.0, "hours": 3600.0,
                 "d": 86400.0, "day": 86400.0, "days": 86400.0}


def time_units(start: str | None = None) -> str:
    """CF units of ``time``: ``seconds since`` the run's start date ``start`` (ISO 8601; naive
    means UTC), or since :data:`DEFAULT_EPOCH` without one."""
    if start is None or str(start).strip() == "":
        return f"seconds since {DEFAULT_EPOCH}"
    try:
        d = datetime.datetime.fromisoformat(str(start).strip().replace("Z", "+00:00"))
    except ValueError:
        raise ConfigError(f"start_time = {start!r}: not an ISO 8601 date-time "
                          "(e.g. 2003-06-26T00:00:00)") from None
    if d.tzinfo is not None:
        d = d.astimezone(datetime.timezone.utc).replace(tzinfo=None)
    return f"seconds since {d.isoformat(sep=' ')}"


def run_start(scene: Scene, meta: dict | None = None) -> tuple[str | None, str]:
    """The run's start date (t = 0) and where it comes from: ``start_time`` of the metadata, else of
    the scene's provenance, else the scene's ``image_date`` (the ice state at t = 0 is the image's;
    its time of day unknown, taken as 00:00 UTC); ``(None, "")`` when none is known."""
    prov = _prov(scene)
    if (meta or {}).get("start_time"):
        return str(meta["start_time"]), "the run's start_time"
    if prov.get("start_time"):
        return prov["start_time"], "the scene's start_time"
    if prov.get("image_date"):
        return prov["image_date"], "the date of the scene's image; time of day unknown, taken as 00:00 UTC"
    return None, ""


def _seconds(var) -> float:
    """Seconds per unit of a time variable: ``seconds since ...`` (this version), ``s`` (older
    files), or hours / days (with or without ``since``)."""
    unit = str(getattr(var, "units", "s")).split(" since ")[0].strip().lower()
    return _TIME_FACTORS.get(unit, 1.0)


def _prov(s) -> dict:
    return {str(k): str(v) for k, v in s.provenance}


def _crs_of(prov: dict):
    """``(attributes of the grid-mapping variable, whether the positions may point at it)``, or None
    when the provenance names no CRS."""
    text = prov.get("crs") or prov.get("crs_wkt")
    origin = prov.get("crs_origin")
    if not text and prov.get("crs_proj4"):  # older Nares scene files: the grid's CRS and its corner
        text = prov["crs_proj4"]
        origin = origin or prov.get("grid_lower_left_projected_m")
    if not text:
        return None
    x0 = y0 = 0.0
    if origin:
        try:
            x0, y0 = (float(t) for t in origin.replace(",", " ").split())
        except ValueError:
            raise ConfigError(f"scene provenance crs_origin = {origin!r}: expected 'X0 Y0' [m]") from None
    try:
        import pyproj
    except ImportError:
        wkt = prov.get("crs_wkt")
        attrs = {"long_name": "coordinate reference system of the positions", "crs_input": text}
        if wkt and not (x0 or y0):
            attrs.update(crs_wkt=wkt, spatial_ref=wkt)
            return attrs, True
        attrs["comment"] = "install pyproj (seaice-jax[geo]) for the CF grid-mapping attributes"
        return attrs, False
    try:
        crs = pyproj.CRS.from_user_input(text)
    except pyproj.exceptions.CRSError as e:
        raise ConfigError(f"scene provenance crs = {text[:80]!r}: not a CRS pyproj accepts ({e})") from None
    note = ""
    if x0 or y0:
        shifted = _shift_origin(crs, x0, y0)
        if shifted is None:
            attrs = {"long_name": "coordinate reference system of the positions", "crs_input": text,
                     "comment": f"the scene's x, y are metres from ({x0:g}, {y0:g}) of this CRS, whose "
                                "projection has no false easting / northing to shift: no grid mapping"}
            return attrs, False
        crs = shifted
        note = f"; the scene's x, y are metres from ({x0:.3f}, {y0:.3f}) of {text[:80]} (false easting / northing shifted)"
    attrs = {k: v for k, v in crs.to_cf().items() if v is not None}
    if attrs.get("grid_mapping_name") == "polar_stereographic" and "latitude_of_projection_origin" not in attrs:
        # CF requires it (+-90); pyproj omits it for variant B, whose pole is the standard parallel's
        attrs["latitude_of_projection_origin"] = 90.0 if float(attrs.get("standard_parallel", 90.0)) > 0 else -90.0
    attrs["long_name"] = "coordinate reference system of the positions"
    attrs["crs_input"] = text
    if note:
        attrs["comment"] = note[2:]
    if not crs.is_projected:
        attrs["comment"] = (attrs.get("comment", "") + " not a projected CRS: the positions [m] do not "
                            "refer to it").strip()
        return attrs, False
    return attrs, "grid_mapping_name" in attrs or "crs_wkt" in attrs


def _shift_origin(crs, x0: float, y0: float):
    """``crs`` with its false easting / northing lowered by ``x0``, ``y0`` (its coordinates minus the
    origin), or None if its projection has no such parameters."""
    import pyproj

    if not crs.is_projected:
        return None
    j = crs.to_json_dict()
    east, north = {8806, 8816, 8826}, {8807, 8817, 8827}  # EPSG false / projection-centre / false-origin
    done = set()
    for par in j.get("conversion", {}).get("parameters", []):
        code = (par.get("id") or {}).get("code")
        if code in east or code in north:
            unit = par.get("unit", "metre")
            if unit not in ("metre", {"type": "LinearUnit", "name": "metre", "conversion_factor": 1}):
                return None
            par["value"] = float(par["value"]) - (x0 if code in east else y0)
            done.add("e" if code in east else "n")
    if done != {"e", "n"}:
        return None
    j.pop("id", None)
    j["name"] = f"{j.get('name', 'CRS')} (origin shifted by {x0:.3f}, {y0:.3f} m)"
    return pyproj.CRS.from_json_dict(j)


def _write_static(ds, scene: Scene, frames: bool = False) -> bool:
    """Dimensions, index coordinates, geometry, provenance and the grid mapping of a scene; returns
    whether the positions refer to the ``crs`` grid mapping.  CF wants one variable per projection
    coordinate standard name: the reference positions carry it in a scene file, the per-frame
    positions (``frames``) in a run's output."""
    s = scene.to_numpy()
    ds.createDimension("particle", s.n_particles)
    ds.createDimension("bond", s.n_bonds)
    ds.createDimension("vertex", s.n_vertex_capacity)
    for dim, n in (("particle", s.n_particles), ("bond", s.n_bonds), ("vertex", s.n_vertex_capacity)):
        var = ds.createVariable(dim, "i4", (dim,))  # index coordinates (xarray, CF)
        var.long_name = f"{dim} index"
        var.units = "1"
        var[:] = np.arange(n, dtype=np.int32)
    crs = _crs_of(_prov(s))
    geo = False
    if crs is not None:
        attrs, geo = crs
        var = ds.createVariable("crs", "i4", ())
        var.setncatts(attrs)
    for name, (dims, dt, units, long_name, get) in _STATIC.items():
        var = ds.createVariable(name, dt, dims)
        var.units = units
        var.long_name = long_name
        if geo and name in _POSITIONS:
            if not frames:
                var.standard_name = _POSITIONS[name]
            var.grid_mapping = "crs"
        if name in _FLAGS:
            var.flag_values = np.array([0, 1], np.uint8)
            var.flag_meanings = _FLAGS[name]
        var[:] = np.asarray(get(s)).astype(dt)
    for k, v in s.provenance:
        ds.setncattr(f"scene_{k}", str(v))
    return geo


def _global_attrs(ds, title: str, params: dict | None, config: dict | None, meta: dict | None):
    ds.Conventions = "CF-1.11"
    ds.title = title
    ds.source = f"seaice_jax {_version()}"
    ds.references = ("West et al. (2022), Improving discrete element simulations of sea ice break up: "
                     "Applications to Nares Strait")
    ds.history = f"{datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')} created"
    if params is not None:
        from .params import Params

        info = Params.info()
        for k, v in params.items():
            ds.setncattr(f"param_{k}", float(v))
            ds.setncattr(f"param_{k}_units", info[k]["units"])
        ds.params_toml = Params(**params).to_toml()
    if config is not None:
        ds.config_json = json.dumps(config, sort_keys=True)
    for k, v in (meta or {}).items():
        if k == "command_line":
            ds.history = f"{ds.history}: {v}"
        ds.setncattr(str(k), v if isinstance(v, (int, float, str)) else json.dumps(v, default=str))


def chmod_like_new_file(path) -> None:
    """Give a ``mkstemp`` file (mode 0600) the permissions of an ordinary new file (0666 & ~umask)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


@contextlib.contextmanager
def atomic_path(path, suffix: str = ".part"):
    """Context manager yielding a temporary file name beside ``path``; on success the file is
    renamed into place (with the permissions of an ordinary new file), on any error it is removed:
    a file is never left half-written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield tmp
        chmod_like_new_file(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def write_scene(path: str | Path, scene: Scene, meta: dict | None = None):
    """Write a scene file atomically (a temporary file renamed into place: never half-written)."""
    import netCDF4

    with atomic_path(path, ".nc.part") as tmp:
        with netCDF4.Dataset(tmp, "w", format="NETCDF4") as ds:
            _global_attrs(ds, "seaice_jax scene", None, None, meta)
            _write_static(ds, scene)


def check_output_path(path, overwrite: bool = False, what: str = "out") -> Path:
    """Host, before any work: ``path`` as a Path, or a one-line :class:`ConfigError` naming ``what``
    if an output file cannot go there -- it exists (and ``overwrite`` is False), it is a directory,
    a folder on its way is a file, or its folder cannot be created or written (tried with a probe
    file: permission bits do not stop root)."""
    import tempfile

    path = Path(path)
    for up in path.parents:
        if up.exists():
            if not up.is_dir():
                raise ConfigError(f"{what} = {str(path)!r}: {str(up)!r} is a file, not a folder")
            break
    if path.is_dir():
        raise ConfigError(f"{what} = {str(path)!r}: is a directory, expected a file name")
    if path.exists() and not overwrite:
        raise ConfigError(f"{what} = {str(path)!r}: the file exists; give another name, or overwrite it "
                          "(--overwrite / overwrite=True)")
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.probe-", dir=parent)
    except OSError as e:
        raise ConfigError(f"{what} = {str(path)!r}: cannot write in its folder {str(parent)!r} "
                          f"({e.strerror})") from None
    os.close(fd)
    os.remove(probe)
    return path


#: contact history entries of a frame, stored as a CF contiguous ragged array along ``contact_entry``
_CONTACT = {
    # name in file: (history field, dtype, units, long_name)
    "contact_i": ("pair_i", "i4", "1", "first particle of a contact pair with history"),
    "contact_j": ("pair_j", "i4", "1", "second particle of the pair"),
    "contact_bond": ("pair_bond", "i4", "1", "bond joining the pair (-1: none)"),
    "contact_was_intact": ("was_intact", "u1", "1", "the pair's bond was intact at the previous step"),
    "contact_xi": ("xi", "f8", "m", "tangential spring displacement"),
    "contact_ridged": ("ridged", "f8", "m2", "ridged (plastic) overlap area A_p"),
    "contact_offset": ("offset", "f8", "m2", "overlap stored when the pair's bond broke A_0"),
    "contact_f_n": ("f_n", "f8", "N", "last normal contact force"),
    "contact_f_t": ("f_t", "f8", "N", "last tangential contact force"),
}
_RESTART = {
    # frame entry: (names in file, dims after time, dtype, units, long_name)
    "restart_u": (("restart_dx", "restart_dy"), ("particle",), "f8", "m", "displacement from the reference centroid (exact)"),
    "restart_force": (("restart_fx", "restart_fy"), ("particle",), "f8", "N", "total force (velocity Verlet)"),
    "restart_torque": (("restart_torque",), ("particle",), "f8", "N m", "total moment (velocity Verlet)"),
    "restart_time0": (("restart_time0",), (), "f8", "s", "time at step 0 of the run segment (time = time0 + step dt)"),
    "restart_contact_skin": (("restart_skin",), (), "f8", "m", "contact broad-phase skin"),
}


def contact_entries(hist: dict) -> np.ndarray:
    """Host: the candidate slots of one frame's contact history (``ContactHistory`` fields as numpy
    ``[C]``) that a restart needs -- the valid pairs whose history differs from a new pair's (a new
    pair has no spring, ridge, stored overlap or force, and ``was_intact`` = "joined by a bond")."""
    fresh = ((hist["xi"] == 0) & (hist["ridged"] == 0) & (hist["offset"] == 0) & (hist["f_n"] == 0)
             & (hist["f_t"] == 0) & (hist["was_intact"] == (hist["pair_bond"] >= 0)))
    return np.flatnonzero(hist["valid"] & ~fresh)


class TrajectoryWriter:
    """Streams frames to a netCDF4 file, chunk by chunk (memory stays flat).

    The frames go to a temporary file beside ``path`` (``.NAME.part-XXXX``, synced after every chunk,
    so a killed run leaves a readable file of its completed chunks); :meth:`close` renames it to
    ``path`` -- also after a divergence or an interrupt, with the frames written so far.  An existing
    ``path`` is replaced only with ``overwrite=True`` (and only then, at the rename).

    Frames that carry restart fields (``rollout.restart_fields``) also store, per frame, the exact
    displacement, the forces, the clock's origin, the contact history (entries along the
    ``contact_entry`` dimension, ``contact_count`` per frame; a CF contiguous ragged array) and the
    configuration (``restart_config``, JSON, buffers as they were), so that
    ``driver.restart`` continues the run from any frame exactly.

    Args:
      path: output file (its folder is created).
      scene: the static geometry (numpy Scene).
      params, config: plain dicts for the attributes.
      meta: extra global attributes.
      overwrite: allow replacing an existing ``path``.
      members: for an ensemble, ``{"params": [dict per member], "varied": {name: [value per member]},
        "cohesion_u": [M, N] or None}``: every frame variable gets a ``member`` dimension after
        ``time``, and each varied value is a variable along ``member``.
    """

    def __init__(self, path, scene: Scene, params: dict, config: dict, meta: dict | None = None,
                 overwrite: bool = False, members: dict | None = None):
        import netCDF4

        self.path = check_output_path(path, overwrite)
        self.scene = scene.to_numpy()
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.part-", dir=self.path.parent)
        os.close(fd)
        self.tmp = Path(tmp)
        self.ds = netCDF4.Dataset(self.tmp, "w", format="NETCDF4")
        self.ds.createDimension("time", None)
        _global_attrs(self.ds, "seaice_jax run", params, config, meta)
        self.geo = _write_static(self.ds, self.scene, frames=True)
        self.lead = ("time",)
        if members is not None:
            self._write_members(members)
            self.lead = ("time", "member")
        start, why = run_start(self.scene, meta)
        self.time_units = time_units(start)
        t = self.ds.createVariable("time", "f8", ("time",))
        t.units = self.time_units
        t.calendar = "standard"
        t.units_metadata = "leap_seconds: none"  # simulated time: no leap seconds
        t.standard_name = "time"
        t.long_name = "simulated time since the start of the run"
        t.axis = "T"
        t.comment = (f"t = 0 is the start of the run, {start} ({why})" if start else
                     f"t = 0 is the start of the run; no calendar date is known for it: the reference date "
                     f"{DEFAULT_EPOCH} is a placeholder, so time - 1970-01-01 is the simulated time "
                     "(give the run a start_time for a real date)")
        st = self.ds.createVariable("step", "i8", ("time",))
        st.units = "1"
        st.long_name = "step index"
        for name, (dims, dt, units, long_name) in _FRAME.items():
            var = self.ds.createVariable(name, dt, self.lead + dims[1:], zlib=dt == "u1")
            var.units = units
            var.long_name = long_name
            if name in _STANDARD_NAMES:
                var.standard_name = _STANDARD_NAMES[name]
            if self.geo and name in _POSITIONS:
                var.standard_name = _POSITIONS[name]
                var.grid_mapping = "crs"
            if name in _FLAGS:
                var.flag_values = np.array([0, 1], np.uint8)
                var.flag_meanings = _FLAGS[name]
        self.n = 0
        self.n_entries = 0
        self.x_ref = np.asarray(self.scene.x_ref, np.float64)

    def _write_members(self, members: dict):
        ds = self.ds
        nm = len(members["params"])
        ds.createDimension("member", nm)
        var = ds.createVariable("member", "i4", ("member",))
        var.long_name = "ensemble member"
        var.units = "1"
        var[:] = np.arange(nm)
        ds.member_params_json = json.dumps(members["params"], sort_keys=True)
        from .params import Params

        info = Params.info()
        for name, values in (members.get("varied") or {}).items():
            var = ds.createVariable(f"member_{name}", "f8", ("member",))
            var.units = info.get(name, {}).get("units", "1")
            var.long_name = f"{name} of each member"
            var[:] = np.asarray(values, np.float64)
        if members.get("cohesion_u") is not None:
            var = ds.createVariable("member_cohesion_u", "f8", ("member", "particle"))
            var.units = "1"
            var.long_name = "each member's uniform draw of the per-particle cohesion"
            var[:] = np.asarray(members["cohesion_u"], np.float64)

    def set_schedule(self, schedule: dict):
        """Record the run's schedule (``dt``, ``output_interval``, ``t_end`` [s]) as attributes."""
        for k in ("dt", "output_interval", "t_end"):
            if k in schedule:
                self.ds.setncattr(f"schedule_{k}", float(schedule[k]))

    def _var(self, name, dims, dt, units, long_name):
        if name not in self.ds.variables:
            var = self.ds.createVariable(name, dt, dims)
            if name == "restart_time0":  # an instant on the run's clock, like time
                units = self.time_units
                var.calendar = "standard"
                var.units_metadata = "leap_seconds: none"
            var.units = units
            var.long_name = long_name
            if name in _STANDARD_NAMES:
                var.standard_name = _STANDARD_NAMES[name]
        return self.ds[name]

    def append(self, frames: dict, config=None):
        """Append host frames (dict of arrays with a leading time axis -- then the member axis for an
        ensemble -- as from ``observe``); ``config``, the Config they ran with, is recorded per
        frame when the frames carry restart fields."""
        k = len(frames["time"])
        if k == 0:
            return
        sl = slice(self.n, self.n + k)
        ds = self.ds
        lead = self.lead
        ens = len(lead) == 2
        ds["time"][sl] = np.asarray(frames["time"], np.float64)[:, 0] if ens else np.asarray(frames["time"], np.float64)
        ds["step"][sl] = np.asarray(frames["step"], np.int64)[:, 0] if ens else np.asarray(frames["step"], np.int64)
        pos = self.x_ref + np.asarray(frames["u"], np.float64)
        ds["x"][sl] = pos[..., 0]
        ds["y"][sl] = pos[..., 1]
        ds["theta"][sl] = np.asarray(frames["theta"], np.float64)
        vel = np.asarray(frames["vel"], np.float64)
        ds["u"][sl] = vel[..., 0]
        ds["v"][sl] = vel[..., 1]
        ds["omega"][sl] = np.asarray(frames["omega"], np.float64)
        ds["bond_intact"][sl] = np.asarray(frames["bond_intact"]).astype("u1")
        hist = {}
        for name, arr in frames.items():
            if name in ("time", "step", "u", "theta", "vel", "omega", "bond_intact"):
                continue
            arr = np.asarray(arr)
            if name.startswith("restart_contact_") and name != "restart_contact_skin":
                hist[name[len("restart_contact_"):]] = arr
                continue
            if name in _RESTART:
                names, extra_dims, dt, units, long_name = _RESTART[name]
                for c, fname in enumerate(names):
                    part = arr[..., c] if len(names) > 1 else arr
                    self._var(fname, lead + extra_dims, dt, units, long_name)[sl] = part.astype(dt)
                continue
            if name not in ds.variables:
                if name in _DIAG_UNITS:
                    extra_dims, dt, units, long_name = _DIAG_UNITS[name]
                else:  # an unlisted diagnostic: per particle, else per bond
                    sizes = {self.scene.n_bonds: "bond", self.scene.n_particles: "particle"}  # particle wins ties
                    extra_dims = tuple(sizes[d] for d in arr.shape[len(lead):])
                    dt, units, long_name = "f8", "1", name
                self._var(name, lead + tuple(extra_dims), dt, units, long_name)
            ds[name][sl] = arr.astype(ds[name].dtype)
        if hist:
            self._append_contact(sl, hist)
        if config is not None and "restart_u" in frames:
            import dataclasses

            text = json.dumps(dataclasses.asdict(config), sort_keys=True)
            var = self._var("restart_config", ("time",), str, "1", "the run's Config at this frame (JSON)")
            for t in range(sl.start, sl.stop):
                var[t] = text
        self.n += k
        ds.sync()

    def _append_contact(self, sl, hist: dict):
        ds = self.ds
        if "contact_entry" not in ds.dimensions:
            ds.createDimension("contact_entry", None)
            for name, (_, dt, units, long_name) in _CONTACT.items():
                self._var(name, ("contact_entry",), dt, units, long_name)
            cnt = self._var("contact_count", self.lead, "i4", "1", "contact history entries of the frame")
            cnt.sample_dimension = "contact_entry"
        k = sl.stop - sl.start
        ens = len(self.lead) == 2
        counts = np.zeros((k,) + ((np.shape(hist["valid"])[1],) if ens else ()), np.int32)
        chunks = []
        for t in range(k):
            for m in range(counts.shape[1] if ens else 1):
                h = {f: (v[t, m] if ens else v[t]) for f, v in hist.items()}
                idx = contact_entries(h)
                if ens:
                    counts[t, m] = len(idx)
                else:
                    counts[t] = len(idx)
                chunks.append({f: h[f][idx] for f in h})
        total = int(counts.sum())
        if total:
            es = slice(self.n_entries, self.n_entries + total)
            for name, (field, dt, _, _) in _CONTACT.items():
                ds[name][es] = np.concatenate([c[field] for c in chunks]).astype(dt)
            self.n_entries += total
        ds["contact_count"][sl] = counts

    def close(self):
        """Close the file and move it into place (idempotent)."""
        if self.ds.isopen():
            self.ds.close()
        if self.tmp is not None and self.tmp.exists():
            chmod_like_new_file(self.tmp)
            os.replace(self.tmp, self.path)
        self.tmp = None


def _open(path):
    import netCDF4

    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{str(path)!r} is a directory, expected a netCDF file")
    if not path.is_file():
        raise ConfigError(f"file {str(path)!r} does not exist")
    try:
        return netCDF4.Dataset(path)
    except OSError as e:
        raise ConfigError(f"{str(path)!r} is not a readable netCDF file: {e}") from None


def _scene_from_ds(ds, path) -> Scene:
    missing = [k for k in _STATIC if k not in ds.variables]
    if missing:
        raise ConfigError(f"{path}: not a seaice_jax scene (missing variables {missing})")
    g = {k: np.asarray(ds.variables[k][:]) for k in _STATIC}
    prov = tuple(sorted((k[len("scene_"):], str(ds.getncattr(k))) for k in ds.ncattrs() if k.startswith("scene_")))
    return Scene(
        x_ref=np.stack([g["x_ref"], g["y_ref"]], axis=1).astype(np.float64),
        vertices=np.stack([g["vertex_x"], g["vertex_y"]], axis=-1).astype(np.float64),
        n_vertices=g["n_vertices"].astype(np.int32),
        area=g["area"].astype(np.float64),
        second_moment=g["second_moment"].astype(np.float64),
        third_moment=g["third_moment"].astype(np.float64),
        radius=g["radius"].astype(np.float64),
        active=g["active"].astype(bool),
        fixed=g["fixed"].astype(bool),
        cohesion_u=g["cohesion_u"].astype(np.float64),
        bond_i=g["bond_i"].astype(np.int32),
        bond_j=g["bond_j"].astype(np.int32),
        bond_active=g["bond_active"].astype(bool),
        bond_d0=np.stack([g["bond_d0_x"], g["bond_d0_y"]], axis=1).astype(np.float64),
        bond_L0=g["bond_L0"].astype(np.float64),
        bond_theta_i0=g["bond_theta_i0"].astype(np.float64),
        bond_theta_j0=g["bond_theta_j0"].astype(np.float64),
        provenance=prov,
    )


def read_scene(path: str | Path) -> Scene:
    """Read the scene (static geometry) of a scene file or of a run's output."""
    with _open(path) as ds:
        return _scene_from_ds(ds, path)


def _member_of(ds, path, member):
    """The member index to read (None for a single run's file)."""
    if "member" not in ds.dimensions:
        if member is not None:
            raise ConfigError(f"member = {member!r}: {path} holds a single run (no member dimension)")
        return None
    n = len(ds.dimensions["member"])
    if member is None:
        raise ConfigError(f"{path}: an ensemble of {n} members; give member = 0 to {n - 1}")
    if not -n <= member < n:
        raise ConfigError(f"member = {member}: {path} has {n} members (0 to {n - 1})")
    return member % n


def _read_frames(var, member, sel=slice(None)):
    a = var[sel]
    if member is not None and len(var.dimensions) > 1 and var.dimensions[1] == "member":
        a = a[:, member] if isinstance(sel, slice) else a[member]
    return np.asarray(a)


def _params_of(ds, member):
    if member is not None and "member_params_json" in ds.ncattrs():
        return json.loads(ds.member_params_json)[member]
    return {k[len("param_"):]: float(ds.getncattr(k)) for k in ds.ncattrs()
            if k.startswith("param_") and not k.endswith("_units")}


def read_trajectory(path: str | Path, member: int | None = None):
    """Read a run's output back into a :class:`~seaice_jax.trajectory.Trajectory` (for an
    ensemble's output, the frames of ``member``)."""
    from .trajectory import Trajectory

    with _open(path) as ds:
        scene = _scene_from_ds(ds, path)
        if "time" not in ds.variables:
            raise ConfigError(f"{path}: a scene file without frames (no 'time' variable)")
        m = _member_of(ds, path, member)
        params = _params_of(ds, m)
        config = json.loads(ds.config_json) if "config_json" in ds.ncattrs() else {}
        core = {"time", "step", "x", "y", "theta", "u", "v", "omega", "bond_intact"}
        diags = {}
        for name, var in ds.variables.items():
            if (var.dimensions and var.dimensions[0] == "time" and name not in core
                    and not name.startswith(("restart_", "contact_"))):
                diags[name] = _read_frames(var, m)
        rd = lambda name: _read_frames(ds[name], m)  # noqa: E731
        return Trajectory(
            times=np.asarray(ds["time"][:], np.float64) * _seconds(ds["time"]),
            positions=np.stack([rd("x"), rd("y")], axis=-1).astype(np.float64),
            angles=rd("theta").astype(np.float64),
            velocities=np.stack([rd("u"), rd("v")], axis=-1).astype(np.float64),
            spins=rd("omega").astype(np.float64),
            bond_intact=rd("bond_intact").astype(bool),
            diagnostics=diags,
            scene=scene,
            params=params,
            config=config,
            stats={"attributes": {k: ds.getncattr(k) for k in ds.ncattrs()}},
        )


def extract_frames(src: str | Path, dst: str | Path, frames=(-1,), overwrite: bool = False) -> Path:
    """Copy a run's output (single or ensemble) keeping only the frames ``frames`` (indices, negative
    from the end): the static scene, every attribute, those frames' variables and their contact
    history entries.  A compact restart point: :func:`read_restart` of the copy's frame ``k`` is
    that of ``src``'s ``frames[k]``, so ``seaice-jax run --restart dst`` continues the run exactly.
    Written through a temporary file; ``dst`` must differ from ``src``.

    Raises:
      ConfigError: no such file or frame, or ``dst`` exists (without ``overwrite``) or is ``src``.
    """
    import netCDF4

    src, dst = Path(src), Path(dst)
    if dst.resolve() == src.resolve():
        raise ConfigError(f"extract_frames: dst = {str(dst)!r} is the source file; give another path")
    check_output_path(dst, overwrite, "dst")
    with _open(src) as ds:
        if "time" not in ds.dimensions:
            raise ConfigError(f"{src}: a scene file without frames (no 'time' dimension)")
        nt = len(ds.dimensions["time"])
        if not len(frames):
            raise ConfigError(f"frames: none given; give at least one frame of {src} (-1: the last)")
        keep = []
        for f in frames:
            if not -nt <= int(f) < nt:
                raise ConfigError(f"frames: {f} is not a frame of {src} ({nt} frames: 0 to {nt - 1}, or negative)")
            keep.append(int(f) % nt)
        entries = None
        if "contact_count" in ds.variables:  # the ragged history: each frame's run of entries
            counts = np.asarray(ds["contact_count"][:], np.int64).reshape(nt, -1).sum(axis=1)
            start = np.concatenate([[0], np.cumsum(counts)])
            entries = np.concatenate([np.arange(start[t], start[t + 1]) for t in keep]).astype(np.int64)
        with atomic_path(dst) as tmp:
            with netCDF4.Dataset(tmp, "w") as out:
                out.setncatts({k: ds.getncattr(k) for k in ds.ncattrs()})
                sizes = {"time": len(keep)} if entries is None else {"time": len(keep), "contact_entry": len(entries)}
                for name, dim in ds.dimensions.items():
                    out.createDimension(name, sizes.get(name, len(dim)))
                for name, var in ds.variables.items():
                    attrs = {k: var.getncattr(k) for k in var.ncattrs()}
                    fill = attrs.pop("_FillValue", None)
                    kw = {} if var.dtype == str else {"zlib": True, "complevel": 4}
                    new = out.createVariable(name, var.dtype, var.dimensions, fill_value=fill, **kw)
                    new.setncatts(attrs)
                    lead = var.dimensions[0] if var.dimensions else None
                    if lead == "time":
                        if var.dtype == str:
                            for k, t in enumerate(keep):
                                new[k] = var[t]
                        else:
                            new[:] = np.stack([np.asarray(var[t]) for t in keep])
                    elif lead == "contact_entry":
                        if entries is not None and len(entries):
                            new[:] = np.asarray(var[:])[entries]
                    elif var.dimensions:
                        new[:] = var[:]
                    else:
                        new.assignValue(var.getValue())
    return dst


def read_restart(path: str | Path, frame: int = -1) -> dict:
    """Host: everything an exact restart from frame ``frame`` of a run's output needs.

    Returns a dict: ``scene``; ``config`` (the run's Config at that frame, a plain dict);
    ``frame`` (numpy arrays ``u``, ``theta``, ``vel``, ``omega``, ``force``, ``torque``,
    ``bond_intact``, ``sigma_1``, ``sigma_2`` and scalars ``time``, ``time0``, ``step``, ``skin``;
    a leading member axis for an ensemble); ``contact`` (per member, the history entries as numpy
    arrays named by ``ContactHistory`` field); ``members`` (None or the ensemble's size);
    ``member_params`` (a dict per member, or None); ``cohesion_u`` ([M, N] or None);
    ``schedule`` (``dt``, ``output_interval``, ``t_end``, ``time`` [s] and ``params``).

    Raises:
      ConfigError: no such file or frame, or a file written without restart fields (an older
        version, or not by ``driver.run``): it says so rather than restarting inexactly.
    """
    with _open(path) as ds:
        scene = _scene_from_ds(ds, path)
        if "time" not in ds.variables or len(ds.dimensions["time"]) == 0:
            raise ConfigError(f"{path}: no frames to restart from")
        nt = len(ds.dimensions["time"])
        if not -nt <= frame < nt:
            raise ConfigError(f"frame = {frame}: {path} has {nt} frames (0 to {nt - 1}, or -1 for the last)")
        t = frame % nt
        if "restart_dx" not in ds.variables or "restart_config" not in ds.variables:
            raise ConfigError(f"{path}: written without restart fields (no restart_dx / restart_config); "
                              "it cannot be continued exactly -- rerun, or use io.read_state for an "
                              "approximate restart (contact history and forces lost)")
        ens = "member" in ds.dimensions
        nm = len(ds.dimensions["member"]) if ens else None
        g = lambda name: np.asarray(ds[name][t])  # noqa: E731
        fr = {
            "u": np.stack([g("restart_dx"), g("restart_dy")], axis=-1),
            "force": np.stack([g("restart_fx"), g("restart_fy")], axis=-1),
            "torque": g("restart_torque"), "theta": g("theta"),
            "vel": np.stack([g("u"), g("v")], axis=-1), "omega": g("omega"),
            "bond_intact": g("bond_intact").astype(bool),
            "time0": g("restart_time0") * _seconds(ds["restart_time0"]),
        }
        time = float(ds["time"][t]) * _seconds(ds["time"])
        step = int(ds["step"][t])
        lead = (nm,) if ens else ()
        fr["time"] = np.full(lead, time)
        fr["step"] = np.full(lead, step, np.int64)
        for name in ("sigma_1", "sigma_2"):
            if name in ds.variables:
                fr[name] = g(name)
        if "restart_skin" in ds.variables:
            fr["skin"] = g("restart_skin")
        config = json.loads(ds["restart_config"][t])
        contact = None
        if "contact_count" in ds.variables:
            counts = np.asarray(ds["contact_count"][:], np.int64).reshape(nt, -1)
            start = int(counts[:t].sum())
            contact = []
            for m in range(counts.shape[1]):
                n = int(counts[t, m])
                sl = slice(start, start + n)
                start += n
                contact.append({field: np.asarray(ds[name][sl]) for name, (field, _, _, _) in _CONTACT.items()})
        attrs = set(ds.ncattrs())
        dt = float(ds.schedule_dt) if "schedule_dt" in attrs else float(ds.dt)
        sched = {
            "dt": dt,
            "output_interval": float(ds.schedule_output_interval) if "schedule_output_interval" in attrs
            else dt * int(config["steps_per_frame"]),
            "t_end": float(ds.schedule_t_end) if "schedule_t_end" in attrs
            else float(ds["time"][nt - 1]) * _seconds(ds["time"]),
            "time": time, "params": _params_of(ds, None),
        }
        member_params = json.loads(ds.member_params_json) if ens else None
        coh = np.asarray(ds["member_cohesion_u"][:]) if "member_cohesion_u" in ds.variables else None
        return {"scene": scene, "config": config, "frame": fr, "contact": contact, "members": nm,
                "member_params": member_params, "cohesion_u": coh, "schedule": sched}


def read_state(path: str | Path, frame: int = -1, dtype=None) -> tuple[Scene, State]:
    """Scene and the state of one frame of a run's output, to restart from.

    The restarted state starts its own step count at 0 with ``time0`` = the frame's time; its
    forces are recomputed before the first step (``driver.run`` primes them); for an exact restart use ``read_restart`` / ``driver.restart``.
    """
    import jax.numpy as jnp

    traj = read_trajectory(path)
    if traj.n_frames == 0:
        raise ConfigError(f"{path}: no frames to restart from")
    if not -traj.n_frames <= frame < traj.n_frames:
        raise ConfigError(f"frame = {frame}: {path} has {traj.n_frames} frames")
    dtype = dtype or jnp.float64
    scene = traj.scene
    n = scene.n_particles
    u = traj.positions[frame] - np.asarray(scene.x_ref)
    t = traj.times[frame]
    state = State(
        u=jnp.asarray(u, dtype), theta=jnp.asarray(traj.angles[frame], dtype),
        vel=jnp.asarray(traj.velocities[frame], dtype), omega=jnp.asarray(traj.spins[frame], dtype),
        force=jnp.zeros((n, 2), dtype), torque=jnp.zeros((n,), dtype),
        bond_intact=jnp.asarray(traj.bond_intact[frame]), time=jnp.asarray(t, dtype),
        time0=jnp.asarray(t, dtype), step=jnp.asarray(0, jnp.int32),
        bad_step=jnp.asarray(-1, jnp.int32), bad_particle=jnp.asarray(-1, jnp.int32), extra={},
    )
    return scene, state
