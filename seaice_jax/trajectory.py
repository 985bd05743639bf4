"""A run's frames on the host: the :class:`Trajectory` record and its assembly from chunks.

Host side only (numpy): the engine (:mod:`seaice_jax.rollout`) returns device frames, the driver
(:mod:`seaice_jax.driver`) and the reader (:func:`seaice_jax.io.read_trajectory`) build these.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from .diagnostics import floe_labels
from .state import Scene


@dataclasses.dataclass
class Trajectory:
    """Frames of a run (host numpy arrays, float64 positions).

      times [T] s; positions [T, N, 2] m; angles [T, N] rad; velocities [T, N, 2] m/s;
      spins [T, N] rad/s; bond_intact [T, B] bool; diagnostics {name: [T, ...]};
      scene (the static geometry); params, config (plain dicts); final_state (State or None);
      stats (timings of the run).
    """

    times: np.ndarray
    positions: np.ndarray
    angles: np.ndarray
    velocities: np.ndarray
    spins: np.ndarray
    bond_intact: np.ndarray
    diagnostics: dict
    scene: Scene
    params: dict
    config: dict
    final_state: Any = None
    stats: dict = dataclasses.field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return len(self.times)

    def frame(self, k: int) -> dict:
        return {
            "time": self.times[k], "positions": self.positions[k], "angles": self.angles[k],
            "velocities": self.velocities[k], "spins": self.spins[k], "bond_intact": self.bond_intact[k],
            **{name: v[k] for name, v in self.diagnostics.items()},
        }


#: frame entries that are the kinematics (the rest are diagnostics)
CORE = ("time", "step", "u", "theta", "vel", "omega", "bond_intact")
#: prefix of the frame entries that only a restart needs (forces, contact history): written to the
#: output file, never kept in a Trajectory
RESTART_PREFIX = "restart_"


def frames_to_trajectory(frames: list[dict], scene_np: Scene, params: dict, config: dict, **kw) -> Trajectory:
    """Concatenate host frame dicts (each with a leading time axis) into a :class:`Trajectory`."""
    cat = {k: np.concatenate([f[k] for f in frames]) for k in frames[0] if not k.startswith(RESTART_PREFIX)}
    x_ref = np.asarray(scene_np.x_ref, np.float64)
    return Trajectory(
        times=cat["time"].astype(np.float64),
        positions=x_ref[None] + cat["u"].astype(np.float64),
        angles=cat["theta"].astype(np.float64),
        velocities=cat["vel"].astype(np.float64),
        spins=cat["omega"].astype(np.float64),
        bond_intact=cat["bond_intact"].astype(bool),
        diagnostics={k: v for k, v in cat.items() if k not in CORE},
        scene=scene_np,
        params=params,
        config=config,
        **kw,
    )


def add_floe_ids(frames: dict, scene_np: Scene) -> dict:
    """Add ``floe_id [T, N]`` (host): connected components of the intact bonds among the free
    particles (fixed coast particles and padding get -1; see ``diagnostics.floe_labels``)."""
    if "damage" not in frames:
        return frames
    frames = dict(frames)
    frames["floe_id"] = np.stack(
        [floe_labels(scene_np, b, include_fixed=False)[1].astype(np.int32) for b in frames["bond_intact"]]
    ) if len(frames["bond_intact"]) else np.zeros((0, scene_np.n_particles), np.int32)
    return frames
