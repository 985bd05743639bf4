"""Cost of contact detection per step against the bond step, at 1k and 10k particles.

    python benchmarks/bench_contact.py [--sizes 1k 10k] [--dtypes float32 float64] [--repeats 5]

Workloads (``sj.sheet``: a jittered Voronoi sheet, 4-8 vertices per cell, 2 km cells):

* ``bond step`` -- the whole step of the bonded sheet without contact (beams, wind, ocean and spin
  drag, velocity Verlet): the reference.
* ``fracturing sheet`` -- the same bonded sheet with contact as a fracture run has it: the
  candidate list holds the intact bonded neighbours too (so that a bond breaking inside a chunk
  becomes a contact at once) and the contact law masks them.
* ``loose pack`` -- the same polygons without bonds: every neighbour is a contact candidate.

For each: the broad phase (``contact.refresh``: grid hashing, sort, pair compaction, history carry
over), once per chunk -- reported per call and amortised over a chunk of the default 1000 steps --
and the narrow phase + contact law + scatter (``contact.contact_loads``), every step.  For the
loose pack also the whole step with contact.  Method: each function is jitted, lowered and
compiled first (compile time reported apart), warmed up once, then timed ``--repeats`` times
(``jax.block_until_ready``); figures are medians.  Device kind, dtype, JAX version and commit are
recorded; results go to ``out/benchmarks/contact_<platform>.json`` at the repository root
(git-ignored), to ``benchmarks/results/contact_<platform>.json`` (the committed record) with
``--write-results``, or to ``--out FILE.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import environment  # noqa: E402

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"  # the committed records (--write-results)
OUT = HERE.parent / "out" / "benchmarks"  # the default: git-ignored
SIZES = {"1k": (40, 25), "10k": (125, 80), "40k": (250, 160)}
CHUNK_STEPS = 1000  # Config default: 100 steps per frame x 10 frames per chunk


def _timed(fn, args, repeats):
    """(compile_s, median_s) of a jitted ``fn(*args)``."""
    import jax

    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(*args))
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        ts.append(time.perf_counter() - t0)
    return compile_s, statistics.median(ts)


def bench_size(label, dtype_name, repeats, steps):
    import jax
    import jax.numpy as jnp

    import seaice_jax as sj
    from seaice_jax import contact
    from seaice_jax.rollout import make_chunk, make_prime
    from seaice_jax.step import make_context, prepare

    nx, ny = SIZES[label]
    sheet = sj.sheet(nx=nx, ny=ny, spacing=2000.0, wall="west")
    loose = sj.scene_from_polygons(sj.scene.build.polygons_of(sheet), fixed=sheet.fixed, bonds="none")
    forcing = sj.Forcing(wind=sj.forcing.constant(20.0, 5.0))
    params = sj.Params()
    dtype = jnp.float32 if dtype_name == "float32" else jnp.float64
    p, f = params.astype(dtype), forcing.astype(dtype)
    out = {"label": label, "n_particles": sheet.n_active, "n_bonds": sheet.n_active_bonds,
           "vertex_capacity": sheet.n_vertex_capacity, "dtype": dtype_name}

    def step_cost(scene, config):
        cfg = config.replace(steps_per_frame=int(steps), frames_per_chunk=1, precision=dtype_name)
        sc = scene.astype(dtype)
        dt = jnp.asarray(0.5 * sj.stable_timestep(scene, params, forcing, cfg).dt_max, dtype)
        st = prepare(cfg, sj.initial_state(scene, dtype), sc)
        st = jax.jit(make_prime(cfg))(st, p, sc, f, dt)
        c, t = _timed(make_chunk(cfg), (st, p, sc, f, dt), repeats)
        return {"compile_s": c, "per_step_s": t / steps, "particle_steps_per_s": scene.n_active * steps / t}

    # the reference: the bond step (no contact)
    base = sj.Config.for_scene(sheet, forcing, precision=dtype_name)
    assert base.bonds and not base.contact
    out["bond_step"] = step_cost(sheet, base)

    def contact_cost(scene, config):
        cfg = contact.sized_config(config.replace(precision=dtype_name), scene)
        sc = scene.astype(dtype)
        ctx = make_context(cfg, p, sc, f)
        st = prepare(cfg, sj.initial_state(scene, dtype), sc)
        h = st.extra["contact"]
        dt = jnp.asarray(1.0, dtype)
        c_bp, t_bp = _timed(lambda s: contact.refresh(cfg, ctx, s), (st,), repeats)
        c_np, t_np = _timed(lambda s: contact.contact_loads(cfg, ctx, s.u, s.theta, s.vel, s.omega, s.bond_intact,
                                                            s.extra["contact"], dt)[:2], (st,), repeats)
        ref = out["bond_step"]["per_step_s"]
        _, h1 = jax.jit(lambda s: contact.pair_loads(cfg, ctx, s.u, s.theta, s.vel, s.omega, s.bond_intact,
                                                    s.extra["contact"], dt))(st)
        return {
            "pair_capacity": h.capacity, "pairs": int(h.n_pairs), "scan_capacity": h.scan_capacity,
            "narrow_capacity": h.narrow_capacity, "pairs_in_narrow_phase": int(h1.n_near),
            "skin_m": float(h.skin),
            "broad_phase": {"compile_s": c_bp, "per_call_s": t_bp, "per_step_s_amortised": t_bp / CHUNK_STEPS},
            "narrow_phase_and_law": {"compile_s": c_np, "per_step_s": t_np,
                                     "slots_per_s": h.narrow_capacity / t_np},
            "contact_per_step_over_bond_step": (t_np + t_bp / CHUNK_STEPS) / ref,
        }

    out["fracturing_sheet"] = contact_cost(sheet, base.replace(contact=True, fracture=True))
    out["loose_pack"] = contact_cost(loose, sj.Config.for_scene(loose, forcing))
    cfg_loose = contact.sized_config(sj.Config.for_scene(loose, forcing, precision=dtype_name), loose)
    out["loose_pack"]["full_step"] = step_cost(loose, cfg_loose)
    return out


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", nargs="+", default=["1k", "10k"], choices=sorted(SIZES))
    ap.add_argument("--dtypes", nargs="+", default=["float32", "float64"], choices=["float32", "float64"])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=20, help="steps per timed chunk of the step benchmarks")
    ap.add_argument("--out", default=None, help="JSON file (default: out/benchmarks/contact_<platform>.json, or "
                    "benchmarks/results/contact_<platform>.json with --write-results)")
    ap.add_argument("--write-results", action="store_true",
                    help="write the record into benchmarks/results/ (the committed records) instead of out/benchmarks/")
    return ap


def output_paths(args, platform: str) -> list[Path]:
    """Every file a run with these arguments writes (``platform``: JAX's, e.g. "cpu")."""
    return [Path(args.out) if args.out else (RESULTS if args.write_results else OUT) / f"contact_{platform}.json"]


def main(argv=None):
    args = build_parser().parse_args(argv)

    import jax

    if "float64" in args.dtypes:
        jax.config.update("jax_enable_x64", True)  # an application may; the library never does
    record = {"benchmark": "contact", **environment(jax), "repeats": args.repeats, "chunk_steps": CHUNK_STEPS,
              "results": []}
    for dt_name in args.dtypes:
        for label in args.sizes:
            r = bench_size(label, dt_name, args.repeats, args.steps)
            record["results"].append(r)
            b = r["bond_step"]["per_step_s"]
            print(f"{label:>4} {dt_name}: bond step {b * 1e3:8.2f} ms", file=sys.stderr)
            for name in ("fracturing_sheet", "loose_pack"):
                c = r[name]
                print(f"      {name:17s} pairs {c['pairs']:6d} (cap {c['pair_capacity']:6d}, narrow {c['pairs_in_narrow_phase']:6d}"
                      f" of {c['narrow_capacity']:6d}); broad phase "
                      f"{c['broad_phase']['per_call_s'] * 1e3:8.2f} ms/call ({c['broad_phase']['per_step_s_amortised'] * 1e3:.4f} ms/step "
                      f"over {CHUNK_STEPS}); narrow+law {c['narrow_phase_and_law']['per_step_s'] * 1e3:8.2f} ms/step "
                      f"= {c['contact_per_step_over_bond_step']:6.1f} x bond step", file=sys.stderr)
            fs = r["loose_pack"]["full_step"]
            print(f"      loose pack full step with contact {fs['per_step_s'] * 1e3:8.2f} ms", file=sys.stderr)
    (path,) = output_paths(args, record["platform"])
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=2))
    print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
