"""What the per-step slot buffers of the contact term cost: one broken state, several sizes, one process.

    python benchmarks/slot_buffers.py CHECKPOINT [--config experiments/nares/config.toml]
        [--steps 100] [--repeats 3] [--rounds 2] [--sizes stored,right,tight] [--out FILE.json]

A checkpoint (``seaice-jax run --checkpoint``) keeps the buffers its run grew to.  This times one
compiled chunk of ``--steps`` steps from that exact state with the narrow-phase, slab-clip and
full-clip slots (``Config.contact_narrow_capacity`` / ``clip`` / ``wide``) at:

* ``stored``: as the checkpoint has them;
* ``right``: :func:`seaice_jax.contact_buffers.right_size` of the need of one warm-up chunk (what
  ``run`` does after every chunk: 1.5 x need + a margin where a buffer holds more than 1.5 x that);
* ``tight``: :func:`~seaice_jax.contact_buffers.slot_target` of the need for all three.

The sizes alternate, ``--rounds`` times (so that a drift of the machine shows as a spread, not as a
difference); each size is compiled once (compile time apart) and called ``--repeats`` times per round;
the medians are per step.  Every run ends in the same state (checked: largest position difference
against ``stored``, round-off only).  The JSON record goes to ``out/benchmarks/slot_buffers.json``
(git-ignored) unless ``--out`` names a file.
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

from _common import checkpoint_chunk, checkpoint_parser, environment, write_record  # noqa: E402

KEYS = ("contact_narrow_capacity", "contact_clip_capacity", "contact_wide_capacity")


def build_parser() -> argparse.ArgumentParser:
    ap = checkpoint_parser(__doc__, "slot_buffers")
    ap.add_argument("--sizes", default="stored,right,tight")
    return ap


def main(argv=None):
    args = build_parser().parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from seaice_jax import contact, contact_buffers

    run = checkpoint_chunk("slot_buffers", args.checkpoint, args.config, args.steps)
    state, cfg0, sched, dt = run["state"], run["config"], run["schedule"], run["dt"]
    sc, p, f, st0 = run["scene"], run["params"], run["forcing"], run["start"]

    def compiled(cfg):
        st = contact_buffers.resize_history(cfg, st0, sc)
        fn, c = run["compile"](cfg, st)
        return fn, st, c

    fn, st, _ = compiled(cfg0)
    warm, _ = jax.block_until_ready(fn(st, p, sc, f, dt))
    if contact_buffers.overflowed(warm):
        raise SystemExit("slot_buffers: the checkpoint's buffers overflow in the first chunk; run it on in `run`")
    h = warm.extra["contact"]
    need = {"n_near": int(h.n_near), "n_clip": int(h.n_clip), "n_wide": int(h.n_wide)}
    margins = (contact._MIN_NARROW, contact._MIN_CLIP, contact._MIN_WIDE)
    configs = {"stored": cfg0, "right": contact_buffers.right_size(cfg0, warm) or cfg0,
               "tight": cfg0.replace(**{k: contact_buffers.slot_target(n, m)
                                        for k, n, m in zip(KEYS, need.values(), margins)})}
    names = [s for s in args.sizes.split(",") if s]
    unknown = sorted(set(names) - set(configs))
    if unknown:
        raise SystemExit(f"slot_buffers: --sizes {args.sizes!r}: unknown {unknown} (stored, right, tight)")
    runs = {}
    for name in names:
        fn, st, c = compiled(configs[name])
        out, _ = jax.block_until_ready(fn(st, p, sc, f, dt))
        runs[name] = {"fn": fn, "st": st, "compile_s": c, "u": np.asarray(out.u), "times": [],
                      "sizes": {k: getattr(configs[name], k) for k in KEYS}}
    ref = runs[names[0]]["u"]
    for _ in range(args.rounds):
        for name in names:
            r = runs[name]
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(r["fn"](r["st"], p, sc, f, dt))
                r["times"].append((time.perf_counter() - t0) / args.steps)
    record = {"benchmark": "slot_buffers", **environment(jax), "checkpoint": str(args.checkpoint),
              "state_time_s": float(state.time), "dt": float(sched["dt"]), "steps": args.steps,
              "repeats": args.repeats, "rounds": args.rounds, "need": need, "pairs": int(h.n_pairs),
              "in_contact": int(np.sum(np.asarray(h.f_n) > 0)), "sizes": {}}
    print(f"{args.checkpoint}: t = {float(state.time) / 3600:.4g} h, {record['in_contact']} pairs in contact; need "
          f"{need['n_near']} narrow-phase, {need['n_clip']} clip, {need['n_wide']} full-clip slots "
          f"({record['device']}, {cfg0.precision}, commit {record['commit']})")
    print("| slots | narrow | clip | full clip | ms/step (median) | ms/step (all) | compile [s] | max dpos vs first [m] |")
    print("|---|---:|---:|---:|---:|---|---:|---:|")
    for name in names:
        r = runs[name]
        med = statistics.median(r["times"])
        dpos = float(np.max(np.abs(r["u"] - ref)))
        record["sizes"][name] = {**r["sizes"], "median_s_per_step": med, "all_s_per_step": r["times"],
                                 "compile_s": r["compile_s"], "max_position_difference_m": dpos}
        s = r["sizes"]
        print(f"| {name} | {s[KEYS[0]]} | {s[KEYS[1]]} | {s[KEYS[2]]} | {med * 1e3:.1f} | "
              f"{', '.join(f'{t * 1e3:.1f}' for t in r['times'])} | {r['compile_s']:.1f} | {dpos:.2g} |")
    write_record(args.out, record)


if __name__ == "__main__":
    main()
