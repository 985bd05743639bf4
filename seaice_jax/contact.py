"""Contact between unbonded and broken-bond pairs: Hopkins' elastic-viscous-plastic ridging law.

West et al. (2022) section 3.3 and Table 1 (``k_np``, ``k_r``, ``mu_r``, ``zeta_r``);
``docs/model.md`` sections 4 and 12.2-12.4.  The pieces:

* broad phase (:mod:`seaice_jax.partition`) once per chunk in :func:`refresh`: the candidate
  pairs (bounding circles within the skin; with fracture on, intact bonded pairs too);
* every step, a cheap prefilter: the candidates without an intact bond whose bounding circles
  overlap now, compacted into ``narrow_capacity`` slots (``FLAG_NARROW`` if more), and on those
  only the narrow phase (:mod:`seaice_jax.overlap`): overlap area ``A``, centroid ``p``, contact
  normal ``n`` (from A = particle ``i`` into B = particle ``j``) and contact length ``L_c``, plus
  the exact rate ``dA/dt`` for the rigid motion of both particles.  Before the clip, an exact
  separating-axis test along the centre line (``overlap.slab_edges``, ``O(V + W)``) rejects
  the pairs that are provably apart (second neighbours in a bonded sheet, floes across a lead);
  the rest are clipped on the edges that meet the pair's overlap slab along the centre line (the
  same pass lists them, and the clip reuses that list; ``overlap.slab_overlap``: at most
  ``overlap.SLAB_EDGES`` per polygon, the same overlap from a ``k x k`` table instead of ``V x W``)
  in ``clip_capacity`` slots (``FLAG_CLIP`` if more), or, the few with more slab edges, on all
  edges in ``wide_capacity`` slots (``FLAG_WIDE``); a rejected pair gets the empty overlap, exactly
  what the clip returns for it;
* the normal law below, and a tangential spring capped by Coulomb friction.

Normal force (``docs/model.md`` 4.2-4.3, 12.2; per pair, ``F >= 0`` pushes ``j`` along ``+n``).
A Kelvin-Voigt element (spring ``k_e``, dashpot ``gamma``) in series with a hardening plastic slider
(ridging), all in area form::

    elastic-viscous   F = k_e A_e + gamma dA_e/dt,      A_e = A - A_0 - A_p
    ridging (slider)  F = k_r L_c + k_np A_p,           only while A_p grows

``A_p`` [m^2] is the ridged (plastic) overlap, ``A_0`` [m^2] the overlap the pair had when its
bond broke (12.2: stored and subtracted, so that the pair does not jump).  Integrated by backward
Euler as a return mapping: the elastic trial ``F_el = k_e (A - A_0 - A_p) + gamma dA/dt``; if it
exceeds the yield force ``F_y = k_r L_c + k_np A_p`` the slider moves by

    dA_p = (F_el - F_y) / (k_e + k_np + gamma / dt),    F = F_y + k_np dA_p

which is exactly the paper's / DEMSI's ridging-branch formula ``F_pl [1/(k_np dt) + (1 + k_e/k_np)
/ gamma] = F_prev/(k_np dt) + dA/dt + (k_e/gamma) A + k_e k_r L/(gamma k_np)`` with
``F_prev = k_r L + k_np A_p`` (the previous force of a pair that is ridging) -- and the switch
"ridging iff ``F_pl < F_el``, ``A_p > 0`` and ``dA_p/dt > 0``" is the same as "``F_el > F_y``".  We
differ from the DEMSI code in using the yield force of the stored ``A_p`` rather than a stored
hypothetical ridging force as ``F_prev``: ``A_p`` is then monotone while the pair is in contact
(ridged ice does not un-ridge), the law needs neither ``1/k_np`` nor ``1/gamma`` (``k_np = 0``,
``zeta_r = 0`` are fine), and the ridging work of a step is ``F dA_p / L_c``.  The force is
clamped at 0 (no adhesion).  When the polygons no longer overlap (``A = 0``) the pair forgets
``A_0``, ``A_p`` and its tangential spring.

Energy: for a face contact (constant ``L_c``) the elastic part is the potential
``k_e A_e^2 / (2 L_c)``; where ``L_c`` changes along the motion the area law is not a potential
force, and a face contact switches its stiffness ``k_e L_c`` on at once, so an undamped,
unridged collision keeps its energy only to the integrator's error at the onset (measured: KE
gains 4e-5 at ``dt`` = 0.05 x :func:`stable_dt`, 1e-2 at 0.9 x; corner contacts 5e-4 at most).
With ``zeta_r > 0`` the dashpot dissipates far more than that.

Coefficients:

* ``k_e = E_i h_i h_j / (h_i R_j + h_j R_i)`` [Pa] with ``R = sqrt(area / pi)`` (``docs/model.md``
  12.2 option (b), Subzero.jl).  Chosen because it is symmetric and smooth in both particles (no
  ``min`` kink under ``jax.grad``), independent of the contact length (option (c) makes the spring
  ``k_e L_c`` constant, i.e. the area law degenerate), equal to DEMSI's option (a) for floes of equal
  size, and it is two half-floes of stiffness ``E h / R`` in series.  Uniform thickness
  ``Params.thickness`` gives ``E h / (R_i + R_j)``, about 1.3e5 Pa for Table 1 and 1.9 km floes.
* ``gamma = zeta_r 2 sqrt(k_e L_c m_eff) / L_c`` [N s m^-2], ``m_eff = m_i m_j / (m_i + m_j)``
  (``m_eff = m_i`` against a fixed particle): ``zeta_r`` is the fraction of critical damping of the
  pair's normal mode ``k_e L_c`` (paper section 4: "multiplied by the critical damping").
* ``k_r`` [N/m], ``k_np`` [Pa], ``mu_r``, ``zeta_r``: ``Params`` (Table 1).

Tangential force (``docs/model.md`` 4.4, 12.4): a spring ``k_t = k_e L_c / (2 (1 + nu_i))`` [N/m]
(``(G/E) k_e L_c``; not DEMSI's dimensionally inconsistent ``(G/L) h``) with dashpot
``2 zeta_r sqrt(k_t m_eff)`` on the relative velocity of the two bodies at the overlap centroid
along ``t = perp(n)``; the spring displacement ``xi`` [m] is stored as a scalar along ``t``, so it
turns with the normal (DEMSI's "project and rescale" in 2D).  Coulomb: ``|F_t| <= mu_r F``; when
the trial exceeds it, ``F_t = +-mu_r F`` and ``xi = -(F_t + gamma_t v_t)/k_t``.

Both forces act at the overlap centroid ``p`` (12.3), equal and opposite on the two bodies, so
linear and angular momentum are conserved exactly (``M_i = (p - x_i) x (-F)``,
``M_j = (p - x_j) x F``).

History (``State.extra["contact"]``, a :class:`ContactHistory`): the candidate pairs and, per
pair, ``xi``, ``A_p``, ``A_0``, the bond state of the last step and the last forces, the
displacements at the last rebuild, the skin and the overflow flags.  Candidates are rebuilt at
every chunk start (:func:`refresh`); a pair that persists keeps its history (matched by
``(i, j)``).  Four static capacities (pairs ``C``, broad-phase scan, narrow-phase slots, clip slots) are
``Config`` fields, chosen from the scene when 0 (:func:`init_history`); on overflow ``run`` grows
them (``contact_buffers.grow``, ``contact_buffers.resize_history``) and redoes the chunk.  The pure ``simulate`` cannot
redo: check ``contact_buffers.overflowed(final_state)``, and size the buffers with :func:`sized_config` first
(inside its jit the scene is traced, so unsized buffers fall back to generous shape-based sizes).

Skin (the broad-phase margin): ``Config.contact_skin`` [m], or, when 0, ``SKIN_FRACTION`` x the
median bounding radius of the real particles.  Every step checks that no particle has moved more
than ``skin / 2`` relative to the others since the list was built (deviation from the midrange
of all displacements, so a uniform drift of the whole pack costs nothing); if one has, the
``FLAG_SKIN`` bit is set, ``contact_buffers.grow`` sets the skin to 3 x the largest deviation seen (at least
1.25 x the old one) and the host redoes the chunk.  So a chunk's relative motion must stay below
``skin / 2``: for speed, keep chunks short enough (``frames_per_chunk x steps_per_frame x dt x
relative speed < skin / 2``); the per-step cost grows with the skin (more candidate pairs).

Gradient policy: the candidate list and every mask (in contact, ridging, slipping, bond intact)
are hard switches; within one branch the forces are smooth functions of positions, velocities and
``Params``, and every singular operation (empty overlap, zero contact length, fixed partner) goes
through :mod:`seaice_jax.safe` so that its value and gradient are finite.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import partition, safe
from .config import scene_needs_contact  # noqa: F401  (re-exported: the contact term's own question)
from .errors import CapacityError, ConfigError
from .geometry import cross2, perp, rotate
from .integrator import critical_h
from .overlap import SLAB_EDGES, pairwise_overlap, slab_edges, slab_overlap, slab_test

# the broad phase compiled once per shape (called eagerly on the host, inlined under a trace)
_candidate_pairs = jax.jit(partition.candidate_pairs, static_argnames=("capacity", "scan_capacity"))
_scan_size = jax.jit(partition.scan_size)

SKIN_FRACTION = 0.5  # default skin / median bounding radius
# buffer sizes per particle slot when the scene is traced (no positions to measure): a dense
# Voronoi pack has about 4 candidate pairs and 17 scan entries per particle at the default skin
TRACED_PAIRS_PER_PARTICLE = 6
TRACED_SCAN_PER_PARTICLE = 24
_MIN_CAPACITY = 16
_MIN_SCAN = 64
_MIN_NARROW = 64
_MIN_CLIP = 64
_MIN_WIDE = 16


# ----------------------------------------------------------------------------- history
@dataclasses.dataclass(frozen=True)
class ContactHistory:
    """Per-pair contact history and the candidate list (``C`` pair capacity, ``N`` particles).

      pair_i, pair_j [C] int32   candidate pair (``i < j``; 0 in unused slots)
      pair_bond [C] int32        the bond joining the pair (-1: none)
      valid [C] bool             slot in use
      xi [C] m                   tangential spring displacement along ``t = perp(n)``
      ridged [C] m^2             ridged (plastic) overlap area ``A_p``
      offset [C] m^2             overlap stored when the pair's bond broke ``A_0``
      was_intact [C] bool        bond intact at the previous step (True for new bonded pairs)
      f_n [C] N, f_t [C] N       last normal / tangential force (diagnostics)
      d_ref [C, 2] m             reference offset ``x_ref[j] - x_ref[i]`` of each pair (set by the
                                 rebuild, so a step gathers only the displacements)
      reach [C] m                ``r_i + r_j``, the sum of the bounding radii (the per-step prefilter)
      u_ref [N, 2] m             displacements when the list was built (skin check)
      skin [] m                  broad-phase margin
      radius_typ [] m            median bounding radius of the real particles (sizing)
      max_dev [] m               largest relative displacement since a list was built, over the chunk
      flags [] int32             overflow bitmask (``partition.FLAG_*``) of the chunk so far
      n_pairs [] int32           most candidate pairs found by a rebuild of the chunk
      n_scan [] int32            most pairs enumerated by a rebuild of the chunk
      n_near [] int32            most pairs in the narrow phase at one step of the chunk
      n_clip [] int32            most of those not separated along their centre line and clipped on the
                                 slab's edges (``overlap.slab_overlap``) at one step
      n_wide [] int32            most of those whose slab meets more than ``overlap.SLAB_EDGES`` edges of
                                 a polygon (clipped on all edges) at one step
    The flags and counts cover the whole chunk (:func:`start_chunk` clears them, a rebuild keeps
    them): an overflow in any of a chunk's rebuild blocks reaches the host, which grows the
    buffers and redoes the chunk; the maxima size the buffers (``contact_buffers``).
    Static (pytree metadata): ``scan_capacity`` (the broad phase's enumeration buffer) and
    ``narrow_capacity`` (the per-step narrow-phase slots, <= ``C``), ``clip_capacity`` (the slots
    of the slab clip, <= ``narrow_capacity``: the narrow pairs that the separating-axis test along
    the centre line does not reject) and ``wide_capacity`` (the slots of the full clip, for the
    pairs of those with more slab edges than the slab clip lists).
    """

    pair_i: Any
    pair_j: Any
    pair_bond: Any
    valid: Any
    xi: Any
    ridged: Any
    offset: Any
    was_intact: Any
    f_n: Any
    f_t: Any
    d_ref: Any
    reach: Any
    u_ref: Any
    skin: Any
    radius_typ: Any
    max_dev: Any
    flags: Any
    n_pairs: Any
    n_scan: Any
    n_near: Any
    n_clip: Any
    n_wide: Any
    scan_capacity: int = 0
    narrow_capacity: int = 0
    clip_capacity: int = 0
    wide_capacity: int = 0

    @property
    def capacity(self) -> int:
        return int(np.shape(self.pair_i)[-1])

    def replace(self, **kw) -> "ContactHistory":
        return dataclasses.replace(self, **kw)


_META = ["scan_capacity", "narrow_capacity", "clip_capacity", "wide_capacity"]
_DATA = [f.name for f in dataclasses.fields(ContactHistory) if f.name not in _META]
jax.tree_util.register_dataclass(ContactHistory, data_fields=_DATA, meta_fields=_META)


# ----------------------------------------------------------------------------- host helpers
def _concrete(x):
    """numpy copy of ``x``, or None if it is a tracer (scene passed as a jit argument)."""
    try:
        return np.asarray(x)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


def _resolve(config, scene, dtype):
    """Host: ``(capacity, scan_capacity, narrow_capacity, clip_capacity, wide_capacity, skin, radius_typ)``
    from the Config or, for zeros, from the scene at its reference configuration."""
    for name in ("contact_capacity", "contact_scan_capacity", "contact_narrow_capacity", "contact_clip_capacity",
                 "contact_wide_capacity"):
        v = getattr(config, name)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ConfigError(f"config.{name} = {v!r}: must be an integer >= 0 (0: chosen from the scene)")
    if not (config.contact_skin >= 0 and math.isfinite(config.contact_skin)):
        raise ConfigError(f"config.contact_skin = {config.contact_skin!r}: must be >= 0 [m] (0: chosen from the scene)")
    cap, scan, narrow = int(config.contact_capacity), int(config.contact_scan_capacity), int(config.contact_narrow_capacity)
    clip, wide = int(config.contact_clip_capacity), int(config.contact_wide_capacity)
    verts, act = _concrete(scene.vertices), _concrete(scene.active)
    if verts is None or act is None:
        # traced scene (e.g. inside the jitted ``simulate``): sizes from the array shapes only
        n = int(np.shape(scene.area)[0])
        cap = cap or TRACED_PAIRS_PER_PARTICLE * n + _MIN_CAPACITY
        scan = scan or TRACED_SCAN_PER_PARTICLE * n + _MIN_SCAN
        narrow = min(narrow or cap, cap)
        r = partition.bounding_radius(jnp.asarray(scene.vertices, dtype))
        r_typ = jnp.nanmedian(jnp.where(jnp.asarray(scene.active), r, jnp.nan))
        skin = config.contact_skin if config.contact_skin > 0 else SKIN_FRACTION * r_typ
        clip = min(clip or narrow, narrow)
        return cap, scan, narrow, clip, min(wide or _default_wide(clip), clip), skin, r_typ
    r = np.sqrt(np.max(np.sum(verts.astype(np.float64) ** 2, axis=-1), axis=-1))
    act = act.astype(bool)
    r_typ = float(np.median(r[act])) if act.any() else 1.0
    skin = float(config.contact_skin) if config.contact_skin > 0 else SKIN_FRACTION * r_typ
    if cap == 0 or scan == 0 or narrow == 0:
        x_np = np.asarray(scene.x_ref, np.float64)
        bond_active = np.asarray(scene.bond_active, bool)
        with jax.ensure_compile_time_eval():
            x = jnp.asarray(x_np, dtype)
            rr = jnp.asarray(r, dtype)
            n_scan = int(_scan_size(x, rr, jnp.asarray(act), skin, jnp.asarray(np.asarray(scene.fixed, bool))))
            e = max(n_scan, 1)
            pl = _candidate_pairs(
                x, rr, jnp.asarray(act), jnp.asarray(np.asarray(scene.fixed, bool)),
                jnp.asarray(np.asarray(scene.bond_i), jnp.int32), jnp.asarray(np.asarray(scene.bond_j), jnp.int32),
                jnp.asarray(bond_active), jnp.asarray(bond_active), skin, capacity=e, scan_capacity=e,
                include_bonded=bool(config.fracture))
            pl = jax.tree_util.tree_map(np.asarray, pl)
        n_pairs = int(pl.n_pairs)
        # pairs the narrow phase would see now: no intact bond, bounding circles overlapping
        v = pl.valid & ~(pl.bond >= 0)
        dd = x_np[pl.j[v]] - x_np[pl.i[v]]
        is_near = np.sum(dd * dd, axis=1) < (r[pl.i[v]] + r[pl.j[v]]) ** 2
        n_near = int(np.sum(is_near))
        # of those, the pairs the separating-axis test cannot prove apart (the clip's load now)
        ii, jj, dn = pl.i[v][is_near], pl.j[v][is_near], dd[is_near]
        n_clip = n_wide = 0
        if len(ii):
            with jax.ensure_compile_time_eval():
                sep, ka, kb = (np.asarray(x) for x in slab_test(
                    jnp.asarray(verts[ii], dtype), jnp.asarray(dn[:, None, :] + verts[jj], dtype),
                    jnp.asarray(dn, dtype)))
            is_wide = ~sep & (np.maximum(ka, kb) > SLAB_EDGES)
            n_clip, n_wide = int(np.sum(~sep & ~is_wide)), int(np.sum(is_wide))
        scan = scan or int(math.ceil(1.5 * n_scan)) + _MIN_SCAN
        cap = cap or int(math.ceil(1.5 * n_pairs)) + _MIN_CAPACITY
        # the narrow phase runs on every one of its slots each step, so it starts small (what the
        # scene needs now) and grows on overflow as fracture frees pairs (measured on a 1,500-particle
        # bonded channel with fracture on: 3.5x faster per step than a floor of a quarter of the pairs)
        narrow = narrow or int(math.ceil(1.5 * n_near)) + _MIN_NARROW
        # the clip runs on the narrow pairs that are not separated along their centre line: at the
        # start of a run most near pairs of a bonded sheet are second neighbours, apart; in a pack of
        # floes nearly all touch
        clip = clip or int(math.ceil(1.5 * n_clip)) + _MIN_CLIP
        wide = wide or int(math.ceil(1.5 * n_wide)) + _MIN_WIDE
    narrow = min(narrow, cap)
    clip = min(clip or narrow, narrow)
    return cap, scan, narrow, clip, min(wide or _default_wide(clip), clip), skin, r_typ


def _default_wide(clip: int) -> int:
    """Full-clip slots when nothing was measured: a sixteenth of the slab-clip slots (the measured
    share of wide pairs is < 0.1% in a pressed pack and in the broken Nares ice)."""
    return max(_MIN_WIDE, clip // 16)


def sized_config(config, scene):
    """Host: ``config`` with the contact buffer sizes and skin measured on the concrete ``scene``
    (what :func:`init_history` would choose), so that a jitted run (``simulate``, where the scene
    is traced and sizes could only be guessed from array shapes) gets tight buffers."""
    if not config.contact:
        return config
    cap, scan, narrow, clip, wide, skin, _ = _resolve(
        config, scene.to_numpy() if hasattr(scene, "to_numpy") else scene, config.dtype)
    return config.replace(contact_capacity=int(cap), contact_scan_capacity=int(scan),
                          contact_narrow_capacity=int(narrow), contact_clip_capacity=int(clip),
                          contact_wide_capacity=int(wide), contact_skin=float(skin))


def _empty_history(n, capacity, scan_capacity, narrow_capacity, clip_capacity, wide_capacity, skin, radius_typ, dtype):
    c = capacity
    zf = jnp.zeros((c,), dtype)
    zi = jnp.asarray(0, jnp.int32)
    return ContactHistory(
        pair_i=jnp.zeros((c,), jnp.int32), pair_j=jnp.zeros((c,), jnp.int32),
        pair_bond=jnp.full((c,), -1, jnp.int32), valid=jnp.zeros((c,), bool),
        xi=zf, ridged=zf, offset=zf, was_intact=jnp.zeros((c,), bool), f_n=zf, f_t=zf,
        d_ref=jnp.zeros((c, 2), dtype), reach=zf, u_ref=jnp.zeros((n, 2), dtype), skin=jnp.asarray(skin, dtype), radius_typ=jnp.asarray(radius_typ, dtype),
        max_dev=jnp.asarray(0.0, dtype), flags=zi, n_pairs=zi, n_scan=zi, n_near=zi, n_clip=zi, n_wide=zi,
        scan_capacity=int(scan_capacity), narrow_capacity=int(narrow_capacity), clip_capacity=int(clip_capacity),
        wide_capacity=int(wide_capacity),
    )


def init_history(config, scene, dtype) -> ContactHistory:
    """The contact history at the start of a run (``State.extra["contact"]``).

    Capacities: ``Config.contact_capacity`` (pairs), ``contact_scan_capacity`` (broad-phase
    enumeration) and ``contact_narrow_capacity`` (per-step narrow phase), each chosen when 0 as
    1.5 x what the scene needs at its reference configuration plus a margin (16 pairs, 64 scan
    slots, 64 narrow-phase slots; the narrow phase then doubles on overflow as fracture frees pairs,
    each growth a recompilation); the skin as in the module docstring.  When the scene
    is traced (the jitted ``simulate``) nothing can be measured: the sizes are then
    ``TRACED_PAIRS_PER_PARTICLE`` / ``TRACED_SCAN_PER_PARTICLE`` per particle slot (generous for a
    dense pack, wasteful for a dilute one; :func:`sized_config` measures them first).  The candidate
    list is built at the reference configuration (``u = 0``, ``theta = 0``, every bond intact), so
    the forces of the first step are right; :func:`refresh` rebuilds it at every chunk start.

    Args:
      config: the run's Config; scene: device or host scene; dtype: floating dtype of the state.
    """
    cap, scan, narrow, clip, wide, skin, r_typ = _resolve(config, scene, dtype)
    n = int(np.shape(scene.area)[0])
    h = _empty_history(n, cap, scan, narrow, clip, wide, skin, r_typ, dtype)
    x = jnp.asarray(scene.x_ref, dtype)
    radius = partition.bounding_radius(jnp.asarray(scene.vertices, dtype))
    intact = jnp.asarray(scene.bond_active).astype(bool)
    pl = _candidate_pairs(
        x, radius, jnp.asarray(scene.active).astype(bool), jnp.asarray(scene.fixed).astype(bool),
        jnp.asarray(scene.bond_i, jnp.int32), jnp.asarray(scene.bond_j, jnp.int32), intact, intact,
        h.skin, capacity=cap, scan_capacity=scan, include_bonded=bool(config.fracture))
    d_ref, reach = pair_statics(scene, pl.i, pl.j, dtype)
    return h.replace(pair_i=pl.i, pair_j=pl.j, pair_bond=pl.bond, valid=pl.valid,
                     was_intact=pl.valid & (pl.bond >= 0), flags=pl.flags, n_pairs=pl.n_pairs, n_scan=pl.n_scan,
                     d_ref=d_ref, reach=reach)


def pair_statics(scene, pair_i, pair_j, dtype=None):
    """Per-candidate constants of a pair list: the reference offset ``x_ref[j] - x_ref[i]``
    ``[..., C, 2]`` [m] (with the float32 low part of ``state.Scene``) and ``r_i + r_j`` ``[..., C]``
    [m].  Computed once per rebuild, so that a step gathers only the displacements."""
    x_ref = jnp.asarray(scene.x_ref, dtype)
    d = x_ref[pair_j] - x_ref[pair_i]
    if getattr(scene, "x_ref_lo", None) is not None:
        lo = jnp.asarray(scene.x_ref_lo, dtype)
        d = d + (lo[pair_j] - lo[pair_i])
    r = partition.bounding_radius(jnp.asarray(scene.vertices, dtype))
    return d, r[pair_i] + r[pair_j]


# ----------------------------------------------------------------------------- chunk start
def refresh(config, ctx, state):
    """Rebuild the candidate pairs at the current configuration (inside jit, once per chunk).

    Pairs that were candidates before keep their history (matched by ``(i, j)``); new pairs start
    with none, and a new pair joined by a bond starts with ``was_intact = True``, so that if its
    bond is already broken the first step stores its overlap as ``A_0`` (no jump).  The skin
    check restarts from the current displacements and the flags from the broad phase's.
    """
    h = state.extra["contact"]
    sc = ctx.scene
    x = sc.x_ref + state.u
    pl = partition.candidate_pairs(
        x, partition.bounding_radius(sc.vertices), sc.active, sc.fixed, sc.bond_i, sc.bond_j,
        sc.bond_active, state.bond_intact, h.skin, capacity=h.capacity, scan_capacity=h.scan_capacity,
        include_bonded=bool(config.fracture))
    old = partition.match_pairs(h.pair_i, h.pair_j, h.valid, pl.i, pl.j, pl.valid)
    keep = old >= 0
    src = jnp.maximum(old, 0)

    def carry(a, fresh):
        return jnp.where(keep, a[src], fresh)

    zf = jnp.zeros_like(h.xi)
    d_ref, reach = pair_statics(sc, pl.i, pl.j)
    new = h.replace(
        pair_i=pl.i, pair_j=pl.j, pair_bond=pl.bond, valid=pl.valid, d_ref=d_ref, reach=reach,
        xi=carry(h.xi, zf), ridged=carry(h.ridged, zf), offset=carry(h.offset, zf),
        was_intact=carry(h.was_intact, pl.valid & (pl.bond >= 0)), f_n=carry(h.f_n, zf), f_t=carry(h.f_t, zf),
        u_ref=jax.lax.stop_gradient(state.u),
        # an overflow of an earlier block of the chunk stays flagged (the host redoes the chunk)
        flags=(h.flags | pl.flags).astype(jnp.int32), n_pairs=jnp.maximum(h.n_pairs, pl.n_pairs),
        n_scan=jnp.maximum(h.n_scan, pl.n_scan),
    )
    return state.replace(extra={**state.extra, "contact": new})


def start_chunk(state):
    """The state with the contact history's flags and counts cleared (at the start of a chunk,
    inside jit: they then cover that chunk only, see :class:`ContactHistory`)."""
    h = state.extra["contact"]
    zi = jnp.zeros_like(h.flags)
    new = h.replace(max_dev=jnp.zeros_like(h.max_dev), flags=zi, n_pairs=zi, n_scan=zi, n_near=zi, n_clip=zi,
                    n_wide=zi)
    return state.replace(extra={**state.extra, "contact": new})


# ----------------------------------------------------------------------------- the law
def elastic_stiffness(params, scene, i, j):
    """``k_e = E_i h_i h_j / (h_i R_j + h_j R_i)`` [Pa] of pairs ``(i, j)`` (``R = sqrt(A/pi)``)."""
    h = params.thickness
    ri, rj = scene.radius[i], scene.radius[j]
    return safe.divide(params.E_i * h * h, h * rj + h * ri)


def _clipped_overlap(h, in_use, va, vb, d):
    """:func:`~seaice_jax.overlap.pairwise_overlap` of the ``K`` narrow-phase slots, computed only
    for the pairs the exact separating-axis test along the centre line ``d`` cannot reject: on the
    edges that meet the pair's overlap slab (``overlap.slab_overlap``, ``SLAB_EDGES`` per polygon,
    compacted into ``h.clip_capacity`` slots), or on all edges for the few pairs with more slab
    edges (``h.wide_capacity`` slots).  A rejected pair gets the empty overlap (all zeros, exactly
    what the clip returns for it).  Returns ``(Overlap [K], n_clip, n_wide)``."""
    k = in_use.shape[0]
    separated, keep_a, keep_b, size = slab_edges(va, vb, d)  # once per slot; the clip reuses them
    count_a, count_b = jnp.sum(keep_a, axis=1, dtype=jnp.int32), jnp.sum(keep_b, axis=1, dtype=jnp.int32)
    maybe = in_use & ~separated
    wide = maybe & (jnp.maximum(count_a, count_b) > SLAB_EDGES)

    def compact(mask, slots):
        csum = jnp.cumsum(mask.astype(jnp.int32))
        sel = jnp.searchsorted(csum, jnp.arange(1, slots + 1, dtype=jnp.int32), side="left").astype(jnp.int32)
        return sel, jnp.minimum(sel, k - 1), csum[-1]

    sel, q, n_clip = compact(maybe & ~wide, h.clip_capacity)
    ov = slab_overlap(va[q], vb[q], d[q], jnp.zeros_like(d[q]), d[q], keep=(keep_a[q], keep_b[q], size[q]))
    sel_w, q_w, n_wide = compact(wide, h.wide_capacity)
    ov_w = pairwise_overlap(va[q_w], vb[q_w], jnp.zeros_like(d[q_w]), d[q_w])

    def back(x, x_w):  # the two slot sets are disjoint; unused slots (sel = K) are dropped
        return jnp.zeros((k,) + x.shape[1:], x.dtype).at[sel].set(x, mode="drop").at[sel_w].set(x_w, mode="drop")

    return jax.tree_util.tree_map(back, ov, ov_w), n_clip, n_wide


def pair_loads(config, ctx, u, theta, vel, omega, bond_intact, history: ContactHistory, dt):
    """Contact geometry and forces of the pairs in contact, and the advanced history.

    The narrow phase runs only on the **live** candidate pairs (no intact bond) whose bounding
    circles overlap at this step (``docs/model.md`` 10.5), compacted into the
    ``history.narrow_capacity`` slots of the returned arrays; the others have no overlap, so their
    history is reset as for separated pairs.  More such pairs than slots sets ``FLAG_NARROW``.

    Args:
      config: Config; ctx: :class:`~seaice_jax.step.Context`.
      u ``[N, 2]`` m, theta ``[N]`` rad, vel ``[N, 2]`` m/s, omega ``[N]`` rad/s.
      bond_intact: ``[B]`` bool; history: :class:`ContactHistory`; dt: [] s.

    Returns:
      ``(pairs, history)`` with ``pairs`` a dict of ``[K]``-leading arrays (``K`` narrow slots):
      ``pair`` (index into the candidate list; ``C`` in unused slots), ``i``, ``j``, ``in_use``
      bool, ``area`` m^2, ``elastic_area`` m^2 (``A - A_0 - A_p``), ``length`` m, ``normal [K, 2]``,
      ``point [K, 2]`` m (overlap centroid relative to particle i), ``area_rate`` m^2/s, ``k_e``
      Pa, ``f_n`` N, ``f_t`` N, ``force [K, 2]`` N (on j; i gets the opposite), ``moment_i``,
      ``moment_j`` N m, ``ridging`` bool, ``slipping`` bool, ``d_ridged`` m^2 (ridged this step).
      The history holds the per-candidate values (``[C]``).
    """
    p, sc = ctx.params, ctx.scene
    h = history
    dtype = u.dtype
    c = h.capacity
    valid = h.valid
    if sc.bond_i.shape[0]:
        intact = (h.pair_bond >= 0) & bond_intact[jnp.maximum(h.pair_bond, 0)]
    else:
        intact = jnp.zeros_like(valid)
    live = valid & ~intact

    # --- per-step prefilter: live pairs whose bounding circles overlap, compacted into K slots
    i_c, j_c = h.pair_i, h.pair_j
    d_c = h.d_ref + (u[j_c] - u[i_c])  # [C, 2] x_j - x_i (d_ref: set by the rebuild, pair_statics)
    reach = h.reach
    near = live & (jnp.sum(jax.lax.stop_gradient(d_c) ** 2, axis=-1) < reach * reach)
    k_cap = h.narrow_capacity
    csum = jnp.cumsum(near.astype(jnp.int32))
    n_near = csum[-1]
    # slot k holds the (k+1)-th near pair: K binary searches, not a scatter of all C candidates
    sel = jnp.searchsorted(csum, jnp.arange(1, k_cap + 1, dtype=jnp.int32), side="left").astype(jnp.int32)
    in_use = sel < c
    q = jnp.minimum(sel, c - 1)  # safe gather index
    i, j, d = i_c[q], j_c[q], d_c[q]

    # --- narrow phase in the frame of particle i, on coordinates of the pair's size: in
    # ``config.narrow_dtype`` (float32 in a float64 run: ~1e-7 of the pair's size), back in ``dtype``
    nd = config.narrow_dtype
    va = rotate(sc.vertices[i], theta[i][:, None])
    vb = d[:, None, :] + rotate(sc.vertices[j], theta[j][:, None])
    ov, n_clip, n_wide = _clipped_overlap(h, in_use, va.astype(nd), vb.astype(nd), d.astype(nd))
    ov = jax.tree_util.tree_map(lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x, ov)
    area = jnp.where(in_use, ov.area, 0.0)
    length = ov.length
    n_c = jnp.where((length > 0)[:, None], ov.normal, safe.unit(d)[0])
    area_rate = (jnp.sum(ov.dA_dxa * vel[i], axis=-1) + jnp.sum(ov.dA_dxb * vel[j], axis=-1)
                 + ov.dA_dtha * omega[i] + ov.dA_dthb * omega[j])  # exact dA/dt (overlap.py)

    # --- history: bond break (12.2) and separation
    newly_broken = in_use & h.was_intact[q]  # a near pair is live: its bond (if any) is broken
    offset = jnp.where(newly_broken, area, h.offset[q])
    ridged = jnp.where(newly_broken, 0.0, h.ridged[q])
    xi = jnp.where(newly_broken, 0.0, h.xi[q])
    apart = area <= 0
    offset = jnp.where(apart, 0.0, offset)
    ridged = jnp.where(apart, 0.0, ridged)
    xi = jnp.where(apart, 0.0, xi)

    # --- normal force: Kelvin-Voigt spring-dashpot in series with the ridging slider (4.2, 12.2)
    k_e = elastic_stiffness(p, sc, i, j)
    m_eff = safe.reciprocal(ctx.inv_mass[i] + ctx.inv_mass[j])
    gamma = 2.0 * p.zeta_r * safe.sqrt(k_e * m_eff) * safe.divide(1.0, safe.sqrt(length))  # N s/m^2
    a_e = area - offset - ridged
    touching = in_use & (a_e > 0)
    f_el = k_e * a_e + gamma * area_rate
    f_y = p.k_r * length + p.k_np * ridged
    ridging = touching & (f_el > f_y)
    d_ridged = jnp.where(ridging, safe.divide(f_el - f_y, k_e + p.k_np + gamma / dt), 0.0)
    f_n = jnp.where(ridging, f_y + p.k_np * d_ridged, f_el)
    f_n = jnp.where(touching, jnp.maximum(f_n, 0.0), 0.0)
    ridged = ridged + d_ridged

    # --- tangential spring with the Coulomb cap (4.4, 12.4), at the overlap centroid
    t_c = perp(n_c)
    r_i = ov.centroid
    r_j = ov.centroid - d
    v_rel = (vel[j] + omega[j][:, None] * perp(r_j)) - (vel[i] + omega[i][:, None] * perp(r_i))
    v_t = jnp.sum(v_rel * t_c, axis=-1)
    k_t = k_e * length / (2.0 * (1.0 + p.nu_i))
    g_t = 2.0 * p.zeta_r * safe.sqrt(k_t * m_eff)
    xi = xi + v_t * dt
    ft_trial = -(k_t * xi + g_t * v_t)
    cap = p.mu_r * f_n
    f_t = jnp.clip(ft_trial, -cap, cap)
    slipping = jnp.abs(ft_trial) > cap
    xi = jnp.where(slipping, safe.divide(-(f_t + g_t * v_t), k_t), xi)
    carrying = f_n > 0
    xi = jnp.where(carrying, xi, 0.0)
    f_t = jnp.where(carrying, f_t, 0.0)
    slipping = slipping & carrying

    force = f_n[:, None] * n_c + f_t[:, None] * t_c  # on j
    moment_i = cross2(r_i, -force)
    moment_j = cross2(r_j, force)

    # --- history of every candidate: pairs not in contact now have none (intact bonds: none yet)
    def back(x):
        return jnp.zeros((c,), x.dtype).at[sel].set(x, mode="drop")

    new = h.replace(xi=back(xi), ridged=back(ridged), offset=back(offset), f_n=back(f_n), f_t=back(f_t),
                    was_intact=valid & intact)
    # --- skin check: relative displacement since the list was built (module docstring)
    shift = jax.lax.stop_gradient(u - h.u_ref)
    act = sc.active[:, None]
    big = jnp.asarray(jnp.finfo(dtype).max, dtype)
    lo = jnp.min(jnp.where(act, shift, big), axis=0)
    hi = jnp.max(jnp.where(act, shift, -big), axis=0)
    mid = jnp.where(jnp.any(sc.active), 0.5 * (lo + hi), 0.0)
    dev = jnp.sqrt(jnp.max(jnp.where(sc.active, jnp.sum((shift - mid[None, :]) ** 2, axis=-1), 0.0)))
    flags = (h.flags | jnp.where(dev > 0.5 * h.skin, partition.FLAG_SKIN, 0)
             | jnp.where(n_near > k_cap, partition.FLAG_NARROW, 0)
             | jnp.where(n_clip > h.clip_capacity, partition.FLAG_CLIP, 0)
             | jnp.where(n_wide > h.wide_capacity, partition.FLAG_WIDE, 0)).astype(jnp.int32)
    new = new.replace(max_dev=jnp.maximum(h.max_dev, dev), flags=flags,
                      n_near=jnp.maximum(h.n_near, n_near.astype(jnp.int32)),
                      n_clip=jnp.maximum(h.n_clip, n_clip.astype(jnp.int32)),
                      n_wide=jnp.maximum(h.n_wide, n_wide.astype(jnp.int32)))
    pairs = {
        "pair": sel, "i": i, "j": j, "in_use": in_use, "area": area, "elastic_area": a_e, "length": length,
        "normal": n_c, "point": r_i, "area_rate": area_rate, "k_e": k_e, "f_n": f_n, "f_t": f_t, "force": force,
        "moment_i": moment_i, "moment_j": moment_j, "ridging": ridging, "slipping": slipping, "d_ridged": d_ridged,
    }
    return pairs, new


def contact_loads(config, ctx, u, theta, vel, omega, bond_intact, history, dt):
    """Contact forces ``[N, 2]`` [N] and moments ``[N]`` [N m] on every particle, and the history.

    Called by ``step.loads`` every step (see :func:`pair_loads` for the arguments).
    """
    pairs, new = pair_loads(config, ctx, u, theta, vel, omega, bond_intact, history, dt)
    n = u.shape[0]
    i, j = pairs["i"], pairs["j"]  # unused slots carry zero force
    f = pairs["force"]
    force = jax.ops.segment_sum(f, j, n) - jax.ops.segment_sum(f, i, n)
    moment = jax.ops.segment_sum(pairs["moment_i"], i, n) + jax.ops.segment_sum(pairs["moment_j"], j, n)
    return force, moment, new


def stable_dt(params, scene, config) -> float:
    """Host: the largest stable timestep [s] from the contact stiffness.

    Per free particle ``p`` the fastest contact modes are bounded with the largest possible
    contact length ``L = 2 r_p`` (the chord lies in both polygons), the stiffest partner
    (``k_e`` with the smaller of ``R_p`` and the smallest real radius) and the lightest free
    partner (``1/m_eff <= 1/m_p + 1/m_min``):

      normal       w^2 = k_e L / m*,   1/m* = 1/m_p + r_p^2/I_p + 1/m_min + r_min^2/I_min
                   (the force acts at the overlap centroid, up to ``r`` off the centre line)
      tangential   w^2 = k_t / m*,     k_t = k_e L / (2 (1 + nu))
      face rocking w^2 = k_e L^3 / 12 (1/I_p + 1/I_min)    (the rotational stiffness of an overlap
                                                              strip)

    and ``dt = critical_h(zeta_r) / w_max`` (the same stability rule as
    :func:`seaice_jax.timestep.critical_h`).  A particle pressed by several neighbours has faster
    modes (about ``sqrt(Z / 2)`` for ``Z`` contacts); ``run`` takes half the estimate by default.
    """

    active = np.asarray(scene.active, bool)
    free = active & ~np.asarray(scene.fixed, bool)
    if not free.any():
        return math.inf
    rho, h = float(params.rho_i), float(params.thickness)
    E, nu, zeta = float(params.E_i), float(params.nu_i), float(params.zeta_r)
    area = np.asarray(scene.area, np.float64)
    J = np.asarray(scene.second_moment, np.float64)
    R = np.asarray(scene.radius, np.float64)
    rb = np.sqrt(np.max(np.sum(np.asarray(scene.vertices, np.float64) ** 2, axis=-1), axis=-1))
    m, I = rho * h * area, rho * h * J
    R_min = float(np.min(R[active]))
    mf, If, Rf, rbf = m[free], I[free], R[free], rb[free]
    # the lightest possible partner: another free particle, or none (fixed partners do not move)
    two_free = int(free.sum()) >= 2
    inv_m_min = float(np.max(1.0 / mf)) if two_free else 0.0
    inv_I_min = float(np.max(1.0 / If)) if two_free else 0.0
    rb_light = float(rbf[np.argmin(mf)])
    k_e = E * h / (Rf + np.minimum(Rf, R_min))
    L = 2.0 * rbf
    k_n = k_e * L
    k_t = k_n / (2.0 * (1.0 + nu))
    # inverse mass of the pair at a contact point with lever arm up to r (translation + rotation)
    inv_m = 1.0 / mf + rbf**2 / If + inv_m_min + rb_light**2 * inv_I_min
    w2 = np.maximum.reduce([
        k_n * inv_m,  # normal (a corner contact off the centre line also turns the floes)
        k_t * inv_m,  # tangential
        k_e * L**3 / 12.0 * (1.0 / If + inv_I_min),  # face rocking
    ])
    w = math.sqrt(float(np.max(w2)))
    return critical_h(zeta) / w if w > 0 else math.inf
