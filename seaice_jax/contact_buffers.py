"""Contact buffers on the host, apart from the contact law: check, grow, reallocate, restore.

After jax-md's neighbour-list pattern: the buffers (candidate pairs, broad-phase scan, narrow-phase,
clip and full-clip slots, and the skin) are static shapes of the compiled program, allocated by
``contact.init_history`` (sized on the scene by ``contact.sized_config``) and refreshed inside jit
by ``contact.refresh``; the jitted code only *flags* an overflow (``ContactHistory.flags``).  Here,
between chunks, the host driver asks :func:`overflowed`, computes larger sizes with :func:`grow`
(the largest need over the members of an ensemble), reallocates the history with
:func:`resize_history` (pairs and their history kept) and redoes the chunk; :func:`restored_history`
rebuilds the history of a restart frame from the entries stored in a run's output.
"""

from __future__ import annotations

import math
import sys

import jax.numpy as jnp
import numpy as np

from . import partition
from .contact import _MIN_CLIP, _MIN_NARROW, _MIN_WIDE, ContactHistory, _default_wide, init_history, pair_statics
from .errors import CapacityError, ConfigError


def _history(state) -> ContactHistory | None:
    return state.extra.get("contact") if state.extra else None


def overflowed(state) -> bool:
    """Host, after a chunk: did any contact buffer overflow or the skin get exceeded?"""
    h = _history(state)
    return h is not None and bool(np.any(np.asarray(h.flags) != 0))


def describe_flags(flags: int) -> str:
    return ", ".join(name for bit, name in partition.FLAG_NAMES.items() if flags & bit) or "none"


def grow(config, state):
    """Host: a Config with larger contact buffers / skin after :func:`overflowed` (the chunk is then
    redone from its saved start, after :func:`resize_history`).

    Pair / scan overflow: 1.5 x the size that was needed (at least 2 x the old capacity).  The
    per-step slot buffers (narrow phase, slab clip, full clip) that overflowed: :func:`slot_target`
    of the need (1.5 x + a margin; the narrow phase at most the pair capacity, the clip at most the
    narrow phase) -- every slot costs time at every step, so they get no more room than that, and
    :func:`right_size` shrinks them again when the need falls.  Skin exceeded: 3 x the largest
    relative displacement seen in the chunk (at least 1.25 x the old skin), and the pair and scan
    capacities scaled by the growth of the cell area ``((2r + s') / (2r + s))^2``.

    Raises:
      CapacityError: if the grid itself is too large (particles spread over more than 2^31 cells).
    """
    h = _history(state)
    return _grown(config, h, int(np.bitwise_or.reduce(np.asarray(h.flags).ravel())), "exceeded")


def _grown(config, h, flags, what, double=True):
    """:func:`grow`'s sizes for the buffers named by ``flags`` (``partition.FLAG_*`` bits).  With
    ``double=False`` (:func:`ahead`: nothing overflowed, so the need is known) the pair and scan
    buffers grow to 1.5 x their need instead of at least doubling: every candidate pair costs a
    little at every step (the per-step prefilter runs over all of them)."""
    if flags & partition.FLAG_GRID:
        raise CapacityError(
            "contact broad phase: the particles are spread over more than 2^31 grid cells (cell size "
            f"2 x largest bounding radius + skin = {float(np.max(h.skin)):.4g} m skin); the scene is too dilute "
            "for one grid -- check for runaway particles")
    cap, scan, narrow = h.capacity, h.scan_capacity, h.narrow_capacity
    skin = float(np.max(np.asarray(h.skin)))
    n_pairs, n_scan = int(np.max(np.asarray(h.n_pairs))), int(np.max(np.asarray(h.n_scan)))
    n_near = int(np.max(np.asarray(h.n_near)))
    n_clip = int(np.max(np.asarray(h.n_clip)))
    n_wide = int(np.max(np.asarray(h.n_wide)))
    clip, wide = h.clip_capacity, h.wide_capacity
    r = float(np.max(np.asarray(h.radius_typ)))
    new_cap, new_scan, new_narrow, new_skin = cap, scan, narrow, skin
    at_least = 2 if double else 1
    if flags & partition.FLAG_SCAN:
        new_scan = max(at_least * scan, int(math.ceil(1.5 * n_scan)))
        new_cap = max(new_cap, int(math.ceil(1.5 * n_pairs * n_scan / max(scan, 1))))
    if flags & partition.FLAG_PAIRS:
        new_cap = max(new_cap, at_least * cap, int(math.ceil(1.5 * n_pairs)))
    if flags & partition.FLAG_SKIN:
        max_dev = float(np.max(np.asarray(h.max_dev)))
        new_skin = max(1.25 * skin, 3.0 * max_dev)
        g = ((2 * r + new_skin) / (2 * r + skin)) ** 2
        new_cap, new_scan = int(math.ceil(new_cap * g)), int(math.ceil(new_scan * g))
    if flags & partition.FLAG_NARROW:
        new_narrow = max(narrow + 1, slot_target(n_near, _MIN_NARROW))
    new_narrow = min(new_narrow, new_cap)
    new_clip = clip
    if flags & partition.FLAG_CLIP:
        new_clip = max(clip + 1, slot_target(n_clip, _MIN_CLIP))
    new_clip = min(new_clip, new_narrow)
    new_wide = wide
    if flags & partition.FLAG_WIDE:
        new_wide = max(wide + 1, slot_target(n_wide, _MIN_WIDE))
    new_wide = min(new_wide, new_clip)
    print(f"seaice_jax: contact: {describe_flags(flags)} {what} -> pair capacity {cap} -> {new_cap}, "
          f"scan capacity {scan} -> {new_scan}, narrow-phase capacity {narrow} -> {new_narrow}, "
          f"clip capacity {clip} -> {new_clip}, full-clip capacity {wide} -> {new_wide}, "
          f"skin {skin:.4g} -> {new_skin:.4g} m", file=sys.stderr)
    return config.replace(contact_capacity=new_cap, contact_scan_capacity=new_scan,
                          contact_narrow_capacity=new_narrow, contact_clip_capacity=new_clip,
                          contact_wide_capacity=new_wide, contact_skin=float(new_skin))


def slot_target(need: int, margin: int) -> int:
    """Slots for a per-step buffer that needed ``need`` at most: ``1.5 need + margin``, as
    ``contact.sized_config`` sizes them on the scene."""
    return int(math.ceil(1.5 * need)) + margin


#: a slot buffer larger than this times :func:`slot_target` of its chunk's need is shrunk to it
SHRINK_ABOVE = 1.5

#: a buffer whose chunk needed more than this fraction of it (the skin: of the displacement that
#: trips it, half the skin) is grown after that chunk, before it overflows (:func:`ahead`)
AHEAD_FRACTION = 0.8


def ahead(config, state, fraction: float = AHEAD_FRACTION):
    """Host, after a chunk that did not overflow: a Config with the contact buffers that came
    within ``fraction`` of overflowing grown as :func:`grow` grows them after an overflow, or None.

    A growth after an overflow costs a recompile and the whole chunk again (on the Nares ice after
    break-up, one hourly chunk: 450-860 s of this 2-core CPU, and the needs rise with the broken
    ice, so the runs of ``experiments/nares`` overflowed 9 times in 42 h); growing ahead costs the
    recompile only.  Needs are the most at one step of the chunk over the members of an ensemble.
    """
    h = _history(state)
    if h is None:
        return None
    top = lambda x: float(np.max(np.asarray(x)))  # noqa: E731
    near = 0
    for bit, need, cap in ((partition.FLAG_PAIRS, h.n_pairs, h.capacity),
                           (partition.FLAG_SCAN, h.n_scan, h.scan_capacity),
                           (partition.FLAG_NARROW, h.n_near, h.narrow_capacity),
                           (partition.FLAG_CLIP, h.n_clip, h.clip_capacity),
                           (partition.FLAG_WIDE, h.n_wide, h.wide_capacity)):
        if top(need) > fraction * cap:
            near |= bit
    if top(h.max_dev) > fraction * 0.5 * top(h.skin):
        near |= partition.FLAG_SKIN
    if not near:
        return None
    new = _grown(config, h, near, f"above {fraction:g} of its room", double=False)
    keys = ("contact_capacity", "contact_scan_capacity", "contact_narrow_capacity", "contact_clip_capacity",
            "contact_wide_capacity")
    same = all(int(getattr(new, k)) == int(c) for k, c in zip(keys, (h.capacity, h.scan_capacity, h.narrow_capacity,
                                                                       h.clip_capacity, h.wide_capacity)))
    return None if same and float(new.contact_skin) == top(h.skin) else new


def right_size(config, state):
    """Host, after a chunk that did not overflow: a Config with the per-step slot buffers (narrow
    phase, slab clip, full clip) shrunk to :func:`slot_target` of the chunk's need where they hold
    more than :data:`SHRINK_ABOVE` times that, or None where nothing changes.

    Every slot is worked on at every step whether a pair fills it or not (on the Nares ice at 72 h,
    40,368 narrow-phase slots for 11,410 pairs: 38.5 ms per step, against 24.4 ms with 17,152 slots;
    ``benchmarks/RESULTS.md``), and growth (:func:`grow`) sizes to the need of the chunk that
    overflowed, so a buffer stays too large after the ice it was grown for has moved apart.  The
    state's history is then reallocated with :func:`resize_history` and the chunk recompiled (the
    slots are per-step temporaries: no pair's history changes).  The pair and scan buffers of the
    broad phase are left as they are.  The needs are the most at one step of the chunk over the
    members of an ensemble."""
    h = _history(state)
    if h is None:
        return None
    narrow, clip, wide = h.narrow_capacity, h.clip_capacity, h.wide_capacity
    need = {k: int(np.max(np.asarray(getattr(h, k)))) for k in ("n_near", "n_clip", "n_wide")}

    def fit(cap, n, margin):
        t = slot_target(n, margin)
        return t if cap > SHRINK_ABOVE * t else cap

    new_narrow = min(fit(narrow, need["n_near"], _MIN_NARROW), h.capacity)
    new_clip = min(fit(clip, need["n_clip"], _MIN_CLIP), new_narrow)
    new_wide = min(fit(wide, need["n_wide"], _MIN_WIDE), new_clip)
    if (new_narrow, new_clip, new_wide) == (narrow, clip, wide):
        return None
    print(f"seaice_jax: contact: slot buffers larger than needed -> narrow-phase capacity {narrow} -> {new_narrow} "
          f"(need {need['n_near']}), clip capacity {clip} -> {new_clip} (need {need['n_clip']}), full-clip capacity "
          f"{wide} -> {new_wide} (need {need['n_wide']})", file=sys.stderr)
    return config.replace(contact_narrow_capacity=new_narrow, contact_clip_capacity=new_clip,
                          contact_wide_capacity=new_wide)


def resize_history(config, state, scene):
    """Host: ``state`` with its contact history re-allocated to ``config``'s capacities and skin
    (the pairs and their history are kept; the next :func:`refresh` rebuilds the list)."""
    h = _history(state)
    cap, scan = int(config.contact_capacity), int(config.contact_scan_capacity)
    if cap <= 0 or scan <= 0:
        raise ConfigError("resize_history: config.contact_capacity and contact_scan_capacity must be set (> 0)")
    narrow = min(int(config.contact_narrow_capacity) or cap, cap)
    clip = min(int(config.contact_clip_capacity) or narrow, narrow)
    wide = min(int(config.contact_wide_capacity) or _default_wide(clip), clip)
    old = h.capacity
    k = min(old, cap)

    def fit(a, fill):
        a = jnp.asarray(a)
        out = jnp.full(a.shape[:-1] + (cap,), fill, a.dtype)
        return out.at[..., :k].set(a[..., :k])

    skin = jnp.full_like(h.skin, config.contact_skin) if config.contact_skin > 0 else h.skin
    new = ContactHistory(
        pair_i=fit(h.pair_i, 0), pair_j=fit(h.pair_j, 0), pair_bond=fit(h.pair_bond, -1), valid=fit(h.valid, False),
        xi=fit(h.xi, 0), ridged=fit(h.ridged, 0), offset=fit(h.offset, 0), was_intact=fit(h.was_intact, False),
        f_n=fit(h.f_n, 0), f_t=fit(h.f_t, 0), d_ref=None, reach=None, u_ref=h.u_ref, skin=skin, radius_typ=h.radius_typ,
        max_dev=jnp.zeros_like(h.max_dev), flags=jnp.zeros_like(h.flags), n_pairs=h.n_pairs, n_scan=h.n_scan,
        n_near=h.n_near, n_clip=h.n_clip, n_wide=h.n_wide, scan_capacity=scan, narrow_capacity=narrow,
        clip_capacity=clip, wide_capacity=wide,
    )
    d_ref, reach = pair_statics(scene, new.pair_i, new.pair_j, jnp.asarray(h.xi).dtype)
    new = new.replace(d_ref=d_ref, reach=reach)
    return state.replace(extra={**state.extra, "contact": new})


def restored_history(config, scene, dtype, entries: dict, skin) -> ContactHistory:
    """Host: the contact history of a restart frame (``io.read_restart``): the stored pairs with
    their history in the first slots of ``config``'s capacities, the skin of that frame.  The next
    :func:`refresh` (the first thing a chunk does) rebuilds the candidate list around them, exactly
    as it would have in the run that wrote the frame: it keeps the history of a persisting pair by
    ``(i, j)``, and every other pair starts fresh, as these stored entries are the only ones whose
    history is not a fresh pair's (``io.contact_entries``)."""
    h = init_history(config, scene, dtype)
    k, cap = len(entries["pair_i"]), h.capacity
    if k > cap:
        raise CapacityError(f"restart: {k} contact pairs with history, but config.contact_capacity = {cap}")

    def put(a, values):
        return jnp.asarray(a).at[:k].set(jnp.asarray(values, jnp.asarray(a).dtype))

    zf, zb = jnp.zeros((cap,), dtype), jnp.zeros((cap,), bool)
    new = h.replace(
        pair_i=put(jnp.zeros((cap,), jnp.int32), entries["pair_i"]), pair_j=put(jnp.zeros((cap,), jnp.int32), entries["pair_j"]),
        pair_bond=put(jnp.full((cap,), -1, jnp.int32), entries["pair_bond"]), valid=put(zb, np.ones(k, bool)),
        xi=put(zf, entries["xi"]), ridged=put(zf, entries["ridged"]), offset=put(zf, entries["offset"]),
        was_intact=put(zb, np.asarray(entries["was_intact"]).astype(bool)), f_n=put(zf, entries["f_n"]),
        f_t=put(zf, entries["f_t"]), skin=jnp.asarray(skin, dtype))
    d_ref, reach = pair_statics(scene, new.pair_i, new.pair_j, dtype)
    return new.replace(d_ref=d_ref, reach=reach)
