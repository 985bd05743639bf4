"""Broad phase: candidate contact pairs by cell hashing, into fixed-capacity arrays, with flags.

A pair ``(i, j)``, ``i < j``, is a **candidate** iff

* both particles are real (``active``) and not both fixed (coastline against coastline never
  matters),
* their bounding circles, grown by the skin, overlap: ``|x_i - x_j| < r_i + r_j + skin`` with
  ``r`` the largest vertex distance from the centroid (:func:`bounding_radius`), and
* they are not joined by an intact bond -- unless ``include_bonded`` (used when fracture is on, so
  that a bond that breaks *during* a chunk becomes a contact at that very step; the contact law
  masks intact bonds every step).

Algorithm (all fixed shapes, no ``while_loop``; integer work only, so reverse mode just passes
through it -- positions enter through ``lax.stop_gradient``):

1. Square cells of side ``h = (max r_free + max r + skin)(1 + 1e-6)`` (``r_free``: the free
   particles; a fixed-fixed pair is never a candidate, so this is the largest reach of a candidate
   pair): every candidate pair lies in the same or in adjacent cells.  Cell ``(cx, cy)`` has the integer key ``cx + W cy`` (one empty border
   column/row on every side, so neighbour keys never wrap).  Padding particles get a key above
   every real one.
2. ``argsort`` the keys (the only ``N log N`` step).  In sorted order the three cells of one grid
   row are one contiguous run, so the half stencil of particle ``p`` -- the rest of its own run
   after ``p`` (cells ``cx``, ``cx + 1``) and the whole run of the row above (``cx - 1 .. cx + 1``)
   -- is two index ranges, found by ``searchsorted``.  Each unordered pair is visited exactly once.
3. The ragged ranges are flattened into ``scan_capacity`` slots (``cumsum`` + ``searchsorted``),
   tested (circle, fixed/fixed, bond), and the accepted ones compacted into ``capacity`` slots
   (``cumsum`` + scatter with ``mode="drop"``).
4. The bond joining each enumerated pair is found by a ``lexsort`` of the bond keys together with
   the pair keys (no ``N^2`` key, no int64 needed).

Overflow is never silent: ``flags`` is a bitmask -- :data:`FLAG_PAIRS` (more accepted pairs than
``capacity``), :data:`FLAG_SCAN` (more enumerated pairs than ``scan_capacity``), :data:`FLAG_GRID`
(the grid needs more than ``2^31`` cell keys) -- and ``n_pairs`` / ``n_scan`` hold the sizes that
were needed (lower bounds when the scan itself overflowed).  ``contact.py`` adds
:data:`FLAG_SKIN` when a particle has moved more than half the skin since the list was built, and
:data:`FLAG_NARROW` when more pairs touch (bounding circles) than its narrow-phase slots hold, and
:data:`FLAG_CLIP` when more of those pass its separating-axis test than its clip slots hold, and
:data:`FLAG_WIDE` when more of those need the full clip than its slots for it hold.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

FLAG_PAIRS = 1
FLAG_SCAN = 2
FLAG_SKIN = 4
FLAG_GRID = 8
FLAG_NARROW = 16
FLAG_CLIP = 32
FLAG_WIDE = 64
FLAG_NAMES = {FLAG_PAIRS: "pair capacity", FLAG_SCAN: "scan capacity", FLAG_SKIN: "skin",
              FLAG_GRID: "grid size", FLAG_NARROW: "narrow-phase capacity", FLAG_CLIP: "clip capacity",
              FLAG_WIDE: "full-clip capacity"}

_INT_MAX = 2**31 - 1


class PairList(NamedTuple):
    """Candidate pairs in fixed-capacity arrays (``C = capacity``).

      i, j [C] int32      particle indices, ``i < j`` (0 in unused slots)
      bond [C] int32      index of the bond joining ``i`` and ``j`` (-1: none)
      valid [C] bool      slot holds a pair
      n_pairs [] int32    pairs accepted (may exceed ``C``: then ``FLAG_PAIRS`` is set)
      n_scan [] int32     pairs enumerated before the tests (may exceed the scan capacity)
      flags [] int32      overflow bitmask (``FLAG_*``)
    """

    i: Any
    j: Any
    bond: Any
    valid: Any
    n_pairs: Any
    n_scan: Any
    flags: Any


def bounding_radius(vertices):
    """Largest vertex distance from the centroid ``[N]`` [m] of body-frame vertices ``[N, V, 2]``
    (rotation-invariant, so the circle test holds at any orientation)."""
    return jnp.sqrt(jnp.max(jnp.sum(vertices * vertices, axis=-1), axis=-1))


def match_pairs(a_i, a_j, a_valid, b_i, b_j, b_valid):
    """For every pair of list ``b``, the index of the equal pair of list ``a`` (-1 if none).

    Pairs are compared as ordered ``(i, j)`` keys; each list must hold each key at most once.
    A ``lexsort`` of both lists (``O((A + B) log(A + B))``), no combined integer key.

    Args:
      a_i, a_j, a_valid: ``[A]`` int, int, bool.
      b_i, b_j, b_valid: ``[B]`` int, int, bool.

    Returns:
      ``[B]`` int32.
    """
    na, nb = a_i.shape[0], b_i.shape[0]
    if na == 0 or nb == 0:
        return jnp.full((nb,), -1, jnp.int32)
    big = jnp.int32(_INT_MAX)
    ki = jnp.concatenate([jnp.where(a_valid, a_i, big), jnp.where(b_valid, b_i, big)]).astype(jnp.int32)
    kj = jnp.concatenate([jnp.where(a_valid, a_j, big), jnp.where(b_valid, b_j, big)]).astype(jnp.int32)
    tag = jnp.concatenate([jnp.zeros((na,), jnp.int32), jnp.ones((nb,), jnp.int32)])
    perm = jnp.lexsort((tag, kj, ki))  # primary ki, then kj, then tag (a before b)
    si, sj, st = ki[perm], kj[perm], tag[perm]
    hit = (si[1:] == si[:-1]) & (sj[1:] == sj[:-1]) & (st[:-1] == 0) & (st[1:] == 1) & (si[1:] != big)
    src = jnp.where(hit, perm[:-1], -1).astype(jnp.int32)
    out = jnp.full((na + nb,), -1, jnp.int32).at[perm[1:]].set(src)
    return out[na:]


def _grid_keys(x, radius, active, fixed, skin):
    """Cell keys ``[N]`` int32 and the key stride ``W`` (traced), plus the grid-size flag."""
    dtype = x.dtype
    big = jnp.asarray(jnp.finfo(dtype).max, dtype)
    act = active[:, None]
    lo = jnp.min(jnp.where(act, x, big), axis=0)
    hi = jnp.max(jnp.where(act, x, -big), axis=0)
    any_active = jnp.any(active)
    lo = jnp.where(any_active, lo, 0.0)
    hi = jnp.where(any_active, hi, 0.0)
    # the largest reach of a candidate pair: fixed-fixed pairs are never candidates, so one end is
    # free -- r_max(free) + r_max(all), not 2 r_max(all) (coast cells can be 2-3x the ice cells)
    r_max = jnp.max(jnp.where(active, radius, 0.0))
    r_free = jnp.max(jnp.where(active & ~fixed, radius, 0.0))
    h = (r_free + r_max + skin) * (1.0 + 1e-6)
    h = jnp.where(h > 0, h, 1.0)
    span = jnp.floor((hi - lo) / h)  # cells - 1 per axis
    w_f = span[0] + 3.0  # border column on each side
    h_f = span[1] + 3.0
    too_big = w_f * h_f >= 0.5 * _INT_MAX
    g = jnp.floor((jnp.where(act, x, lo[None, :]) - lo[None, :]) / h)
    g = jnp.clip(g, 0.0, jnp.maximum(span, 0.0)[None, :])  # guards round-off at the top edge
    w = jnp.where(too_big, 3, w_f.astype(jnp.int32))
    cx = g[:, 0].astype(jnp.int32) + 1
    cy = g[:, 1].astype(jnp.int32) + 1
    key = jnp.where(active & ~too_big, cx + w * cy, _INT_MAX).astype(jnp.int32)
    return key, w, too_big


def candidate_pairs(x, radius, active, fixed, bond_i, bond_j, bond_active, bond_intact, skin, *,
                    capacity: int, scan_capacity: int, include_bonded=False) -> PairList:
    """All candidate pairs (module docstring) into ``capacity`` slots.

    Args:
      x: ``[N, 2]`` m, centroid positions (no gradient flows through the broad phase).
      radius: ``[N]`` m, bounding radii (:func:`bounding_radius`).
      active, fixed: ``[N]`` bool.
      bond_i, bond_j, bond_active, bond_intact: ``[B]`` bond topology and current state.
      skin: [] m, the margin for motion until the next rebuild.
      capacity: static size ``C`` of the pair list.
      scan_capacity: static size ``E`` of the enumeration buffer (pairs before the tests).
      include_bonded: keep pairs joined by an intact bond (fracture on); bool or [] bool array.

    Returns:
      :class:`PairList`.
    """
    sg = jax.lax.stop_gradient
    x, radius, skin = sg(x), sg(radius), sg(jnp.asarray(skin, x.dtype))
    n = x.shape[0]
    order, len0, start1, len1, too_big = _half_stencil(x, radius, active, fixed, skin)
    p = jnp.arange(n, dtype=jnp.int32)
    lens = jnp.stack([len0, len1], axis=1).reshape(2 * n)
    starts = jnp.stack([p + 1, start1], axis=1).reshape(2 * n)
    csum = jnp.cumsum(lens)
    n_scan = csum[-1]
    e = jnp.arange(scan_capacity, dtype=jnp.int32)
    seg = jnp.minimum(jnp.searchsorted(csum, e, side="right").astype(jnp.int32), 2 * n - 1)
    local = e - (csum[seg] - lens[seg])
    in_scan = e < n_scan
    q = jnp.clip(starts[seg] + local, 0, n - 1)
    ii = order[seg // 2]
    jj = order[q]
    a = jnp.minimum(ii, jj)
    b = jnp.maximum(ii, jj)

    d = x[b] - x[a]
    thr = radius[a] + radius[b] + skin
    near = jnp.sum(d * d, axis=-1) < thr * thr
    ok = in_scan & near & ~(fixed[a] & fixed[b]) & active[a] & active[b] & (a != b)

    # compact the near pairs first (order kept), then find their bonds: the bond lookup sorts the
    # bonds with the near pairs only, not with the whole enumeration (often 10-20x larger)
    nb = bond_i.shape[0]
    keep_bonded = isinstance(include_bonded, bool) and include_bonded
    c1 = capacity if (keep_bonded or not nb) else capacity + nb  # intact bonded pairs are removed after
    n_near = jnp.sum(ok.astype(jnp.int32))
    a1, b1, v1 = _compact(ok, c1, a, b)
    if nb:
        bi = jnp.minimum(bond_i, bond_j)
        bj = jnp.maximum(bond_i, bond_j)
        bond1 = match_pairs(bi, bj, bond_active, a1, b1, v1)
        ok1 = v1 & ~((bond1 >= 0) & bond_intact[jnp.maximum(bond1, 0)] & ~jnp.asarray(include_bonded))
    else:
        bond1 = jnp.full((c1,), -1, jnp.int32)
        ok1 = v1
    # pairs accepted (a lower bound if the first buffer overflowed; FLAG_PAIRS is set then anyway)
    n_pairs = jnp.sum(ok1.astype(jnp.int32)) + jnp.maximum(n_near - c1, 0)
    out_i, out_j, valid = _compact(ok1, capacity, a1, b1)
    (out_b,) = _compact(ok1, capacity, bond1, fill=-1)[:1]
    flags = (jnp.where(n_pairs > capacity, FLAG_PAIRS, 0) | jnp.where(n_scan > scan_capacity, FLAG_SCAN, 0)
             | jnp.where(too_big, FLAG_GRID, 0)).astype(jnp.int32)
    return PairList(i=out_i, j=out_j, bond=out_b, valid=valid, n_pairs=n_pairs.astype(jnp.int32),
                    n_scan=n_scan.astype(jnp.int32), flags=flags)


def _compact(keep, capacity: int, *arrays, fill=0):
    """The entries of each ``[E]`` array where ``keep``, in order, in ``capacity`` slots (``fill``
    after them; extra entries dropped), and (with ``fill=0`` only) the ``[capacity]`` valid mask."""
    pos = jnp.cumsum(keep.astype(jnp.int32)) - 1
    dst = jnp.where(keep & (pos < capacity), pos, capacity)
    out = [jnp.full((capacity,), fill, jnp.int32).at[dst].set(arr, mode="drop") for arr in arrays]
    valid = jnp.arange(capacity) < jnp.minimum(jnp.sum(keep.astype(jnp.int32)), capacity)
    return (*out, valid)


def _half_stencil(x, radius, active, fixed, skin):
    """Sort particles by grid cell and, for each, the runs of candidates of its half stencil: the rest
    of its own row-run (cells cx, cx+1) and the row above (cx-1 .. cx+1).

    Returns ``(order, len0, start1, len1, too_big)``: ``order`` the particle
    indices in key order; for sorted position p, the own-row run is ``p+1 .. p+len0`` and the
    row-above run ``start1 .. start1+len1-1``.
    """
    n = x.shape[0]
    key, w, too_big = _grid_keys(x, radius, active, fixed, skin)
    order = jnp.argsort(key, stable=True).astype(jnp.int32)
    skey = key[order]
    real = skey != _INT_MAX
    p = jnp.arange(n, dtype=jnp.int32)
    safe_key = jnp.where(real, skey, 0)
    end0 = jnp.searchsorted(skey, safe_key + 2, side="left").astype(jnp.int32)
    start1 = jnp.searchsorted(skey, safe_key + w - 1, side="left").astype(jnp.int32)
    end1 = jnp.searchsorted(skey, safe_key + w + 2, side="left").astype(jnp.int32)
    len0 = jnp.where(real, jnp.maximum(end0 - (p + 1), 0), 0)
    len1 = jnp.where(real, jnp.maximum(end1 - start1, 0), 0)
    return order, len0, start1, len1, too_big


def scan_size(x, radius, active, skin, fixed=None):
    """Number of pairs the half stencil enumerates (the scan capacity needed), [] int32.

    Cheap (sort + searchsorted, no buffers); used to size the buffers on the host.
    """
    sg = jax.lax.stop_gradient
    x, radius, skin = sg(x), sg(radius), sg(jnp.asarray(skin, x.dtype))
    fixed = jnp.zeros_like(active) if fixed is None else fixed
    _, len0, _, len1, _ = _half_stencil(x, radius, active, fixed, skin)
    return jnp.sum(len0 + len1).astype(jnp.int32)
