"""The beam law: energy consistency, torque balance, dissipative damping, classic end forces."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import seaice_jax as sj
from seaice_jax import bonds
from seaice_jax.step import make_context
from _builders import chain


def _setup(rng, zeta=0.7, ratio=0.3):
    scene = sj.sheet(nx=4, ny=3, spacing=1000.0, wall="none")
    params = sj.Params(zeta_b=zeta, beam_radius_ratio=ratio)
    cfg = sj.Config.for_scene(scene, None)
    ctx = make_context(cfg, params.astype(jnp.float64), scene.astype(jnp.float64), sj.Forcing().astype(jnp.float64))
    n = scene.n_particles
    u = jnp.asarray(rng.normal(scale=20.0, size=(n, 2)))  # non-small: 2% of the cell size
    th = jnp.asarray(rng.normal(scale=0.05, size=n))
    return scene, ctx, u, th


def test_forces_are_minus_energy_gradient():
    rng = np.random.default_rng(0)
    scene, ctx, u, th = _setup(rng)
    sc = scene.astype(jnp.float64)
    intact = jnp.asarray(scene.bond_active)
    zero_v, zero_w = jnp.zeros_like(u), jnp.zeros_like(th)
    loads = bonds.beam_loads(ctx.beam, sc, u, th, zero_v, zero_w)
    f, m = bonds.scatter_loads(loads, sc, intact, scene.n_particles)
    gu, gth = jax.grad(lambda a, b: bonds.beam_energy(ctx.beam, sc, a, b, intact), argnums=(0, 1))(u, th)
    scale_f = float(jnp.max(jnp.abs(f)))
    scale_m = float(jnp.max(jnp.abs(m)))
    np.testing.assert_allclose(np.asarray(f), -np.asarray(gu), atol=1e-10 * scale_f)
    np.testing.assert_allclose(np.asarray(m), -np.asarray(gth), atol=1e-10 * scale_m)


def test_each_bond_is_force_and_torque_free():
    rng = np.random.default_rng(1)
    scene, ctx, u, th = _setup(rng)
    sc = scene.astype(jnp.float64)
    vel = jnp.asarray(rng.normal(size=u.shape))
    om = jnp.asarray(rng.normal(scale=1e-3, size=th.shape))
    L = bonds.beam_loads(ctx.beam, sc, u, th, vel, om)
    x = np.asarray(scene.x_ref) + np.asarray(u)

    def cross(a, b):
        return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]

    i, j = np.asarray(scene.bond_i), np.asarray(scene.bond_j)
    fi = np.asarray(L["force_i"])
    # torque about the origin of the pair: x_i x F_i + x_j x (-F_i) + M_i + M_j = 0
    tq = cross(x[i], fi) - cross(x[j], fi) + np.asarray(L["moment_i"]) + np.asarray(L["moment_j"])
    ref = np.abs(cross(x[i], fi)).max()
    assert np.abs(tq).max() < 1e-12 * ref


def test_damping_never_adds_energy():
    rng = np.random.default_rng(2)
    scene, ctx, u, th = _setup(rng, zeta=0.7)
    sc = scene.astype(jnp.float64)
    intact = jnp.asarray(scene.bond_active)
    for trial in range(20):
        vel = jnp.asarray(rng.normal(size=u.shape))
        om = jnp.asarray(rng.normal(scale=1e-3, size=th.shape))
        f1, m1 = bonds.scatter_loads(bonds.beam_loads(ctx.beam, sc, u, th, vel, om), sc, intact, scene.n_particles)
        f0, m0 = bonds.scatter_loads(bonds.beam_loads(ctx.beam, sc, u, th, 0 * vel, 0 * om), sc, intact,
                                     scene.n_particles)
        power = float(jnp.sum((f1 - f0) * vel) + jnp.sum((m1 - m0) * om))
        assert power <= 1e-9 * float(jnp.sum(jnp.abs(f1 - f0) * jnp.abs(vel)))


def test_classic_end_forces_two_particles():
    """Rotating particle 0 alone by psi: moments 4EI psi/L on it, 2EI psi/L on the other,
    transverse forces 6 EI psi / L^2 (Euler-Bernoulli element, docs/model.md 1.4)."""
    scene = chain(2, a=1000.0, fixed_first=False)
    params = sj.Params(beam_radius_ratio=0.5, zeta_b=0.0)
    cfg = sj.Config.for_scene(scene, None)
    sc = scene.astype(jnp.float64)
    ctx = make_context(cfg, params.astype(jnp.float64), sc, sj.Forcing().astype(jnp.float64))
    psi = 1e-6
    th = jnp.array([psi, 0.0])
    L = bonds.beam_loads(ctx.beam, sc, jnp.zeros((2, 2)), th, jnp.zeros((2, 2)), jnp.zeros(2))
    r_b = 0.5 * np.sqrt(1e6 / np.pi)
    EI = 5e8 * np.pi * r_b**4 / 4
    assert float(L["moment_i"][0]) == pytest.approx(-4 * EI * psi / 1000.0, rel=1e-9)
    assert float(L["moment_j"][0]) == pytest.approx(-2 * EI * psi / 1000.0, rel=1e-9)
    assert abs(float(L["shear"][0])) == pytest.approx(6 * EI * psi / 1000.0**2, rel=1e-9)


@pytest.mark.parametrize("section", ["circular", "rectangular"])
def test_section_constants_two_particles(section):
    """Axial stiffness E A / L and end moments 4 E I psi / L, 2 E I psi / L of one beam for both
    sections against their closed forms: circle of radius r_b (A = pi r^2, I = pi r^4 / 4), or
    rectangle 2 r_b wide and h deep (A = 2 r h, I = h (2 r)^3 / 12)."""
    scene = chain(2, a=1000.0, fixed_first=False)
    h = 2.0
    params = sj.Params(beam_radius_ratio=0.5, zeta_b=0.0, thickness=h)
    cfg = sj.Config.for_scene(scene, None, beam_section=section)
    sc = scene.astype(jnp.float64)
    ctx = make_context(cfg, params.astype(jnp.float64), sc, sj.Forcing().astype(jnp.float64))
    r = 0.5 * np.sqrt(1e6 / np.pi)
    A, I = (np.pi * r**2, np.pi * r**4 / 4) if section == "circular" else (2 * r * h, h * (2 * r) ** 3 / 12)
    assert float(ctx.beam.k_n[0]) == pytest.approx(5e8 * A / 1000.0, rel=1e-12)
    assert float(ctx.beam.k_b[0]) == pytest.approx(5e8 * I / 1000.0, rel=1e-12)
    assert float(ctx.beam.radius[0]) == pytest.approx(r, rel=1e-12)
    psi = 1e-6
    L = bonds.beam_loads(ctx.beam, sc, jnp.zeros((2, 2)), jnp.array([psi, 0.0]), jnp.zeros((2, 2)), jnp.zeros(2))
    assert float(L["moment_i"][0]) == pytest.approx(-4 * 5e8 * I * psi / 1000.0, rel=1e-9)
    assert float(L["moment_j"][0]) == pytest.approx(-2 * 5e8 * I * psi / 1000.0, rel=1e-9)


def test_rectangular_network_stiffness_does_not_depend_on_particle_size():
    """The uniform-strain (Voigt) stiffness of the bond network (every bond's own length, direction
    and stiffness) on two Voronoi blocks of the same size, one with 4x as many particles (mean
    radius halved).  Per bond, the circular section's ``k_n L0^2 = E_b pi r_b^2 L0 ~ R^3`` and the
    rectangular one's ``E_b 2 r_b h L0 ~ R^2``, against ``R^2`` of area per bond: so the ratio of the
    two sections' moduli on one block is ``pi r_b / (2 h)`` and must follow the particle radius
    (exactly 2x here, 1 % allowed for the spread of radii).  Both moduli also share the network's
    edge effect: the block's boundary particles have fewer bonds (mean coordination 5.23 -> 5.61
    from 200 to 800 particles), which stiffens the finer block by 5.0 % (rectangular, measured);
    the rectangular modulus must stay within that edge effect (0.95 - 1.08x), the circular one must
    halve."""
    from seaice_jax.calibrate import build_specimen, voigt_estimate

    blocks = [build_specimen(60e3, 120e3, n, builder="voronoi") for n in (200, 800)]
    p = sj.Params()
    radius = [float(np.mean(np.asarray(b.scene.radius)[np.asarray(b.scene.active)])) for b in blocks]
    rect = [voigt_estimate(b, p, "rectangular")["network"]["modulus"] for b in blocks]
    circ = [voigt_estimate(b, p, "circular")["network"]["modulus"] for b in blocks]
    sections_ratio = [c / r for c, r in zip(circ, rect)]
    assert sections_ratio[0] / sections_ratio[1] == pytest.approx(radius[0] / radius[1], rel=0.01)
    assert 0.95 < rect[1] / rect[0] < 1.08
    assert 0.45 < circ[1] / circ[0] < 0.58
