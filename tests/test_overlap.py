"""Narrow phase (seaice_jax.overlap) against shapely, an independent polygon library (test-only).

Issue 4, "what must be true" 1: areas and centroids within 1e-6 relative in float64 on thousands
of random convex pairs, touching, nested and disjoint ones included.  Also: contact length and
normal, the exact area sensitivities, padding, float32, and finite gradients where the overlap
is empty or degenerate.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from shapely.geometry import MultiPoint, Polygon, box

from seaice_jax.overlap import convex_overlap, pairwise_overlap

V = 10  # vertex capacity of the random pairs
_overlap = jax.jit(convex_overlap)
KINDS = ("random", "random", "random", "nested", "touching", "identical", "nested_shared_edge",
         "vertex_touch", "near_touching")


def rand_convex(rng, scale):
    """A random convex CCW polygon of 3..V vertices (hull of points on a random ellipse)."""
    while True:
        n = int(rng.integers(3, V + 1))
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = rng.uniform(0.5, 1.0, n) if rng.random() < 0.3 else np.ones(n)
        pts = np.stack([np.cos(ang) * rad, np.sin(ang) * rad * rng.uniform(0.4, 1.0)], 1) * scale
        hull = MultiPoint(pts).convex_hull
        if hull.geom_type != "Polygon" or hull.area < 1e-3 * scale**2:
            continue
        c = np.array(hull.exterior.coords)[:-1]
        th = rng.uniform(0, 2 * np.pi)
        c = c @ np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]).T
        return c if Polygon(c).exterior.is_ccw else c[::-1]


def pad(v, n=V):
    return np.concatenate([v, np.repeat(v[-1:], n - len(v), 0)])


def make_pair(rng, kind):
    s = 10 ** rng.uniform(2, 3.5)  # 100 m .. 3 km floes
    a = rand_convex(rng, s)
    if kind == "random":  # overlapping or disjoint
        b = rand_convex(rng, s * rng.uniform(0.3, 2.0)) + rng.normal(size=2) * s * 1.2
    elif kind == "nested":
        b = a.mean(0) + (a - a.mean(0)) * rng.uniform(0.2, 0.9) + rng.normal(size=2) * s * 0.01
    elif kind in ("touching", "near_touching"):  # a reflected across one of its edges
        i = int(rng.integers(len(a)))
        p, q = a[i], a[(i + 1) % len(a)]
        e = (q - p) / np.linalg.norm(q - p)
        nrm = np.array([-e[1], e[0]])
        b = a - 2 * ((a - p) @ nrm)[:, None] * nrm[None]
        b[i], b[(i + 1) % len(a)] = p, q  # shared vertices bit-identical
        b = b[::-1]
        if kind == "near_touching":  # a tiny overlap or gap
            b = b + nrm * s * 10 ** rng.uniform(-9, -6) * rng.choice([-1.0, 1.0])
    elif kind == "identical":
        b = a.copy()
    elif kind == "nested_shared_edge":  # a cut by a box: shares parts of a's edges, same direction
        lo, hi = a.min(0), a.max(0)
        bx = box(*(lo + (hi - lo) * rng.uniform(0, 0.4, 2)), *(hi - (hi - lo) * rng.uniform(0, 0.4, 2)))
        cut = Polygon(a).intersection(bx)
        b = np.array(cut.exterior.coords)[:-1] if cut.geom_type == "Polygon" and cut.area > 1e-6 * s * s else a.copy()
    elif kind == "vertex_touch":
        b = rand_convex(rng, s)
        b = b + (a[np.argmax(a[:, 0])] - b[np.argmin(b[:, 0])])
    else:
        raise ValueError(kind)
    if not Polygon(b).exterior.is_ccw:
        b = b[::-1]
    return a, b


@pytest.fixture(scope="module")
def random_pairs():
    rng = np.random.default_rng(20240604)
    pairs, kinds = [], []
    while len(pairs) < 4500:
        kind = KINDS[len(pairs) % len(KINDS)]
        a, b = make_pair(rng, kind)
        if 3 <= len(b) <= V:
            pairs.append((a, b))
            kinds.append(kind)
    va = np.stack([pad(a) for a, _ in pairs])
    vb = np.stack([pad(b) for _, b in pairs])
    ov = jax.jit(pairwise_overlap)(jnp.asarray(va), jnp.asarray(vb))
    return pairs, np.array(kinds), jax.tree_util.tree_map(np.asarray, ov)


def test_area_and_centroid_match_shapely(random_pairs):
    pairs, kinds, ov = random_pairs
    err_a, err_c, n_overlap = {}, {}, 0
    for k, (a, b) in enumerate(pairs):
        pa, pb = Polygon(a), Polygon(b)
        inter = pa.intersection(pb)
        ref = pb.area if kinds[k] == "nested_shared_edge" else inter.area  # b lies in a
        small = min(pa.area, pb.area)
        if ref > 1e-6 * small:  # a real overlap: relative area and centroid errors
            n_overlap += 1
            ea = abs(ov.area[k] - ref) / ref
            c_ref = np.array((pb if kinds[k] == "nested_shared_edge" else inter).centroid.coords[0])
            ec = np.linalg.norm(ov.centroid[k] - c_ref) / np.sqrt(ref)
            err_c[kinds[k]] = max(err_c.get(kinds[k], 0.0), ec)
        else:  # empty, touching or a sliver: error relative to the smaller polygon
            ea = abs(ov.area[k] - ref) / small
        err_a[kinds[k]] = max(err_a.get(kinds[k], 0.0), ea)
    print(f"\n{len(pairs)} pairs ({n_overlap} overlapping); max relative area error by kind:",
          {k: f"{v:.1e}" for k, v in err_a.items()},
          "\nmax centroid error / sqrt(area):", {k: f"{v:.1e}" for k, v in err_c.items()})
    assert n_overlap > 1500
    assert set(err_a) == set(KINDS)
    assert max(err_a.values()) < 1e-6
    assert max(err_c.values()) < 1e-6
    assert np.all(ov.area >= -1e-9 * np.max(ov.area))


def test_touching_and_disjoint_are_exactly_empty(random_pairs):
    pairs, kinds, ov = random_pairs
    for kind in ("touching", "vertex_touch"):
        m = kinds == kind
        small = np.array([min(Polygon(a).area, Polygon(b).area) for (a, b), k in zip(pairs, kinds) if k == kind])
        assert np.all(np.abs(ov.area[m]) <= 1e-12 * small)
    disjoint = np.array([not Polygon(a).intersects(Polygon(b)) for a, b in pairs])
    assert disjoint.sum() > 100
    # exactly empty, except vertex contacts within round-off (shapely: gaps of ~1e-14 m)
    clear = disjoint & np.array([Polygon(a).distance(Polygon(b)) > 1e-9 for a, b in pairs])
    assert np.all(ov.area[clear] == 0) and np.all(ov.length[clear] == 0) and np.all(ov.normal[clear] == 0)
    assert np.all(np.abs(ov.area[disjoint]) < 1e-20) and np.all(ov.length[disjoint] < 1e-9)


def test_chord_and_normal():
    """Two boundary crossings: L_c is the distance between them, n is perpendicular to the chord
    and points from A into B (moving B along n reduces the overlap at the rate L_c)."""
    rng = np.random.default_rng(3)
    done = 0
    for _ in range(400):
        a = rand_convex(rng, 1000.0)
        b = rand_convex(rng, 1000.0) + rng.normal(size=2) * 900.0
        pts = Polygon(a).exterior.intersection(Polygon(b).exterior)
        if pts.geom_type != "MultiPoint" or len(pts.geoms) != 2:
            continue
        q1, q2 = (np.array(p.coords[0]) for p in pts.geoms)
        ov = _overlap(jnp.asarray(pad(a)), jnp.asarray(pad(b)))
        if ov.area < 1.0:
            continue
        chord = q2 - q1
        assert float(ov.length) == pytest.approx(np.linalg.norm(chord), rel=1e-9)
        assert abs(float(jnp.dot(ov.normal, chord))) < 1e-9 * np.linalg.norm(chord)
        eps = 1e-3
        up, down = (Polygon(b + sgn * eps * np.asarray(ov.normal)).intersection(Polygon(a)).area for sgn in (1, -1))
        assert (up - down) / (2 * eps) == pytest.approx(-float(ov.length), rel=1e-6)
        done += 1
    assert done > 50


def test_area_sensitivities_are_exact_derivatives():
    """dA/dx and dA/dtheta returned by the narrow phase equal the autodiff derivatives of the area
    under rigid motion (they give the exact dA/dt used by the damping)."""
    rng = np.random.default_rng(5)
    rot = lambda v, t: v @ jnp.array([[jnp.cos(t), jnp.sin(t)], [-jnp.sin(t), jnp.cos(t)]])

    def area(q, va, vb, ca, cb):  # q = (xa, ya, tha, xb, yb, thb)
        pa = rot(va, q[2]) + (ca + q[0:2])[None, :]
        pb = rot(vb, q[5]) + (cb + q[3:5])[None, :]
        return convex_overlap(pa, pb, ca + q[0:2], cb + q[3:5]).area

    grad_area = jax.jit(jax.grad(area))
    done = 0
    for _ in range(20):
        a0, b0 = rand_convex(rng, 800.0), rand_convex(rng, 800.0)
        ca, cb = jnp.zeros(2), jnp.asarray(rng.normal(size=2) * 600.0)
        va, vb = jnp.asarray(pad(a0)), jnp.asarray(pad(b0))
        ov = _overlap(va + ca[None, :], vb + cb[None, :], ca, cb)
        if float(ov.area) < 1.0:
            continue
        g = grad_area(jnp.zeros(6), va, vb, ca, cb)
        mine = jnp.concatenate([ov.dA_dxa, ov.dA_dtha[None], ov.dA_dxb, ov.dA_dthb[None]])
        np.testing.assert_allclose(mine, g, rtol=1e-9, atol=1e-9 * float(jnp.max(jnp.abs(g))))
        done += 1
    assert done >= 5


def test_padding_does_not_matter():
    rng = np.random.default_rng(11)
    a, b = rand_convex(rng, 500.0), rand_convex(rng, 500.0) + np.array([300.0, 100.0])
    r1 = _overlap(jnp.asarray(pad(a, len(a))), jnp.asarray(pad(b, len(b))))
    r2 = _overlap(jnp.asarray(pad(a, 14)), jnp.asarray(pad(b, 12)))
    for x, y in zip(r1[:-1], r2[:-1]):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-9)


def test_float32_in_a_local_frame(random_pairs):
    """float32 works: coordinates of the pair's own size (the contact module uses particle i's
    frame) give ~1e-6 relative areas."""
    pairs, kinds, ov64 = random_pairs
    sel = [k for k in range(len(pairs)) if kinds[k] == "random" and ov64.area[k] > 1e-3 * Polygon(pairs[k][0]).area][:300]
    va = jnp.asarray(np.stack([pad(pairs[k][0]) for k in sel]), jnp.float32)
    vb = jnp.asarray(np.stack([pad(pairs[k][1]) for k in sel]), jnp.float32)
    ov = jax.jit(pairwise_overlap)(va, vb)
    assert ov.area.dtype == jnp.float32
    rel = np.abs(np.asarray(ov.area, np.float64) - ov64.area[sel]) / ov64.area[sel]
    print(f"\nfloat32 max relative area error {rel.max():.1e} ({len(sel)} pairs)")
    assert rel.max() < 1e-4


@pytest.mark.parametrize("case", ["disjoint", "touching", "vertex", "nested", "identical", "degenerate_padding"])
def test_gradients_finite_where_empty_or_degenerate(case):
    sq = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * 500.0
    a = pad(sq, 6)
    b = {"disjoint": sq + [2000.0, 0.0], "touching": sq + [1000.0, 0.0], "vertex": sq + [1000.0, 1000.0],
         "nested": 0.3 * sq + [10.0, 0.0], "identical": sq, "degenerate_padding": sq + [600.0, 300.0]}[case]
    b = np.asarray(b)
    b = pad(b, 6)

    ga, gb = _grad_f(jnp.asarray(a), jnp.asarray(b), jnp.asarray(b[:4].mean(0)))
    assert np.all(np.isfinite(ga)) and np.all(np.isfinite(gb))
    jf = _jvp_f(jnp.asarray(a), jnp.asarray(b), jnp.asarray(b[:4].mean(0)))
    assert np.isfinite(float(jf))
    if case == "disjoint":
        assert np.all(ga == 0) and np.all(gb == 0)


def _everything(va, vb, cb):
    ov = convex_overlap(va, vb, jnp.zeros(2, va.dtype), cb)
    return (ov.area + jnp.sum(ov.centroid) + ov.length + jnp.sum(ov.normal) + jnp.sum(ov.dA_dxa)
            + ov.dA_dtha + ov.dA_dthb)


_grad_f = jax.jit(jax.grad(_everything, argnums=(0, 1)))
_jvp_f = jax.jit(lambda va, vb, cb: jax.jvp(lambda x: _everything(x, vb, cb), (va,), (jnp.ones_like(va),))[1])


def test_separating_axis_rejection_never_rejects_an_overlap(random_pairs):
    """The contact term's cheap rejection (``separated_on_axis``, before the clip) is exact: on the
    random, touching, nested, identical, vertex-touching and sliver pairs above, and on every one
    of them along three axes (the centre line, which the contact term uses, and two random ones),
    a rejected pair is disjoint by shapely, and the clip gives it exactly the empty overlap (all
    zeros) -- what the contact term substitutes for it."""
    from seaice_jax.overlap import separated_on_axis

    pairs, kinds, ov = random_pairs
    va = jnp.asarray(np.stack([pad(a) for a, _ in pairs]))
    vb = jnp.asarray(np.stack([pad(b) for _, b in pairs]))
    rng = np.random.default_rng(7)
    centre = np.array([b.mean(0) - a.mean(0) for a, b in pairs])
    axes = [centre, rng.normal(size=centre.shape), rng.normal(size=centre.shape)]
    rejected_any = np.zeros(len(pairs), bool)
    for axis in axes:
        rej = np.asarray(jax.jit(separated_on_axis)(va, vb, jnp.asarray(axis)))
        rejected_any |= rej
        for k in np.flatnonzero(rej):
            a, b = Polygon(pairs[k][0]), Polygon(pairs[k][1])
            assert not a.intersects(b) and a.distance(b) > 0, (kinds[k], k)
        for name in ov._fields:
            v = np.asarray(getattr(ov, name))[rej]
            assert np.all(v == 0), name
    # it rejects the pairs it should: most clearly disjoint pairs along the centre line
    rej_c = np.asarray(jax.jit(separated_on_axis)(va, vb, jnp.asarray(centre)))
    far = np.array([Polygon(a).distance(Polygon(b)) > 0.1 * np.sqrt(Polygon(a).area) for a, b in pairs])
    print(f"\n{rej_c.sum()} of {len(pairs)} pairs rejected along the centre line; {far.sum()} clearly apart")
    assert rej_c[far].mean() > 0.5
    # never a touching, sliver, nested or identical pair
    for kind in ("touching", "near_touching", "nested", "identical", "nested_shared_edge", "vertex_touch"):
        overlapping = np.array([Polygon(a).intersection(Polygon(b)).area > 0 for a, b in pairs]) & (kinds == kind)
        assert not np.any(rejected_any & overlapping), kind
    # a zero axis proves nothing
    assert not np.any(np.asarray(separated_on_axis(va, vb, jnp.zeros_like(va[:, 0]))))


def test_separating_axis_rejection_at_round_off_gaps():
    """Touching squares shifted apart by gaps from 1e-13 m to 1 m (1 km floes, float64): rejected only
    where the gap exceeds the stated tolerance (COLLINEAR_EPS x eps x coordinate size)."""
    from seaice_jax.overlap import COLLINEAR_EPS, separated_on_axis

    sq = np.array([[-500.0, -500.0], [500.0, -500.0], [500.0, 500.0], [-500.0, 500.0]])
    gaps = np.concatenate([-np.logspace(-13, 0, 14), [0.0], np.logspace(-13, 0, 14)])
    va = jnp.asarray(np.repeat(sq[None], len(gaps), 0))
    vb = jnp.asarray(sq[None] + np.stack([1000.0 + gaps, np.zeros_like(gaps)], 1)[:, None, :])
    rej = np.asarray(separated_on_axis(va, vb, jnp.asarray(np.tile([1.0, 0.0], (len(gaps), 1)))))
    tol = COLLINEAR_EPS * np.finfo(np.float64).eps * 1500.0
    assert not np.any(rej[gaps <= 0])
    assert np.all(rej[gaps > 4 * tol]) and not np.any(rej[gaps < 0.25 * tol])


def test_fast_clip_reduction_equals_the_reference_bit_for_bit():
    """The variadic-reduction clip (the values the narrow phase uses) and the three plain reductions
    (whose derivative the custom JVP takes) agree exactly, ties and exact zeros included."""
    from seaice_jax.overlap import _clip_fast, _clip_reference

    rng = np.random.default_rng(3)
    h = rng.normal(size=(200, 8, 8)) * 1e6
    h[:50] = np.round(h[:50] / 1e6)  # many exact zeros and ties
    h = jnp.asarray(h)
    qv = jnp.asarray(rng.random((200, 8)) < 0.9)
    fi = jnp.asarray(rng.random((200, 8, 8)) < 0.05)
    fo = jnp.asarray(rng.random((200, 8, 8)) < 0.05) & ~fi
    for axis, strict in ((0, False), (1, True)):
        h1 = jnp.roll(h, -1, axis=1 + axis)  # the end of each edge: the next vertex
        a = jax.vmap(lambda x, x1, q, i, o: _clip_fast(x, x1, axis, strict, q, i, o))(h, h1, qv, fi, fo)
        b = jax.vmap(lambda x, x1, q, i, o: _clip_reference(x, x1, axis, strict, q, i, o))(h, h1, qv, fi, fo)
        for x, y in zip(a, b):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_slab_clip_equals_the_full_clip(random_pairs):
    """The clip restricted to the edges that meet a pair's overlap slab (``overlap.slab_overlap``)
    gives the full clip's overlap, on the random, touching, nested, identical, vertex-touching and
    sliver pairs above, along the centre line (what the contact term uses) and along a random axis
    (the argument holds for any axis): every output equal to round-off of the pair's size.  The
    edge counts route a pair to it only when each polygon has at most ``k`` slab edges; with
    ``k = V`` every pair is routed, and the slab clip must still agree."""
    from seaice_jax.overlap import slab_overlap, slab_test

    pairs, kinds, ov = random_pairs
    va = jnp.asarray(np.stack([pad(a) for a, _ in pairs]))
    vb = jnp.asarray(np.stack([pad(b) for _, b in pairs]))
    centre = np.array([b.mean(0) - a.mean(0) for a, b in pairs])
    rng = np.random.default_rng(11)
    size = np.maximum(np.max(np.abs(np.asarray(va)), axis=(1, 2)), np.max(np.abs(np.asarray(vb)), axis=(1, 2)))
    for axis in (centre, rng.normal(size=centre.shape)):
        ax = jnp.asarray(axis)
        sep, count_a, count_b = (np.asarray(x) for x in jax.jit(slab_test)(va, vb, ax))
        for k in (4, V):
            fits = ~sep & (np.maximum(count_a, count_b) <= k)
            sl = jax.jit(lambda a, b, x: slab_overlap(a, b, x, k=k))(va, vb, ax)
            assert fits.sum() > 1000
            for name in ("area", "moment", "length", "dA_dxa", "dA_dxb", "dA_dtha", "dA_dthb"):
                # an output of dimension size^p: round-off of a few hundred eps x size^p (the Green
                # sums group the same segment terms differently).  The centroid is compared as the
                # first moment area x centroid (what a contact force's lever arm carries): of a
                # round-off sliver (area 1e-4 m^2 along a 300 m chord) the centroid itself is
                # ill-conditioned in either clip, its moment is not.
                p = {"area": 2, "moment": 3, "dA_dtha": 2, "dA_dthb": 2}.get(name, 1)

                def get(o, name=name):
                    if name == "moment":
                        return np.asarray(o.area)[:, None] * np.asarray(o.centroid)
                    return np.asarray(getattr(o, name))

                x, y = get(sl)[fits], get(ov)[fits]
                tol = 1e-13 * size[fits] ** p
                err = np.abs(x - y).reshape(len(tol), -1).max(axis=1)
                assert np.all(err <= tol), (name, k, kinds[fits][np.argmax(err / tol)], float(np.max(err / tol)))
            # the contact normal is defined where the chord is not round-off
            good = fits & (np.asarray(ov.length) > 1e-9 * size)
            np.testing.assert_allclose(np.asarray(sl.normal)[good], np.asarray(ov.normal)[good], atol=1e-9)
        # a pair the slab clip would truncate is not routed to it: with k = 4, some pairs need more
        print(f"\n{int(np.sum(~sep & (np.maximum(count_a, count_b) > 4)))} of {int(np.sum(~sep))} clipped pairs need the full clip")
