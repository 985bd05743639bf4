"""Memory of a gradient through a rollout, with and without ``Config.checkpoint`` (issue 11, item 4).

    python benchmarks/bench_grad_memory.py [--out FILE.json] [--write-results]

``jax.grad`` of the mean final displacement with respect to the beam modulus ``E_b``, through the
pure ``simulate`` of a bonded 10 x 10 sheet under wind (bonds, drag; the smooth pre-failure phase
that calibration differentiates), for 1,000 and 10,000 steps laid out as frames x steps per frame.
The memory is XLA's own buffer assignment of the compiled gradient program
(``compiled.memory_analysis()``: temporaries + arguments + outputs, in bytes): the peak that the
program needs, measured on the program that runs, not an estimate of ours.  Wall time of one
gradient (after compilation) is recorded beside it.  float64, CPU unless a GPU is present.

The JSON record goes to ``out/benchmarks/grad_memory.json`` at the repository root (git-ignored);
``--write-results`` writes the committed ``benchmarks/results/grad_memory.json``, ``--out FILE.json``
anywhere.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _common import RESULTS, environment  # noqa: E402

OUT = HERE.parent / "out" / "benchmarks"  # the default: git-ignored
NAME = "grad_memory.json"


def case(n_frames: int, spf: int, checkpoint: bool) -> dict:
    import jax
    import jax.numpy as jnp

    import seaice_jax as sj
    from seaice_jax.rollout import simulate

    F64 = jnp.float64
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


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=None, help=f"JSON file (default: out/benchmarks/{NAME}, or "
                    f"benchmarks/results/{NAME} with --write-results)")
    ap.add_argument("--write-results", action="store_true",
                    help="write the record into benchmarks/results/ (the committed records) instead of out/benchmarks/")
    return ap


def output_paths(args) -> list[Path]:
    """Every file a run with these arguments writes."""
    return [Path(args.out) if args.out else (RESULTS if args.write_results else OUT) / NAME]


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    (out_path,) = output_paths(args)
    import jax

    jax.config.update("jax_enable_x64", True)
    rows = []
    for frames, spf in ((10, 100), (100, 100), (10, 1000)):
        for ck in (False, True):
            r = case(frames, spf, ck)
            rows.append(r)
            print(f"{r['steps']:6d} steps = {frames:4d} frames x {spf:5d}; checkpoint {str(ck):5s}: "
                  f"temporaries {r['temp_bytes'] / 2**20:9.2f} MiB, total {r['total_bytes'] / 2**20:9.2f} MiB, "
                  f"grad {r['grad']:.6e}, {r['grad_wall_s']:.2f} s per gradient", flush=True)
    rec = {"environment": environment(jax), "dtype": "float64", "rows": rows}
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with open(out_path, "w") as f:
        json.dump(rec, f, indent=2)
    print(f"wrote {out_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
