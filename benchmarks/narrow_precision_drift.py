"""How far a float32 narrow phase takes a breaking pack from the float64 run, against chaos.

    python benchmarks/narrow_precision_drift.py CHECKPOINT [--config experiments/nares/config.toml]
        [--hours 1] [--perturb-m 1e-6] [--seed 0] [--out FILE.json]

From one broken state (a checkpoint of ``seaice-jax run --checkpoint``), three runs of ``--hours``
simulated hours at the checkpoint's dt, in chunks of 600 s (one broad phase each, as ``run``
rebuilds), the slot buffers right-sized to a warm-up chunk's need:

* ``float64``: the run as it is;
* ``float32 narrow phase``: the same with ``Config.contact_narrow_precision = "float32"``;
* ``float64, perturbed``: the float64 run from the state with every free particle moved by a
  random ``--perturb-m`` [m] (normal, per component): the size of difference that the dynamics of
  a breaking pack makes of round-off alone.

At the end, against the float64 run: the largest and median position difference of the free
particles, how many bonds differ in state, and each run's broken bonds.  If the float32 narrow
phase parts from float64 no more than the perturbed run does, its error is below what the chaos of
break-up does to any round-off.  A chunk whose buffers overflow stops the script (it does not grow
them: run such a state on in ``seaice-jax run`` first).  The JSON record goes to
``out/benchmarks/narrow_precision_drift.json`` (git-ignored) unless ``--out`` names a file.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _common import checkpoint_chunk, checkpoint_parser, environment, write_record  # noqa: E402

REBUILD_S = 600.0


def build_parser():
    ap = checkpoint_parser(__doc__, "narrow_precision_drift", timing=False)
    ap.add_argument("--hours", type=float, default=1.0, help="simulated hours of each run")
    ap.add_argument("--perturb-m", type=float, default=1e-6, help="position perturbation of the third run [m]")
    ap.add_argument("--seed", type=int, default=0)
    return ap


def main(argv=None):
    args = build_parser().parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    from seaice_jax import contact_buffers

    run = checkpoint_chunk("narrow_precision_drift", args.checkpoint, args.config, chunk_s=REBUILD_S, float64=True)
    cfg0, dt, steps, sc, p, f, st0 = (run[k] for k in ("config", "dt", "steps", "scene", "params", "forcing", "start"))
    n_chunks = max(int(round(args.hours * 3600.0 / (steps * float(dt)))), 1)
    fn, _ = run["compile"](cfg0.replace(contact_narrow_precision=""), st0)
    warm, _ = jax.block_until_ready(fn(st0, p, sc, f, dt))
    cfg64 = (contact_buffers.right_size(cfg0, warm) or cfg0).replace(contact_narrow_precision="")
    free = np.asarray(sc.active) & ~np.asarray(sc.fixed)
    rng = np.random.default_rng(args.seed)
    kick = np.where(free[:, None], rng.normal(0.0, args.perturb_m, (free.size, 2)), 0.0)
    variants = {"float64": (cfg64, 0.0), "float32 narrow phase": (cfg64.replace(contact_narrow_precision="float32"), 0.0),
                "float64, perturbed": (cfg64, 1.0)}
    ends = {}
    for name, (cfg, k) in variants.items():
        st = contact_buffers.resize_history(cfg, st0, sc)
        st = st.replace(u=st.u + jnp.asarray(k * kick, st.u.dtype))
        fn, _ = run["compile"](cfg, st)
        t0 = time.perf_counter()
        for c in range(n_chunks):
            st, _ = fn(st, p, sc, f, dt)
            if contact_buffers.overflowed(st):
                raise SystemExit(f"narrow_precision_drift: {name}: a contact buffer overflowed in chunk {c + 1} "
                                 f"({contact_buffers.describe_flags(int(st.extra['contact'].flags))})")
        st = jax.block_until_ready(st)
        ends[name] = {"u": np.asarray(st.u), "intact": np.asarray(st.bond_intact), "wall_s": time.perf_counter() - t0}
        print(f"{name}: {n_chunks} chunks of {steps} steps in {ends[name]['wall_s']:.0f} s", file=sys.stderr, flush=True)
    real = np.asarray(sc.bond_active)
    ref = ends["float64"]
    start_broken = int(np.sum(real & ~np.asarray(st0.bond_intact)))
    rows = {}
    for name, e in ends.items():
        d = np.linalg.norm(e["u"] - ref["u"], axis=-1)[free]
        rows[name] = {"broken_bonds": int(np.sum(real & ~e["intact"])),
                      "bonds_differing_from_float64": int(np.sum(real & (e["intact"] != ref["intact"]))),
                      "position_difference_max_m": float(d.max()), "position_difference_median_m": float(np.median(d)),
                      "wall_s": e["wall_s"]}
    moved = np.linalg.norm(ref["u"] - np.asarray(st0.u), axis=-1)[free]
    record = {"benchmark": "narrow_precision_drift", **environment(jax), "checkpoint": str(args.checkpoint),
              "state_time_s": float(run["state"].time), "dt": float(dt), "steps_per_chunk": steps, "chunks": n_chunks,
              "hours": n_chunks * steps * float(dt) / 3600.0, "perturb_m": args.perturb_m,
              "broken_at_start": start_broken, "median_displacement_float64_m": float(np.median(moved)),
              "largest_displacement_float64_m": float(moved.max()), "runs": rows}
    print(f"{args.checkpoint}: t = {float(run['state'].time) / 3600:.4g} h + {record['hours']:.3g} h "
          f"({n_chunks} x {steps} steps of {float(dt):.4g} s); {start_broken} bonds broken at the start; the float64 "
          f"run moved the free ice a median {record['median_displacement_float64_m']:.3g} m (at most "
          f"{record['largest_displacement_float64_m']:.3g} m) ({record['device']}, commit {record['commit']})")
    print("| run | broken bonds | bonds differing from float64 | position difference, median [m] | largest [m] |")
    print("|---|---:|---:|---:|---:|")
    for name, r in rows.items():
        print(f"| {name} | {r['broken_bonds']:,} | {r['bonds_differing_from_float64']:,} | "
              f"{r['position_difference_median_m']:.3g} | {r['position_difference_max_m']:.3g} |")
    write_record(args.out, record)


if __name__ == "__main__":
    main()
