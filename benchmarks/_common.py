"""Shared helpers of the benchmark scripts: the provenance of a measurement."""

from __future__ import annotations

import os
import platform
import subprocess
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"


def commit() -> str:
    """The short git commit of the checkout ("unknown" outside git)."""
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True,
                              text=True, check=True).stdout.strip()
    except Exception:
        return "unknown"


def environment(jax) -> dict:
    """Device, platform, versions, CPU count, commit and date of a measurement."""
    return {"device": jax.devices()[0].device_kind, "platform": jax.devices()[0].platform,
            "jax": jax.__version__, "python": platform.python_version(), "cpus": os.cpu_count(),
            "commit": commit(), "date": time.strftime("%Y-%m-%d %H:%M:%S")}


def timed_loop(fn, args, repeats: int, inner: int = 10) -> dict:
    """Per-call time of a jitted ``fn(*args)`` without the per-call dispatch: ``inner`` calls run in
    one compiled ``lax.fori_loop`` (lowered and compiled first: ``compile_s``), which is called once
    untimed, then ``repeats`` times with ``jax.block_until_ready``; ``median_s`` is the median of
    (call time / ``inner``), ``all_s`` every one.  ``out`` is ``fn(*args)`` (the last iteration's).

    So that XLA cannot hoist the loop-invariant call out of the loop, every floating input gets
    ``+ z``, with ``z`` an exact zero carried by the loop that depends on the previous output."""
    import statistics

    import jax
    import jax.numpy as jnp

    inner = max(int(inner), 1)
    leaves, tree = jax.tree_util.tree_flatten(args)
    is_float = [jnp.issubdtype(jnp.result_type(x), jnp.floating) for x in leaves]
    out0 = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(fn, *args))

    def looped(*a):
        xs = jax.tree_util.tree_leaves(a)

        def body(_, carry):
            z, _prev = carry
            ys = [x + z.astype(jnp.result_type(x)) if f else x for x, f in zip(xs, is_float)]
            out = fn(*jax.tree_util.tree_unflatten(tree, ys))
            probe = [o for o in jax.tree_util.tree_leaves(out) if jnp.size(o)]
            z = (jnp.where(jnp.ravel(probe[0])[0].astype(jnp.float32) == -1.2345e-30, 1e-30, 0.0).astype(jnp.float32)
                 if probe else z)
            return z, out

        return jax.lax.fori_loop(0, inner, body, (jnp.zeros((), jnp.float32), out0))[1]

    t0 = time.perf_counter()
    compiled = jax.jit(looped).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(*args))
    ts = []
    for _ in range(max(int(repeats), 1)):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        ts.append((time.perf_counter() - t0) / inner)
    return {"compile_s": compile_s, "median_s": statistics.median(ts), "all_s": ts, "inner": inner, "out": out}


def write_record(path, record: dict) -> None:
    """Write a benchmark's JSON record (its folder made if needed) and say where."""
    import json

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=1))
    print(f"wrote {out}")


def checkpoint_parser(doc: str, name: str, timing: bool = True):
    """The arguments of a benchmark that runs chunks from one checkpoint: ``checkpoint``,
    ``--config`` (default: the Nares run's TOML), with ``timing`` ``--steps``, ``--repeats`` and
    ``--rounds``, and ``--out`` (default ``out/benchmarks/NAME.json``, git-ignored)."""
    import argparse

    root = HERE.parent
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint", help="a restart point of `seaice-jax run --checkpoint` (.ckpt)")
    ap.add_argument("--config", default=str(root / "experiments" / "nares" / "config.toml"),
                    help="the run's TOML (its scene, parameters and forcing)")
    if timing:
        ap.add_argument("--steps", type=int, default=100)
        ap.add_argument("--repeats", type=int, default=3)
        ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--out", default=str(root / "out" / "benchmarks" / f"{name}.json"))
    return ap


def checkpoint_chunk(name: str, checkpoint_path, config_path, steps: int | None = None, *,
                     chunk_s: float | None = None, float64: bool = False):
    """One broken state to time chunks from (host; float64 needs x64 enabled by the caller).

    Loads a checkpoint of ``seaice-jax run --checkpoint`` and the run's TOML (its scene, parameters
    and forcing), and sets the chunk to one frame of ``steps`` steps (or, with ``chunk_s``, as many
    steps of the run's dt as make that many seconds) with one broad phase.  Returns a dict:
    ``state`` (as stored), ``config`` (the checkpoint's, with that chunk), ``schedule``, ``dt``,
    ``steps``, ``scene``, ``params``, ``forcing`` (in the run's dtype), ``start`` (the state with the
    history the config's terms carry) and ``compile(config, state) -> (compiled chunk, compile
    seconds)``.  ``name`` prefixes the errors: a missing checkpoint, and with ``float64`` a run
    that is not float64."""
    import jax
    import jax.numpy as jnp

    from seaice_jax import checkpoint, runconfig
    from seaice_jax.rollout import make_chunk
    from seaice_jax.step import prepare

    if not Path(checkpoint_path).is_file():
        raise SystemExit(f"{name}: no checkpoint {checkpoint_path}")
    spec = runconfig.load(config_path)
    state, cfg, sched = checkpoint.load(checkpoint_path)
    if float64 and cfg.precision != "float64":
        raise SystemExit(f"{name}: {checkpoint_path} is a {cfg.precision} run; this compares against float64, "
                         "so it needs a float64 run")
    if chunk_s is not None:
        steps = max(int(round(chunk_s / float(sched["dt"]))), 1)
    dtype = jnp.float64 if cfg.precision == "float64" else jnp.float32
    dt = jnp.asarray(sched["dt"], dtype)
    sc, p, f = spec.scene.astype(dtype), spec.params.astype(dtype), spec.forcing.astype(dtype)
    cfg = cfg.replace(steps_per_frame=steps, frames_per_chunk=1, contact_rebuild_steps=steps)

    def compile_chunk(config, st):
        t0 = time.perf_counter()
        fn = jax.jit(make_chunk(config)).lower(st, p, sc, f, dt).compile()
        return fn, time.perf_counter() - t0

    return {"state": state, "config": cfg, "schedule": sched, "dt": dt, "steps": steps, "scene": sc, "params": p,
            "forcing": f, "start": prepare(cfg, state, sc), "compile": compile_chunk}
