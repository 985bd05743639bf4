"""Narrow phase: the overlap of two convex polygons, from Green's theorem on clipped edges.

The overlap ``P = A n B`` of two convex polygons is bounded by the part of each edge of ``A`` that
lies inside ``B`` and the part of each edge of ``B`` that lies inside ``A``.  Each part is one
parameter interval ``[t_lo, t_hi]`` of its edge, found by clipping the edge against the other
polygon's half-planes (Cyrus-Beck: only ``max`` / ``min`` of the per-half-plane bounds, no vertex
lists, no compaction).  Green's theorem over those segments gives, with ``p' = p - o``,

    area      A   = 1/2 sum cross(p', q')                         [m^2]
    moment    M   = 1/6 sum (p' + q') cross(p', q')               [m^3]
    centroid  c   = o + M / A                                      [m]

(``docs/model.md`` 10.5; cost ~ V^2.  This implementation, with the robustness below, runs
about 2.8e5 pairs/s in float32 and 2e5 in float64 for 8-gons on the 2-core CPU, all outputs).

Contact geometry from the same segments (``docs/model.md`` 4.3, 12.2, 12.3):

* ``S_A = sum_{A parts} |e| n_out = -perp(sum_{A parts} (q - p))`` is the length-weighted outward
  normal of the part of A's boundary inside B.  It is exactly ``dA/dx_A``: translating A by
  ``dx`` changes the overlap area by ``S_A . dx``; likewise ``S_B = dA/dx_B`` (``= -S_A`` for a
  closed boundary).  The **contact normal** is ``n = S / |S|`` with ``S = (S_A - S_B) / 2``
  (pointing from A into B: moving B along ``n`` reduces the overlap), and the **contact length**
  is ``L_c = |S|``.  When A's boundary enters B once, ``sum (q - p)`` over A's parts telescopes to
  ``q2 - q1``, the chord between the two boundary-intersection points, so ``L_c`` is the chord
  length and ``n`` is perpendicular to it (Subzero's rule, 12.3); with more crossings it is the
  net chord.  Hence also ``dA/dt = L_c x (normal closing speed)`` for translations, the polygon
  form of Hopkins' ``delta_dot L``.
* ``dA/dtheta_A = -sum_{A parts} (|q - x_A|^2 - |p - x_A|^2) / 2`` (rotation of A about its
  centroid ``x_A``), likewise for B; with these ``dA/dt = S_A.v_A + S_B.v_B + dA/dtheta_A w_A +
  dA/dtheta_B w_B`` exactly, for rigid motion at the given velocities.

Robustness and gradients:

* Padded vertices repeat the last real vertex, so padding edges have zero length: they clip
  nothing and contribute nothing (masked by ``|e|^2 > 0``).
* Clipping decisions use only vertex-against-line values ``h`` (|edge| x signed distance) and the
  crossing parameter ``h0 / (h0 - h1)``, which lies in ``[0, 1]`` whenever it is used: there is no
  division by the cross product of two near-parallel edges.  (XLA contracts ``a*b - c*d`` into
  FMAs and may evaluate one expression differently in two fusions, so a tiny cross product cannot
  be trusted to have the same sign twice; a distance that is far from 0 can.)
* Collinear edge pairs -- one edge's end points within ``COLLINEAR_EPS`` x eps x (coordinate
  size) of the other's line, tested both ways -- are decided once for both polygons: same
  direction (nested polygons sharing an edge): A's part counted, B's not; opposite direction
  (touching polygons): neither.  So touching polygons, even rebuilt from different body frames,
  have area exactly 0 and no chord, and a shared edge is never counted twice.
* The Green sums are taken about ``o``, the mean of the segment end points: any residual gap in
  the boundary costs (gap) x (size of the overlap region), not (gap) x (distance to the origin).
* Every division is guarded (``safe.divide``); an empty overlap gives area 0, centroid ``o``
  (or 0), normal 0 and finite, zero gradients.  Within one configuration branch (the same edges
  crossing) the area is a smooth function of the vertices and reverse mode is exact.

Only the edges near the overlap matter.  Along the centre line ``n`` (A to B) the overlap lies in
the slab ``min_B n.p <= n.p <= max_A n.p``; an edge that misses the slab bounds nothing, and an edge
of A is clipped only by B's half-planes whose edges meet the slab (:func:`slab_test` gives the
argument).  :func:`slab_overlap` lists those edges (4 or fewer per polygon for 99.96% of the
clipped pairs of broken Nares ice, whose cells have 5-8 vertices padded to 12) and runs the same
clip on the ``k x k`` table: the same overlap to round-off, about 2.5x faster per pair there.

Shapes: one pair at a time; ``jax.vmap`` over pairs (:func:`pairwise_overlap`, :func:`slab_overlap`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from . import safe
from .geometry import cross2, perp


class Overlap(NamedTuple):
    """Overlap geometry of a pair (leading pair axes ``[...]`` when vmapped).

      area [...] m^2            overlap area ``A`` (>= 0 up to round-off)
      centroid [..., 2] m       overlap centroid (the frame's coordinates; ``o`` when empty)
      normal [..., 2]           unit contact normal from A into B (zero vector when ``L_c = 0``)
      length [...] m            contact length ``L_c = |dA/dx_B|`` (chord between the crossings)
      dA_dxa, dA_dxb [..., 2] m area sensitivity to translating A / B  [m^2 / m]
      dA_dtha, dA_dthb [...] m^2 area sensitivity to rotating A / B about ``ca`` / ``cb`` [m^2/rad]
      n_segments [...] int      number of boundary segments of the overlap (0: empty)
    """

    area: Any
    centroid: Any
    normal: Any
    length: Any
    dA_dxa: Any
    dA_dxb: Any
    dA_dtha: Any
    dA_dthb: Any
    n_segments: Any


def _clip_intervals(h0, h1, axis, strict, q_valid, force_in, force_out):
    """Parameter interval ``[t_lo, t_hi]`` of each edge of P inside all half-planes of Q.

    ``h0`` / ``h1`` (the start / end point of each edge of P against each half-plane of Q) are laid
    out ``[E_A, E_B]`` (rows: A, columns: B) for both polygons; P's edges run along ``axis`` (0: P = A,
    1: P = B) and Q's half-planes along the other axis.  ``h >= 0`` (``> 0`` if ``strict``) says that a
    point of P is inside a half-plane of Q; ``h`` is linear along an edge, so the edge crosses the line
    at ``t* = h0 / (h0 - h1)`` -- always in ``[0, 1]`` when the end values differ in sign, with no
    division by a near-zero cross product of near-parallel edges (whose sign XLA's FMA contraction
    need not even reproduce between two uses).

    Args:
      h0, h1: ``[E_A, E_B]`` edge-end-against-half-plane values (m^2).
      axis: the axis of P's edges.
      strict: whether ``h == 0`` is outside.
      q_valid: non-degenerate edges of Q (padding half-planes impose nothing), along the other axis.
      force_in, force_out: ``[E_A, E_B]`` collinear edge pairs decided by the caller.

    Returns:
      ``(t_lo, t_hi)`` along ``axis``; the edge part is non-empty iff ``t_hi > t_lo``.
    """
    return _clip_fast(h0, h1, axis, strict, q_valid, force_in, force_out)


def _clip_setup(h0, h1, axis, strict, q_valid, force_in, force_out):
    in0 = (h0 > 0) if strict else (h0 >= 0)
    in1 = (h1 > 0) if strict else (h1 >= 0)
    qv = jnp.expand_dims(q_valid, axis)
    free = qv & ~force_in & ~force_out
    lower = free & ~in0 & in1  # entering: t >= t*
    upper = free & in0 & ~in1  # leaving:  t <= t*
    out = (free & ~in0 & ~in1) | force_out
    t = safe.divide(h0, h0 - h1)
    return lower, upper, out, t


def _clip_reference(h0, h1, axis, strict, q_valid, force_in, force_out):
    """:func:`_clip_intervals` with three plain reductions (differentiable by JAX itself)."""
    other = 1 - axis
    lower, upper, out, t = _clip_setup(h0, h1, axis, strict, q_valid, force_in, force_out)
    big = jnp.asarray(jnp.inf, h0.dtype)
    t_lo = jnp.maximum(jnp.max(jnp.where(lower, t, -big), axis=other), 0.0)
    t_hi = jnp.minimum(jnp.min(jnp.where(upper, t, big), axis=other), 1.0)
    t_hi = jnp.where(jnp.any(out, axis=other), t_lo, t_hi)
    return t_lo, t_hi


def _clip_fast(h0, h1, axis, strict, q_valid, force_in, force_out):
    """The same values as :func:`_clip_reference` (bit for bit: max and min are exact) from one
    variadic reduction -- XLA then makes one loop of the three reductions instead of three passes
    over the ``[V, W]`` tables (about 18% of the narrow phase on the 2-core CPU)."""
    other = 1 - axis
    lower, upper, out, t = _clip_setup(h0, h1, axis, strict, q_valid, force_in, force_out)
    big = jnp.asarray(jnp.inf, h0.dtype)
    lo, hi, any_out = jax.lax.reduce(
        (jnp.where(lower, t, -big), jnp.where(upper, t, big), out.astype(h0.dtype)),
        (-big, big, jnp.zeros((), h0.dtype)),
        lambda x, y: (jnp.maximum(x[0], y[0]), jnp.minimum(x[1], y[1]), jnp.maximum(x[2], y[2])),
        (other,))
    t_lo = jnp.maximum(lo, 0.0)
    t_hi = jnp.where(any_out > 0, t_lo, jnp.minimum(hi, 1.0))
    return t_lo, t_hi


# a variadic reduce has no JAX derivative: the values come from the fast path, the tangents from
# the reference formula (the same values, so the derivative is the exact one of _clip_reference)
_clip_intervals = jax.custom_jvp(_clip_intervals, nondiff_argnums=(2, 3))


@_clip_intervals.defjvp
def _clip_intervals_jvp(axis, strict, primals, tangents):
    h0, h1, q_valid, force_in, force_out = primals
    out = _clip_fast(h0, h1, axis, strict, q_valid, force_in, force_out)
    _, d_out = jax.jvp(lambda x0, x1: _clip_reference(x0, x1, axis, strict, q_valid, force_in, force_out),
                       (h0, h1), (tangents[0], tangents[1]))
    return out, d_out


# collinearity tolerance: a vertex closer than COLLINEAR_EPS * eps * s to a line (s: the largest
# coordinate magnitude of the pair in its frame) is on it.  Round-off in a vertex-line distance is
# about 2 eps s, so this decides collinear edges consistently; the area it can move is a sliver
# of that width (float64: ~1e-12 m for kilometre floes; float32: ~2 mm).
COLLINEAR_EPS = 8.0


def convex_overlap(va, vb, ca=None, cb=None) -> Overlap:
    """Overlap of two convex, counter-clockwise polygons with padded vertex arrays.

    Args:
      va: ``[V, 2]`` m, vertices of A (padding repeats the last real vertex).
      vb: ``[W, 2]`` m, vertices of B, in the same frame.  For float32 accuracy use a frame near
        the pair (e.g. A's centroid at the origin), not absolute basin coordinates.
      ca, cb: ``[2]`` m, the rotation centres of A and B (their centroids) for ``dA_dtha`` /
        ``dA_dthb`` (default: the frame origin).

    Returns:
      :class:`Overlap` (scalars and ``[2]`` vectors).
    """
    return _overlap_of_edges(va, jnp.roll(va, -1, axis=0), vb, jnp.roll(vb, -1, axis=0), _frame_size(va, vb), ca, cb)


def _frame_size(va, vb):
    """``s``: the largest coordinate magnitude of the pair (the scale of its round-off)."""
    sg = jax.lax.stop_gradient
    return sg(jnp.maximum(jnp.max(jnp.abs(va)), jnp.max(jnp.abs(vb))))


def _overlap_of_edges(a0, a1, b0, b1, s, ca=None, cb=None) -> Overlap:
    """:func:`convex_overlap` from edge lists: edge ``i`` of A runs from ``a0[i]`` to ``a1[i]``
    (``[E_A, 2]`` m), edge ``w`` of B from ``b0[w]`` to ``b1[w]`` (``[E_B, 2]``); zero-length edges
    are absent.  The lists hold all edges of each polygon (:func:`convex_overlap`) or any subset
    that contains every edge meeting the pair's overlap slab (:func:`slab_overlap`): the result is
    the same (module docstring).  ``s`` [m]: :func:`_frame_size` of the whole pair, so that the
    collinearity decisions do not depend on which edges are listed."""
    dtype = a0.dtype
    zero2 = jnp.zeros((2,), dtype)
    ca = zero2 if ca is None else ca
    cb = zero2 if cb is None else cb
    ea, eb = a1 - a0, b1 - b0  # [E_A, 2], [E_B, 2]
    la2 = jnp.sum(ea * ea, axis=-1)
    lb2 = jnp.sum(eb * eb, axis=-1)
    a_valid, b_valid = la2 > 0, lb2 > 0

    # edge-end-against-half-plane values (>= 0: inside), all laid out [E_A, E_B]:
    #   ha0[i, k] = cross(e_B,k, a0_i - b0_k)   start of A's edge i against half-plane k of B
    #   ha1[i, k] = cross(e_B,k, a1_i - b0_k)   its end
    #   hb0[i, w] = cross(e_A,i, b0_w - a0_i)   start of B's edge w against half-plane i of A
    #   hb1[i, w] = cross(e_A,i, b1_w - a0_i)   its end
    def h_against_b(p):
        d = p[:, None, :] - b0[None, :, :]
        return eb[None, :, 0] * d[..., 1] - eb[None, :, 1] * d[..., 0]

    def h_against_a(q):
        d = a0[:, None, :] - q[None, :, :]
        return ea[:, None, 1] * d[..., 0] - ea[:, None, 0] * d[..., 1]

    ha0, ha1 = h_against_b(a0), h_against_b(a1)
    hb0, hb1 = h_against_a(b0), h_against_a(b1)

    # collinear edge pairs (one edge's end points on the other's line, tested both ways so that
    # a short edge on a long one is caught), decided once for both sides:
    # same direction (nested, shared edge) -> count A's part only; opposite (touching) -> neither
    sg = jax.lax.stop_gradient
    scale = COLLINEAR_EPS * jnp.finfo(dtype).eps * s
    tol_b = (scale * jnp.sqrt(sg(lb2)))[None, :]  # h is |edge| x distance
    tol_a = (scale * jnp.sqrt(sg(la2)))[:, None]
    col = ((jnp.abs(sg(ha0)) <= tol_b) & (jnp.abs(sg(ha1)) <= tol_b)) | ((jnp.abs(sg(hb0)) <= tol_a) & (jnp.abs(sg(hb1)) <= tol_a))
    col = col & a_valid[:, None] & b_valid[None, :]  # [E_A, E_B]
    same_dir = (ea[:, None, 0] * eb[None, :, 0] + ea[:, None, 1] * eb[None, :, 1]) > 0
    ta_lo, ta_hi = _clip_intervals(ha0, ha1, 0, False, b_valid, col & same_dir, col & ~same_dir)
    tb_lo, tb_hi = _clip_intervals(hb0, hb1, 1, True, a_valid, jnp.zeros_like(col), col)

    seg_a = a_valid & (ta_hi > ta_lo)
    seg_b = b_valid & (tb_hi > tb_lo)
    pa = a0 + ta_lo[:, None] * ea
    qa = a0 + ta_hi[:, None] * ea
    pb = b0 + tb_lo[:, None] * eb
    qb = b0 + tb_hi[:, None] * eb
    p = jnp.concatenate([pa, pb])  # [E_A + E_B, 2]
    q = jnp.concatenate([qa, qb])
    seg = jnp.concatenate([seg_a, seg_b])
    segf = seg.astype(dtype)
    n_seg = jnp.sum(seg.astype(jnp.int32))

    # Green's theorem about o = mean of the segment endpoints (see the module docstring)
    o = safe.divide(jnp.sum(segf[:, None] * 0.5 * (p + q), axis=0), jnp.sum(segf))
    pp, qq = p - o[None, :], q - o[None, :]
    cr = jnp.where(seg, cross2(pp, qq), 0.0)
    area = 0.5 * jnp.sum(cr)
    moment = jnp.sum(cr[:, None] * (pp + qq), axis=0) / 6.0
    centroid = o + safe.divide(moment, area)

    # contact geometry: S_A = dA/dx_A, S_B = dA/dx_B (docs/model.md 4.3, 12.3)
    dva = jnp.where(seg_a[:, None], qa - pa, 0.0)
    dvb = jnp.where(seg_b[:, None], qb - pb, 0.0)
    s_a = -perp(jnp.sum(dva, axis=0))
    s_b = -perp(jnp.sum(dvb, axis=0))
    s = 0.5 * (s_a - s_b)
    normal, length = safe.unit(s)

    def spin(pts_p, pts_q, mask, c):
        r2q = jnp.sum((pts_q - c[None, :]) ** 2, axis=-1)
        r2p = jnp.sum((pts_p - c[None, :]) ** 2, axis=-1)
        return -0.5 * jnp.sum(jnp.where(mask, r2q - r2p, 0.0))

    return Overlap(
        area=area,
        centroid=centroid,
        normal=normal,
        length=length,
        dA_dxa=s_a,
        dA_dxb=s_b,
        dA_dtha=spin(pa, qa, seg_a, ca),
        dA_dthb=spin(pb, qb, seg_b, cb),
        n_segments=n_seg,
    )


def pairwise_overlap(va, vb, ca=None, cb=None) -> Overlap:
    """:func:`convex_overlap` over a leading pair axis: ``va [P, V, 2]``, ``vb [P, W, 2]``,
    ``ca``, ``cb`` ``[P, 2]`` (default zeros).  Returns an :class:`Overlap` with ``[P]`` leaves."""
    if ca is None:
        ca = jnp.zeros(va.shape[:1] + (2,), va.dtype)
    if cb is None:
        cb = jnp.zeros(vb.shape[:1] + (2,), vb.dtype)
    return jax.vmap(convex_overlap)(va, vb, ca, cb)


def separated_on_axis(va, vb, axis, ca=None, cb=None):
    """Exact, cheap rejection: ``[P]`` bool, True only where the projections of the two polygons on
    ``axis`` are disjoint by more than round-off, so that they cannot overlap (separating axis
    theorem); the clip is then skipped.  Never True for an overlapping pair, nor for touching ones.

    ``O(V + W)`` per pair against ``O(V W)`` for :func:`convex_overlap`.  The contact term uses the
    centre line ``x_j - x_i``, the axis that separates a pair of neighbouring convex cells whenever
    any one does (Voronoi / power cells: their shared edge is perpendicular to it).  Round-off in a
    projection is at most a few ``eps x s`` (``s`` the largest coordinate magnitude of the pair in
    its frame); a pair counts as separated only beyond ``COLLINEAR_EPS x eps x s``.

    Args:
      va: ``[P, V, 2]``, vb: ``[P, W, 2]`` m, in one frame per pair (padding repeats a vertex).
      axis: ``[P, 2]``, any non-zero direction (need not be unit; zero: never separated).
      ca, cb: unused (the signature of :func:`pairwise_overlap`).
    """
    return slab_test(va, vb, axis)[0]


# an edge is listed for the slab clip when it comes within SLAB_EPS x eps x s of the slab (a wide
# margin over the few eps s of round-off in a projection: listing an extra edge changes nothing)
SLAB_EPS = 64.0
# edges per polygon in the slab clip: 4 holds 99.96% of the clipped pairs of the broken Nares ice
# (22 h) and of a pressed pack, whose cells have 5-8 vertices padded to 12 (benchmarks/RESULTS.md);
# pairs needing more take the full clip (contact._clipped_overlap)
SLAB_EDGES = 4


def slab_edges(va, vb, axis):
    """``(separated [P], keep_a [P, V], keep_b [P, W], s [P])``: the separating-axis test along
    ``axis``, per polygon its non-degenerate edges that meet the overlap slab (see :func:`slab_test`),
    and the pair's frame size ``s`` [m] (:func:`_frame_size`).  The contact term computes these once
    per narrow-phase slot and hands those of the clipped pairs to :func:`slab_overlap` (``keep``),
    which would otherwise compute them again."""
    sg = jax.lax.stop_gradient
    va, vb, axis = sg(va), sg(vb), sg(axis)
    n, _ = safe.unit(axis)
    # projections as products, not einsum: a batched dot of [V, 2] x [2] is ~4x slower on the CPU
    pa = va[..., 0] * n[:, None, 0] + va[..., 1] * n[:, None, 1]
    pb = vb[..., 0] * n[:, None, 0] + vb[..., 1] * n[:, None, 1]
    s = jnp.maximum(jnp.max(jnp.abs(va), axis=(1, 2)), jnp.max(jnp.abs(vb), axis=(1, 2)))
    eps = jnp.finfo(va.dtype).eps
    tol = COLLINEAR_EPS * eps * s
    a_lo, a_hi = jnp.min(pa, axis=1), jnp.max(pa, axis=1)
    b_lo, b_hi = jnp.min(pb, axis=1), jnp.max(pb, axis=1)
    separated = (b_lo - a_hi > tol) | (a_lo - b_hi > tol)
    margin = (SLAB_EPS * eps * s)[:, None]
    real_a = jnp.sum((jnp.roll(va, -1, axis=1) - va) ** 2, axis=-1) > 0
    real_b = jnp.sum((jnp.roll(vb, -1, axis=1) - vb) ** 2, axis=-1) > 0
    keep_a = real_a & (jnp.maximum(pa, jnp.roll(pa, -1, axis=1)) >= b_lo[:, None] - margin)
    keep_b = real_b & (jnp.minimum(pb, jnp.roll(pb, -1, axis=1)) <= a_hi[:, None] + margin)
    return separated, keep_a, keep_b, s


def slab_test(va, vb, axis):
    """The separating-axis test along ``axis`` and the edge counts of the slab clip.

    With ``n`` the unit axis (the centre line from A to B), the overlap of the pair lies in the slab
    ``S = {p : min_B n.p <= n.p <= max_A n.p}``; only edges that meet ``S`` can bound it, and an edge of
    A inside ``B`` is clipped only by half-planes of B's edges that meet ``S`` (B's other half-planes
    contain ``B n S``, and the two edges at B's lowest vertex already bound ``n.p >= min_B n.p``).  So
    clipping the edges of each polygon that meet ``S`` against the other's such half-planes gives the
    overlap exactly (:func:`slab_overlap`), in ``O(k^2)`` for ``k`` such edges instead of ``O(V W)``.

    Args: as :func:`separated_on_axis`.

    Returns:
      ``(separated [P] bool, count_a [P] int32, count_b [P] int32)``: the counts of A's and B's edges
      that meet the slab (with a margin of ``SLAB_EPS x eps x s``).
    """
    separated, keep_a, keep_b, _ = slab_edges(va, vb, axis)
    return separated, jnp.sum(keep_a, axis=1, dtype=jnp.int32), jnp.sum(keep_b, axis=1, dtype=jnp.int32)


def _listed_edges(v, keep, k):
    """The first ``k`` kept edges of a ``[V, 2]`` polygon as ``(start [k, 2], end [k, 2])``; unused
    slots are zero-length (absent: start = end)."""
    rank = jnp.cumsum(keep.astype(jnp.int32)) - 1
    hit = keep[None, :] & (rank[None, :] == jnp.arange(k)[:, None])  # [k, V]: slot k holds edge i
    idx = jnp.sum(jnp.where(hit, jnp.arange(v.shape[0])[None, :], 0), axis=1)
    start = v[idx]
    return start, jnp.where(jnp.any(hit, axis=1)[:, None], jnp.roll(v, -1, axis=0)[idx], start)


def slab_overlap(va, vb, axis, ca=None, cb=None, k: int = SLAB_EDGES, keep=None) -> Overlap:
    """:func:`pairwise_overlap` of pairs whose slab along ``axis`` meets at most ``k`` edges of each
    polygon (:func:`slab_test`): the same overlap from ``k x k`` tables instead of ``V x W``.

    Args:
      va ``[P, V, 2]``, vb ``[P, W, 2]`` m; axis ``[P, 2]`` (the centre line, A to B);
      ca, cb ``[P, 2]`` m rotation centres (default zeros); k: edges listed per polygon.  A pair with
      more slab edges than ``k`` would lose some: the caller routes those to :func:`pairwise_overlap`.
      keep: ``(keep_a [P, V], keep_b [P, W], s [P])`` from :func:`slab_edges` of the same pairs,
        if the caller has them (the default computes them: the same values).
    """
    if ca is None:
        ca = jnp.zeros(va.shape[:1] + (2,), va.dtype)
    if cb is None:
        cb = jnp.zeros(vb.shape[:1] + (2,), vb.dtype)
    keep_a, keep_b, size = slab_edges(va, vb, axis)[1:] if keep is None else keep

    def one(va, vb, keep_a, keep_b, size, ca, cb):
        a0, a1 = _listed_edges(va, keep_a, k)
        b0, b1 = _listed_edges(vb, keep_b, k)
        return _overlap_of_edges(a0, a1, b0, b1, size, ca, cb)

    return jax.vmap(one)(va, vb, keep_a, keep_b, size, ca, cb)
