"""Differentiability (issue 2, item 4): jax.grad of a 200-step run against central finite
differences in float64, with padded particles and bonds present."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import seaice_jax as sj
from seaice_jax.rollout import simulate

F64 = jnp.float64


@pytest.fixture(scope="module")
def setup():
    scene = sj.sheet(nx=4, ny=3, spacing=1000.0, wall="east", particle_capacity=16)
    scene = sj.scene_from_polygons(sj.scene.polygons_of(scene), fixed=np.asarray(scene.fixed)[: scene.n_active],
                                   particle_capacity=16, bond_capacity=scene.n_active_bonds + 7)
    forcing = sj.Forcing(wind=sj.forcing.constant(15.0, 3.0), ocean=sj.forcing.constant(0.0, 0.1))
    cfg = sj.Config.for_scene(scene, forcing, steps_per_frame=50)
    base = sj.Params(beam_radius_ratio=0.1)
    dt = 0.5 * sj.stable_timestep(scene, base, forcing, cfg).dt_max
    assert scene.n_particles > scene.n_active and scene.n_bonds > scene.n_active_bonds  # padding present
    return scene, forcing, cfg, base, dt


def _objective(setup):
    scene, forcing, cfg, base, dt = setup
    sc, fo = scene.astype(F64), forcing.astype(F64)
    free = jnp.asarray(np.asarray(scene.active) & ~np.asarray(scene.fixed))

    def J(E_b, C_a, zeta_b):
        p = base.astype(F64).replace(E_b=E_b, C_a=C_a, zeta_b=zeta_b)
        final, frames = simulate(cfg, p, sc, fo, dt, n_frames=4)  # 4 x 50 = 200 steps
        u = jnp.where(free[:, None], final.u, 0.0)
        # displacement energy-like measure plus the kinetic state (depends on damping)
        return jnp.sum(u**2) + 1e4 * jnp.sum(jnp.where(free[:, None], final.vel, 0.0) ** 2)

    return J


def test_grad_matches_central_differences(setup):
    J = _objective(setup)
    x0 = {"E_b": 5.0e8, "C_a": 1.5e-3, "zeta_b": 0.7}
    args = [jnp.asarray(v, F64) for v in x0.values()]
    val, grads = jax.value_and_grad(J, argnums=(0, 1, 2))(*args)
    assert np.isfinite(float(val))
    Jj = jax.jit(J)
    for k, (name, v) in enumerate(x0.items()):
        h = 1e-4 * v
        plus = list(args)
        minus = list(args)
        plus[k] = plus[k] + h
        minus[k] = minus[k] - h
        fd = (float(Jj(*plus)) - float(Jj(*minus))) / (2 * h)
        g = float(grads[k])
        rel = abs(g - fd) / abs(fd)
        print(f"d J / d {name}: grad {g:.10e}  FD {fd:.10e}  rel err {rel:.2e}")
        assert np.isfinite(g) and rel < 1e-4, name


@pytest.mark.slow  # 20-45 s (its own padded program); the unpadded gradient tests stay in the default run
def test_padding_gives_no_nan_in_values_or_gradients(setup):
    scene, forcing, cfg, base, dt = setup
    sc, fo = scene.astype(F64), forcing.astype(F64)

    def everything(p):
        final, frames = simulate(cfg, p, sc, fo, dt, n_frames=2)
        # deliberately include padded entries
        return jnp.sum(final.u**2) + jnp.sum(final.vel**2) + jnp.sum(final.omega**2) + jnp.sum(final.force**2)

    p = base.astype(F64)
    val, g = jax.value_and_grad(everything)(p)
    assert np.isfinite(float(val))
    leaves = jax.tree_util.tree_leaves(g)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in leaves)
    final, _ = simulate(cfg, p, sc, fo, dt, n_frames=2)
    pad = ~np.asarray(scene.active)
    assert np.all(np.asarray(final.u)[pad] == 0) and np.all(np.asarray(final.vel)[pad] == 0)


@pytest.mark.slow  # 20-44 s, its own checkpointed program; the central-difference test stays (issue 15 item 3: the default run was 10 min 28 s alone at 82b5016)
def test_checkpointed_step_gives_the_same_gradient(setup):
    """``Config.checkpoint`` (jax.checkpoint on each step: reverse-mode memory grows with frames,
    not steps) must not change the gradient."""
    scene, forcing, cfg, base, dt = setup
    sc, fo = scene.astype(F64), forcing.astype(F64)

    def J(E_b, config):
        final, _ = simulate(config, base.astype(F64).replace(E_b=E_b), sc, fo, dt, n_frames=2)
        return jnp.sum(final.u**2)

    g0 = jax.grad(J)(jnp.asarray(5e8, F64), cfg)
    g1 = jax.grad(J)(jnp.asarray(5e8, F64), cfg.replace(checkpoint=True))
    assert float(g1) == pytest.approx(float(g0), rel=1e-12)
