"""Exact restarts: a run resumed from its checkpoint is the run that was stopped, contact history
(ridged areas, bond-break overlaps, tangential springs) and grown buffers included."""

import jax
import numpy as np
import pytest

import seaice_jax as sj
from seaice_jax import checkpoint
from seaice_jax.errors import ConfigError
from seaice_jax.driver import resume


def _leaves(state):
    return jax.tree_util.tree_leaves(jax.device_get(state))


@pytest.mark.slow  # 55 s alone (two contact + fracture compiles); test_io restarts from a frame by default
def test_resumed_contact_run_equals_the_uninterrupted_run(tmp_path):
    sheet = sj.sheet(6, 5, spacing=2000.0)
    pack = sj.scene_from_polygons(sj.scene.build.polygons_of(sheet), fixed=sheet.fixed, bonds="none")
    forcing = sj.Forcing(wind=sj.forcing.constant(30.0, 5.0))
    params = sj.Params()
    config = sj.Config.for_scene(pack, forcing).replace(frames_per_chunk=1)
    kw = dict(dt=0.25, output_interval=250.0, progress=False)
    whole = sj.run(pack, params, forcing, config=config, duration=1000.0, **kw)
    ck = tmp_path / "run.ckpt"
    first = sj.run(pack, params, forcing, config=config, duration=500.0, checkpoint=ck, **kw)
    h = first.final_state.extra["contact"]
    # the history that a netCDF restart would lose is there, and non-trivial
    assert float(np.max(np.abs(np.asarray(h.xi)))) > 0 and float(np.max(np.asarray(h.f_n))) > 0
    second = resume(pack, params, forcing, ck, duration=500.0, progress=False)
    a, b = _leaves(whole.final_state), _leaves(second.final_state)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))  # bit for bit
    np.testing.assert_array_equal(second.positions[-1], whole.positions[-1])


def test_checkpoint_errors_name_the_file(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        checkpoint.load(tmp_path / "missing.ckpt")
    bad = tmp_path / "bad.ckpt"
    bad.write_text("not a pickle")
    with pytest.raises(ConfigError, match="not a readable seaice_jax checkpoint"):
        checkpoint.load(bad)
