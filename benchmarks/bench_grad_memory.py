"""Memory of a gradient through a rollout, with and without ``Config.checkpoint`` (issue 11, item 4).

    python benchmarks/bench_grad_memory.py [--out benchmarks/results/grad_memory.json]

``jax.grad`` of the mean final displacement with respect to the beam modulus ``E_b``, through the
pure ``simulate`` of a bonded 10 x 10 sheet under wind (bonds, drag; the smooth pre-failure phase
that calibration differentiates), for 1,000 and 10,000 steps laid out as frames x steps per frame.
The memory is XLA's own buffer assignment of the compiled gradient program
(``compiled.memory_analysis()``: temporaries + arguments + outputs, in bytes): the peak that the
program needs, measured on the program that runs, not an estimate of ours.  Wall time of one
gradient (after compilation) is recorded beside it.  float64, CPU unless a GPU is present.
"""

from __future__ import annotations

import argparse
import json
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402

import seaice_jax as sj  # noqa: E402
from seaice_jax.rollout import simulate  # noqa: E402

from _common import RESULTS, environment  # noqa: E402

F64 = jnp.float64


def case(n_frames: int, spf: int, checkpoint: bool) -> dict:
    scene = sj.sheet(10, 10, spacing=1000.0, wall="east")
    forcing = sj.Forcing(wind=sj.forcing.ramp(20.0, 0.0, 3600.0))
    cfg = sj.Config.for_scene(scene, forcing, steps_per_frame=spf, checkpoint=checkpoint)
    dt = 0.4 * sj.stable_timestep(scene, sj.Params(), forcing, cfg).dt_max
    sc, fo = scene.astype(F64), forcing.astype(F64)
    base = sj.Params().astype(F64)

    def loss(e_b):
        final, _ = simulate(cfg, base.replace(E_b=e_b), sc, fo, dt, n_frames)
        return jnp.mean(final.u[:, 0])

    g = jax.jit(jax.grad(loss))
    t0 = time.perf_counter()
    compiled = g.lower(jnp.asarray(5e8, F64)).compile()
    compile_s = time.perf_counter() - t0
    mem = compiled.memory_analysis()
    jax.block_until_ready(compiled(jnp.asarray(5e8, F64)))
    t1 = time.perf_counter()
    val = float(compiled(jnp.asarray(5e8, F64)))
    wall = time.perf_counter() - t1
    total = int(mem.temp_size_in_bytes + mem.argument_size_in_bytes + mem.output_size_in_bytes)
    return {"steps": n_frames * spf, "frames": n_frames, "steps_per_frame": spf, "checkpoint": checkpoint,
            "temp_bytes": int(mem.temp_size_in_bytes), "total_bytes": total, "grad": val,
            "compile_s": round(compile_s, 2), "grad_wall_s": round(wall, 3), "particles": scene.n_active}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(RESULTS / "grad_memory.json"))
    args = ap.parse_args(argv)
    rows = []
    for frames, spf in ((10, 100), (100, 100), (10, 1000)):
        for ck in (False, True):
            r = case(frames, spf, ck)
            rows.append(r)
            print(f"{r['steps']:6d} steps = {frames:4d} frames x {spf:5d}; checkpoint {str(ck):5s}: "
                  f"temporaries {r['temp_bytes'] / 2**20:9.2f} MiB, total {r['total_bytes'] / 2**20:9.2f} MiB, "
                  f"grad {r['grad']:.6e}, {r['grad_wall_s']:.2f} s per gradient", flush=True)
    rec = {"environment": environment(jax), "dtype": "float64", "rows": rows}
    with open(args.out, "w") as f:
        json.dump(rec, f, indent=2)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
