"""Fracture: non-local stress (eq. 10), principal stresses, Mohr-Coulomb envelope with cut-offs
(eqs. 5-9), bond breaking as masks, and the floe diagnostics.

Every figure the issue asks for is printed (run with ``-s`` to see them)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import seaice_jax as sj
from seaice_jax import bonds, diagnostics, fracture
from seaice_jax.geometry import centroid, signed_area
from seaice_jax.scene import polygons_of
from seaice_jax.scene.sheet import clip_to_box, voronoi_cells_in_box
from seaice_jax.step import make_context

F64 = jnp.float64
P = sj.Params()
update_bonds = jax.jit(fracture.update_bonds, static_argnums=0)


# ----------------------------------------------------------------------------- helpers
def _dedupe(poly, tol):
    keep = [k for k in range(len(poly)) if np.linalg.norm(poly[k] - poly[k - 1]) > tol]
    return np.asarray(poly)[keep]


def hex_patch(nx, ny, a):
    """A triangular lattice of regular hexagons (flat sides facing the 6 neighbours) clipped to the
    rectangle ``[0, nx a] x [0, ny a sqrt(3)/2]``.  Returns (polygons, W, H)."""
    dy = math.sqrt(3.0) / 2.0 * a
    W, H = nx * a, ny * dy
    ang = np.deg2rad(30.0 + 60.0 * np.arange(6))
    R = a / math.sqrt(3.0)
    polys = []
    for k in range(ny):
        for m in range(nx + 1):
            x, y = (m + 0.5 * (k % 2)) * a, (k + 0.5) * dy
            if x > W + 1e-9 * a:
                continue
            c = clip_to_box(np.stack([x + R * np.cos(ang), y + R * np.sin(ang)], 1), 0.0, 0.0, W, H)
            if len(c) < 3 or abs(signed_area(c)) < 1e-3 * a * a:
                continue
            polys.append(_dedupe(c, 1e-9 * a))
    return polys, W, H


def voronoi_patch(nx, ny, a, jitter=0.3, seed=0):
    rng = np.random.default_rng(seed)
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    seeds = np.stack([(ix.ravel() + 0.5) * a, (iy.ravel() + 0.5) * a], 1)
    seeds = seeds + (rng.random(seeds.shape) - 0.5) * jitter * a
    cells = voronoi_cells_in_box(seeds, (0.0, 0.0, nx * a, ny * a))
    return [_dedupe(c, 1e-9 * a) for c in cells], nx * a, ny * a


def edges_of(polys, W, H, tol):
    lo_x = np.array([p[:, 0].min() < tol for p in polys])
    hi_x = np.array([p[:, 0].max() > W - tol for p in polys])
    lo_y = np.array([p[:, 1].min() < tol for p in polys])
    hi_y = np.array([p[:, 1].max() > H - tol for p in polys])
    return lo_x, hi_x, lo_y, hi_y


def context(scene, params=P, config=None):
    cfg = config or sj.Config(contact=False)
    return make_context(cfg, params.astype(F64), scene.astype(F64), sj.Forcing().astype(F64))


def loads_at(ctx, scene, u, theta=None, vel=None, omega=None):
    n = scene.n_particles
    z2, z1 = jnp.zeros((n, 2), F64), jnp.zeros((n,), F64)
    return bonds.beam_loads(ctx.beam, ctx.scene, jnp.asarray(u, F64), z1 if theta is None else theta,
                            z2 if vel is None else vel, z1 if omega is None else omega)


def force_on_set(scene, f, members):
    """Total bond force on the particles of ``members`` from the particles outside it."""
    bi, bj = np.asarray(scene.bond_i), np.asarray(scene.bond_j)
    gi, gj = members[bi], members[bj]
    return f[gi & ~gj].sum(0) - f[gj & ~gi].sum(0)


def relaxed_patch(polys, W, H, a, eps, n_steps):
    """Boundary cells fixed at the affine displacement ``eps . (x - x_c)``, interior started there
    and relaxed (quasi-static, beam damping).  Returns (scene, sigma [N,2,2], macro [2,2], interior,
    max speed at the end)."""
    lo_x, hi_x, lo_y, hi_y = edges_of(polys, W, H, 1e-6 * a)
    touch = lo_x | hi_x | lo_y | hi_y
    scene = sj.scene_from_polygons(polys, fixed=touch)
    c = np.array([centroid(p) for p in polys])
    u0 = (c - np.array([W / 2, H / 2])) @ eps.T
    cfg = sj.Config.for_scene(scene, None, fracture=False, contact=False)
    dt = 0.4  # s; the stable estimate is about 1.0 s for these 1 km cells (sj.stable_timestep)
    state = sj.initial_state(scene, F64).replace(u=jnp.asarray(u0))
    n_frames = 4
    cfg = cfg.replace(steps_per_frame=max(1, n_steps // n_frames))
    d_s, d_p, d_f = scene.astype(F64), P.astype(F64), sj.Forcing().astype(F64)
    final, _ = jax.jit(lambda s: sj.simulate(cfg, d_p, d_s, d_f, dt, n_frames, state=s))(state)
    ctx = make_context(cfg, d_p, d_s, d_f)
    L = bonds.beam_loads(ctx.beam, d_s, final.u, final.theta, final.vel, final.omega)
    sigma = np.asarray(fracture.nonlocal_stress(d_s, L, d_s.bond_active, d_p.thickness))
    f = np.asarray(L["force_i"])
    h = float(P.thickness)
    # traction on each face of the patch = the external force holding that face / length / h
    t_right = -force_on_set(scene, f, hi_x) / (H * h)
    t_left = force_on_set(scene, f, lo_x) / (H * h)
    t_top = -force_on_set(scene, f, hi_y) / (W * h)
    t_bot = force_on_set(scene, f, lo_y) / (W * h)
    sxy_v = 0.5 * (t_right[1] + t_left[1])  # sigma_yx from the vertical faces
    sxy_h = 0.5 * (t_top[0] + t_bot[0])  # sigma_xy from the horizontal faces
    macro = np.array([[0.5 * (t_right[0] + t_left[0]), 0.5 * (sxy_v + sxy_h)],
                      [0.5 * (sxy_v + sxy_h), 0.5 * (t_top[1] + t_bot[1])]])
    # interior: neither touching the boundary nor bonded to a cell that does
    bi, bj = np.asarray(scene.bond_i), np.asarray(scene.bond_j)
    near = touch.copy()
    near[bj[touch[bi]]] = True
    near[bi[touch[bj]]] = True
    speed = float(jnp.max(safe_norm(final.vel)))
    return scene, sigma, macro, ~near, speed, (sxy_v, sxy_h)


def safe_norm(v):
    return jnp.sqrt(jnp.sum(v * v, axis=-1))


EPS = np.array([[1.0e-5, 0.3e-5], [0.3e-5, -0.5e-5]])  # a general (tension, compression, shear) strain


# ----------------------------------------------------------------------------- 1. stress of a strained patch
def test_nonlocal_stress_of_one_bond_uses_area_times_thickness():
    """Two squares, one stretched bond: sigma = N L / (2 A h) n n on both, tension positive."""
    sq = np.array([[0, 0], [1000, 0], [1000, 1000], [0, 1000.0]])
    scene = sj.scene_from_polygons([sq, sq + [1000, 0]])
    params = P.replace(thickness=2.0)
    ctx = context(scene, params)
    L = loads_at(ctx, scene, np.array([[0, 0], [0.1, 0.0]]))
    sig = np.asarray(fracture.nonlocal_stress(ctx.scene, L, ctx.scene.bond_active, ctx.params.thickness))
    N = float(L["axial"][0])
    assert N > 0
    expect = N * 1000.1 / (2 * 1.0e6 * 2.0)
    for k in range(2):
        np.testing.assert_allclose(sig[k], [[expect, 0], [0, 0]], rtol=1e-12, atol=1e-12 * expect)
    # a broken bond contributes nothing
    sig0 = fracture.nonlocal_stress(ctx.scene, L, jnp.zeros(1, bool), ctx.params.thickness)
    assert np.all(np.asarray(sig0) == 0)


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_stress_patch_hexagonal_matches_boundary_traction():
    """Issue check 1 (regular lattice): every interior particle's stress within 5% of the macroscopic
    stress measured as boundary force / boundary length / thickness, symmetric."""
    a = 1000.0
    polys, W, H = hex_patch(20, 20, a)
    scene, sigma, macro, interior, speed, (sxy_v, sxy_h) = relaxed_patch(polys, W, H, a, EPS, n_steps=2000)
    scale = np.linalg.norm(macro)
    err = np.linalg.norm(sigma[interior] - macro, axis=(1, 2)) / scale
    asym = np.max(np.abs(sigma - np.swapaxes(sigma, 1, 2)))
    print(f"\nhex patch: {scene.n_active} cells, {interior.sum()} interior; macro stress [Pa] "
          f"{np.round(macro.ravel(), 1).tolist()}; interior error |sigma_i - macro| / |macro|: "
          f"max {err.max():.4f}, median {np.median(err):.4f}; asymmetry {asym:.2e} Pa; macro sigma_xy "
          f"from vertical / horizontal faces {sxy_v:.1f} / {sxy_h:.1f} Pa; final max speed {speed:.2e} m/s")
    assert speed < 1e-7  # quasi-static (the imposed displacement is ~0.1 m)
    assert interior.sum() > 200
    assert err.max() < 0.05
    assert asym <= 1e-12 * scale
    assert abs(sxy_v - sxy_h) < 0.05 * scale


@pytest.mark.slow  # 12-27 s; the hexagonal stress patch stays (issue 15 item 3: the default run was 10 min 28 s alone at 82b5016)
def test_stress_patch_voronoi_mean_matches_boundary_traction():
    """Issue check 1 (irregular Voronoi cells): the area-weighted mean interior stress within 5%;
    the per-particle scatter is reported (it is not small: the non-local stress of an irregular cell
    depends on its own geometry)."""
    a = 1000.0
    polys, W, H = voronoi_patch(14, 14, a)
    scene, sigma, macro, interior, speed, _ = relaxed_patch(polys, W, H, a, EPS, n_steps=4000)
    area = np.asarray(scene.area)[interior]
    mean = (sigma[interior] * area[:, None, None]).sum(0) / area.sum()
    scale = np.linalg.norm(macro)
    err_mean = np.linalg.norm(mean - macro) / scale
    err = np.linalg.norm(sigma[interior] - macro, axis=(1, 2)) / scale
    print(f"\nvoronoi patch: {interior.sum()} interior; mean error {err_mean:.4f}; per-particle error "
          f"median {np.median(err):.3f}, max {err.max():.3f}; final max speed {speed:.2e} m/s")
    assert speed < 1e-7
    assert err_mean < 0.05


# ----------------------------------------------------------------------------- principal stresses
def test_principal_stresses_match_eigh():
    rng = np.random.default_rng(0)
    s = rng.normal(size=(2000, 2, 2)) * 1e5
    s = 0.5 * (s + np.swapaxes(s, 1, 2))
    s1, s2, n1 = (np.asarray(x) for x in fracture.principal_stresses(jnp.asarray(s)))
    w = np.linalg.eigvalsh(s)
    np.testing.assert_allclose(s1, w[:, 1], rtol=1e-12, atol=1e-7)
    np.testing.assert_allclose(s2, w[:, 0], rtol=1e-12, atol=1e-7)
    np.testing.assert_allclose(np.einsum("kij,kj->ki", s, n1), s1[:, None] * n1, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(n1, axis=1), 1.0, rtol=1e-14)
    assert np.all(n1[:, 0] >= 0)


def test_principal_stresses_gradient_finite_at_isotropic_stress():
    def f(s):
        s1, s2, n1 = fracture.principal_stresses(s)
        return jnp.sum(s1 * 2.0 + s2 + n1[..., 0] + 3.0 * n1[..., 1])

    grad, jacfwd = jax.jit(jax.grad(f)), jax.jit(jax.jacfwd(f))
    for s in (jnp.zeros((2, 2), F64), 5e4 * jnp.eye(2, dtype=F64), -2e5 * jnp.eye(2, dtype=F64)):
        g = grad(s)
        jf = jacfwd(s)
        assert np.all(np.isfinite(np.asarray(g))) and np.all(np.isfinite(np.asarray(jf)))
        s1, s2, n1 = fracture.principal_stresses(s)
        assert float(s1) == float(s2) == float(s[0, 0])
        np.testing.assert_array_equal(np.asarray(n1), [1.0, 0.0])


# ----------------------------------------------------------------------------- 2. the envelope
MU = 0.7
S_ = math.sqrt(MU**2 + 1.0)


def test_uniaxial_compression_fails_at_sigma_c():
    """Compression-positive eq. 5 through the one sign-convention function: uniaxial compression
    (sigma_1 = 0, sigma_2 = -X) fails at X = sigma_c = 2c / (sqrt(mu^2+1) - mu)."""
    c = np.array([40e3, 48e3, 56e3])
    sigma_c = 2 * c / (S_ - MU)
    np.testing.assert_allclose(sigma_c, [153652.445, 184382.934, 215113.423], rtol=1e-8)  # by hand, mu = 0.7
    for fac, fails in ((1 - 1e-9, False), (1 + 1e-9, True)):
        env = fracture.mohr_coulomb_margin(jnp.zeros(3), jnp.asarray(-fac * sigma_c), jnp.asarray(c), P)
        assert np.all(np.asarray(env.fails) == fails), (fac, env)
    # the compressive cut-off (-192 kPa on the mean, i.e. 384 kPa uniaxial) does not come first
    assert np.all(sigma_c / 2 < -P.sigma_Nc)


def test_uniaxial_tension_fails_at_sigma_c_over_q():
    """Uniaxial tension (sigma_1 = T, sigma_2 = 0) fails on the Coulomb line at T = sigma_c / q =
    2c / (sqrt(mu^2+1) + mu), well before the tensile cut-off (2 sigma_Nt = 160 kPa uniaxial)."""
    c = np.array([40e3, 48e3, 56e3])
    q = (S_ + MU) ** 2
    T = 2 * c / (S_ - MU) / q
    np.testing.assert_allclose(T, 2 * c / (S_ + MU), rtol=1e-12)
    np.testing.assert_allclose(T, [41652.445, 49982.934, 58313.423], rtol=1e-8)  # by hand
    np.testing.assert_allclose(float(P.q()), q, rtol=1e-14)
    for fac, fails in ((1 - 1e-9, False), (1 + 1e-9, True)):
        env = fracture.mohr_coulomb_margin(jnp.asarray(fac * T), jnp.zeros(3), jnp.asarray(c), P)
        assert np.all(np.asarray(env.fails) == fails)
        assert np.all(np.asarray(env.tension) < 0)  # not the cut-off


def test_compressive_cutoff():
    """Eq. 7: equi-biaxial compression never meets the Coulomb line; it fails at s_m = sigma_Nc."""
    c = jnp.asarray(48e3)
    for fac, fails in ((1 - 1e-9, False), (1 + 1e-9, True)):
        s = fac * P.sigma_Nc
        env = fracture.mohr_coulomb_margin(jnp.asarray(s), jnp.asarray(s), c, P)
        assert bool(env.fails) == fails
        assert float(env.coulomb) < 0
    env = fracture.mohr_coulomb_margin(jnp.asarray(P.sigma_Nc), jnp.asarray(P.sigma_Nc), c, P)
    assert bool(env.fails)  # on the cut-off: fails (eq. 7 is <=)


def test_tensile_cutoff():
    """Eq. 6.  With Table 1 the Coulomb apex c / mu (57-80 kPa) is at or below sigma_Nt = 80 kPa, so the
    tensile cut-off never decides; with sigma_Nt = 30 kPa it does."""
    c = jnp.asarray(48e3)
    apex = 48e3 / MU
    for fac, fails in ((1 - 1e-9, False), (1 + 1e-9, True)):  # Table 1: the apex decides
        env = fracture.mohr_coulomb_margin(jnp.asarray(fac * apex), jnp.asarray(fac * apex), c, P)
        assert bool(env.fails) == fails
        assert float(env.tension) < 0
    np.testing.assert_allclose(P.c_max / MU, P.sigma_Nt, rtol=1e-12)  # the strongest particle's apex
    p30 = P.replace(sigma_Nt=30e3)
    for fac, fails in ((1 - 1e-9, False), (1 + 1e-9, True)):
        s = fac * 30e3
        env = fracture.mohr_coulomb_margin(jnp.asarray(s), jnp.asarray(s), c, p30)
        assert bool(env.fails) == fails
        assert float(env.coulomb) < 0


def _closed_form_fails(s1, s2, c, p):
    """Independent closed form: the invariant (neXtSIM) form tau + sin(phi) s_m > c cos(phi) with
    tan(phi) = mu, plus the two mean-stress cut-offs (tension positive)."""
    phi = np.arctan(p.mu)
    s_m, tau = 0.5 * (s1 + s2), 0.5 * (s1 - s2)
    return (tau + np.sin(phi) * s_m > c * np.cos(phi)) | (s_m >= p.sigma_Nt) | (s_m <= p.sigma_Nc)


@pytest.mark.parametrize("sigma_Nt", [80e3, 30e3])
def test_envelope_random_states_agree_with_closed_form(sigma_Nt):
    p = P.replace(sigma_Nt=sigma_Nt)
    rng = np.random.default_rng(1)
    n = 200_000
    a = rng.uniform(-450e3, 150e3, size=(2, n))
    s1, s2 = a.max(0), a.min(0)
    c = rng.uniform(p.c_min, p.c_max, size=n)
    env = fracture.mohr_coulomb_margin(jnp.asarray(s1), jnp.asarray(s2), jnp.asarray(c), p)
    got = np.asarray(env.fails)
    want = _closed_form_fails(s1, s2, c, p)
    # leave out states within 1e-6 Pa of a branch (round-off decides there)
    near = np.minimum.reduce([np.abs(np.asarray(env.coulomb)), np.abs(np.asarray(env.tension)),
                              np.abs(np.asarray(env.compression))]) < 1e-6
    agree = (got == want) | near
    by = {name: int(np.sum(np.asarray(getattr(env, name)) >= 0)) for name in ("coulomb", "tension", "compression")}
    print(f"\nenvelope (sigma_Nt = {sigma_Nt / 1e3:g} kPa): {n} random states, {int(got.sum())} fail "
          f"(outside each branch: {by}), {int(np.sum(got == want))} agree with the closed form, "
          f"{int(near.sum())} within 1e-6 Pa of a branch")
    assert np.all(agree)
    assert by["coulomb"] > 1000 and by["compression"] > 1000
    if sigma_Nt < 50e3:
        assert np.sum((np.asarray(env.tension) >= 0) & (np.asarray(env.coulomb) <= 0)) > 100

    # just inside / just outside, along rays from an interior point to the envelope
    s1c, s2c = jnp.asarray(s1[:2000]), jnp.asarray(s2[:2000])
    s1c, s2c = np.asarray(s1c), np.asarray(s2c)
    cc = c[:2000]
    theta = rng.uniform(0, 2 * np.pi, 2000)
    d1, d2 = np.cos(theta), np.sin(theta)
    o1, o2 = -20e3, -40e3  # inside for every cohesion in range
    lo, hi = np.zeros(2000), np.full(2000, 2e6)
    for _ in range(200):  # bisection on the closed form
        mid = 0.5 * (lo + hi)
        x1, x2 = o1 + mid * d1, o2 + mid * d2
        f = _closed_form_fails(np.maximum(x1, x2), np.minimum(x1, x2), cc, p)
        lo, hi = np.where(f, lo, mid), np.where(f, mid, hi)
    for r, fails in ((lo * (1 - 1e-7), False), (hi * (1 + 1e-7), True)):
        x1, x2 = o1 + r * d1, o2 + r * d2
        env = fracture.mohr_coulomb_margin(jnp.asarray(np.maximum(x1, x2)), jnp.asarray(np.minimum(x1, x2)),
                                           jnp.asarray(cc), p)
        assert np.all(np.asarray(env.fails) == fails)


# ----------------------------------------------------------------------------- bond breaking (unit)
def _star():
    """A square centre particle 0 with neighbours 1 (+x), 2 (-x), 3 (+y)."""
    sq = np.array([[0, 0], [1000, 0], [1000, 1000], [0, 1000.0]])
    polys = [sq, sq + [1000, 0], sq - [1000, 0], sq + [0, 1000]]
    return sj.scene_from_polygons(polys, bonds=[(0, 1), (0, 2), (0, 3)], cohesion_seed=3)


def _fake_loads(scene, axial):
    d = np.asarray(scene.bond_d0)
    n = d / np.linalg.norm(d, axis=1, keepdims=True)
    axial = np.asarray(axial, float)
    z = np.zeros(len(axial))
    return {"force_i": jnp.asarray(axial[:, None] * n), "chord": jnp.asarray(d), "axial": jnp.asarray(axial),
            "shear": jnp.asarray(z), "moment_i": jnp.asarray(z), "moment_j": jnp.asarray(z)}


def test_nonlocal_breaks_the_more_tensile_side_only():
    scene = _star()
    ctx = context(scene)
    cfg = sj.Config(fracture=True, contact=False)
    intact = jnp.ones(3, bool)
    # 0 is pulled in x (bonds to 1 and 2), more strongly towards 1; bond 0-3 slightly compressed
    loads = _fake_loads(scene, [0.7e8, 0.6e8, -1e6])
    new, diag = update_bonds(cfg, ctx, loads, intact)
    s1 = np.asarray(diag["sigma_1"])
    # sigma_1(0) = (0.7e8 + 0.6e8) * 1000 m / (2 * 1e6 m^3) = 65 kPa: outside for any cohesion in
    # 40-56 kPa (uniaxial tensile strength 41.7-58.3 kPa); 1 and 2 (35, 30 kPa) are inside
    np.testing.assert_allclose(s1[:3], [65e3, 35e3, 30e3], rtol=1e-3)
    np.testing.assert_array_equal(np.asarray(diag["particle_failed"]), [True, False, False, False])
    np.testing.assert_array_equal(np.asarray(new), [False, True, True])  # the +x side (to 1) broke
    # the same with the loads swapped: the -x side breaks
    new2, _ = update_bonds(cfg, ctx, _fake_loads(scene, [0.6e8, 0.7e8, -1e6]), intact)
    np.testing.assert_array_equal(np.asarray(new2), [True, False, True])
    # permanence and masks only: a broken bond stays broken, shapes unchanged
    again, _ = update_bonds(cfg, ctx, _fake_loads(scene, [0.0, 0.0, 0.0]), new)
    np.testing.assert_array_equal(np.asarray(again), np.asarray(new))
    assert new.shape == intact.shape and new.dtype == jnp.bool_
    # below the envelope nothing breaks
    keep, d = update_bonds(cfg, ctx, _fake_loads(scene, [1e7, 1e7, 0.0]), intact)
    assert np.all(np.asarray(keep)) and not np.any(np.asarray(d["particle_failed"]))


def test_local_mode_breaks_single_bonds():
    scene = _star()
    ctx = context(scene)
    cfg = sj.Config(fracture=True, fracture_mode="local", contact=False)
    vol = np.asarray(fracture.bond_tributary_volume(ctx.scene, 1.0))
    np.testing.assert_allclose(vol, [1e6 / 3 + 1e6, 1e6 / 3 + 1e6, 1e6 / 3 + 1e6])
    c = np.asarray(fracture.cohesion(P, scene))
    # bond 0-1 pulled just above its uniaxial tensile strength, the other two just below theirs
    T = 2 * np.minimum(c[0], c[[1, 2, 3]]) / (S_ + MU)  # local stress N L / Omega_b at failure
    N = T * vol / 1000.0 * np.array([1 + 1e-6, 1 - 1e-6, 1 - 1e-6])
    new, diag = update_bonds(cfg, ctx, _fake_loads(scene, N), jnp.ones(3, bool))
    np.testing.assert_array_equal(np.asarray(new), [False, True, True])
    np.testing.assert_array_equal(np.asarray(diag["particle_failed"]), [True, True, False, False])


def test_padding_never_fails_and_stays_finite():
    sq = np.array([[0, 0], [1000, 0], [1000, 1000], [0, 1000.0]])
    scene = sj.scene_from_polygons([sq, sq + [1000, 0]], particle_capacity=4, bond_capacity=3)
    ctx = context(scene)
    for mode in ("nonlocal", "local"):
        cfg = sj.Config(fracture=True, contact=False, fracture_mode=mode)
        u = jnp.asarray([[0, 0], [5.0, 0], [0, 0], [0, 0]], F64)  # bond far beyond failure

        def f(u):
            L = loads_at(ctx, scene, u)
            new, diag = fracture.update_bonds(cfg, ctx, L, ctx.scene.bond_active)
            return jnp.sum(diag["sigma_1"] ** 2 + diag["sigma_2"]) + jnp.sum(diag["failure_margin"]), (new, diag)

        (val, (new, diag)), g = jax.jit(jax.value_and_grad(f, has_aux=True))(u)
        assert np.isfinite(float(val)) and np.all(np.isfinite(np.asarray(g)))
        for k in ("sigma_1", "sigma_2", "failure_margin"):
            assert np.all(np.isfinite(np.asarray(diag[k])))
        assert np.all(np.asarray(diag["sigma_1"])[2:] == 0)
        assert not np.any(np.asarray(diag["particle_failed"])[2:])
        np.testing.assert_array_equal(np.asarray(new), [False, False, False])


# ----------------------------------------------------------------------------- 3. specimens
def specimen(nx=12, ny=6, a=1000.0, seed=1):
    polys, W, H = voronoi_patch(nx, ny, a, seed=seed)
    lo_x, hi_x, _, _ = edges_of(polys, W, H, 1e-6 * a)
    return sj.scene_from_polygons(polys, fixed=lo_x | hi_x), lo_x, hi_x, W, H


def pull(scene, left, right, W, sign, rate, strain, mode="nonlocal", n_out=40):
    bv = np.zeros((scene.n_particles, 2))
    bv[right, 0] = sign * 0.5 * rate * W
    bv[left, 0] = -sign * 0.5 * rate * W
    forcing = sj.Forcing(boundary_velocity=bv)
    cfg = sj.Config.for_scene(scene, forcing, fracture=True, contact=False, fracture_mode=mode)
    duration = strain / rate
    return sj.run(scene, P, forcing, duration=duration, config=cfg, output_interval=duration / n_out,
                  progress=False)


def grip_stress(scene, traj, left, right, H):
    ctx = context(scene)
    x_ref = np.asarray(scene.x_ref)
    fn = jax.jit(lambda u, th, v, om: bonds.beam_loads(ctx.beam, ctx.scene, u, th, v, om)["force_i"])
    out = []
    for k in range(traj.n_frames):
        f = np.asarray(fn(jnp.asarray(traj.positions[k] - x_ref), jnp.asarray(traj.angles[k]),
                          jnp.asarray(traj.velocities[k]), jnp.asarray(traj.spins[k]))) * traj.bond_intact[k][:, None]
        out.append(0.5 * (-force_on_set(scene, f, right)[0] + force_on_set(scene, f, left)[0]) / (H * P.thickness))
    return np.array(out)


def crack_angle(scene, traj):
    """Angle [deg] to the load (x) axis of the principal axis of the broken bonds that separate floes."""
    intact = traj.bond_intact[-1]
    _, lab = diagnostics.floe_labels(scene, intact)
    bi, bj = np.asarray(scene.bond_i), np.asarray(scene.bond_j)
    sep = np.asarray(scene.bond_active) & ~intact & (lab[bi] != lab[bj])
    mid = 0.5 * (traj.positions[-1][bi[sep]] + traj.positions[-1][bj[sep]])
    c = mid - mid.mean(0)
    axis = np.linalg.eigh(c.T @ c)[1][:, -1]
    return math.degrees(math.atan2(abs(axis[1]), abs(axis[0]))), int(sep.sum())


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_specimen_tension_cracks_perpendicular_to_the_load():
    scene, left, right, W, H = specimen()
    traj = pull(scene, left, right, W, +1.0, rate=4e-7, strain=1.2e-3)
    stress = grip_stress(scene, traj, left, right, H)
    n_frag = diagnostics.n_fragments(scene, traj.bond_intact[-1])
    ang, n_sep = crack_angle(scene, traj)
    c = np.asarray(fracture.cohesion(P, scene))
    t_particle = 2 * c / (S_ + MU)
    print(f"\ntension specimen: effective tensile strength {stress.max() / 1e3:.1f} kPa (particle uniaxial "
          f"strength {t_particle.min() / 1e3:.1f}-{t_particle.max() / 1e3:.1f} kPa); {n_frag} fragments; crack "
          f"({n_sep} separating bonds) at {ang:.0f} deg to the load")
    assert np.all(np.isfinite(traj.positions)) and np.all(np.isfinite(traj.diagnostics["sigma_1"]))
    assert n_frag >= 2
    assert ang > 60.0
    assert 0.3 * t_particle.min() < stress.max() < 1.2 * t_particle.max()
    assert abs(stress[-1]) < 0.05 * stress.max()  # separated: no load left


@pytest.mark.slow  # 22-49 s, a full fracture run; the tension specimen stays (issue 15 item 3: the default run was 10 min 28 s alone at 82b5016)
def test_specimen_compression_fails():
    scene, left, right, W, H = specimen()
    traj = pull(scene, left, right, W, -1.0, rate=8e-7, strain=2.4e-3)
    stress = -grip_stress(scene, traj, left, right, H)
    k = int(np.argmax(stress))
    real = np.asarray(scene.bond_active)
    broken = (real[None] & ~traj.bond_intact).sum(1)
    c = np.asarray(fracture.cohesion(P, scene))
    sc = 2 * c / (S_ - MU)
    print(f"\ncompression specimen: effective compressive strength {stress[k] / 1e3:.1f} kPa (particle "
          f"uniaxial strength {sc.min() / 1e3:.1f}-{sc.max() / 1e3:.1f} kPa); {broken[-1]} bonds broken; "
          f"stress at the end {stress[-1] / 1e3:.1f} kPa")
    assert np.all(np.isfinite(traj.positions))
    assert broken[-1] > 10
    assert k < traj.n_frames - 1 and stress[-1] < 0.7 * stress[k]  # softened after the peak
    assert 0.2 * sc.min() < stress[k] < 1.2 * sc.max()


# ----------------------------------------------------------------------------- 4. after fracture
@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_fully_broken_scene_moves_like_unbonded_particles():
    """Every bond broken from the start: the run is finite and identical to the same particles with
    no bonds at all (free drift)."""
    base = sj.sheet(4, 3, 1000.0, wall="none")
    polys = polygons_of(base)
    unbonded = sj.scene_from_polygons(polys, bonds="none")
    forcing = sj.Forcing(wind=sj.forcing.constant(5.0, -12.0))
    cfg = sj.Config.for_scene(base, forcing, fracture=True, contact=False)
    st = sj.initial_state(base, F64).replace(bond_intact=jnp.zeros(base.n_bonds, bool))
    a = sj.run(base, P, forcing, duration=1800.0, dt=1.0, config=cfg, state=st, output_interval=600.0,
               progress=False)
    cfg0 = sj.Config.for_scene(unbonded, forcing, contact=False)
    b = sj.run(unbonded, P, forcing, duration=1800.0, dt=1.0, config=cfg0, output_interval=600.0, progress=False)
    assert np.all(np.isfinite(a.positions)) and np.all(np.isfinite(a.diagnostics["sigma_1"]))
    assert np.all(a.diagnostics["sigma_1"] == 0)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-9)
    assert np.all(np.linalg.norm(a.velocities[-1], axis=1) > 0.1)  # drifting


@pytest.mark.slow  # 14-31 s; benchmarks/extremes.py and the slow test_extremes cover it too (issue 15 item 3: the default run was 10 min 28 s alone at 82b5016)
def test_everything_breaks_and_the_run_stays_finite():
    """Very weak ice pulled apart by random body forces fractures completely: nothing is NaN, every
    particle ends as its own fragment and moves on freely."""
    scene = sj.sheet(4, 3, 1000.0, wall="none")
    weak = P.replace(c_min=1.0, c_max=2.0, sigma_Nt=10.0, sigma_Nc=-10.0)
    rng = np.random.default_rng(0)
    forcing = sj.Forcing(body_force=rng.normal(size=(scene.n_particles, 2)) * 1e5)
    cfg = sj.Config.for_scene(scene, forcing, fracture=True, contact=False)
    traj = sj.run(scene, weak, forcing, duration=2 * 3600.0, dt=1.0, config=cfg, output_interval=1800.0,
                  progress=False)
    real = np.asarray(scene.bond_active)
    assert np.all(np.isfinite(traj.positions)) and np.all(np.isfinite(traj.velocities))
    assert np.all(np.isfinite(traj.diagnostics["sigma_1"])) and np.all(np.isfinite(traj.diagnostics["sigma_2"]))
    assert (traj.bond_intact[-1] & real).sum() == 0
    assert diagnostics.n_fragments(scene, traj.bond_intact[-1]) == scene.n_active
    assert np.all(traj.diagnostics["sigma_1"][-1] == 0) and np.all(traj.diagnostics["sigma_2"][-1] == 0)
    np.testing.assert_array_equal(diagnostics.damage(scene, traj.bond_intact[-1]), traj.diagnostics["damage"][-1])
    # each particle now drifts along its own load (no bond holds it back)
    f = np.asarray(forcing.body_force)
    cos = np.sum(traj.velocities[-1] * f, axis=1) / (np.linalg.norm(traj.velocities[-1], axis=1) * np.linalg.norm(f, axis=1))
    assert np.all(cos > 0.99)


# ----------------------------------------------------------------------------- 5. gradients before failure
def _gradient_setup():
    scene = sj.sheet(4, 3, 1000.0, wall="east")
    d_s = scene.astype(F64)
    forcing = sj.Forcing(wind=sj.forcing.constant(0.0, -8.0)).astype(F64)
    cfg = sj.Config.for_scene(scene, forcing, fracture=True, contact=False, steps_per_frame=40, checkpoint=True)
    state0 = sj.initial_state(scene, F64)

    def J(cfg, x, w):
        """sum of the final y-displacements + w * (sum of the last frame's sigma_1 - sigma_2) / 1 kPa,
        as a function of x = (E_b / 5e8, C_a / 1.5e-3)."""
        params = P.astype(F64).replace(E_b=x[0] * 5e8, C_a=x[1] * 1.5e-3)
        final, frames = sj.simulate(cfg, params, d_s, forcing, 1.0, 3, state=state0)
        val = jnp.sum(final.u[:, 1])
        if cfg.fracture:
            val = val + w * 1e-3 * (jnp.sum(frames["sigma_1"][-1]) - jnp.sum(frames["sigma_2"][-1]))
        return val, (frames["bond_intact"], frames.get("sigma_1"))

    return scene, cfg, J


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_gradients_before_failure_match_finite_differences():
    """Issue check 5: fracture on, ice loaded but nothing broken: reverse-mode gradients of a quantity
    that includes the non-local stress match central differences (float64)."""
    scene, cfg_on, J = _gradient_setup()
    x0 = jnp.asarray([1.0, 1.0], F64)
    vg = jax.jit(jax.value_and_grad(lambda x, w: J(cfg_on, x, w), has_aux=True))
    (_, (intact, s1)), g = vg(x0, 1.0)
    assert np.all(np.asarray(intact) == np.asarray(scene.bond_active)[None])  # nothing broke
    assert float(jnp.max(s1)) > 100.0  # but the ice is loaded
    h = 1e-5
    g = np.asarray(g)
    for w in (1.0, 0.0):
        gw = g if w == 1.0 else np.asarray(vg(x0, w)[1])
        fd = np.array([(float(vg(x0 + h * e, w)[0][0]) - float(vg(x0 - h * e, w)[0][0])) / (2 * h) for e in np.eye(2)])
        rel = np.abs(gw - fd) / np.abs(fd)
        print(f"\ngradient before failure (stress weight {w}): autodiff {gw}, central FD {fd}, relative error {rel}")
        assert np.all(np.isfinite(gw))
        assert np.all(rel < 1e-6)


@pytest.mark.slow
def test_fracture_term_leaves_pre_failure_gradients_unchanged():
    scene, cfg_on, J = _gradient_setup()
    x0 = jnp.asarray([1.0, 1.0], F64)
    g_on = jax.jit(jax.grad(lambda x: J(cfg_on, x, 0.0)[0]))(x0)
    g_off = jax.jit(jax.grad(lambda x: J(cfg_on.replace(fracture=False), x, 0.0)[0]))(x0)
    np.testing.assert_allclose(np.asarray(g_on), np.asarray(g_off), rtol=1e-12)


# ----------------------------------------------------------------------------- diagnostics
def test_floe_labels_and_sizes():
    sq = np.array([[0, 0], [1000, 0], [1000, 1000], [0, 1000.0]])
    polys = [sq + [1000 * k, 0] for k in range(5)]
    scene = sj.scene_from_polygons(polys, particle_capacity=6, bond_capacity=5)
    intact = np.array([True, False, True, True, False])  # bonds 0-1 | 1-2 broken | 2-3, 3-4, padding
    n, lab = diagnostics.floe_labels(scene, intact)
    assert n == 2
    np.testing.assert_array_equal(lab, [0, 0, 1, 1, 1, -1])
    np.testing.assert_allclose(diagnostics.floe_areas(scene, intact), [2e6, 3e6])
    assert diagnostics.n_fragments(scene, intact, min_particles=3) == 1
    np.testing.assert_array_equal(diagnostics.damage(scene, intact), [0, 1, 1, 0, 0, 0])
    assert diagnostics.n_intact(intact, scene) == 3
    sizes, counts = diagnostics.floe_size_distribution([2e6, 3e6])
    np.testing.assert_allclose(sizes, 2 * np.sqrt(np.array([2e6, 3e6]) / np.pi))
    np.testing.assert_array_equal(counts, [2, 1])
    fixed_scene = sj.scene_from_polygons(polys, fixed=[True, False, False, False, True])
    n2, lab2 = diagnostics.floe_labels(fixed_scene, intact[:4], include_fixed=False)
    assert n2 == 2 and lab2[0] == -1 and lab2[4] == -1


# ----------------------------------------------------------------------------- 6. non-local vs local (slow)
@pytest.mark.slow
def test_nonlocal_against_local_fragments():
    """Issue check 6 (the figures are in experiments/specimen/README.md): the same 24 x 12 specimen in
    quasi-static compression fragments far more, and fails earlier, with local failure."""
    scene, left, right, W, H = specimen(24, 12)
    out = {}
    for mode in ("nonlocal", "local"):
        traj = pull(scene, left, right, W, -1.0, rate=1e-7, strain=1.5e-3, mode=mode, n_out=60)
        out[mode] = (float(-grip_stress(scene, traj, left, right, H).min()),
                     diagnostics.n_fragments(scene, traj.bond_intact[-1]),
                     int((np.asarray(scene.bond_active) & ~traj.bond_intact[-1]).sum()))
    print(f"\nnon-local vs local (compression, 24 x 12): (strength Pa, fragments, broken bonds) {out}")
    assert out["local"][0] < out["nonlocal"][0]
    assert out["local"][1] > 5 * out["nonlocal"][1]
