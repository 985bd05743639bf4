"""Intact against broken ice on the same polygons: cost per step, simulated time per wall second,
and where a step's time goes.

    python benchmarks/bench_broken.py [--sizes 2k 10k] [--states channel nares] [--lammps]
        [--repeats 5] [--steps 200] [--spinup-steps 2000] [--dt-fraction 0.5] [--dtype float64]
        [--narrow-precision float32]
        [--channel-state RUN.nc] [--nares-state RUN.nc] [--state-frame -1] [--frame-seconds 3600]
        [--inner 10] [--no-terms] [--right-size] [--out FILE.json] [--table FILE.md] [--write-results]

``--sizes`` and ``--states`` take zero or more names (``--sizes`` alone: no pair workload);
``tiny`` (140 particles) is for trying the script out.  Results: a JSON record in
``out/benchmarks/broken_<platform>.json`` (``--out``) and a markdown table on stdout and in
``out/benchmarks/broken_table.md`` (``--table``), under the repository root (git-ignored);
``--write-results`` puts them in ``benchmarks/results/`` instead (the committed
``broken_<platform>.json`` and ``broken_table.md``).  Progress lines go to stderr.

Workloads (float64 unless ``--dtype float32``):

* ``pair <size>`` -- ``sj.sheet(nx, ny)`` (jittered Voronoi cells of 2 km, the east column fixed;
  2k: 50 x 40, 10k: 125 x 80, tiny: 14 x 10) under a steady 22 m/s wind towards the wall
  (``forcing.constant(22, 0)``), ocean at rest:
  - ``intact``: the bonded sheet, ``Config.for_scene`` (beams, wind, ocean and spin drag; no contact);
  - ``broken``: the same polygons without bonds (``bonds="none"``; contact on, bonds off), spun
    up first for ``--spinup-steps`` steps at the timed dt (the same compiled chunk, repeated, with
    ``driver.run``'s grow-and-redo on a contact overflow) so that the floes are pressed together
    against the wall and each other when the timing starts, not touching at zero overlap.
* ``channel`` / ``nares`` -- the paper's scenes (``experiments/<name>/config.toml``: bonds,
  non-local fracture, contact, wind ramp, ocean at rest):
  - ``intact``: the reference state (at rest, every bond intact, t = 0 where the wind ramp is
    still 0), full config;
  - ``broken``: a restart point of a run (``--nares-state RUN.ckpt`` from ``seaice-jax run --checkpoint``:
    the exact state, contact history and grown buffers included, at the run's dt), or the last frame of a
    run's output (``--channel-state`` / ``--nares-state``, a
    netCDF written by ``seaice-jax run``; read with ``io.read_state``, which keeps kinematics and
    bond mask but not the contact history: the first step re-stores the overlap of each broken
    pair as its offset); "not available" without one.  Same dt as the intact state (the estimate
    at the reference configuration, as ``run`` takes it).
  - ``broken, right-sized`` (``--right-size``, with a checkpoint): the same state with its
    narrow-phase, clip and full-clip slot buffers shrunk to 1.5 x the need of a warm-up chunk
    (``contact_buffers.right_size``, as ``run`` does after every chunk); a checkpoint keeps the
    buffers its run had grown to.
* ``hex <size>`` (with ``--lammps``) -- the LAMMPS peer's ``in.sheet`` lattice as polygons
  (``bench_engine.hex_sheet`` / ``sheet_model``: body force, linear drag, dt = 0.05 s, 2k and 10k
  as in ``bench_engine``), ``intact`` (bonded) and ``broken`` (same cells, no bonds, spun up as
  above), side by side with LAMMPS ``in.sheet`` (base variant: bonds + ``bpm/spring`` contacts)
  serial and ``mpirun -np 2``.  No per-term split for these.

Method.  dt = ``--dt-fraction`` x ``stable_timestep(scene, params, forcing, config).dt_max`` (its
parts -- bond modes, contact stiffness, drag -- are recorded).  The timed unit is one compiled
chunk of ``--steps`` steps (one frame; with contact the broad phase runs once at its start).  It
is lowered and compiled first (compile time reported apart), called once untimed (a contact
overflow there grows the buffers and recompiles, as ``run`` does), then called ``--repeats`` times
from the same start state with ``jax.block_until_ready``; figures are medians.  Particle-steps/s
count the real particles (``scene.n_active``, fixed ones included).

Per-term split (ms per step, medians; each term jitted alone on the start state of the timed chunk
after its broad phase, run ``--inner`` (10) times inside one compiled ``fori_loop`` so that the
per-call dispatch is amortised as it is in the chunk's scan -- every floating input gets ``+ z``
with ``z`` an exact zero carried by the loop, so XLA cannot hoist the call; compiled first, one
untimed call, ``--repeats`` timed calls; ``_common.timed_loop``):

* ``broad phase``: ``contact.refresh`` (grid hashing, sort, pair compaction, history carry-over),
  per call, and amortised per step over the rebuild period of a run: ``run`` rebuilds about every
  600 s of simulated time, so over round(600 s / dt) steps;
* ``narrow phase``: the geometry of the ``narrow_capacity`` slots that ``contact.pair_loads`` fills
  at this step (unused slots included: the step computes them too): the separating-axis rejection
  and the clip on the ``clip_capacity`` slots (``contact._clipped_overlap``); in a checkout without
  the rejection, ``overlap.pairwise_overlap`` on every slot.  Pairs/s counts the slots in use;
* ``law + scatter``: ``contact.contact_loads`` (per-step prefilter, narrow phase, Hopkins law,
  history, scatter onto particles) minus the narrow phase; ``pair_loads`` alone is in the JSON;
* ``bonds``: ``bonds.beam_loads`` + ``bonds.scatter_loads``;
* ``fracture``: ``fracture.update_bonds`` on those bond loads;
* ``drag``: wind, ocean and spin drag as ``step.loads`` calls them (plus relaxation damping and
  prescribed loads where the config has them);
* ``all loads``: ``step.loads`` (every term together, as a step evaluates them; a check on the
  sum of the terms, which are compiled apart and so fused differently);
* ``host``: what ``run`` does on the host per frame: fetch the frame, floe labels
  (``rollout.add_floe_ids``) and the netCDF write (``io.TrajectoryWriter.append``, a temporary
  file), per frame and amortised per step assuming one frame per ``--frame-seconds`` (3600 s) of
  simulated time, i.e. round(3600 s / dt) steps per frame;
* ``rest``: the chunk's per-step time minus the device terms above (the broad phase counted once
  per chunk): integrator, boundary, divergence check, frame, and fusion differences (can be < 0).

Columns of the markdown table:

* ``N``: real particles; ``dt``: timestep [s] and what limits the estimate;
* ``ms/step``: median chunk time / steps; ``particle-steps/s``: N x steps / median chunk time;
* ``sim s/wall s``: dt x steps / median chunk time (how fast simulated time advances);
* ``sim s/wall s (run)``: the same with the broad phase amortised over the run's rebuild period
  instead of the chunk, plus the host time per step (what a ``run`` would get; needs the split);
* ``compile``: compile seconds of the chunk (apart from the timing);
* ``in contact``: candidate pairs carrying a normal force at the end of the timed chunk;
* ``near / slots``: narrow-phase pairs in use (``n_near``: most live candidate pairs with
  overlapping bounding circles at one step of the timed chunk) of the narrow capacity; ``pairs``
  the candidate pairs of the broad phase (of the pair capacity), ``skin`` [m];
* ratios: broken / intact in ms per step, in dt, and in simulated seconds per wall second.

Cost: every workload compiles its chunk and about ten term functions; the broken packs also run
the spin-up (10 chunks at the defaults).  On the 2-core CPU the 10k pair takes minutes.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import environment, timed_loop  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results"  # the committed records (--write-results)
OUT = ROOT / "out" / "benchmarks"  # the default: git-ignored
SIZES = {"tiny": (14, 10), "2k": (50, 40), "10k": (125, 80)}
STATES = {
    "channel": ("experiments/channel/config.toml", "experiments/channel/channel.nc"),
    "nares": ("experiments/nares/config.toml", "experiments/nares/nares.nc"),
}
REBUILD_S = 600.0  # run (frame_schedule) rebuilds the contact broad phase about every 600 s
WIND = (22.0, 0.0)  # m/s, towards +x: the east wall
MAX_GROWS = 10


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- the compiled chunk
def _compile(cfg, st, p, sc, f, dt):
    import jax

    from seaice_jax.rollout import make_chunk

    t0 = time.perf_counter()
    compiled = jax.jit(make_chunk(cfg)).lower(st, p, sc, f, dt).compile()
    return compiled, time.perf_counter() - t0


def _chunk_with_growth(cfg, compiled, st, p, sc, f, dt):
    """One chunk from ``st``; on a contact overflow grow the buffers, resize the start state's
    history, recompile and redo the chunk (``driver.run``'s pattern).

    Returns ``(cfg, compiled, start, out, frames, grows, compile_s)`` with ``start`` the (resized)
    start state that ``compiled`` takes."""
    import jax

    from seaice_jax import contact, contact_buffers

    saved = st
    out, frames = jax.block_until_ready(compiled(st, p, sc, f, dt))
    grows, compile_s = 0, 0.0
    while cfg.contact and contact_buffers.overflowed(out):
        grows += 1
        if grows > MAX_GROWS:
            raise RuntimeError(f"contact buffers overflowed {MAX_GROWS} times in one chunk")
        cfg = contact_buffers.grow(cfg, out)
        saved = contact_buffers.resize_history(cfg, saved, sc)
        compiled, c = _compile(cfg, saved, p, sc, f, dt)
        compile_s += c
        out, frames = jax.block_until_ready(compiled(saved, p, sc, f, dt))
    return cfg, compiled, saved, out, frames, grows, compile_s


def _contact_info(h):
    import numpy as np

    return {"pair_capacity": h.capacity, "scan_capacity": h.scan_capacity, "narrow_capacity": h.narrow_capacity,
            "skin_m": float(h.skin), "pairs": int(h.n_pairs), "n_near": int(h.n_near),
            "in_contact": int(np.sum(np.asarray(h.f_n) > 0))}


# ----------------------------------------------------------------------------- per-term split
def _terms(cfg, sc, p, f, st, frames, d_dt, scene, params, steps, rebuild_steps, frame_steps, repeats, inner):
    """Per-term times [s] of one step (each term jitted alone) on the start state ``st`` of the
    timed chunk; None for a term the config does not trace, {"error": ...} if it failed."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from seaice_jax import bonds, contact, fracture, io, overlap
    from seaice_jax import forcing as forcing_mod
    from seaice_jax.geometry import rotate
    from seaice_jax.driver import json_dict
    from seaice_jax.trajectory import add_floe_ids
    from seaice_jax.step import loads as step_loads
    from seaice_jax.step import make_context

    ctx = make_context(cfg, p, sc, f)
    n = int(sc.area.shape[0])

    def timed(fn, fargs, repeats):
        return timed_loop(fn, fargs, repeats, inner)
    out = {name: None for name in ("broad_phase", "pair_loads", "narrow_phase", "contact_loads", "law_and_scatter",
                                   "beam_loads", "bonds", "fracture", "drag", "all_loads", "host")}

    def guard(name, fn):
        try:
            out[name] = fn()
        except Exception as e:  # a term that cannot be timed alone must not sink the benchmark
            out[name] = {"error": f"{type(e).__name__}: {e}"}
            _log(f"      term {name}: {out[name]['error']}")

    def entry(r, **kw):
        return {"compile_s": r["compile_s"], "per_step_s": r["median_s"], "inner": r["inner"], **kw}

    state = {"contact": st}
    if cfg.contact:
        def broad():
            r = timed(lambda c, s: contact.refresh(cfg, c, s), (ctx, st), repeats)
            state["contact"] = r["out"]
            return {"compile_s": r["compile_s"], "per_call_s": r["median_s"], "rebuild_steps": rebuild_steps,
                    "per_step_s": r["median_s"] / rebuild_steps, "per_step_s_in_chunk": r["median_s"] / steps}

        guard("broad_phase", broad)
        sc_ = state["contact"]

        def pl_fn(c, s, dt):
            return contact.pair_loads(cfg, c, s.u, s.theta, s.vel, s.omega, s.bond_intact, s.extra["contact"], dt)

        def pair_loads_():
            r = timed(pl_fn, (ctx, sc_, d_dt), repeats)
            pairs, h1 = r["out"]
            state["pairs"] = pairs
            in_use = np.asarray(pairs["in_use"])
            return entry(r, slots=int(in_use.size), in_use=int(in_use.sum()),
                         in_contact=int(np.sum(in_use & (np.asarray(pairs["f_n"]) > 0))),
                         ridging=int(np.sum(in_use & np.asarray(pairs["ridging"]))))

        guard("pair_loads", pair_loads_)

        def overlap_inputs(c, s, i, j):  # as pair_loads builds them (frame of particle i)
            s_ = c.scene
            d = (s_.x_ref[j] - s_.x_ref[i]) + (s.u[j] - s.u[i])
            if s_.x_ref_lo is not None:
                d = d + (s_.x_ref_lo[j] - s_.x_ref_lo[i])
            va = rotate(s_.vertices[i], s.theta[i][:, None])
            vb = d[:, None, :] + rotate(s_.vertices[j], s.theta[j][:, None])
            return va, vb, d

        def narrow():
            pairs = state["pairs"]
            va, vb, d = jax.jit(overlap_inputs)(ctx, sc_, pairs["i"], pairs["j"])
            h = sc_.extra["contact"]
            in_use = pairs["in_use"]
            if hasattr(contact, "_clipped_overlap"):  # separating-axis rejection, then the clip slots
                r = timed(lambda a, b, d: contact._clipped_overlap(h, in_use, a, b, d), (va, vb, d), repeats)
                n_clip = int(r["out"][1])
                extra = {}
                if len(r["out"]) > 2:  # slab clip (k x k) and full clip (the pairs with more slab edges)
                    extra = dict(wide_slots=int(h.wide_capacity), wide=int(r["out"][2]))
                return entry(r, slots=int(d.shape[0]), clip_slots=int(h.clip_capacity), clipped=n_clip, **extra,
                             pairs_per_s=int(np.sum(np.asarray(in_use))) / r["median_s"],
                             slots_per_s=int(d.shape[0]) / r["median_s"])
            r = timed(lambda a, b, d: overlap.pairwise_overlap(a, b, jnp.zeros_like(d), d), (va, vb, d), repeats)
            return entry(r, slots=int(d.shape[0]), pairs_per_s=int(np.sum(np.asarray(in_use))) / r["median_s"],
                         slots_per_s=int(d.shape[0]) / r["median_s"])

        if "pairs" in state:
            guard("narrow_phase", narrow)

        def contact_loads_():
            r = timed(lambda c, s, dt: contact.contact_loads(cfg, c, s.u, s.theta, s.vel, s.omega, s.bond_intact,
                                                                  s.extra["contact"], dt), (ctx, sc_, d_dt), repeats)
            return entry(r)

        guard("contact_loads", contact_loads_)
        cl, nw = out["contact_loads"], out["narrow_phase"]
        if cl and nw and "error" not in cl and "error" not in nw:
            out["law_and_scatter"] = {"per_step_s": cl["per_step_s"] - nw["per_step_s"],
                                      "note": "contact_loads minus narrow phase, each jitted alone"}

    if cfg.bonds:
        def beam():
            r = timed(lambda c, s: bonds.beam_loads(c.beam, c.scene, s.u, s.theta, s.vel, s.omega), (ctx, st),
                           repeats)
            state["bond_loads"] = r["out"]
            return entry(r)

        guard("beam_loads", beam)

        def bonds_():
            def fn(c, s):
                loads = bonds.beam_loads(c.beam, c.scene, s.u, s.theta, s.vel, s.omega)
                return bonds.scatter_loads(loads, c.scene, s.bond_intact, n)

            return entry(timed(fn, (ctx, st), repeats))

        guard("bonds", bonds_)
        if cfg.fracture and "bond_loads" in state:
            guard("fracture", lambda: entry(timed(
                lambda c, bl, bi: fracture.update_bonds(cfg, c, bl, bi), (ctx, state["bond_loads"], st.bond_intact),
                repeats)))

    drag_terms = [k for k in ("wind", "ocean_drag", "spin_drag") if getattr(cfg, k)]
    if cfg.relaxation_damping > 0:
        drag_terms.append("relaxation")
    if cfg.external_loads:
        drag_terms.append("external_loads")
    if drag_terms:
        def drag_fn(c, s):  # as step.loads calls them
            prm, s_, frc = c.params, c.scene, c.forcing
            force, moment = jnp.zeros_like(s.u), jnp.zeros_like(s.theta)
            xy = s_.x_ref + s.u
            if cfg.wind:
                force = force + forcing_mod.wind_drag(prm, s_.area, forcing_mod.velocity_at(frc.wind, s.time, xy))
            if cfg.ocean_drag:
                u_o = forcing_mod.velocity_at(frc.ocean, s.time, xy)
                force = force + forcing_mod.ocean_drag(prm, s_.area, u_o, s.vel)
            if cfg.spin_drag:
                moment = moment + forcing_mod.spin_drag(prm, s_.third_moment, s.omega)
            if cfg.relaxation_damping > 0:
                force = force - cfg.relaxation_damping * c.mass[:, None] * s.vel
                moment = moment - cfg.relaxation_damping * c.inertia * s.omega
            if cfg.external_loads:
                if frc.body_force is not None:
                    force = force + frc.body_force
                if frc.body_moment is not None:
                    moment = moment + frc.body_moment
            return force, moment

        guard("drag", lambda: entry(timed(drag_fn, (ctx, st), repeats), parts=drag_terms))

    def all_loads():  # every term together, as the step evaluates them (consistency check)
        def fn(c, s, dt):
            return step_loads(cfg, c, s.u, s.theta, s.vel, s.omega, s.bond_intact, s.time, s.extra, dt)[:4]

        return entry(timed(fn, (ctx, state["contact"], d_dt), repeats))

    guard("all_loads", all_loads)

    def host():
        scene_np = scene.to_numpy()
        t_fetch, t_floe, t_write = [], [], []
        with tempfile.TemporaryDirectory() as wd:
            writer = io.TrajectoryWriter(Path(wd) / "frames.nc", scene_np, params.to_dict(), json_dict(cfg),
                                         {"dt": float(d_dt)})
            try:
                for _ in range(max(repeats, 1) + 1):  # the first round warms up (netCDF variables created)
                    t0 = time.perf_counter()
                    fr = {k: np.asarray(v) for k, v in jax.device_get(frames).items()}
                    t1 = time.perf_counter()
                    fr = add_floe_ids(fr, scene_np)
                    t2 = time.perf_counter()
                    writer.append(fr)
                    t3 = time.perf_counter()
                    t_fetch.append(t1 - t0)
                    t_floe.append(t2 - t1)
                    t_write.append(t3 - t2)
            finally:
                writer.close()
        med = {k: statistics.median(v[1:]) for k, v in (("fetch", t_fetch), ("floe_ids", t_floe),
                                                         ("write", t_write))}
        per_frame = sum(med.values())
        return {"per_frame_s": per_frame, **{f"{k}_per_frame_s": v for k, v in med.items()},
                "frame_steps": frame_steps, "per_step_s": per_frame / frame_steps}

    guard("host", host)
    return out


def _val(t, name, key="per_step_s"):
    e = t.get(name) if t else None
    if not e or "error" in e:
        return None
    return e.get(key)


# ----------------------------------------------------------------------------- one workload
def run_workload(label, case, scene, params, forcing, config, args, *, dt=None, state=None, spinup_steps=0,
                 terms=True, extra=None, right_size=False):
    """Time one workload (module docstring); returns its JSON record."""
    import jax
    import jax.numpy as jnp

    import seaice_jax as sj
    from seaice_jax import contact
    from seaice_jax.rollout import make_prime
    from seaice_jax.step import prepare

    dtype_name = args.dtype
    dtype = jnp.float64 if dtype_name == "float64" else jnp.float32
    steps, repeats = int(args.steps), int(args.repeats)
    config = config.replace(precision=dtype_name)
    if config.contact and args.narrow_precision:  # Config.contact_narrow_precision (the overlap only)
        config = config.replace(contact_narrow_precision=args.narrow_precision)
    rec = {"workload": label, "case": case, "particles": scene.n_active, "free": scene.n_free,
           "bonds": scene.n_active_bonds, "dtype": dtype_name, "physics": config.describe(), "steps": steps,
           "repeats": repeats, **(extra or {})}
    _log(f"{label} {case}: {scene.n_active} particles, {scene.n_active_bonds} bonds; {config.describe()}")

    t0 = time.perf_counter()
    est = sj.stable_timestep(scene, params, forcing, config)
    rec["estimate"] = {"dt_max": est.dt_max, "dt_elastic": est.dt_elastic, "dt_contact": est.dt_contact,
                       "dt_drag": est.dt_drag, "limited_by": est.limited_by, "text": str(est),
                       "seconds": time.perf_counter() - t0}
    if dt is None:
        dt = args.dt_fraction * est.dt_max
        rec["dt_rule"] = f"{args.dt_fraction} x estimate"
    else:
        rec["dt_rule"] = "given"
    if not (math.isfinite(dt) and dt > 0):
        raise RuntimeError(f"{label} {case}: no finite timestep ({est})")
    rec["dt"] = float(dt)
    _log(f"  {est}; dt = {dt:.4g} s ({rec['dt_rule']})")

    cfg = config.replace(steps_per_frame=steps, frames_per_chunk=1,
                         contact_rebuild_steps=steps if config.contact else 0)
    if cfg.contact:
        cfg = contact.sized_config(cfg, scene)
    sc, p, f = scene.astype(dtype), params.astype(dtype), forcing.astype(dtype)
    d_dt = jnp.asarray(dt, dtype)
    st = prepare(cfg, sj.initial_state(scene, dtype) if state is None else state, sc)
    if cfg.integrator == "verlet":
        st = jax.jit(make_prime(cfg))(st, p, sc, f, d_dt)
    compiled, compile_s = _compile(cfg, st, p, sc, f, d_dt)
    rec["compile_s"] = compile_s
    grows, regrow_compile_s = 0, 0.0

    if spinup_steps > 0:
        n_chunks = max(1, math.ceil(spinup_steps / steps))
        t0 = time.perf_counter()
        for _ in range(n_chunks):
            cfg, compiled, _, st, _, g, c = _chunk_with_growth(cfg, compiled, st, p, sc, f, d_dt)
            grows, regrow_compile_s = grows + g, regrow_compile_s + c
            if int(st.bad_step) >= 0:
                break
        rec["spinup"] = {"steps": n_chunks * steps, "simulated_s": n_chunks * steps * dt,
                         "wall_s": time.perf_counter() - t0, "diverged": int(st.bad_step) >= 0}
        if cfg.contact:
            rec["spinup"]["contact"] = _contact_info(st.extra["contact"])
        _log(f"  spin-up {n_chunks * steps} steps ({n_chunks * steps * dt:.4g} s simulated) in "
             f"{rec['spinup']['wall_s']:.1f} s" + (f"; narrow-phase pairs {int(st.extra['contact'].n_near)}"
                                                    if cfg.contact else ""))
        if rec["spinup"]["diverged"]:
            _log(f"  WARNING: {label} {case} diverged in the spin-up (step {int(st.bad_step)})")

    # warm-up (and growth, if the start state needs bigger buffers), then the timed calls
    cfg, compiled, st, out, frames, g, c = _chunk_with_growth(cfg, compiled, st, p, sc, f, d_dt)
    grows, regrow_compile_s = grows + g, regrow_compile_s + c
    if right_size:  # the slot buffers shrunk to the warm-up chunk's need, as `run` does after a chunk
        from seaice_jax import contact_buffers

        before = {k: getattr(cfg, k) for k in ("contact_narrow_capacity", "contact_clip_capacity",
                                               "contact_wide_capacity")}
        smaller = contact_buffers.right_size(cfg, out)
        rec["right_size"] = {"before": before, "changed": smaller is not None}
        if smaller is not None:
            cfg = smaller
            st = contact_buffers.resize_history(cfg, st, sc)
            compiled, c = _compile(cfg, st, p, sc, f, d_dt)
            regrow_compile_s += c
            cfg, compiled, st, out, frames, g, c = _chunk_with_growth(cfg, compiled, st, p, sc, f, d_dt)
            grows, regrow_compile_s = grows + g, regrow_compile_s + c
        rec["right_size"]["after"] = {k: getattr(cfg, k) for k in before}
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(st, p, sc, f, d_dt))
        ts.append(time.perf_counter() - t0)
    med = statistics.median(ts)
    rec.update({
        "regrow_compile_s": regrow_compile_s, "contact_grows": grows, "chunk_s_all": ts, "chunk_s": med,
        "per_step_s": med / steps, "particle_steps_per_s": scene.n_active * steps / med,
        "sim_s_per_wall_s": dt * steps / med, "diverged": int(out.bad_step) >= 0,
    })
    if rec["diverged"]:
        _log(f"  WARNING: {label} {case} diverged in the timed chunk (step {int(out.bad_step)})")
    if cfg.contact:
        rec["contact"] = _contact_info(out.extra["contact"])  # n_near: the most at one step of the chunk
        rec["contact"]["rebuild_steps_in_run"] = max(1, round(REBUILD_S / dt))
    rec["config"] = {k: getattr(cfg, k) for k in ("contact_capacity", "contact_scan_capacity",
                                                  "contact_narrow_capacity", "contact_skin", "contact_rebuild_steps")}
    _log(f"  {med / steps * 1e3:.3f} ms/step, {rec['particle_steps_per_s']:.3g} particle-steps/s, "
         f"{rec['sim_s_per_wall_s']:.3g} sim s/wall s (compile {compile_s:.1f} s)"
         + (f"; narrow-phase pairs {rec['contact']['n_near']} of {rec['contact']['narrow_capacity']}"
            if cfg.contact else ""))

    if terms:
        rebuild_steps = max(1, round(REBUILD_S / dt))
        frame_steps = max(1, round(args.frame_seconds / dt))
        t = _terms(cfg, sc, p, f, st, frames, d_dt, scene, params, steps, rebuild_steps, frame_steps, repeats,
                   args.inner)
        rec["terms"] = t
        bp_call = _val(t, "broad_phase", "per_call_s") or 0.0
        device = sum(_val(t, k) or 0.0 for k in ("contact_loads", "bonds", "fracture", "drag"))
        rec["rest_per_step_s"] = rec["per_step_s"] - device - bp_call / steps
        host = _val(t, "host") or 0.0
        run_step = rec["per_step_s"] - bp_call / steps + bp_call / rebuild_steps + host
        rec["run_per_step_s"] = run_step
        rec["run_sim_s_per_wall_s"] = dt / run_step
        _log("  terms [ms/step]: " + ", ".join(
            f"{k} {_val(t, k) * 1e3:.3g}" for k in ("broad_phase", "narrow_phase", "law_and_scatter", "bonds",
                                                   "fracture", "drag", "host") if _val(t, k) is not None))
    return rec


# ----------------------------------------------------------------------------- suites
def suite_pair(args, records):
    import numpy as np

    import seaice_jax as sj

    params = sj.Params()
    forcing = sj.Forcing(wind=sj.forcing.constant(*WIND))
    for size in args.sizes:
        nx, ny = SIZES[size]
        sheet = sj.sheet(nx, ny)
        loose = sj.scene_from_polygons(sj.scene.build.polygons_of(sheet),
                                       fixed=np.asarray(sheet.fixed)[np.asarray(sheet.active)], bonds="none")
        cfg_i = sj.Config.for_scene(sheet, forcing)
        cfg_b = sj.Config.for_scene(loose, forcing)
        assert cfg_i.bonds and not cfg_i.contact and cfg_b.contact and not cfg_b.bonds
        label = f"pair {size}"
        extra = {"kind": "pair", "size": size, "nx": nx, "ny": ny, "wind_m_s": list(WIND)}
        records.append(run_workload(label, "intact", sheet, params, forcing, cfg_i, args, terms=not args.no_terms,
                                    extra=extra))
        records.append(run_workload(label, "broken", loose, params, forcing, cfg_b, args,
                                    spinup_steps=args.spinup_steps, terms=not args.no_terms, extra=extra))


def suite_state(name, args, records):
    import dataclasses as dc

    import jax.numpy as jnp
    import numpy as np

    from seaice_jax import io, runconfig

    toml, scene_file = (ROOT / s for s in STATES[name])
    extra = {"kind": "state", "state": name, "config_file": str(toml.relative_to(ROOT))}
    if not scene_file.is_file():
        hint = f"seaice-jax init --scene {name} --out {scene_file.relative_to(ROOT)}"
        _log(f"{name}: scene {scene_file} missing; build it with:  {hint}  -- skipped")
        records.append({"workload": name, "case": "intact", "status": "scene missing", "hint": hint, **extra})
        return
    spec = runconfig.load(toml)
    cfg = spec.config(args.dtype)
    records.append(run_workload(name, "intact", spec.scene, spec.params, spec.forcing, cfg, args,
                                terms=not args.no_terms, extra=extra))
    dt_intact = records[-1]["dt"]
    path = getattr(args, f"{name}_state")
    if not path:
        _log(f"{name} broken: not available (give --{name}-state RUN.nc, an output of `seaice-jax run "
             f"{toml.relative_to(ROOT)}`)")
        records.append({"workload": name, "case": "broken", "status": "not available", **extra})
        return
    dtype = jnp.float64 if args.dtype == "float64" else jnp.float32
    if str(path).endswith(".ckpt"):  # a restart point of `seaice-jax run --checkpoint`: the exact state
        from seaice_jax import checkpoint

        state, ck_cfg, sched = checkpoint.load(path)
        broken = int(np.sum(np.asarray(spec.scene.bond_active) & ~np.asarray(state.bond_intact)))
        extra = {**extra, "state_file": str(path), "state_time_s": float(state.time), "broken_bonds": broken,
                 "run_file_dt": float(sched["dt"])}
        _log(f"{name} broken: checkpoint {path} (t = {float(state.time) / 3600:.3g} h, {broken} broken bonds, "
             f"run dt {sched['dt']:.4g} s)")
        records.append(run_workload(name, "broken", spec.scene, spec.params, spec.forcing,
                                    ck_cfg.replace(precision=args.dtype), args, dt=float(sched["dt"]), state=state,
                                    terms=not args.no_terms, extra=extra))
        if args.right_size:
            records.append(run_workload(name, "broken, right-sized", spec.scene, spec.params, spec.forcing,
                                        ck_cfg.replace(precision=args.dtype), args, dt=float(sched["dt"]),
                                        state=state, terms=not args.no_terms, extra=extra, right_size=True))
        return
    scene, state = io.read_state(path, frame=args.state_frame, dtype=dtype)
    if (scene.n_particles, scene.n_bonds) != (spec.scene.n_particles, spec.scene.n_bonds):
        raise SystemExit(f"{path}: its scene ({scene.n_particles} particles, {scene.n_bonds} bonds) is not the "
                         f"{name} scene ({spec.scene.n_particles}, {spec.scene.n_bonds})")
    spec = dc.replace(spec, scene=scene)
    broken = int(np.sum(np.asarray(scene.bond_active) & ~np.asarray(state.bond_intact)))
    attrs = {}
    try:
        attrs = io.read_trajectory(path).stats.get("attributes", {})
    except Exception:
        pass
    extra = {**extra, "state_file": str(path), "state_frame": args.state_frame, "state_time_s": float(state.time),
             "broken_bonds": broken, "run_file_dt": float(attrs["dt"]) if "dt" in attrs else None}
    _log(f"{name} broken: frame {args.state_frame} of {path} (t = {float(state.time) / 3600:.3g} h, "
         f"{broken} broken bonds)")
    records.append(run_workload(name, "broken", spec.scene, spec.params, spec.forcing, spec.config(args.dtype), args,
                                dt=dt_intact, state=state, terms=not args.no_terms, extra=extra))


def suite_lammps(args, records):
    """seaice_jax on the in.sheet lattice, intact and broken, and LAMMPS (bench_engine's helpers)."""
    import numpy as np

    import seaice_jax as sj
    from bench_engine import SIZES as ENGINE_SIZES
    from bench_engine import hex_sheet, lammps_exe, run_lammps, sheet_model

    sizes = {"tiny": (10, 10), **ENGINE_SIZES}
    have = lammps_exe()[0] is not None
    if not have:
        _log("LAMMPS peer not found (install the LAMMPS BPM peer and set LAMMPS_PEER, see bench_engine.py); timing seaice_jax alone")
    out = {"found": have, "rows": []}
    for size in args.sizes:
        if size not in sizes:
            continue
        nx, ny = sizes[size]
        hexs = hex_sheet(nx, ny)
        params, forcing, cfg = sheet_model(hexs, args.dtype)
        loose = sj.scene_from_polygons(sj.scene.build.polygons_of(hexs),
                                       fixed=np.asarray(hexs.fixed)[np.asarray(hexs.active)], bonds="none")
        cfg_b = sj.Config.for_scene(loose, forcing, ocean_drag=False, spin_drag=False, wind=False,
                                    relaxation_damping=cfg.relaxation_damping, precision=args.dtype)
        label = f"hex {size}"
        extra = {"kind": "hex", "size": size, "nx": nx, "ny": ny}
        records.append(run_workload(label, "intact", hexs, params, forcing, cfg, args, dt=0.05, terms=False,
                                    extra=extra))
        records.append(run_workload(label, "broken", loose, params, forcing, cfg_b, args, dt=0.05,
                                    spinup_steps=args.spinup_steps, terms=False, extra=extra))
        row = {"size": size, "nx": nx, "ny": ny, "particles": hexs.n_active, "steps": args.steps}
        if not have:
            row["lammps"] = "not found"
        else:
            for mode in ("ser", "mpi2"):
                rates = []
                try:
                    for _ in range(args.repeats):
                        with tempfile.TemporaryDirectory() as wd:
                            r = run_lammps(nx, ny, args.steps, mode, wd)
                        rates.append(r["atoms"] * r["steps"] / r["loop_s"])
                        row["lammps_atoms"], row["lammps_bonds"] = r["atoms"], r["bonds"]
                    row[f"lammps_{mode}_particle_steps_per_s"] = statistics.median(rates)
                    row[f"lammps_{mode}_all"] = rates
                except Exception as e:  # e.g. no mpirun
                    row[f"lammps_{mode}_particle_steps_per_s"] = None
                    row[f"lammps_{mode}_error"] = f"{type(e).__name__}: {e}"
                    _log(f"  LAMMPS {mode}: {row[f'lammps_{mode}_error']}")
            _log(f"  LAMMPS {size}: serial {row.get('lammps_ser_particle_steps_per_s')}, "
                 f"MPI x2 {row.get('lammps_mpi2_particle_steps_per_s')} particle-steps/s")
        out["rows"].append(row)
    return out


# ----------------------------------------------------------------------------- report
def _strict(x):
    """The record with non-finite floats (an estimate part that does not apply: inf) as null."""
    if isinstance(x, dict):
        return {k: _strict(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_strict(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _g(x, fmt="{:.3g}"):
    return "-" if x is None else fmt.format(x)


def _ms(x):
    return "-" if x is None else f"{x * 1e3:.3g}"


def ratios(records):
    by = {}
    for r in records:
        if "per_step_s" in r:
            by.setdefault(r["workload"], {})[r["case"]] = r
    out = []
    for name, cases in by.items():
        if "intact" in cases and "broken" in cases:
            i, b = cases["intact"], cases["broken"]
            row = {"workload": name, "per_step": b["per_step_s"] / i["per_step_s"],
                   "sim_s_per_wall_s": b["sim_s_per_wall_s"] / i["sim_s_per_wall_s"], "dt": b["dt"] / i["dt"]}
            if "run_sim_s_per_wall_s" in i and "run_sim_s_per_wall_s" in b:
                row["run_sim_s_per_wall_s"] = b["run_sim_s_per_wall_s"] / i["run_sim_s_per_wall_s"]
            out.append(row)
    return out


def markdown(record):
    env, recs = record["env"], record["results"]
    lines = [f"Intact against broken ice ({record['dtype']}; {env['device']}, {env['cpus']} CPUs, JAX {env['jax']}, "
             f"commit {env['commit']}, {env['date']}; medians of {record['repeats']} chunks of {record['steps']} "
             f"steps; broken pair packs spun up {record['spinup_steps']} steps first)", "",
             "| workload | case | N | dt [s] | limited by | ms/step | particle-steps/s | sim s/wall s "
             "| sim s/wall s (run) | compile [s] | in contact | near / slots | pairs / capacity | skin [m] |",
             "|---|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in recs:
        if "per_step_s" not in r:
            lines.append(f"| {r['workload']} | {r['case']} | | | | {r.get('status', '-')} | | | | | | | | |")
            continue
        c = r.get("contact")
        near = f"{c['n_near']} / {c['narrow_capacity']}" if c else "-"
        touching = f"{c['in_contact']}" if c else "-"
        pairs = f"{c['pairs']} / {c['pair_capacity']}" if c else "-"
        skin = f"{c['skin_m']:.3g}" if c else "-"
        lines.append(
            f"| {r['workload']} | {r['case']} | {r['particles']} | {r['dt']:.3g} | {r['estimate']['limited_by']} "
            f"| {_ms(r['per_step_s'])} | {_g(r['particle_steps_per_s'])} | {_g(r['sim_s_per_wall_s'])} "
            f"| {_g(r.get('run_sim_s_per_wall_s'))} | {r['compile_s']:.1f} | {touching} | {near} | {pairs} | {skin} |")
    rat = record["ratios"]
    if rat:
        lines += ["", "| broken / intact | ms per step | dt | sim s per wall s | sim s per wall s (run) |",
                  "|---|---:|---:|---:|---:|"]
        for q in rat:
            lines.append(f"| {q['workload']} | {q['per_step']:.3g} | {q['dt']:.3g} | {q['sim_s_per_wall_s']:.3g} "
                         f"| {_g(q.get('run_sim_s_per_wall_s'))} |")
    with_terms = [r for r in recs if r.get("terms")]
    if with_terms:
        lines += ["", "Per-term split [ms per step; each term jitted alone on the start state of the timed chunk; "
                  "- : not in the config]", "",
                  "| workload | case | broad phase per call | broad phase per step (steps) | narrow phase "
                  "| law + scatter | bonds | fracture | drag | all loads | host per step (steps/frame) | rest | chunk step |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in with_terms:
            t = r["terms"]
            bp = t.get("broad_phase") or {}
            ho = t.get("host") or {}
            bp_n = f" ({bp['rebuild_steps']})" if "rebuild_steps" in bp else ""
            ho_n = f" ({ho['frame_steps']})" if "frame_steps" in ho else ""
            lines.append(
                f"| {r['workload']} | {r['case']} | {_ms(_val(t, 'broad_phase', 'per_call_s'))} "
                f"| {_ms(_val(t, 'broad_phase'))}{bp_n} | {_ms(_val(t, 'narrow_phase'))} "
                f"| {_ms(_val(t, 'law_and_scatter'))} | {_ms(_val(t, 'bonds'))} | {_ms(_val(t, 'fracture'))} "
                f"| {_ms(_val(t, 'drag'))} | {_ms(_val(t, 'all_loads'))} | {_ms(_val(t, 'host'))}{ho_n} | {_ms(r.get('rest_per_step_s'))} "
                f"| {_ms(r['per_step_s'])} |")
        lines += ["", f"Broad phase amortised over round({REBUILD_S:g} s / dt) steps (``run`` rebuilds about every "
                  f"{REBUILD_S:g} s simulated); host (frame fetch, floe labels, netCDF write) over round("
                  f"{record['frame_seconds']:g} s / dt) steps, one frame per {record['frame_seconds']:g} s simulated "
                  "(assumed); rest = chunk step - device terms (broad phase once per chunk); \"sim s/wall s (run)\" "
                  "= dt / (chunk step with the broad phase amortised as above + host).  Law + scatter is the "
                  "difference of two functions compiled apart (XLA fuses the narrow phase differently inside "
                  "contact_loads), so it can come out near 0 or below."]
    lam = record.get("lammps")
    if lam is not None:
        lines += ["", "| LAMMPS in.sheet | N | steps | serial particle-steps/s | MPI x2 particle-steps/s |",
                  "|---|---:|---:|---:|---:|"]
        for row in lam["rows"]:
            if "lammps" in row:
                lines.append(f"| {row['size']} | {row['particles']} | {row['steps']} | {row['lammps']} | "
                             f"{row['lammps']} |")
            else:
                lines.append(f"| {row['size']} | {row.get('lammps_atoms', row['particles'])} | {row['steps']} "
                             f"| {_g(row.get('lammps_ser_particle_steps_per_s'))} "
                             f"| {_g(row.get('lammps_mpi2_particle_steps_per_s'))} |")
        if not lam["rows"]:
            lines.append("| (no size with a LAMMPS lattice) | | | | |")
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", nargs="*", default=["2k", "10k"], choices=sorted(SIZES),
                    help="pair workload sizes (none: no pair workload)")
    ap.add_argument("--states", nargs="*", default=["channel", "nares"], choices=sorted(STATES),
                    help="experiment scenes (none: no state workload)")
    ap.add_argument("--lammps", action="store_true", help="the in.sheet lattice and the LAMMPS peer side by side")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=200, help="steps per timed chunk")
    ap.add_argument("--spinup-steps", type=int, default=2000, help="spin-up steps of the broken packs")
    ap.add_argument("--dt-fraction", type=float, default=0.5, help="dt = this x the stable estimate")
    ap.add_argument("--dtype", default="float64", choices=["float32", "float64"])
    ap.add_argument("--narrow-precision", default="", choices=["", "float32", "float64"],
                    help="Config.contact_narrow_precision of the workloads with contact ('': --dtype)")
    ap.add_argument("--channel-state", help="a channel run's output (netCDF) to take the broken state from")
    ap.add_argument("--nares-state", help="a nares run's output (netCDF) to take the broken state from")
    ap.add_argument("--state-frame", type=int, default=-1, help="frame of the state files (default: the last)")
    ap.add_argument("--frame-seconds", type=float, default=3600.0,
                    help="simulated seconds per output frame, to amortise the host work")
    ap.add_argument("--no-terms", action="store_true", help="skip the per-term split")
    ap.add_argument("--right-size", action="store_true",
                    help="also time the broken state of a checkpoint with its slot buffers shrunk to the need "
                         "(contact_buffers.right_size, as `run` does after each chunk)")
    ap.add_argument("--inner", type=int, default=10, help="per-term split: calls per timed loop (amortises dispatch)")
    ap.add_argument("--out", default=None, help="JSON file (default: out/benchmarks/broken_<platform>.json, or "
                    "benchmarks/results/broken_<platform>.json with --write-results)")
    ap.add_argument("--table", default=None, help="markdown file (default: out/benchmarks/broken_table.md, or "
                    "benchmarks/results/broken_table.md with --write-results)")
    ap.add_argument("--write-results", action="store_true", help="write the JSON record and the table into "
                    "benchmarks/results/ (the committed records) instead of out/benchmarks/")
    return ap


def output_paths(args, platform: str) -> list[Path]:
    """Every file a run with these arguments writes: the JSON record and the markdown table
    (``platform``: JAX's, e.g. "cpu")."""
    folder = RESULTS if args.write_results else OUT
    return [Path(args.out) if args.out else folder / f"broken_{platform}.json",
            Path(args.table) if args.table else folder / "broken_table.md"]


def main(argv=None):
    args = build_parser().parse_args(argv)

    import jax

    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)  # an application may; the library never does
    env = environment(jax)
    records = []
    record = {"benchmark": "broken", "env": env, **env, "dtype": args.dtype, "repeats": args.repeats,
              "steps": args.steps, "spinup_steps": args.spinup_steps, "dt_fraction": args.dt_fraction,
              "rebuild_s": REBUILD_S, "frame_seconds": args.frame_seconds, "argv": sys.argv[1:],
              "results": records}
    t0 = time.perf_counter()
    suite_pair(args, records)
    for name in args.states:
        suite_state(name, args, records)
    if args.lammps:
        record["lammps"] = suite_lammps(args, records)
    record["ratios"] = ratios(records)
    record["wall_s"] = time.perf_counter() - t0
    path, tpath = output_paths(args, env["platform"])
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_strict(record), indent=2, default=str))
    table = markdown(record)
    tpath.parent.mkdir(parents=True, exist_ok=True)
    tpath.write_text(table)
    print(table)
    _log(f"wrote {path} and {tpath} ({record['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
