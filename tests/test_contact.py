"""Hopkins ridging contact (seaice_jax.contact): conservation, energy, force balance, Coulomb,
gradients, bond breaking, and the overflow path of the host driver.

Issue 4, "what must be true" 2-4 and 6.  The scenes are square floes of 1 km (so the contact
length and the elastic energy ``k_e A_e^2 / (2 L)`` of a face contact are known in closed form).
Chunks are compiled once per configuration and reused across scenes of the same shape
(explicit capacities), to keep the test time down.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import seaice_jax as sj
from seaice_jax import contact, contact_buffers, overlap, partition
from seaice_jax.rollout import make_prime
from seaice_jax.step import make_context, prepare

A = 1000.0  # floe side [m]


def square(cx, cy, a=A, angle=0.0):
    h = a / 2
    p = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
    c, s = np.cos(angle), np.sin(angle)
    return p @ np.array([[c, s], [-s, c]]) + [cx, cy]


_COMPILED = {}


def compiled(cfg):
    if cfg not in _COMPILED:
        _COMPILED[cfg] = (jax.jit(sj.make_chunk(cfg)), jax.jit(make_prime(cfg)))
    return _COMPILED[cfg]


def evolve(cfg, params, scene, forcing, dt, n_chunks, state=None, frames=None):
    """Run ``n_chunks`` chunks; returns the list of states after each chunk (first: the start).
    If ``frames`` is a list, the frames within the chunks are appended to it."""
    chunk, prime = compiled(cfg)
    dtype = cfg.dtype
    d, f, p = scene.astype(dtype), forcing.astype(dtype), params.astype(dtype)
    dt = jnp.asarray(dt, dtype)
    st = prepare(cfg, state if state is not None else sj.initial_state(scene, dtype), d)
    st = prime(st, p, d, f, dt)
    out = [st]
    for _ in range(n_chunks):
        st, fr = chunk(st, p, d, f, dt)
        assert not contact_buffers.overflowed(st), contact_buffers.describe_flags(int(st.extra["contact"].flags))
        assert int(st.bad_step) < 0
        out.append(st)
        if frames is not None:
            frames.extend(dict(zip(fr, x)) for x in zip(*(np.asarray(v) for v in fr.values())))
    return out


def mass(params, scene):
    return np.asarray(params.rho_i * params.thickness * scene.area), np.asarray(params.rho_i * params.thickness * scene.second_moment)


def momenta(params, scene, st):
    m, inertia = mass(params, scene)
    x = np.asarray(scene.x_ref, np.float64) + np.asarray(st.u, np.float64)
    v, w = np.asarray(st.vel, np.float64), np.asarray(st.omega, np.float64)
    p = np.einsum("n,nk->k", m, v)
    L = np.sum(m * (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0]) + inertia * w)
    ke = 0.5 * np.sum(m * np.sum(v * v, axis=1) + inertia * w * w)
    return p, L, ke


def pair_state(st):
    h = st.extra["contact"]
    v = np.asarray(h.valid)
    return {k: np.asarray(getattr(h, k))[v] for k in ("pair_i", "pair_j", "ridged", "offset", "f_n", "f_t", "xi")}


# 2 free floes, no drag: the collision configuration (one compile for every collision test)
COLLISION = sj.Config(bonds=False, wind=False, ocean_drag=False, spin_drag=False, contact=True,
                      steps_per_frame=20, frames_per_chunk=5, contact_capacity=4, contact_scan_capacity=16, contact_narrow_capacity=4,
                      contact_skin=400.0)


def collision(params, v0, dy=0.0, angle=0.0, dtype="float64", gap=1.0, duration=600.0, dt_fraction=0.2, frames=None):
    """Floe 0 at (0, 5 km), floe 1 (turned by ``angle``) ``gap`` to its right (clear of its turned
    corners) and ``dy`` higher; they approach at ``v0`` each."""
    half = 0.5 * A * (abs(np.cos(angle)) + abs(np.sin(angle)))  # half width of the turned square
    scene = sj.scene_from_polygons([square(0.0, 5000.0), square(0.5 * A + half + gap, 5000.0 + dy, angle=angle)],
                                   bonds="none")
    assert float(overlap.convex_overlap(jnp.asarray(scene.vertices[0]),
                                        jnp.asarray(scene.vertices[1] + scene.x_ref[1] - scene.x_ref[0])).area) == 0
    cfg = COLLISION.replace(precision=dtype)
    dt = dt_fraction * contact.stable_dt(params, scene, cfg)
    st0 = sj.initial_state(scene, cfg.dtype, velocity=np.array([[v0, 0.0], [-v0, 0.0]]))
    n = int(np.ceil(duration / (cfg.steps_per_frame * cfg.frames_per_chunk * dt)))
    return scene, evolve(cfg, params, scene, sj.Forcing(), dt, n, state=st0, frames=frames)


# ----------------------------------------------------------------------------- which scenes
def test_scene_needs_contact():
    sheet = sj.sheet(nx=6, ny=4, spacing=1000.0, wall="none")
    assert not contact.scene_needs_contact(sheet, fracture=False)
    assert contact.scene_needs_contact(sheet, fracture=True)
    assert not sj.Config.for_scene(sheet, sj.Forcing()).contact
    assert sj.Config.for_scene(sheet, sj.Forcing(), fracture=True).contact
    loose = sj.scene_from_polygons([square(0, 0), square(2000, 0)], bonds="none")
    assert contact.scene_needs_contact(loose, fracture=False)
    assert sj.Config.for_scene(loose, sj.Forcing()).contact
    bonded = sj.scene_from_polygons([square(0, 0), square(A, 0)], bonds=[(0, 1)])
    assert not contact.scene_needs_contact(bonded, fracture=False)


@pytest.mark.slow
def test_contact_is_traced_only_where_pairs_can_meet():
    """docs/model.md 10.1, invariant 3: one bonded sheet without fracture traces no contact code (read from
    the lowered program), a scene of loose floes does."""
    from seaice_jax.rollout import traced_terms

    forcing = sj.Forcing(wind=sj.forcing.constant(10.0, 0.0))
    sheet = sj.sheet(nx=4, ny=3, wall="east")
    assert "contact" not in traced_terms(sj.Config.for_scene(sheet, forcing), sj.Params(), sheet, forcing)
    loose = sj.scene_from_polygons([square(0, 0), square(1500.0, 0)], bonds="none")
    cfg = sj.Config.for_scene(loose, forcing)
    assert cfg.contact and "contact" in cfg.describe()
    assert "contact" in traced_terms(cfg, sj.Params(), loose, forcing)


@pytest.mark.slow
def test_buffers_sized_from_the_scene():
    """Capacities 0: measured on a concrete scene (1.5 x need + margin); the traced fallback sizes
    from the shapes; explicit values are kept."""
    scene = sj.scene_from_polygons([square(x, y) for x in (0.0, 1000.0, 2000.0) for y in (0.0, 1000.0)], bonds="none")
    cfg = sj.Config.for_scene(scene, sj.Forcing())
    sized = contact.sized_config(cfg, scene)
    h = contact.init_history(cfg, scene.astype(jnp.float64), jnp.float64)
    assert (h.capacity, h.scan_capacity) == (sized.contact_capacity, sized.contact_scan_capacity)
    assert float(h.skin) == pytest.approx(sized.contact_skin) == pytest.approx(0.5 * np.sqrt(2) * 500.0)
    assert int(h.n_pairs) == 11 and int(h.valid.sum()) == 11  # 7 edge neighbours + 4 diagonals of the 3 x 2 block
    assert sized.contact_capacity == int(np.ceil(1.5 * 11)) + 16
    traced = jax.eval_shape(lambda s: contact.init_history(cfg, s, jnp.float64), scene.astype(jnp.float64))
    assert traced.pair_i.shape == (contact.TRACED_PAIRS_PER_PARTICLE * 6 + 16,)
    # too few narrow-phase slots for the touching pairs of the block: flagged at the step
    small = sized.replace(contact_narrow_capacity=2)
    d = scene.astype(jnp.float64)
    st = prepare(small, sj.initial_state(scene, jnp.float64), d)
    ctx = make_context(small, sj.Params().astype(jnp.float64), d, sj.Forcing().astype(jnp.float64))
    pairs, h2 = jax.jit(lambda s: contact.pair_loads(small, ctx, s.u, s.theta, s.vel, s.omega, s.bond_intact,
                                                     s.extra["contact"], 1.0))(st)
    assert pairs["area"].shape == (2,) and int(h2.n_near) >= 7
    assert int(h2.flags) & partition.FLAG_NARROW and not int(st.extra["contact"].flags)


# ----------------------------------------------------------------------------- conservation
@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_collision_conserves_momentum_and_loses_energy():
    """An off-centre collision of two rotated free floes (Table 1: ridging, zeta_r = 1, friction):
    linear and angular momentum (about the origin, 5 km away) to 1e-10 relative, KE never above its
    initial value and finally lower."""
    params = sj.Params()
    scene, states = collision(params, v0=0.5, dy=300.0, angle=0.1, duration=250.0)
    p0, L0, ke0 = momenta(params, scene, states[0])
    m = mass(params, scene)[0]
    dp = max(np.max(np.abs(momenta(params, scene, s)[0] - p0)) for s in states) / (m[0] * 0.5)
    dL = max(abs(momenta(params, scene, s)[1] - L0) for s in states) / abs(L0)
    ke = np.array([momenta(params, scene, s)[2] for s in states])
    print(f"\nmomentum error {dp:.1e}, angular momentum error {dL:.1e}, KE end / KE0 {ke[-1] / ke0:.3f}, "
          f"max KE / KE0 {ke.max() / ke0:.6f}, spins {np.asarray(states[-1].omega)}")
    assert dp < 1e-10 and dL < 1e-10
    assert np.all(ke <= ke0 * (1 + 1e-12)) and ke[-1] < 0.5 * ke0
    assert abs(float(states[-1].omega[0])) > 1e-6  # the contact made the floes spin
    assert max(pair_state(s)["ridged"].max(initial=0) for s in states) > 0  # it ridged


def _face_energy(params, scene, st):
    """KE, elastic energy and plastic work of the aligned face contact of two squares (``st``: a
    state, or a frame dict, which has no ridged area)."""
    frame = isinstance(st, dict)
    u, vel = (st["u"], st["vel"]) if frame else (st.u, st.vel)
    m = mass(params, scene)[0]
    ke = 0.5 * np.sum(m * np.sum(np.asarray(vel, np.float64) ** 2, axis=1))
    closure = -(1.0 + float(u[1, 0] - u[0, 0]))  # A - centre distance (1 m initial gap)
    area = max(closure, 0.0) * A
    a_p = 0.0 if frame else float(pair_state(st)["ridged"].sum())
    k_e = params.E_i * params.thickness / (2 * float(scene.radius[0]))
    a_e = max(area - a_p, 0.0)
    u_e = 0.5 * k_e * a_e**2 / A
    w_p = params.k_r * a_p + params.k_np * a_p**2 / (2 * A)  # int (k_r L + k_np a) da / L
    return ke, u_e, w_p, a_p, area


@pytest.mark.slow  # 30-60 s (every-20-steps frames); the plastic collision energy balance stays in the default run
def test_elastic_collision_energy_never_increases():
    params = sj.Params()  # zeta_r = 1 (Table 1)
    frames = []
    scene, states = collision(params, v0=0.01, frames=frames)
    assert all(np.all(pair_state(s)["ridged"] == 0) for s in states)  # elastic regime: nothing ridged
    e = np.array([_face_energy(params, scene, s) for s in states[:1] + frames])  # every 20 steps
    ke0 = e[0, 0]
    assert np.max(e[:, 4]) > 0  # they did touch
    total = e[:, 0] + e[:, 1]
    assert np.all(np.diff(total) <= 1e-12 * ke0)
    assert np.all(e[:, 0] <= ke0) and e[-1, 0] < 0.1 * ke0
    print(f"\nelastic, zeta_r = 1: KE end / KE0 = {e[-1, 0] / ke0:.4f}")


def test_plastic_collision_loses_the_ridging_work():
    """zeta_r = 0: the only loss is the ridging slider's work int F dA_p / L = k_r A_p +
    k_np A_p^2 / (2 L); KE + elastic energy + that work stays KE0, and after the floes separate
    their KE is KE0 minus the work of the ridge they built."""
    params = sj.Params(zeta_r=0.0)
    scene, states = collision(params, v0=0.5, dt_fraction=0.1)  # (the balance converges with dt)
    e = np.array([_face_energy(params, scene, s) for s in states])
    ke0 = e[0, 0]
    in_contact = e[:, 4] > 0
    balance = (e[:, 0] + e[:, 1] + e[:, 2]) / ke0 - 1
    assert np.all(np.diff(e[in_contact, 3]) >= 0)  # ridged area only grows while in contact
    a_p = e[in_contact, 3].max()
    w_p = params.k_r * a_p + params.k_np * a_p**2 / (2 * A)
    assert not in_contact[-1] and w_p > 0.5 * ke0
    end_err = (e[-1, 0] - (ke0 - w_p)) / ke0
    print(f"\nplastic, zeta_r = 0: ridged {a_p:.0f} m^2, work / KE0 {w_p / ke0:.4f}, KE end / KE0 "
          f"{e[-1, 0] / ke0:.4f}, balance error in contact {np.abs(balance[in_contact]).max():.1e}, after {end_err:.1e}")
    assert np.abs(balance[in_contact]).max() < 2e-3
    assert abs(end_err) < 2e-3


@pytest.mark.slow
def test_float32_collision():
    params = sj.Params()
    scene, states = collision(params, v0=0.5, dy=300.0, angle=0.1, dtype="float32", duration=150.0)
    assert states[-1].u.dtype == jnp.float32
    p0, _, ke0 = momenta(params, scene, states[0])
    m = mass(params, scene)[0]
    dp = max(np.max(np.abs(momenta(params, scene, s)[0] - p0)) for s in states) / (m[0] * 0.5)
    ke = np.array([momenta(params, scene, s)[2] for s in states])
    print(f"\nfloat32: momentum error {dp:.1e}, KE end / KE0 {ke[-1] / ke0:.3f}")
    assert dp < 1e-5 and ke[-1] < 0.5 * ke0 and np.all(ke <= ke0 * (1 + 1e-5))


# ----------------------------------------------------------------------------- force balance
@pytest.mark.slow  # 17-38 s (issue 15 item 3: the default run was 10 min 28 s alone at 82b5016)
def test_wind_against_coast_force_balance():
    """A floe blown against a fixed coastline particle comes to rest with k_e A = wind drag.

    Elastic regime (a gentle start: 0.2 m gap, so the impact does not ridge); the geometry is
    rotated by 0.3 rad so nothing is axis-aligned."""
    ang = 0.3
    rot = np.array([[np.cos(ang), np.sin(ang)], [-np.sin(ang), np.cos(ang)]])
    polys = [square(0, 0) @ rot, square(A + 0.2, 0) @ rot]
    scene = sj.scene_from_polygons(polys, fixed=[False, True], bonds="none")
    U = 20.0
    forcing = sj.Forcing(wind=sj.forcing.constant(U * np.cos(ang), U * np.sin(ang)))
    params = sj.Params()
    cfg = sj.Config.for_scene(scene, forcing, contact_capacity=4, contact_scan_capacity=16, contact_narrow_capacity=4, contact_skin=400.0).replace(
        steps_per_frame=200, frames_per_chunk=1)
    assert cfg.contact and cfg.wind and cfg.ocean_drag and cfg.spin_drag
    dt = 0.5 * contact.stable_dt(params, scene, cfg)
    states = evolve(cfg, params, scene, forcing, dt, int(np.ceil(1500.0 / (200 * dt))))
    st = states[-1]
    ps = pair_state(st)
    assert np.all(ps["ridged"] == 0)
    drag = params.rho_a * params.C_a * float(scene.area[0]) * U * U
    # the steady overlap, measured on the final geometry
    x = np.asarray(scene.x_ref) + np.asarray(st.u)
    va = sj.geometry.rotate(jnp.asarray(scene.vertices[0]), st.theta[0])
    vb = sj.geometry.rotate(jnp.asarray(scene.vertices[1]), st.theta[1]) + jnp.asarray(x[1] - x[0])[None, :]
    ov = overlap.convex_overlap(va, vb)
    k_e = params.E_i * params.thickness / float(scene.radius[0] + scene.radius[1])
    rel = k_e * float(ov.area) / drag - 1
    print(f"\nsteady overlap {float(ov.area):.4f} m^2 over {float(ov.length):.1f} m; k_e A / drag - 1 = {rel:.1e}; "
          f"speed {float(jnp.max(jnp.abs(st.vel))):.1e} m/s")
    assert float(jnp.max(jnp.abs(st.vel))) < 1e-6
    assert abs(rel) < 0.02
    assert ps["f_n"][0] == pytest.approx(drag, rel=0.02)


# ----------------------------------------------------------------------------- friction
PUSH = sj.Config(bonds=False, wind=False, ocean_drag=False, spin_drag=False, external_loads=True, contact=True,
                 steps_per_frame=100, frames_per_chunk=1, contact_capacity=4, contact_scan_capacity=16, contact_narrow_capacity=4,
                 contact_skin=400.0)


@pytest.mark.slow  # 15-35 s per push (issue 15 item 3: the default run was 10 min 28 s alone at 82b5016)
@pytest.mark.parametrize("push", [0.5, 2.0])
def test_coulomb_limit_sliding_along_a_wall(push):
    """A floe pressed against a fixed wall (normal load F_N) and pushed along it (push x mu_r F_N):
    |F_t| / F_n <= mu_r always; below the limit it sticks, above it slides with |F_t| = mu_r F_n
    and accelerates at (F_T - mu_r F_n) / m."""
    scene = sj.scene_from_polygons([square(0, 0), np.array([[500.0, -2e4], [1500.0, -2e4], [1500.0, 2e4], [500.0, 2e4]])],
                                   fixed=[False, True], bonds="none")
    params = sj.Params()
    F_N = 5e6
    F_T = push * params.mu_r * F_N
    forcing = sj.Forcing(body_force=np.array([[F_N, F_T], [0.0, 0.0]]))
    dt = 0.5 * contact.stable_dt(params, scene, PUSH)
    states = evolve(PUSH, params, scene, forcing, dt, 12)
    ratios = []
    for s in states[1:]:
        ps = pair_state(s)
        assert ps["f_n"][0] > 0
        ratios.append(abs(ps["f_t"][0]) / ps["f_n"][0])
    ratios = np.array(ratios)
    m = mass(params, scene)[0][0]
    vy = np.array([float(s.vel[0, 1]) for s in states])
    t = np.array([float(s.time) for s in states])
    assert np.all(ratios <= params.mu_r * (1 + 1e-12))
    if push < 1:
        print(f"\nstick: |F_t|/F_n = {ratios[-1]:.4f} (push {F_T / F_N:.3f}), v_t = {vy[-1]:.1e} m/s")
        assert ratios[-1] == pytest.approx(F_T / F_N, rel=0.01)
        assert abs(vy[-1]) < 1e-4
    else:
        acc = np.polyfit(t[-6:], vy[-6:], 1)[0]
        expected = (F_T - params.mu_r * F_N) / m  # on average the wall's normal force is F_N
        print(f"\nslide: |F_t|/F_n = {ratios[-1]:.6f} (mu_r {params.mu_r}), acceleration {acc:.6e} vs "
              f"(F_T - mu_r F_N)/m = {expected:.6e} ({acc / expected - 1:+.1e})")
        assert np.allclose(ratios[2:], params.mu_r, rtol=1e-9)
        assert acc == pytest.approx(expected, rel=0.01)


# ----------------------------------------------------------------------------- gradients
@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_gradients_match_finite_differences():
    """jax.grad through a short elastic-contact run (the pure, jitted ``simulate``) against central
    finite differences in float64: a floe pressed by wind on a fixed floe near its steady overlap,
    slightly rotated (normal, tangential spring and moments all active, nothing ridges or slips), and
    a third floe that is a candidate but never touches (an empty overlap in the gradient)."""
    rot = lambda p, t: (p - p.mean(0)) @ np.array([[np.cos(t), np.sin(t)], [-np.sin(t), np.cos(t)]]) + p.mean(0)
    polys = [rot(square(0, 0), 1e-6), square(A - 0.003, 150.0), square(-A - 150.0, 0.0)]  # ~ the steady overlap
    scene = sj.scene_from_polygons(polys, fixed=[False, True, False], bonds="none")
    forcing = sj.Forcing(wind=sj.forcing.constant(15.0, 2.0))
    params = sj.Params()
    cfg = sj.Config.for_scene(scene, forcing, contact_capacity=4, contact_scan_capacity=16, contact_narrow_capacity=4, contact_skin=400.0).replace(
        steps_per_frame=15)
    dt = 0.3 * contact.stable_dt(params, scene, cfg)
    names = ("E_i", "zeta_r", "nu_i", "C_a", "thickness")  # (mu_r: no slip, so no gradient)
    d_scene, d_forcing = scene.astype(jnp.float64), forcing.astype(jnp.float64)

    def run(x):
        p = dataclasses.replace(params, **{k: x[n] for n, k in enumerate(names)})
        st, frames = sj.simulate(cfg, p.astype(jnp.float64), d_scene, d_forcing, dt, 3)
        loss = 1e3 * (st.u[0, 0] + 0.3 * st.u[0, 1]) + 1e6 * st.theta[0] + 1e2 * jnp.sum(frames["vel"][:, 0, 1])
        return loss, st

    x0 = jnp.array([float(getattr(params, k)) for k in names])
    vg = jax.jit(jax.value_and_grad(run, has_aux=True))  # one compile serves the FD values too
    (_, st), g = vg(x0)
    ps = pair_state(st)
    live = ps["f_n"] > 0
    assert not contact_buffers.overflowed(st)
    assert live.sum() == 1 and np.all(ps["ridged"] == 0) and len(ps["f_n"]) == 2  # one contact, one empty pair
    assert abs(ps["f_t"][live][0]) > 0 and abs(ps["f_t"][live][0]) < params.mu_r * ps["f_n"][live][0]
    assert np.all(np.isfinite(g))
    f = lambda x: vg(x)[0][0]
    errs = {}
    for n, k in enumerate(names):
        eps = 1e-4 * abs(float(x0[n]))  # (smaller steps: round-off noise of the loss dominates)
        e = jnp.zeros_like(x0).at[n].set(eps)
        fd = (f(x0 + e) - f(x0 - e)) / (2 * eps)
        errs[k] = abs(float(g[n]) - float(fd)) / abs(float(fd))
    print("\ngradient vs central FD, relative error:", {k: f"{v:.1e}" for k, v in errs.items()})
    assert max(errs.values()) < 1e-5


# ----------------------------------------------------------------------------- bonds breaking
@pytest.mark.parametrize("precision", ["float64", pytest.param("float32", marks=pytest.mark.slow)])
def test_broken_bond_does_not_jump(precision):
    """A bonded pair squeezed into overlap carries no contact force while the bond is intact; when
    the bond breaks, its overlap is stored and subtracted, so the force starts from zero and
    grows only with the *further* overlap.  (float32 too: areas of the pair's own size.)"""
    scene = sj.scene_from_polygons([square(0, 0), square(A - 0.5, 0)], bonds=[(0, 1)])  # 500 m^2 overlap
    params = sj.Params(zeta_r=0.0)
    cfg = sj.Config.for_scene(scene, sj.Forcing(), fracture=True, bonds=False, ocean_drag=False, spin_drag=False,
                              contact_capacity=4, contact_scan_capacity=16, contact_narrow_capacity=4, contact_skin=400.0, precision=precision)
    dtype = cfg.dtype
    rel = 1e-9 if precision == "float64" else 1e-4  # float32: 1.5e-5 on 500 m^2, 5e-4 on the 10 m^2 more
    d = scene.astype(dtype)
    ctx = make_context(cfg, params.astype(dtype), d, sj.Forcing().astype(dtype))
    st = prepare(cfg, sj.initial_state(scene, dtype), d)
    h = st.extra["contact"]
    assert int(h.valid.sum()) == 1 and int(h.pair_bond[0]) == 0  # the bonded pair is a candidate

    loads = jax.jit(lambda u, intact, h: contact.pair_loads(cfg, ctx, u, st.theta, st.vel, st.omega, intact, h, 0.1)[1])
    u = st.u
    h = loads(u, jnp.array([True]), h)
    assert float(h.f_n[0]) == 0  # intact bond: no contact
    h = loads(u, jnp.array([False]), h)  # the bond breaks
    assert h.offset.dtype == dtype
    assert float(h.offset[0]) == pytest.approx(0.5 * A, rel=rel)  # the stored overlap
    assert float(h.f_n[0]) == 0  # no jump
    u2 = u.at[1, 0].add(-0.01)  # 1 cm further: 10 m^2 more overlap (elastic)
    h = loads(u2, jnp.array([False]), h)
    k_e = params.E_i * params.thickness / float(2 * scene.radius[0])
    assert float(h.f_n[0]) == pytest.approx(k_e * 0.01 * A, rel=20 * rel)
    u3 = u.at[1, 0].add(0.6)  # pulled apart: the stored overlap is forgotten
    h = loads(u3, jnp.array([False]), h)
    assert float(h.offset[0]) == 0 and float(h.f_n[0]) == 0


# ----------------------------------------------------------------------------- host driver
@pytest.mark.slow
def _pushed_squares():
    """Four unbonded squares (one fixed) pushed together by a 20 m/s wind, 2-frame chunks:
    ``(scene, params, forcing, base config, run kwargs)`` for the buffer-growth tests."""
    polys = [square(0, 0), square(A + 30.0, 0), square(2 * A + 60.0, 0), square(0, A + 30.0)]
    scene = sj.scene_from_polygons(polys, fixed=[False, False, True, False], bonds="none")
    forcing = sj.Forcing(wind=sj.forcing.constant(20.0, 0.0))
    base = sj.Config.for_scene(scene, forcing).replace(frames_per_chunk=2)
    return scene, sj.Params(), forcing, base, dict(duration=1200.0, dt=0.3, output_interval=100.0)


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_run_grows_buffers_and_redoes_the_chunk(capfd):
    """Capacities and skin that are too small are grown by ``run`` (the user is told on stderr);
    the result equals a run that had enough room from the start."""
    scene, params, forcing, base, kw = _pushed_squares()
    ok = sj.run(scene, params, forcing, config=base, **kw)
    tiny = base.replace(contact_capacity=1, contact_scan_capacity=2, contact_narrow_capacity=1,
                        contact_clip_capacity=1, contact_skin=1.0)
    grown = sj.run(scene, params, forcing, config=tiny, **kw)
    err = capfd.readouterr().err
    assert "overflowed" in err and "skin" in err
    np.testing.assert_allclose(grown.positions, ok.positions, rtol=0, atol=1e-9)
    h = grown.final_state.extra["contact"]
    assert h.capacity > 1 and h.scan_capacity > 2 and h.narrow_capacity > 1 and float(h.skin) > 1.0
    assert h.clip_capacity > 1 and "clip capacity" in err
    np.testing.assert_array_equal(grown.bond_intact, ok.bond_intact)


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_run_grows_the_full_clip_buffer(capfd, monkeypatch):
    """With the slab clip listing one edge per polygon, every touching pair of squares (three slab
    edges each) takes the full clip: a one-slot full-clip buffer overflows, grows, the chunk is redone,
    and the run equals one made with the slab clip (the same overlaps to round-off)."""
    scene, params, forcing, base, kw = _pushed_squares()
    ok = sj.run(scene, params, forcing, config=base, **kw)
    monkeypatch.setattr(contact, "SLAB_EDGES", 1)
    grown = sj.run(scene, params, forcing, config=base.replace(contact_wide_capacity=1), **kw)
    err = capfd.readouterr().err
    assert "full-clip capacity" in err and "overflowed" in err
    h = grown.final_state.extra["contact"]
    assert h.wide_capacity > 1 and int(h.n_wide) > 1
    np.testing.assert_allclose(grown.positions, ok.positions, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(grown.bond_intact, ok.bond_intact)


@pytest.mark.slow
def test_fracturing_run_that_grows_its_buffers_equals_one_sized_large():
    """A bonded sheet that breaks under a storm: a run started with one-slot narrow-phase and clip
    buffers (they grow, each growth a recompile and a redone chunk) ends in the state of a run
    whose buffers were large from the start -- the same bonds broken, positions to round-off."""
    sheet = sj.sheet(10, 6, spacing=2000.0)
    params = sj.Params(c_min=2e3, c_max=4e3)  # weak ice: bonds break within the run
    forcing = sj.Forcing(wind=sj.forcing.constant(60.0, 0.0))
    base = sj.Config.for_scene(sheet, forcing, fracture=True).replace(frames_per_chunk=1)
    kw = dict(duration=4 * 600.0, output_interval=600.0, progress=False)
    big = contact.sized_config(base, sheet)
    # large = 4x the sized pair buffer (1,200 slots): the sized one (300) is already below 1.5 x the
    # slot target of this breaking sheet's need (151 near pairs -> 291), so slots "as many as the
    # pairs" would never be shrunk and the right-size check below could not fail or pass
    large = 4 * big.contact_capacity
    big = big.replace(contact_capacity=large, contact_narrow_capacity=large, contact_clip_capacity=large)
    ref = sj.run(sheet, params, forcing, config=big, **kw)
    small = sj.run(sheet, params, forcing, config=base.replace(contact_narrow_capacity=1, contact_clip_capacity=1,
                                                               contact_wide_capacity=1), **kw)
    broken = int(np.sum(np.asarray(sheet.bond_active) & ~ref.bond_intact[-1]))
    h = small.final_state.extra["contact"]
    print(f"\n{broken} bonds broken; narrow {h.narrow_capacity}, clip {h.clip_capacity} slots after growth")
    assert broken > 10 and h.narrow_capacity > 1 and h.clip_capacity > 1
    np.testing.assert_array_equal(small.bond_intact, ref.bond_intact)
    np.testing.assert_allclose(small.positions, ref.positions, rtol=0, atol=1e-6)
    # the large buffers were shrunk to the need after the first chunk (contact_buffers.right_size)
    hr = ref.final_state.extra["contact"]
    assert ref.stats["buffer_shrinks"] >= 1 and hr.narrow_capacity < big.contact_narrow_capacity
    assert hr.narrow_capacity <= contact_buffers.SHRINK_ABOVE * contact_buffers.slot_target(
        int(hr.n_near), contact._MIN_NARROW) or hr.narrow_capacity == hr.capacity


@pytest.mark.slow  # about a minute on 2 CPU cores; test_shrunk_buffers_of_three_floes is the quick one
def test_shrinking_the_slot_buffers_changes_nothing(monkeypatch):
    """A fracturing run whose narrow-phase and clip buffers start at 4 x the scene's pair buffer: the
    driver shrinks them to 1.5 x the need after the first chunk (``right_size``; a recompile).  The
    run ends where the same run that keeps them large ends: the same bonds broken, positions to
    1e-9 m (round-off: XLA may fuse the smaller program differently)."""
    sheet = sj.sheet(10, 6, spacing=2000.0)
    params = sj.Params(c_min=2e3, c_max=4e3)
    forcing = sj.Forcing(wind=sj.forcing.constant(60.0, 0.0))
    base = sj.Config.for_scene(sheet, forcing, fracture=True).replace(frames_per_chunk=1)
    big = contact.sized_config(base, sheet)
    c4 = 4 * big.contact_capacity  # every buffer 4 x what the scene needs (the pair buffer too: the
    big = big.replace(contact_capacity=c4, contact_narrow_capacity=c4, contact_clip_capacity=c4)  # narrow <= pairs)
    kw = dict(duration=3 * 600.0, output_interval=600.0, progress=False)
    shrunk = sj.run(sheet, params, forcing, config=big, **kw)
    monkeypatch.setattr(contact_buffers, "SHRINK_ABOVE", float("inf"))
    kept = sj.run(sheet, params, forcing, config=big, **kw)
    hs, hk = shrunk.final_state.extra["contact"], kept.final_state.extra["contact"]
    assert (shrunk.stats["buffer_shrinks"], kept.stats["buffer_shrinks"]) == (1, 0)
    assert hk.narrow_capacity == big.contact_narrow_capacity and hs.narrow_capacity < hk.narrow_capacity / 2
    assert hs.clip_capacity < hk.clip_capacity / 2
    assert int(np.sum(np.asarray(sheet.bond_active) & ~kept.bond_intact[-1])) > 10
    np.testing.assert_array_equal(shrunk.bond_intact, kept.bond_intact)
    np.testing.assert_allclose(shrunk.positions, kept.positions, rtol=0, atol=1e-9)


def test_right_size_rule():
    """Shrink only above 1.5 x the target 1.5 x need + margin; never below the need's target, the
    clip never above the narrow phase; None when nothing changes."""
    loose = sj.scene_from_polygons([square(0, 0), square(1500.0, 0)], bonds="none")
    cfg = contact.sized_config(sj.Config.for_scene(loose, sj.Forcing()), loose)
    h = contact.init_history(cfg, loose.astype(jnp.float64), jnp.float64)
    h = h.replace(n_near=jnp.asarray(100, jnp.int32), n_clip=jnp.asarray(40, jnp.int32), n_wide=jnp.asarray(0, jnp.int32))
    h = dataclasses.replace(h, narrow_capacity=1000, clip_capacity=150, wide_capacity=16)
    h = dataclasses.replace(h, pair_i=jnp.zeros(5000, jnp.int32))  # a pair capacity of 5000 (h.capacity)
    st = sj.initial_state(loose, jnp.float64).replace(extra={"contact": h})
    new = contact_buffers.right_size(cfg, st)
    t_near = contact_buffers.slot_target(100, contact._MIN_NARROW)
    assert new.contact_narrow_capacity == t_near == 214
    assert new.contact_clip_capacity == 150  # 150 <= 1.5 x (60 + 64): kept
    assert new.contact_wide_capacity == 16
    h2 = dataclasses.replace(h, narrow_capacity=300)  # 300 <= 1.5 x 214: kept
    assert contact_buffers.right_size(cfg, st.replace(extra={"contact": h2})) is None


def test_ahead_grows_a_buffer_close_to_overflowing():
    """After a chunk that came within 0.8 of a buffer (or of the displacement that trips the skin),
    ``ahead`` grows it as ``grow`` would after an overflow -- slot buffers to 1.5 x need + margin,
    the skin to 3 x the displacement -- and leaves the others; None when every buffer has room."""
    loose = sj.scene_from_polygons([square(0, 0), square(1500.0, 0)], bonds="none")
    cfg = contact.sized_config(sj.Config.for_scene(loose, sj.Forcing()), loose)
    h = contact.init_history(cfg, loose.astype(jnp.float64), jnp.float64)
    h = dataclasses.replace(h, pair_i=jnp.zeros(5000, jnp.int32), scan_capacity=50000,  # pair capacity 5000
                            narrow_capacity=1000, clip_capacity=500, wide_capacity=16)
    i32 = lambda n: jnp.asarray(n, jnp.int32)  # noqa: E731
    roomy = h.replace(n_pairs=i32(3000), n_scan=i32(30000), n_near=i32(700), n_clip=i32(300), n_wide=i32(5),
                      max_dev=0.3 * 0.5 * h.skin)
    st = sj.initial_state(loose, jnp.float64)
    with_h = lambda hh: st.replace(extra={"contact": hh})  # noqa: E731
    assert contact_buffers.ahead(cfg, with_h(roomy)) is None  # 0.6-0.7 of every buffer: room left
    new = contact_buffers.ahead(cfg, with_h(roomy.replace(n_near=i32(801))))  # above 0.8 x 1000
    assert new.contact_narrow_capacity == contact_buffers.slot_target(801, contact._MIN_NARROW) == 1266
    assert (new.contact_capacity, new.contact_clip_capacity, new.contact_wide_capacity) == (5000, 500, 16)
    assert new.contact_skin == pytest.approx(float(h.skin))
    new = contact_buffers.ahead(cfg, with_h(roomy.replace(max_dev=0.45 * h.skin)))  # 0.9 of the trip point
    assert new.contact_skin == pytest.approx(max(1.25, 3 * 0.45) * float(h.skin))
    assert new.contact_capacity > 5000  # the candidate buffers scale with the cell area
    new = contact_buffers.ahead(cfg, with_h(roomy.replace(n_pairs=i32(4100))))  # 0.82 of 5000 pairs
    assert new.contact_capacity == 6150  # 1.5 x the need, not 2 x the capacity as after an overflow
    # a narrow phase already as large as the pair buffer cannot grow alone: nothing to do
    full = dataclasses.replace(roomy, narrow_capacity=5000, clip_capacity=500).replace(n_near=i32(4500))
    assert contact_buffers.ahead(cfg, with_h(full)) is None


@pytest.mark.slow
def test_stable_dt_is_stable():
    """A run at 0.9 x contact.stable_dt stays bounded (a fast collision of free floes, zeta_r = 0)."""
    params = sj.Params(zeta_r=0.0, k_r=1e9)  # no ridging: the stiffest, purely elastic contact
    for angle, dy in ((0.0, 0.0), (0.02, 100.0), (0.3, 300.0)):
        half = 0.5 * A * (np.cos(angle) + np.sin(angle))
        scene = sj.scene_from_polygons([square(0.0, 0.0), square(0.5 * A + half + 1.0, dy, angle=angle)], bonds="none")
        dt = 0.9 * contact.stable_dt(params, scene, COLLISION)
        st0 = sj.initial_state(scene, jnp.float64, velocity=np.array([[0.5, 0.0], [-0.5, 0.0]]))
        states = evolve(COLLISION, params, scene, sj.Forcing(), dt, int(400 / (100 * dt)), state=st0)
        ke = np.array([momenta(params, scene, s)[2] for s in states])
        print(f"\nangle {angle}: dt {dt:.3f} s, KE max / KE0 {ke.max() / ke[0]:.4f}")
        assert np.all(ke <= ke[0] * 1.05)


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_separating_axis_rejection_changes_nothing(monkeypatch):
    """The contact loads and the advanced history of a pressed pack (floes touching, overlapping and
    apart) are bit for bit the same with the rejection before the clip as with the clip on every
    narrow-phase slot."""
    sheet = sj.sheet(8, 6, spacing=2000.0)
    pack = sj.scene_from_polygons(sj.scene.build.polygons_of(sheet), fixed=sheet.fixed, bonds="none")
    forcing = sj.Forcing(wind=sj.forcing.constant(30.0, 5.0))
    params = sj.Params()
    pressed = sj.run(pack, params, forcing, duration=1200.0, dt=0.25, output_interval=1200.0, progress=False)
    st = pressed.final_state
    cfg = contact.sized_config(sj.Config.for_scene(pack, forcing), pack)
    h = st.extra["contact"]
    cfg = cfg.replace(contact_clip_capacity=h.narrow_capacity)
    sc = pack.astype(jnp.float64)
    ctx = make_context(cfg, params.astype(jnp.float64), sc, forcing.astype(jnp.float64))

    def loads(s):
        return contact.pair_loads(cfg, ctx, s.u, s.theta, s.vel, s.omega, s.bond_intact, s.extra["contact"], 0.25)

    pairs, h1 = jax.jit(lambda s: loads(s))(st)
    real_test = contact.slab_edges

    def never_separated(va, vb, axis):
        sep, keep_a, keep_b, size = real_test(va, vb, axis)
        return jnp.zeros_like(sep), keep_a, keep_b, size

    monkeypatch.setattr(contact, "slab_edges", never_separated)
    pairs0, h0 = jax.jit(lambda s: loads(s))(st)  # a new function: traced again, with the patch
    rejected = int(h1.n_near) - int(h1.n_clip) - int(h1.n_wide)
    touching = int(np.sum(np.asarray(pairs["f_n"]) > 0))
    print(f"\n{int(h1.n_near)} pairs near, {rejected} rejected by the separating axis, {touching} in contact")
    # the patch took effect: every near pair was clipped (slab or full clip)
    assert rejected > 0 and touching > 10 and int(h0.n_clip) + int(h0.n_wide) == int(h0.n_near)
    for name in pairs:
        np.testing.assert_array_equal(np.asarray(pairs[name]), np.asarray(pairs0[name]), err_msg=name)
    for name in ("xi", "ridged", "offset", "f_n", "f_t", "was_intact", "flags", "max_dev"):
        np.testing.assert_array_equal(np.asarray(getattr(h1, name)), np.asarray(getattr(h0, name)), err_msg=name)


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_slab_clip_equals_the_full_clip_in_a_pressed_pack(monkeypatch):
    """The contact loads and history of a pressed pack with the clip restricted to the edges meeting
    each pair's overlap slab (the default) equal those with every pair clipped on all its edges (the
    slab clip listing no edges, so that every clipped pair takes the full clip), to round-off:
    the two sum the same Green's-theorem terms in a different grouping (``overlap.slab_test``)."""
    sheet = sj.sheet(8, 6, spacing=2000.0)
    pack = sj.scene_from_polygons(sj.scene.build.polygons_of(sheet), fixed=sheet.fixed, bonds="none")
    forcing = sj.Forcing(wind=sj.forcing.constant(30.0, 5.0))
    params = sj.Params()
    pressed = sj.run(pack, params, forcing, duration=1200.0, dt=0.25, output_interval=1200.0, progress=False)
    st = pressed.final_state
    h = st.extra["contact"]
    cfg = contact.sized_config(sj.Config.for_scene(pack, forcing), pack)
    cfg = cfg.replace(contact_clip_capacity=h.narrow_capacity, contact_wide_capacity=h.narrow_capacity)
    zero = jnp.zeros((), jnp.int32)  # the counts are maxima since the rebuild: start them afresh
    h = h.replace(clip_capacity=h.narrow_capacity, wide_capacity=h.narrow_capacity, n_clip=zero, n_wide=zero)
    st = st.replace(extra={**st.extra, "contact": h})
    sc = pack.astype(jnp.float64)
    ctx = make_context(cfg, params.astype(jnp.float64), sc, forcing.astype(jnp.float64))

    def loads(s):
        return contact.pair_loads(cfg, ctx, s.u, s.theta, s.vel, s.omega, s.bond_intact, s.extra["contact"], 0.25)

    pairs, h1 = jax.jit(loads)(st)
    monkeypatch.setattr(contact, "SLAB_EDGES", 0)  # every clipped pair is "wide": the full clip
    pairs0, h0 = jax.jit(lambda s: loads(s))(st)
    assert int(h1.n_clip) > 10 and int(h1.n_wide) == 0  # the slab clip took every pair ...
    assert int(h0.n_clip) == 0 and int(h0.n_wide) == int(h1.n_clip)  # ... and the patch the full clip
    touching = np.asarray(pairs["f_n"]) > 0
    assert touching.sum() > 10
    np.testing.assert_array_equal(touching, np.asarray(pairs0["f_n"]) > 0)
    # Green's sums over k x k against V x W terms: relative round-off of a few eps of the pair's
    # size (areas ~1e4 m^2 of km floes: ~1e-9 m^2; forces ~k_e x area)
    for name in ("area", "length", "normal", "point", "area_rate", "f_n", "f_t", "force", "moment_i", "moment_j"):
        a, b = np.asarray(pairs[name]), np.asarray(pairs0[name])
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * max(np.max(np.abs(b)), 1e-300), err_msg=name)
    for name in ("in_use", "i", "j", "ridging", "slipping"):
        np.testing.assert_array_equal(np.asarray(pairs[name]), np.asarray(pairs0[name]), err_msg=name)


def _three_pressed_floes():
    """Three 1 km squares in a row, each pressed 5 m into the next (the scene builder allows 1 % of
    the radius, 5.6 m), the outer two moving apart at 0.2 m/s: (scene, velocities, Config, dt)."""
    floes = [square(x * (A - 5.0), 0.0) for x in (-1, 0, 1)]
    scene = sj.scene_from_polygons(floes, bonds="none")
    vel = np.array([[-0.2, 0.0], [0.0, 0.0], [0.2, 0.0]])
    base = sj.Config.for_scene(scene, sj.Forcing())
    return scene, vel, base, 0.5 * contact.stable_dt(sj.Params(), scene, base)


def test_an_overflow_in_an_early_rebuild_block_is_not_lost():
    """Three pressed floes flying apart: their contacts exist only at the start of the chunk, in the
    first of its two broad-phase blocks.  With one narrow-phase slot the overflow happens there and
    nowhere else; the refresh that starts the second block must keep its flag (and the counts), so
    that the driver grows the buffer and redoes the chunk -- and the run equals one with room for
    every pair from the start (before the fix, the flag was cleared and the floes flew apart with
    one contact force of the three missing)."""
    scene, vel, base, dt = _three_pressed_floes()
    # one frame of 2 x 200 steps: the floes are apart (>= 1 m) before the second block starts
    kw = dict(dt=dt, duration=400 * dt, output_interval=400 * dt, progress=False,
              state=sj.initial_state(scene, jnp.float64, velocity=vel))
    cfg = contact.sized_config(base.replace(contact_rebuild_steps=200), scene)
    ref = sj.run(scene, sj.Params(), sj.Forcing(), config=cfg.replace(contact_narrow_capacity=cfg.contact_capacity), **kw)
    x = ref.positions[-1][:, 0]
    assert x[1] - x[0] > A + 1.0 and x[2] - x[1] > A + 1.0  # apart at the end of the chunk
    small = sj.run(scene, sj.Params(), sj.Forcing(), config=cfg.replace(contact_narrow_capacity=1), **kw)
    assert small.final_state.extra["contact"].narrow_capacity > 1  # the overflow was seen and the chunk redone
    np.testing.assert_allclose(small.positions, ref.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(small.velocities, ref.velocities, rtol=0, atol=1e-12)


def test_shrunk_buffers_of_three_floes(monkeypatch):
    """The three pressed floes of the test above with slot buffers of 400 for 2 pairs: shrunk after
    the first chunk (of two), and the run ends where the run that keeps them ends (bit for bit
    here, where the clip does the same work in fewer slots)."""
    scene, vel, base, dt = _three_pressed_floes()
    cfg = contact.sized_config(base.replace(contact_rebuild_steps=100), scene)
    cfg = cfg.replace(contact_capacity=400, contact_narrow_capacity=400, contact_clip_capacity=400,
                      contact_wide_capacity=64, frames_per_chunk=1)
    kw = dict(dt=dt, duration=400 * dt, output_interval=200 * dt, progress=False,
              state=sj.initial_state(scene, jnp.float64, velocity=vel))
    shrunk = sj.run(scene, sj.Params(), sj.Forcing(), config=cfg, **kw)
    monkeypatch.setattr(contact_buffers, "SHRINK_ABOVE", float("inf"))
    kept = sj.run(scene, sj.Params(), sj.Forcing(), config=cfg, **kw)
    hs, hk = shrunk.final_state.extra["contact"], kept.final_state.extra["contact"]
    assert (shrunk.stats["buffer_shrinks"], kept.stats["buffer_shrinks"]) == (1, 0)
    assert (hs.narrow_capacity, hs.clip_capacity, hs.wide_capacity) == (
        contact_buffers.slot_target(2, contact._MIN_NARROW), contact_buffers.slot_target(2, contact._MIN_CLIP),
        contact_buffers.slot_target(0, contact._MIN_WIDE))
    assert (hk.narrow_capacity, hk.clip_capacity) == (400, 400)
    np.testing.assert_array_equal(shrunk.positions, kept.positions)
    np.testing.assert_array_equal(shrunk.velocities, kept.velocities)


def test_a_resize_after_the_last_chunk_compiles_nothing(monkeypatch):
    """Buffers resized after a chunk are compiled before the next one, so a run whose only chunk
    ends in a shrink compiles its chunk once, and a two-chunk run with a shrink after the first
    compiles twice (the recorded buffers are the shrunk ones in both)."""
    from seaice_jax import driver

    made = []
    real = driver.make_chunk
    monkeypatch.setattr(driver, "make_chunk", lambda cfg, **kw: made.append(cfg) or real(cfg, **kw))
    scene, vel, base, dt = _three_pressed_floes()
    cfg = contact.sized_config(base.replace(contact_rebuild_steps=100), scene)
    cfg = cfg.replace(contact_capacity=400, contact_narrow_capacity=400, contact_clip_capacity=400,
                      contact_wide_capacity=64, frames_per_chunk=1)
    st0 = sj.initial_state(scene, jnp.float64, velocity=vel)
    one = sj.run(scene, sj.Params(), sj.Forcing(), config=cfg, dt=dt, duration=200 * dt,
                 output_interval=200 * dt, progress=False, state=st0)
    assert one.stats["buffer_shrinks"] == 1 and len(made) == 1
    assert one.final_state.extra["contact"].narrow_capacity < 400
    made.clear()
    two = sj.run(scene, sj.Params(), sj.Forcing(), config=cfg, dt=dt, duration=400 * dt,
                 output_interval=200 * dt, progress=False, state=st0)
    assert two.stats["buffer_shrinks"] == 1 and len(made) == 2
    assert made[1].contact_narrow_capacity < made[0].contact_narrow_capacity == 400


def test_a_float32_narrow_phase_differs_from_float64_by_float32_round_off_only():
    """``Config.contact_narrow_precision = "float32"`` in a float64 run: the overlap of every pair of
    a squeezed pack (30 Voronoi floes pushed towards their centre by 2e-5 of their distance, so
    4 cm into each other -- elastic: ridging starts at ``k_r / k_e`` = 12 cm --, turned and moving a
    little at random) is computed in float32 and the law in float64.  The loads differ from the
    all-float64 ones by float32 round-off of the pair's coordinates and no more: each input is
    rounded by at most eps32 / 2 x ``s`` (``s`` the pair's coordinate size in i's frame, a few km),
    which moves the overlap's boundary by about that, so its area by at most ~eps32 x ``s`` x its
    perimeter (measured: 0.2 of that; the bound allows 2 x).  The normal force is ``k_e`` x the area
    plus the dashpot on ``dA/dt`` (relative error ~eps32).  The difference must also be far above
    float64 round-off (else the option did nothing), and the same pairs touch, ridge and slip."""
    sheet = sj.sheet(6, 5, spacing=2000.0, seed=3)  # (seed 3: two cells whose shared edge tripped GEOS)
    pack = sj.scene_from_polygons(sj.scene.build.polygons_of(sheet), fixed=sheet.fixed, bonds="none")
    n = pack.area.shape[0]
    rng = np.random.default_rng(7)
    x = np.asarray(pack.x_ref)
    act = np.asarray(pack.active)
    u = np.where(act[:, None], -2e-5 * (x - x[act].mean(axis=0)), 0.0)
    theta = np.where(act, rng.uniform(-2e-6, 2e-6, n), 0.0)
    vel = np.where(act[:, None], rng.normal(0.0, 1e-4, (n, 2)), 0.0)
    omega = np.where(act, rng.normal(0.0, 1e-9, n), 0.0)
    forcing, params = sj.Forcing(), sj.Params()
    st0 = sj.initial_state(pack, jnp.float64).replace(u=jnp.asarray(u), theta=jnp.asarray(theta))
    st0 = st0.replace(vel=jnp.asarray(vel), omega=jnp.asarray(omega))
    base = contact.sized_config(sj.Config.for_scene(pack, forcing), pack)
    sc = pack.astype(jnp.float64)
    out = {}
    for name in ("", "float32"):
        cfg = base.replace(contact_narrow_precision=name)
        assert cfg.narrow_dtype == (jnp.float32 if name else jnp.float64)
        st = prepare(cfg, st0, sc)
        ctx = make_context(cfg, params.astype(jnp.float64), sc, forcing.astype(jnp.float64))
        pairs, _ = jax.jit(lambda s, c=cfg, x=ctx: contact.pair_loads(
            c, x, s.u, s.theta, s.vel, s.omega, s.bond_intact, s.extra["contact"], 0.25))(st)
        out[name] = {k: np.asarray(v) for k, v in pairs.items()}
    ref, low = out[""], out["float32"]
    for name in ("in_use", "i", "j", "ridging", "slipping"):
        np.testing.assert_array_equal(low[name], ref[name], err_msg=name)
    assert low["area"].dtype == np.float64 and low["force"].dtype == np.float64  # the law stays float64
    touching = ref["f_n"] > 0
    assert touching.sum() > 30 and not ref["ridging"].any()
    np.testing.assert_array_equal(low["f_n"] > 0, touching)
    i, j = ref["i"], ref["j"]
    s = np.asarray(pack.radius)[i] + np.asarray(pack.radius)[j]  # the pair's coordinate size in i's frame
    eps32 = float(np.finfo(np.float32).eps)
    perimeter = 2.0 * ref["length"] + 1.0  # the overlap's boundary: two crossing chords at most (+1 m)
    darea = np.abs(low["area"] - ref["area"])
    bound = 2.0 * eps32 * s * perimeter
    assert np.all(darea <= bound), float(np.max(darea / bound))
    assert np.max(darea[touching] / ref["area"][touching]) > 1e3 * np.finfo(np.float64).eps  # float32 was used
    df = np.abs(low["f_n"] - ref["f_n"])[touching]
    damping = np.abs(ref["f_n"] - ref["k_e"] * ref["elastic_area"])[touching]  # |gamma dA/dt|
    allowed = (ref["k_e"] * bound)[touching] + 20.0 * eps32 * damping
    assert np.all(df <= allowed), float(np.max(df / allowed))
