"""Ensembles across processes with ``jax.distributed`` (issue 11): two processes on this machine,
one CPU device each, joined by ``jax.distributed.initialize`` (gloo collectives on CPU), run one
ensemble of two members -- each process steps one member -- and must give the same members as
the same ensemble run in one process; process 0 alone writes the output file.

The processes are real (``subprocess``), so the test covers what a two-host launch does, with the
coordinator on localhost instead of a cluster's first node."""

import json
import os
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import seaice_jax as sj
from seaice_jax.driver import run_ensemble

WORKER = textwrap.dedent(
    """
    import json, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    port, pid, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    jax.distributed.initialize(coordinator_address=f"127.0.0.1:{port}", num_processes=2, process_id=pid)
    import numpy as np
    sys.path.insert(0, sys.argv[4])
    from _distributed_case import case
    from seaice_jax.driver import run_ensemble
    scene, members, forcing, kw = case()
    trajs, stats = run_ensemble(scene, members, forcing, out=out, **kw)  # the same call in every process
    print(json.dumps({"process": pid, "processes": jax.process_count(), "devices": len(jax.devices()),
                      "local": len(jax.local_devices()), "sharded_over": stats["sharded_over"],
                      "positions": [t.positions[-1].tolist() for t in trajs],
                      "intact": [t.bond_intact[-1].tolist() for t in trajs]}))
    """
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow  # three processes compile the same program: about 1.5 min of CPU
def test_ensemble_across_two_processes_equals_one_process(tmp_path):
    from _distributed_case import case

    here = os.path.dirname(__file__)
    port = _free_port()
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env.pop("XLA_FLAGS", None)  # one CPU device per process
    out = tmp_path / "dist.nc"
    procs = [subprocess.Popen([sys.executable, "-c", WORKER, str(port), str(pid), str(out), here], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for pid in (0, 1)]
    try:
        res = [p.communicate(timeout=600) for p in procs]
    finally:
        for p in procs:
            p.kill()
    for p, (so, se) in zip(procs, res):
        assert p.returncode == 0, se[-3000:]
    recs = [json.loads(so.strip().splitlines()[-1]) for so, _ in res]
    assert [r["processes"] for r in recs] == [2, 2] and [r["local"] for r in recs] == [1, 1]
    assert all(r["devices"] == 2 and r["sharded_over"] == 2 for r in recs)

    scene, members, forcing, kw = case()
    alone, _ = run_ensemble(scene, members, forcing, **kw)
    broken = [int((np.asarray(scene.bond_active) & ~t.bond_intact[-1]).sum()) for t in alone]
    assert min(broken) > 0, "the case must break bonds, so that the fracture masks are compared too"
    assert broken[0] != broken[1], "the members must differ, so that a swap of members would show"
    for r in recs:  # every process gets all the members back
        for m, t in enumerate(alone):
            # same program on the same CPU type, one member per device: equal to round-off
            np.testing.assert_allclose(np.array(r["positions"][m]), t.positions[-1], rtol=0, atol=1e-9)
            assert np.array_equal(np.array(r["intact"][m]), t.bond_intact[-1])
    # process 0 wrote the file, with both members
    back = [sj.read_trajectory(out, member=m) for m in range(2)]
    for b, t in zip(back, alone):
        np.testing.assert_allclose(b.positions[-1], t.positions[-1], rtol=0, atol=1e-9)


if __name__ == "__main__":  # pragma: no cover
    pytest.main([__file__, "-q"])
