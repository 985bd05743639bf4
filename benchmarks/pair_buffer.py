"""Step time against the size of the contact pair (candidate) buffer, on a saved broken state.

    python benchmarks/pair_buffer.py --state experiments/nares/nares_run13.ckpt --factors 1 2.5 --steps 200 --repeats 7

The state (a ``seaice-jax run --checkpoint`` file of the Nares run; not committed: 5.8 MB) is
stepped in one process with its stored pair and scan buffers times each factor (the pairs are the
same, the extra slots empty), the cases alternated, ms per step as the median of the repeats;
the final displacements of all cases must agree.  The contact buffers never shrink their pair
buffer (``contact_buffers.right_size`` shrinks the per-step slot buffers only); this measures
what an oversized pair buffer costs."""
import argparse
import time

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--state", required=True, help="a checkpoint (.ckpt) of a run of --config")
    ap.add_argument("--config", default="experiments/nares/config.toml")
    ap.add_argument("--factors", type=float, nargs="+", default=[1.0, 2.5])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp

    from seaice_jax import checkpoint, contact_buffers, runconfig
    from seaice_jax.rollout import make_chunk
    from seaice_jax.step import prepare

    jax.config.update("jax_enable_x64", True)  # a benchmark script, not the library
    spec = runconfig.load(args.config)
    st, cfg, sched = checkpoint.load(args.state)
    dtype = jnp.float64
    sc, p, f = spec.scene.astype(dtype), spec.params.astype(dtype), spec.forcing.astype(dtype)
    dt = jnp.asarray(sched["dt"], dtype)
    base = cfg.replace(steps_per_frame=args.steps, frames_per_chunk=1, contact_rebuild_steps=args.steps)
    cases = {}
    for k in args.factors:
        c = base.replace(contact_capacity=int(base.contact_capacity * k),
                         contact_scan_capacity=int(base.contact_scan_capacity * k))
        s0 = prepare(c, contact_buffers.resize_history(c, st, sc), sc)
        comp = jax.jit(make_chunk(c)).lower(s0, p, sc, f, dt).compile()
        out = jax.block_until_ready(comp(s0, p, sc, f, dt))
        if contact_buffers.overflowed(out[0]):
            raise SystemExit(f"x{k}: a contact buffer overflowed")
        cases[k] = (comp, s0, [], np.asarray(out[0].u))
        print(f"x{k:g}: {c.contact_capacity} pair slots ({int(st.extra['contact'].n_pairs)} pairs)", flush=True)
    for _ in range(args.repeats):
        for comp, s0, ts, _ in cases.values():
            t0 = time.perf_counter()
            jax.block_until_ready(comp(s0, p, sc, f, dt))
            ts.append((time.perf_counter() - t0) / args.steps * 1e3)
    ref = next(iter(cases.values()))[3]
    for k, (_, _, ts, u) in cases.items():
        print(f"x{k:g}: ms/step median {np.median(ts):.2f} (of {np.round(ts, 1).tolist()}); "
              f"max |u - u(x{args.factors[0]:g})| = {float(np.max(np.abs(u - ref))):.3g} m")
    print(f"device {jax.devices()[0].device_kind}, float64, {args.steps} steps per chunk, t = {float(st.time) / 3600:.3g} h")


if __name__ == "__main__":
    main()
