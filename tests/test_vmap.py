"""Batched runs (issue 2, item 5): vmap over Params equals separate runs; one trace per run."""

import jax.numpy as jnp
import numpy as np

import seaice_jax as sj
from seaice_jax.driver import run_ensemble
from seaice_jax.ensemble import simulate_ensemble
from seaice_jax.rollout import simulate

F64 = jnp.float64


def _scene():
    scene = sj.sheet(nx=5, ny=3, spacing=1000.0, wall="east")
    forcing = sj.Forcing(wind=sj.forcing.ramp(20.0, 0.0, 3600.0))
    return scene, forcing


def test_vmap_equals_separate_runs():
    scene, forcing = _scene()
    cfg = sj.Config.for_scene(scene, forcing, steps_per_frame=20)
    members = [sj.Params(E_b=4e8, C_a=1.2e-3), sj.Params(E_b=5e8, C_a=1.5e-3), sj.Params(E_b=7e8, zeta_b=0.3)]
    dt = 0.4 * min(sj.stable_timestep(scene, p, forcing, cfg).dt_max for p in members)
    sc, fo = scene.astype(F64), forcing.astype(F64)
    batch = sj.params.stack([p.astype(F64) for p in members])
    finals, frames = simulate_ensemble(cfg, batch, sc, fo, dt, n_frames=5)
    for k, p in enumerate(members):
        f1, fr1 = simulate(cfg, p.astype(F64), sc, fo, dt, n_frames=5)
        np.testing.assert_allclose(np.asarray(frames["u"][k]), np.asarray(fr1["u"]), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(np.asarray(finals.vel[k]), np.asarray(f1.vel), rtol=1e-12, atol=1e-18)
    # the members really differ (by far more than the 1e-12 agreement above)
    u = np.asarray(frames["u"])
    assert np.abs(u[0] - u[2]).max() > 0.01 * np.abs(u[2]).max()


def test_ensemble_driver_traces_the_step_once():
    scene, forcing = _scene()
    members = [sj.Params(E_b=e) for e in (4e8, 5e8, 6e8)]
    cfg = sj.Config.for_scene(scene, forcing, frames_per_chunk=2)
    trajs, stats = run_ensemble(scene, members, forcing, duration=1800.0, output_interval=150.0, config=cfg)
    assert stats["steps"] > 1000 and len(trajs) == 3
    assert stats["n_traces"] == 1
    # and each member equals its own single run with the same dt
    single = sj.run(scene, members[1], forcing, duration=1800.0, dt=stats["dt"], output_interval=150.0,
                    config=cfg, progress=False)
    np.testing.assert_allclose(trajs[1].positions, single.positions, rtol=0, atol=1e-9)


def test_single_run_traces_the_step_once(monkeypatch):
    import seaice_jax.driver as drv

    made = []
    real = drv.make_chunk

    def spy(config, **kw):
        ch = real(config, **kw)
        made.append(ch)
        return ch

    monkeypatch.setattr(drv, "make_chunk", spy)
    scene, forcing = _scene()
    cfg = sj.Config.for_scene(scene, forcing, frames_per_chunk=3)
    traj = sj.run(scene, sj.Params(), forcing, duration=3600.0, output_interval=100.0, config=cfg, progress=False)
    n_chunks = (traj.n_frames - 1) // 3
    assert n_chunks >= 10  # many chunk calls ...
    assert len(made) == 1 and made[0].n_traces[0] == 1  # ... one trace
