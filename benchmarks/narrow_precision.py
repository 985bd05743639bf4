"""The contact narrow phase in float32 inside a float64 run: what it saves and what it costs.

    python benchmarks/narrow_precision.py CHECKPOINT [--config experiments/nares/config.toml]
        [--steps 100] [--repeats 3] [--rounds 2] [--out FILE.json]

``Config.contact_narrow_precision = "float32"`` computes the polygon overlap of every narrow-phase
slot (the separating-axis test, the slab lists and the clip) in float32, on coordinates in the
frame of particle ``i``, and hands area, centroid, normal, length and the area's sensitivities back
to the float64 law.  From one broken state (a checkpoint of ``seaice-jax run --checkpoint``, its
slot buffers right-sized to the need of one warm-up chunk, as ``run`` does), this measures:

* **cost**: one compiled chunk of ``--steps`` steps with the narrow phase in float64 and in
  float32, alternated ``--rounds`` times, ``--repeats`` calls each (compile time apart; medians
  per step); and the narrow phase alone (``contact._clipped_overlap`` on the state's slots,
  ``_common.timed_loop``);
* **accuracy at the state**: the contact forces of every pair in contact, float32 against
  float64 narrow phase (largest and median difference over the largest force; pairs whose
  "touching" differs), and the overlap area against the float64 one;
* **after the chunk**: the largest position difference between the two runs, beside the size of
  the displacement in the chunk (the same state, the same dt: round-off growing through the
  dynamics of a breaking pack, not a statement of which is "right").

The JSON record goes to ``out/benchmarks/narrow_precision.json`` (git-ignored) unless ``--out``
names a file.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from _common import checkpoint_chunk, checkpoint_parser, environment, timed_loop, write_record  # noqa: E402

PRECISIONS = ("float64", "float32")


def build_parser() -> argparse.ArgumentParser:
    return checkpoint_parser(__doc__, "narrow_precision")


def main(argv=None):
    args = build_parser().parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    from seaice_jax import contact, contact_buffers
    from seaice_jax.geometry import rotate
    from seaice_jax.step import make_context

    run = checkpoint_chunk("narrow_precision", args.checkpoint, args.config, args.steps, float64=True)
    state, cfg0, sched, dt = run["state"], run["config"], run["schedule"], run["dt"]
    sc, p, f, compiled = run["scene"], run["params"], run["forcing"], run["compile"]
    cfg0 = cfg0.replace(contact_narrow_precision="")
    st0 = run["start"]

    fn, _ = compiled(cfg0, st0)
    warm, _ = jax.block_until_ready(fn(st0, p, sc, f, dt))
    if contact_buffers.overflowed(warm):
        raise SystemExit("narrow_precision: the checkpoint's buffers overflow in the first chunk; run it on in `run`")
    cfg64 = contact_buffers.right_size(cfg0, warm) or cfg0
    st = contact_buffers.resize_history(cfg64, st0, sc)
    configs = {"float64": cfg64, "float32": cfg64.replace(contact_narrow_precision="float32")}

    # --- accuracy at the state: the pair loads of one evaluation
    def pair_loads(cfg):
        def fn(st):
            ctx = make_context(cfg, p, sc, f)
            pairs, _ = contact.pair_loads(cfg, ctx, st.u, st.theta, st.vel, st.omega, st.bond_intact,
                                          st.extra["contact"], dt)
            return pairs
        return {k: np.asarray(v) for k, v in jax.jit(fn)(st).items()}

    ref, low = pair_loads(configs["float64"]), pair_loads(configs["float32"])
    in_use = ref["in_use"]
    touching = in_use & (ref["f_n"] > 0)
    touching32 = in_use & (low["f_n"] > 0)
    df = np.linalg.norm(low["force"] - ref["force"], axis=-1)[touching]
    fmax = float(np.max(np.linalg.norm(ref["force"], axis=-1)[touching])) if touching.any() else 0.0
    clipped = in_use & (ref["area"] > 0)
    darea = np.abs(low["area"] - ref["area"])[clipped]
    accuracy = {
        "pairs_in_contact": int(touching.sum()), "pairs_clipped": int(clipped.sum()),
        "touching_differs": int(np.sum(touching != touching32)),
        "ridging_differs": int(np.sum((ref["ridging"] != low["ridging"]) & in_use)),
        "slipping_differs": int(np.sum((ref["slipping"] != low["slipping"]) & in_use)),
        "largest_force_N": fmax,
        "force_difference_max_over_largest": float(np.max(df) / fmax) if df.size else 0.0,
        "force_difference_median_over_largest": float(np.median(df) / fmax) if df.size else 0.0,
        "area_difference_max_m2": float(np.max(darea)) if darea.size else 0.0,
        "area_difference_median_m2": float(np.median(darea)) if darea.size else 0.0,
        "area_median_m2": float(np.median(ref["area"][clipped])) if clipped.any() else 0.0,
    }

    # --- the narrow phase alone, on the state's slots (the inputs as pair_loads builds them)
    h = st.extra["contact"]
    pl = ref["pair"]
    ok = pl < h.capacity
    q = np.minimum(pl, h.capacity - 1)
    i_c, j_c = np.asarray(h.pair_i)[q], np.asarray(h.pair_j)[q]
    d = np.asarray(h.d_ref)[q] + np.asarray(st.u)[j_c] - np.asarray(st.u)[i_c]
    va = rotate(sc.vertices[i_c], st.theta[i_c][:, None])
    vb = jnp.asarray(d)[:, None, :] + rotate(sc.vertices[j_c], st.theta[j_c][:, None])
    kernel = {}
    for name, nd in (("float64", jnp.float64), ("float32", jnp.float32)):
        r = timed_loop(lambda a, b, c, m: contact._clipped_overlap(h, m, a, b, c)[0].area,
                       (va.astype(nd), vb.astype(nd), jnp.asarray(d, nd), jnp.asarray(ok)),
                       repeats=args.repeats * args.rounds)
        kernel[name] = {"median_s": r["median_s"], "all_s": r["all_s"], "compile_s": r["compile_s"]}

    # --- cost of the chunk, and where the two runs end
    runs = {}
    for name in PRECISIONS:
        fn, c = compiled(configs[name], st)
        out, _ = jax.block_until_ready(fn(st, p, sc, f, dt))
        if contact_buffers.overflowed(out):
            raise SystemExit(f"narrow_precision: the {name} chunk overflowed its buffers")
        runs[name] = {"fn": fn, "compile_s": c, "u": np.asarray(out.u), "times": []}
    for _ in range(args.rounds):
        for name in PRECISIONS:
            r = runs[name]
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(r["fn"](st, p, sc, f, dt))
                r["times"].append((time.perf_counter() - t0) / args.steps)
    u0 = np.asarray(st.u)
    moved = float(np.max(np.linalg.norm(runs["float64"]["u"] - u0, axis=-1)))
    dpos = float(np.max(np.linalg.norm(runs["float32"]["u"] - runs["float64"]["u"], axis=-1)))

    need = {"n_near": int(warm.extra["contact"].n_near), "n_clip": int(warm.extra["contact"].n_clip),
            "n_wide": int(warm.extra["contact"].n_wide)}
    record = {"benchmark": "narrow_precision", **environment(jax), "checkpoint": str(args.checkpoint),
              "state_time_s": float(state.time), "dt": float(sched["dt"]), "steps": args.steps,
              "repeats": args.repeats, "rounds": args.rounds, "need": need,
              "slots": {k: getattr(cfg64, k) for k in ("contact_narrow_capacity", "contact_clip_capacity",
                                                       "contact_wide_capacity")},
              "accuracy": accuracy, "kernel": kernel,
              "chunk": {n: {"median_s_per_step": statistics.median(runs[n]["times"]), "all_s_per_step": runs[n]["times"],
                            "compile_s": runs[n]["compile_s"]} for n in PRECISIONS},
              "largest_displacement_in_chunk_m": moved, "position_difference_after_chunk_m": dpos}
    a = accuracy
    print(f"{args.checkpoint}: t = {float(state.time) / 3600:.4g} h, dt = {float(sched['dt']):.4g} s; "
          f"{a['pairs_in_contact']} pairs in contact, {a['pairs_clipped']} overlapping; slots {record['slots']} "
          f"({record['device']}, commit {record['commit']})")
    print("| narrow phase | ms/step (median) | ms/step (all) | compile [s] | narrow phase alone [ms] |")
    print("|---|---:|---|---:|---:|")
    for n in PRECISIONS:
        ch = record["chunk"][n]
        print(f"| {n} | {ch['median_s_per_step'] * 1e3:.1f} | {', '.join(f'{t * 1e3:.1f}' for t in ch['all_s_per_step'])} "
              f"| {ch['compile_s']:.1f} | {kernel[n]['median_s'] * 1e3:.1f} |")
    print(f"forces at the state, float32 against float64 narrow phase: largest difference "
          f"{a['force_difference_max_over_largest']:.2g}, median {a['force_difference_median_over_largest']:.2g} "
          f"of the largest force ({a['largest_force_N']:.3g} N); touching differs for {a['touching_differs']}, "
          f"ridging for {a['ridging_differs']}, slipping for {a['slipping_differs']} pairs; overlap area: largest "
          f"difference {a['area_difference_max_m2']:.2g} m^2, median {a['area_difference_median_m2']:.2g} m^2 "
          f"(median area {a['area_median_m2']:.3g} m^2)")
    print(f"after {args.steps} steps: positions differ by at most {dpos:.2g} m (largest displacement in the chunk "
          f"{moved:.3g} m)")
    write_record(args.out, record)


if __name__ == "__main__":
    main()
