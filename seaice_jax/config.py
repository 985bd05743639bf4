"""Static configuration (hashable; a change recompiles).

``Config`` says which physics terms are traced, the float precision, the integrator and how steps
are grouped into frames and chunks.  It holds no physical coefficient (those are ``Params``) and
no array (those are ``Scene`` / ``State`` / ``Forcing``).

The usual way to get one is :func:`Config.for_scene`, which switches on exactly the terms the
scene and forcing need -- a scene without bonds traces no bond code, a scene without wind no wind
code (``docs/model.md`` 10.1, invariant 3) -- and then applies the user's overrides.
"""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .errors import ConfigError

INTEGRATORS = ("verlet", "euler")
PRECISIONS = ("float32", "float64")
FRACTURE_MODES = ("nonlocal", "local")
BEAM_SECTIONS = ("circular", "rectangular")  # seaice_jax.bonds.beam_section


@dataclasses.dataclass(frozen=True)
class Config:
    """Static settings.

    Physics switches (each term is traced only if True):
      bonds: cohesive beam forces (André et al. 2012).
      wind: wind drag (eq. 11).
      ocean_drag: ocean drag on translation (eq. 12).
      spin_drag: resistive ocean-drag moment (eq. 13).
      external_loads: prescribed body forces / moments from ``Forcing`` (tests, calibration).
      boundary_motion: fixed particles move at ``Forcing.boundary_velocity`` (calibration).
      contact: contact between unbonded / broken pairs (Hopkins; issue 4).
      fracture: bond breaking by the Mohr-Coulomb test (issue 3).
      fracture_mode: "nonlocal" (per-particle stress, the paper) or "local" (per bond).
      beam_section: "circular" (a round beam of radius ``beam_radius_ratio x R``, the paper's
        reading; the network's modulus grows with the particle size) or "rectangular" (the ice
        thickness deep and ``2 beam_radius_ratio x R`` wide; the modulus does not depend on the
        particle size).  ``seaice_jax.bonds.beam_section``, ``docs/model.md`` 1.2.
    Numerics:
      precision: "float32" or "float64".  float64 needs ``jax.config.update("jax_enable_x64",
        True)`` in the *application* (the library never changes global JAX state).
      integrator: "verlet" (velocity Verlet, 2nd order; default) or "euler" (symplectic Euler).
      steps_per_frame: steps between two output frames (inner scan length).
      frames_per_chunk: frames per compiled chunk (middle scan length); the host checks for
        divergence and streams output once per chunk.
      max_speed: a particle faster than this [m/s] marks the run as diverged.
      checkpoint: wrap each frame and each step in ``jax.checkpoint``: reverse mode keeps one state
        per frame, and replays one frame at a time keeping one state per step, so its memory
        grows with ``frames + steps_per_frame`` states instead of with every step's intermediates.
      relaxation_damping: numerical mass-proportional damping rate gamma [1/s] (force
        ``-gamma m v``, moment ``-gamma I omega``) for quasi-static loading and dynamic relaxation
        to equilibrium; not a physical term (0: not traced).  Static solutions do not depend on it.
    Contact:
      contact_capacity: capacity of the candidate-pair buffer (0: chosen from the scene, 1.5 x
        the pairs at the reference configuration + 16); with fracture on it holds the intact
        bonded neighbours too.
      contact_scan_capacity: capacity of the broad phase's enumeration buffer (pairs of nearby
        cells before the distance test; 0: chosen from the scene, 1.5 x the need + 64).
      contact_skin: broad-phase margin [m] for the motion within one chunk (0: half the median
        bounding radius).  A particle moving more than skin / 2 relative to the others before the
        next rebuild sets an overflow flag; the chunk is then redone with a larger skin.
      contact_narrow_capacity: slots of the per-step narrow phase, which runs only on candidate
        pairs without an intact bond whose bounding circles overlap (0: chosen from the scene,
        1.5 x the pairs touching at the start + 64; at most the pair capacity).
      contact_clip_capacity: slots of the exact polygon clip, which runs only on the narrow-phase
        pairs that an exact separating-axis test (the centre line) cannot prove apart (0: chosen from the
        scene, 1.5 x those pairs at the reference configuration + 64; at most
        the narrow-phase capacity).  The clip runs on the edges that meet each pair's overlap slab
        (``overlap.slab_overlap``, exact).
      contact_wide_capacity: slots of the full clip (all edges), for the clipped pairs whose slab
        meets more than ``overlap.SLAB_EDGES`` edges of a polygon (0: 1.5 x those at the reference
        configuration + 16; at most the clip capacity).
      contact_rebuild_steps: steps between two broad-phase rebuilds (a divisor of
        ``steps_per_frame``; 0: every frame).  ``run`` sets it so that a rebuild happens at least
        every 600 s of simulated time.
      contact_narrow_precision: float precision of the polygon overlap (the narrow phase: the
        separating-axis test and the clip, computed in the frame of particle ``i`` on coordinates
        of the pair's size); "" (default): ``precision``.  "float32" in a float64 run is a
        speed-for-accuracy choice: the overlap's area, centroid, normal and length carry a
        relative error of ~1e-7 of the pair's size (``docs/model.md`` 4.5; measured in
        ``benchmarks/narrow_precision.py``); the law, the history and the integration stay in
        ``precision``.
      On overflow anywhere in a chunk ``run`` grows these (``contact_buffers.grow``; the three slot
      buffers to 1.5 x the need + their margin), says so on stderr and redoes the chunk; after a
      chunk it grows any buffer whose need came above 0.8 of it (the skin: above 0.8 of the
      displacement that trips it; ``contact_buffers.ahead``: a recompile instead of a redone chunk)
      and otherwise, unless the chunk was just redone after a growth, shrinks a slot buffer that holds
      more than 1.5 x that (``contact_buffers.right_size``: every slot costs time at every step).
    """

    bonds: bool = True
    wind: bool = True
    ocean_drag: bool = True
    spin_drag: bool = True
    external_loads: bool = False
    boundary_motion: bool = False
    contact: bool = False
    fracture: bool = False
    fracture_mode: str = "nonlocal"
    beam_section: str = "circular"
    precision: str = "float64"
    integrator: str = "verlet"
    steps_per_frame: int = 100
    frames_per_chunk: int = 10
    max_speed: float = 50.0
    checkpoint: bool = False
    relaxation_damping: float = 0.0
    # --- contact settings (owned by contact.py / partition.py; see their docstrings)
    contact_capacity: int = 0
    contact_scan_capacity: int = 0
    contact_skin: float = 0.0
    contact_narrow_capacity: int = 0
    contact_clip_capacity: int = 0
    contact_wide_capacity: int = 0
    contact_rebuild_steps: int = 0
    contact_narrow_precision: str = ""

    def __post_init__(self):
        for f in dataclasses.fields(self):  # a string where a switch or a number is expected is an error
            v, kind = getattr(self, f.name), type(f.default)
            if kind is bool and not isinstance(v, (bool, np.bool_)):
                raise ConfigError(f"config.{f.name} = {v!r}: expected true or false")
            if kind is int and (isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer))):
                raise ConfigError(f"config.{f.name} = {v!r}: expected an integer")
            if kind is float and (isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer,
                                                                                         np.floating))):
                raise ConfigError(f"config.{f.name} = {v!r}: expected a number")
            if kind is float and not np.isfinite(v):
                raise ConfigError(f"config.{f.name} = {v!r}: must be finite")
            if f.name.startswith("contact_") and kind in (int, float) and v < 0:
                raise ConfigError(f"config.{f.name} = {v!r}: must be >= 0 (0: chosen from the scene)")
        if self.precision not in PRECISIONS:
            raise ConfigError(f"config.precision = {self.precision!r}: expected one of {PRECISIONS}")
        if self.contact_narrow_precision not in ("",) + PRECISIONS:
            raise ConfigError(f"config.contact_narrow_precision = {self.contact_narrow_precision!r}: expected "
                              f"one of {PRECISIONS}, or '' (the run's precision)")
        if self.precision == "float32" and self.contact_narrow_precision == "float64":
            raise ConfigError("config.contact_narrow_precision = 'float64' in a float32 run: the narrow phase "
                              "cannot be more precise than the positions it reads; use '' or 'float32'")
        if self.integrator not in INTEGRATORS:
            raise ConfigError(f"config.integrator = {self.integrator!r}: expected one of {INTEGRATORS}")
        if self.fracture_mode not in FRACTURE_MODES:
            raise ConfigError(f"config.fracture_mode = {self.fracture_mode!r}: expected one of {FRACTURE_MODES}")
        if self.beam_section not in BEAM_SECTIONS:
            raise ConfigError(f"config.beam_section = {self.beam_section!r}: expected one of {BEAM_SECTIONS}")
        for name in ("steps_per_frame", "frames_per_chunk"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ConfigError(f"config.{name} = {v!r}: must be an integer >= 1")
        if not self.relaxation_damping >= 0:
            raise ConfigError(f"config.relaxation_damping = {self.relaxation_damping!r}: must be >= 0 [1/s]")
        if not self.max_speed > 0:
            raise ConfigError(f"config.max_speed = {self.max_speed!r}: must be > 0 [m/s]")
        if self.precision == "float64" and not _x64_enabled():
            raise ConfigError(
                "config.precision = 'float64' but JAX runs in 32-bit mode; call "
                "jax.config.update('jax_enable_x64', True) in your application first "
                "(the library never changes global JAX state), or use precision='float32'"
            )

    @property
    def dtype(self):
        return jnp.float64 if self.precision == "float64" else jnp.float32

    @property
    def narrow_dtype(self):
        """The dtype of the contact narrow phase (``contact_narrow_precision``, else ``dtype``)."""
        if self.contact_narrow_precision == "float32":
            return jnp.float32
        return self.dtype

    def replace(self, **kw) -> "Config":
        unknown = set(kw) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise ConfigError(f"config: unknown field(s) {sorted(unknown)}")
        return dataclasses.replace(self, **kw)

    @classmethod
    def for_scene(cls, scene, forcing=None, **overrides) -> "Config":
        """The terms this scene and forcing need, then ``overrides``.

        * ``bonds`` is on iff the scene has at least one real bond;
        * ``wind`` is on iff the forcing has a wind field (not ``none``);
        * ``ocean_drag`` and ``spin_drag`` are on unless the scene has no free particle;
        * ``external_loads`` / ``boundary_motion`` iff the forcing carries them;
        * ``contact`` iff unbonded pairs can meet: fracture is on, or the bond graph of the real
          particles has more than one connected component (:func:`scene_needs_contact`);
        * ``precision`` defaults to float64 if x64 is enabled, else float32.
        """
        has_free = bool(np.any(np.asarray(scene.active) & ~np.asarray(scene.fixed)))
        fracture = bool(overrides.get("fracture", False))
        auto = dict(
            bonds=bool(np.any(np.asarray(scene.bond_active))),
            wind=forcing is not None and forcing.wind.kind != "none",
            ocean_drag=has_free,
            spin_drag=has_free,
            external_loads=forcing is not None and forcing.has_external_loads,
            boundary_motion=forcing is not None and forcing.boundary_velocity is not None,
            contact=has_free and scene_needs_contact(scene, fracture),
            precision="float64" if _x64_enabled() else "float32",
        )
        auto.update(overrides)
        unknown = set(auto) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ConfigError(f"config: unknown field(s) {sorted(unknown)}")
        return cls(**auto)

    def terms(self) -> list[str]:
        """Names of the physics terms this configuration traces, in step order."""
        names = [
            ("bonds", "beam bonds"),
            ("contact", "contact"),
            ("wind", "wind drag"),
            ("ocean_drag", "ocean drag"),
            ("spin_drag", "spin drag"),
            ("external_loads", "external loads"),
            ("boundary_motion", "boundary motion"),
            ("relaxation_damping", "relaxation damping"),
            ("fracture", f"fracture ({self.fracture_mode})"),
        ]
        return [label for flag, label in names if getattr(self, flag)]

    def describe(self) -> str:
        narrow = self.contact_narrow_precision
        narrow = f" (contact overlap in {narrow})" if self.contact and narrow and narrow != self.precision else ""
        return (
            f"physics: {', '.join(self.terms()) or 'none'}; precision {self.precision}{narrow}; "
            f"integrator {self.integrator}"
        )

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)


def scene_needs_contact(scene, fracture: bool) -> bool:
    """True iff unbonded pairs can meet: ``fracture`` is on, or the bond graph of the real
    particles (fixed ones included) has more than one connected component (host)."""
    if fracture:
        return True
    active = np.asarray(scene.active, bool)
    idx = np.flatnonzero(active)
    if len(idx) < 2:
        return False
    remap = -np.ones(len(active), np.int64)
    remap[idx] = np.arange(len(idx))
    ba = np.asarray(scene.bond_active, bool)
    bi, bj = remap[np.asarray(scene.bond_i)[ba]], remap[np.asarray(scene.bond_j)[ba]]
    ok = (bi >= 0) & (bj >= 0)
    g = coo_matrix((np.ones(int(ok.sum())), (bi[ok], bj[ok])), shape=(len(idx), len(idx)))
    n_comp, _ = connected_components(g, directed=False)
    return n_comp > 1


def _x64_enabled() -> bool:
    return bool(jax.config.read("jax_enable_x64"))
