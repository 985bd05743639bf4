"""seaice_jax: a GPU-ready, differentiable bonded discrete-element model of sea-ice break-up.

After West et al. (2022), "Improving discrete element simulations of sea ice break up:
Applications to Nares Strait".  SI units throughout; tension-positive stresses.

The library never changes global JAX state: for float64 runs, call
``jax.config.update("jax_enable_x64", True)`` in your application.

A minute's tour::

    import seaice_jax as sj
    scene = sj.sheet(nx=20, ny=10, spacing=2000.0, wall="east")   # bonded polygons, fixed wall
    forcing = sj.Forcing(wind=sj.forcing.ramp(22.0, 0.0, duration=24 * 3600))
    traj = sj.run(scene, sj.Params(), forcing, duration=6 * 3600)
    traj.times, traj.positions, traj.angles, traj.velocities, traj.spins, traj.bond_intact
"""

from ._version import __version__

from . import calibrate, diagnostics, forcing, fracture
from .config import Config
from .errors import (CapacityError, ConfigError, DivergenceError, RunInterrupted, SceneError, SeaIceError,
                     TimestepError)
from .forcing import Field, Forcing
from .io import read_scene, read_state, read_trajectory, write_scene
from .params import Params
from .driver import restart, resume, run, run_ensemble
from .rollout import make_chunk, simulate
from .scene import scene_from_polygons, sheet
from .state import Scene, State, initial_state
from .timestep import TimestepEstimate, stable_timestep
from .trajectory import Trajectory

__all__ = [
    "Config", "Params", "Scene", "State", "Forcing", "Field", "Trajectory", "TimestepEstimate",
    "forcing", "fracture", "diagnostics", "calibrate", "scene_from_polygons", "sheet", "initial_state", "run", "run_ensemble", "resume", "restart", "simulate", "make_chunk",
    "stable_timestep", "read_scene", "read_state", "read_trajectory", "write_scene",
    "SeaIceError", "ConfigError", "SceneError", "TimestepError", "CapacityError", "DivergenceError", "RunInterrupted",
]
