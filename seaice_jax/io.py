"""netCDF4 input and output: scenes, streamed trajectories, restarts.

One file per run, CF-style (``Conventions = "CF-1.8"``): dimensions ``time`` (unlimited),
``particle``, ``bond``, ``vertex``; the static geometry once; per frame ``x``, ``y`` (absolute
centroid positions, float64), ``theta``, ``u``, ``v`` (velocity components), ``omega``,
``bond_intact`` and the diagnostics of the traced terms (``damage``, ...).  Every variable has
``units`` and ``long_name``; the global attributes hold every parameter (``param_<name>`` and the
whole table as ``params_toml``), the Config (``config_json``), the package version, the scene's
provenance (``scene_<key>``) and the command line (``history``).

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
    from . import __version__

    return __version__


def _write_static(ds, scene: Scene):
    s = scene.to_numpy()
    ds.createDimension("particle", s.n_particles)
    ds.createDimension("bond", s.n_bonds)
    ds.createDimension("vertex", s.n_vertex_capacity)
    for name, (dims, dt, units, long_name, get) in _STATIC.items():
        var = ds.createVariable(name, dt, dims)
        var.units = units
        var.long_name = long_name
        var[:] = np.asarray(get(s)).astype(dt)
    for k, v in s.provenance:
        ds.setncattr(f"scene_{k}", str(v))


def _global_attrs(ds, title: str, params: dict | None, config: dict | None, meta: dict | None):
    ds.Conventions = "CF-1.8"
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
    """Host, before any work: ``path`` as a Path, or a one-line :class:`ConfigError` if an output file
    cannot go there -- it exists (and ``overwrite`` is False), it is a directory, or its folder
    cannot be created or written."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{what} = {str(path)!r}: is a directory, expected a file name")
    if path.exists() and not overwrite:
        raise ConfigError(f"{what} = {str(path)!r}: the file exists; give another name, or overwrite it "
                          "(--overwrite / overwrite=True)")
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"{what} = {str(path)!r}: cannot create its folder ({e.strerror})") from None
    if not os.access(parent, os.W_OK):
        raise ConfigError(f"{what} = {str(path)!r}: its folder {str(parent)!r} is not writable")
    return path


class TrajectoryWriter:
    """Streams frames to a netCDF4 file, chunk by chunk (memory stays flat).

    The frames go to a temporary file beside ``path`` (``.NAME.part-XXXX``, synced after every chunk,
    so a killed run leaves a readable file of its completed chunks); :meth:`close` renames it to
    ``path`` -- also after a divergence or an interrupt, with the frames written so far.  An existing
    ``path`` is replaced only with ``overwrite=True`` (and only then, at the rename).

    Args:
      path: output file (its folder is created).
      scene: the static geometry (numpy Scene).
      params, config: plain dicts for the attributes.
      meta: extra global attributes.
      overwrite: allow replacing an existing ``path``.
    """

    def __init__(self, path, scene: Scene, params: dict, config: dict, meta: dict | None = None,
                 overwrite: bool = False):
        import netCDF4

        self.path = check_output_path(path, overwrite)
        self.scene = scene.to_numpy()
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.part-", dir=self.path.parent)
        os.close(fd)
        self.tmp = Path(tmp)
        self.ds = netCDF4.Dataset(self.tmp, "w", format="NETCDF4")
        self.ds.createDimension("time", None)
        _global_attrs(self.ds, "seaice_jax run", params, config, meta)
        _write_static(self.ds, self.scene)
        t = self.ds.createVariable("time", "f8", ("time",))
        t.units = "s"
        t.long_name = "simulated time since the start of the run"
        t.axis = "T"
        st = self.ds.createVariable("step", "i8", ("time",))
        st.units = "1"
        st.long_name = "step index"
        for name, (dims, dt, units, long_name) in _FRAME.items():
            var = self.ds.createVariable(name, dt, dims, zlib=dt == "u1")
            var.units = units
            var.long_name = long_name
        self.n = 0
        self.x_ref = np.asarray(self.scene.x_ref, np.float64)

    def append(self, frames: dict):
        """Append host frames (dict of arrays with a leading time axis, as from ``observe``)."""
        k = len(frames["time"])
        if k == 0:
            return
        sl = slice(self.n, self.n + k)
        ds = self.ds
        ds["time"][sl] = np.asarray(frames["time"], np.float64)
        ds["step"][sl] = np.asarray(frames["step"], np.int64)
        pos = self.x_ref[None] + np.asarray(frames["u"], np.float64)
        ds["x"][sl] = pos[..., 0]
        ds["y"][sl] = pos[..., 1]
        ds["theta"][sl] = np.asarray(frames["theta"], np.float64)
        vel = np.asarray(frames["vel"], np.float64)
        ds["u"][sl] = vel[..., 0]
        ds["v"][sl] = vel[..., 1]
        ds["omega"][sl] = np.asarray(frames["omega"], np.float64)
        ds["bond_intact"][sl] = np.asarray(frames["bond_intact"]).astype("u1")
        for name, arr in frames.items():
            if name in ("time", "step", "u", "theta", "vel", "omega", "bond_intact"):
                continue
            arr = np.asarray(arr)
            if name not in ds.variables:
                if name in _DIAG_UNITS:
                    extra_dims, dt, units, long_name = _DIAG_UNITS[name]
                else:  # an unlisted diagnostic: per particle, else per bond
                    sizes = {self.scene.n_bonds: "bond", self.scene.n_particles: "particle"}  # particle wins ties
                    extra_dims = tuple(sizes[d] for d in arr.shape[1:])
                    dt, units, long_name = "f8", "1", name
                var = ds.createVariable(name, dt, ("time",) + tuple(extra_dims))
                var.units = units
                var.long_name = long_name
            ds[name][sl] = arr.astype(ds[name].dtype)
        self.n += k
        ds.sync()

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


def read_trajectory(path: str | Path):
    """Read a run's output back into a :class:`~seaice_jax.rollout.Trajectory`."""
    from .rollout import Trajectory

    with _open(path) as ds:
        scene = _scene_from_ds(ds, path)
        if "time" not in ds.variables:
            raise ConfigError(f"{path}: a scene file without frames (no 'time' variable)")
        params = {k[len("param_"):]: float(ds.getncattr(k)) for k in ds.ncattrs()
                  if k.startswith("param_") and not k.endswith("_units")}
        config = json.loads(ds.config_json) if "config_json" in ds.ncattrs() else {}
        core = {"time", "step", "x", "y", "theta", "u", "v", "omega", "bond_intact"}
        diags = {}
        for name, var in ds.variables.items():
            if var.dimensions and var.dimensions[0] == "time" and name not in core:
                diags[name] = np.asarray(var[:])
        return Trajectory(
            times=np.asarray(ds["time"][:], np.float64),
            positions=np.stack([ds["x"][:], ds["y"][:]], axis=-1).astype(np.float64),
            angles=np.asarray(ds["theta"][:], np.float64),
            velocities=np.stack([ds["u"][:], ds["v"][:]], axis=-1).astype(np.float64),
            spins=np.asarray(ds["omega"][:], np.float64),
            bond_intact=np.asarray(ds["bond_intact"][:]).astype(bool),
            diagnostics=diags,
            scene=scene,
            params=params,
            config=config,
            stats={"attributes": {k: ds.getncattr(k) for k in ds.ncattrs()}},
        )


def read_state(path: str | Path, frame: int = -1, dtype=None) -> tuple[Scene, State]:
    """Scene and the state of one frame of a run's output, to restart from.

    The restarted state starts its own step count at 0 with ``time0`` = the frame's time; its
    forces are recomputed before the first step (``rollout.run`` primes them).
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
