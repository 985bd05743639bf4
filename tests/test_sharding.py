"""Ensembles sharded over devices: two host CPU devices (XLA_FLAGS, set before JAX starts, so the
check runs in a subprocess) give the same members as one device -- for a bonded sheet, and for a
breaking sheet with fracture and contact (issue 11, item 1)."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent(
    """
    import json, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    import seaice_jax as sj
    from seaice_jax.driver import run_ensemble
    scene = sj.sheet(nx=4, ny=3, spacing=1000.0, wall="east")
    forcing = sj.Forcing(wind=sj.forcing.constant(15.0, 0.0))
    members = [sj.Params(E_b=e) for e in (4e8, 6e8)]
    kw = dict(duration=600.0, dt=0.2, output_interval=300.0)
    sharded, s1 = run_ensemble(scene, members, forcing, **kw)
    single, s2 = run_ensemble(scene, members, forcing, devices=jax.devices()[:1], **kw)
    diff = max(float(np.abs(a.positions - b.positions).max()) for a, b in zip(sharded, single))
    # fracture and contact: a small sheet that breaks against its wall
    sheet = sj.sheet(5, 4, spacing=2000.0, wall="east")
    wind = sj.Forcing(wind=sj.forcing.ramp(30.0, 5.0, 300.0))
    cfg = sj.Config.for_scene(sheet, wind).replace(fracture=True, contact=True, frames_per_chunk=2)
    pm = [sj.Params(c_min=4e3, c_max=8e3), sj.Params(c_min=3.2e3, c_max=4.8e3)]
    kw = dict(duration=500.0, dt=0.25, output_interval=250.0, config=cfg)
    b_sh, s3 = run_ensemble(sheet, pm, wind, **kw)
    b_one, s4 = run_ensemble(sheet, pm, wind, devices=jax.devices()[:1], **kw)
    diff_c = max(float(np.abs(a.positions - b.positions).max()) for a, b in zip(b_sh, b_one))
    masks = all(bool(np.array_equal(a.bond_intact, b.bond_intact)) for a, b in zip(b_sh, b_one))
    broken = [int((np.asarray(sheet.bond_active) & ~t.bond_intact[-1]).sum()) for t in b_sh]
    print(json.dumps({"devices": len(jax.devices()), "sharded_over": s1["sharded_over"],
                      "single": s2["sharded_over"], "diff": diff, "contact_sharded_over": s3["sharded_over"],
                      "diff_contact": diff_c, "masks_equal": masks, "broken": broken}))
    """
)


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_ensemble_sharded_over_two_cpu_devices():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr
    rec = json.loads(out.stdout.strip().splitlines()[-1])
    assert rec["devices"] == 2 and rec["sharded_over"] == 2 and rec["single"] == 1
    assert rec["diff"] < 1e-9
    assert rec["contact_sharded_over"] == 2 and min(rec["broken"]) > 0
    assert rec["masks_equal"] and rec["diff_contact"] < 1e-9
