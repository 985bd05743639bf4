"""Ensembles sharded over devices: two host CPU devices (XLA_FLAGS, set before JAX starts, so the
check runs in a subprocess) give the same members as one device."""

import json
import os
import subprocess
import sys
import textwrap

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
    print(json.dumps({"devices": len(jax.devices()), "sharded_over": s1["sharded_over"],
                      "single": s2["sharded_over"], "diff": diff}))
    """
)


def test_ensemble_sharded_over_two_cpu_devices():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    rec = json.loads(out.stdout.strip().splitlines()[-1])
    assert rec["devices"] == 2 and rec["sharded_over"] == 2 and rec["single"] == 1
    assert rec["diff"] < 1e-9
