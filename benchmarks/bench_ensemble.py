"""Ensemble throughput against batch size (issue 11, item 3).

    python benchmarks/bench_ensemble.py [--members 1,2,4,8] [--repeats 3] [--out FILE.json] [--write-results]

The 2,000-polygon sheet of the broken-ice benchmark (``sj.sheet(50, 40)``, east wall, 22 m/s
wind), fracture and contact on, members over the cohesion range (c_min from 32 to 48 kPa, c_max =
c_min + 16 kPa).  For each batch size M: the driver's compiled chunk (``rollout.make_chunk`` under
``jax.vmap``, buffers sized by ``contact.sized_config``) of 1 frame x 200 steps, lowered and
compiled once (``compile_s``, apart), called once untimed, then ``repeats`` times from the same
state; the median wall time per call gives the aggregate particle-steps/s (M x 2,000 particles x
200 steps / time) and the per-member figure.  Also the memory XLA assigns to the program
(``memory_analysis``), and per member.  float64.

The JSON record goes to ``out/benchmarks/ensemble_throughput.json`` at the repository root
(git-ignored); ``--write-results`` writes the committed ``benchmarks/results/ensemble_throughput.json``,
``--out FILE.json`` anywhere.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _common import RESULTS, environment  # noqa: E402

OUT = HERE.parent / "out" / "benchmarks"  # the default: git-ignored
NAME = "ensemble_throughput.json"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--members", default="1,2,4,8")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--steps", type=int, default=200)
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
    import jax.numpy as jnp
    import numpy as np

    import seaice_jax as sj
    from seaice_jax import contact
    from seaice_jax.params import stack
    from seaice_jax.rollout import make_chunk, make_prime
    from seaice_jax.state import initial_state
    from seaice_jax.step import prepare

    F64 = jnp.float64
    sizes = [int(m) for m in args.members.split(",")]

    scene = sj.sheet(50, 40, spacing=2000.0, wall="east")
    forcing = sj.Forcing(wind=sj.forcing.ramp(22.0, 0.0, 24 * 3600.0))
    cfg = sj.Config.for_scene(scene, forcing).replace(fracture=True, contact=True, steps_per_frame=args.steps,
                                                      frames_per_chunk=1, contact_rebuild_steps=args.steps)
    cfg = contact.sized_config(cfg, scene)
    dt = 0.5 * sj.stable_timestep(scene, sj.Params(), forcing, cfg).dt_max
    sc, fo = scene.astype(F64), forcing.astype(F64)
    d_dt = jnp.asarray(dt, F64)
    st0 = prepare(cfg, initial_state(scene, F64), sc)
    rows = []
    for m in sizes:
        lows = np.linspace(32e3, 48e3, m) if m > 1 else np.array([40e3])
        batch = stack([sj.Params(c_min=float(c), c_max=float(c) + 16e3).astype(F64) for c in lows])
        states = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (m,) + x.shape), st0)
        states = jax.jit(jax.vmap(make_prime(cfg), in_axes=(0, 0, None, None, None)))(states, batch, sc, fo, d_dt)
        fn = jax.jit(jax.vmap(make_chunk(cfg), in_axes=(0, 0, None, None, None)))
        t0 = time.perf_counter()
        compiled = fn.lower(states, batch, sc, fo, d_dt).compile()
        compile_s = time.perf_counter() - t0
        mem = compiled.memory_analysis()
        mem_total = int(mem.temp_size_in_bytes + mem.argument_size_in_bytes + mem.output_size_in_bytes)
        jax.block_until_ready(compiled(states, batch, sc, fo, d_dt))
        times = []
        for _ in range(args.repeats):
            t1 = time.perf_counter()
            out, _ = compiled(states, batch, sc, fo, d_dt)
            jax.block_until_ready(out)
            times.append(time.perf_counter() - t1)
        med = statistics.median(times)
        ps = m * scene.n_active * args.steps / med
        assert not bool(np.any(np.asarray(out.extra["contact"].flags))), "a contact buffer overflowed"
        row = {"members": m, "compile_s": round(compile_s, 2), "median_s": med, "all_s": times,
               "aggregate_particle_steps_per_s": ps, "per_member_particle_steps_per_s": ps / m,
               "memory_bytes": mem_total, "memory_per_member_bytes": mem_total / m}
        rows.append(row)
        print(f"M = {m}: {med:.3f} s per {args.steps} steps, aggregate {ps:.3g} particle-steps/s "
              f"({ps / m:.3g} per member), compile {compile_s:.1f} s, XLA memory {mem_total / 2**20:.1f} MiB",
              flush=True)
    rec = {"environment": environment(jax), "dtype": "float64", "particles": scene.n_active, "dt": dt,
           "steps": args.steps, "rows": rows}
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with open(out_path, "w") as f:
        json.dump(rec, f, indent=2)
    print(f"wrote {out_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
