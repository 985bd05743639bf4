"""Throughput of the engine, and the LAMMPS BPM peer side by side.

    python benchmarks/bench_engine.py default            # the default scene, float32 and float64
    python benchmarks/bench_engine.py sheet [--sizes 2k 10k 40k] [--lammps]   # vs LAMMPS (in.sheet)
    python benchmarks/bench_engine.py precision          # speed/accuracy: dt, dtype and integrator

Each writes one JSON record, ``SUITE.json``: by default into ``out/benchmarks/`` at the repository
root (git-ignored); ``--write-results`` writes it into ``benchmarks/results/`` (the committed
records), ``--out FILE.json`` anywhere.

Method: the compiled chunk (``make_chunk``) is lowered and compiled first and its compile time is
reported apart; one untimed call warms it; then ``--repeats`` timed calls of ``--steps`` steps each
(``jax.block_until_ready`` on the outputs); the figure is the median.  Particle-steps/s counts every
real particle (fixed ones included, as LAMMPS counts its frozen atoms).  Device kind, dtype, JAX
version and git commit go into the JSON record.

The ``sheet`` suite builds the same workload as ``in.sheet``, the LAMMPS input of the LAMMPS BPM
peer (LAMMPS 22 Jul 2025, PyPI wheel ``lammps==2025.7.22.4.0``, BPM package; the input and its
installer are a development set-up that is not part of this repository: ``LAMMPS_DIR`` below is
where the script expects them, beside the checkout; without the installed peer, ``--lammps`` times
seaice_jax alone): a hexagonal
lattice of N = 2 nx ny particles (nearest-neighbour spacing 1 m), each a hexagonal Voronoi cell,
bonded to its 6 neighbours, the first column clamped, a uniform body force and a linear drag
(``relaxation_damping`` = LAMMPS ``fix viscous``), dt = 0.05 s, beams with the same axial, shear
and bending stiffness as the LAMMPS bond_coeff (Kr = Ks = 1, Kb = 1/12).  LAMMPS runs in the same
script, interleaved repetition by repetition, serial and ``mpirun -np 2``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import environment  # noqa: E402

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"  # the committed records (--write-results)
OUT = HERE.parent / "out" / "benchmarks"  # the default: git-ignored
LAMMPS_DIR = (HERE / ".." / ".." / "shared" / "bench" / "lammps").resolve()
SIZES = {"2k": (50, 20), "10k": (100, 50), "40k": (200, 100)}


def time_chunk(scene, params, forcing, config, dt, steps, repeats):
    """Compile time [s] and the median steps/s of ``repeats`` calls of ``steps`` steps."""
    import jax
    import jax.numpy as jnp

    from seaice_jax.rollout import make_chunk, make_prime
    from seaice_jax.state import initial_state
    from seaice_jax.step import prepare

    cfg = config.replace(steps_per_frame=int(steps), frames_per_chunk=1)
    if cfg.contact:
        from seaice_jax import contact

        cfg = contact.sized_config(cfg.replace(contact_rebuild_steps=min(int(steps), 100)), scene)
    dtype = cfg.dtype
    sc, pr, fo = scene.astype(dtype), params.astype(dtype), forcing.astype(dtype)
    d_dt = jnp.asarray(dt, dtype)
    state = prepare(cfg, initial_state(scene, dtype), sc)
    t0 = time.perf_counter()
    compiled = jax.jit(make_chunk(cfg)).lower(state, pr, sc, fo, d_dt).compile()
    compile_s = time.perf_counter() - t0
    if cfg.integrator == "verlet":
        state = jax.jit(make_prime(cfg))(state, pr, sc, fo, d_dt)
    state, fr = compiled(state, pr, sc, fo, d_dt)  # warm-up
    jax.block_until_ready((state, fr))
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        state, fr = compiled(state, pr, sc, fo, d_dt)
        jax.block_until_ready((state, fr))
        rates.append(steps / (time.perf_counter() - t0))
    assert int(state.bad_step) < 0, "benchmark run diverged"
    return compile_s, statistics.median(rates), rates


# ------------------------------------------------------------------------------------ suites
def suite_default(args):
    import jax

    jax.config.update("jax_enable_x64", True)
    import seaice_jax as sj
    from seaice_jax import runconfig

    spec = runconfig.load(runconfig.default_config_path())
    est = sj.stable_timestep(spec.scene, spec.params, spec.forcing)
    dt = 0.5 * est.dt_max
    rows = []
    for prec in ("float32", "float64"):
        cfg = spec.config(prec)
        c, med, rates = time_chunk(spec.scene, spec.params, spec.forcing, cfg, dt, args.steps, args.repeats)
        n = spec.scene.n_active
        rows.append({"scene": "default", "precision": prec, "particles": n, "bonds": spec.scene.n_active_bonds,
                     "steps": args.steps, "repeats": args.repeats, "compile_s": c, "steps_per_s": med,
                     "particle_steps_per_s": med * n, "all_steps_per_s": rates})
        print(f"default scene {prec}: compile {c:.2f} s, {med:.4g} steps/s, {med * n:.4g} particle-steps/s "
              f"(median of {args.repeats} x {args.steps} steps)")
    return {"suite": "default", "env": environment(jax), "dt": dt, "rows": rows}


def hex_sheet(nx, ny):
    """The in.sheet lattice as seaice_jax polygons (hexagonal Voronoi cells), first column fixed."""
    import seaice_jax as sj
    from seaice_jax.scene.sheet import voronoi_cells_in_box

    s3 = np.sqrt(3.0)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    a = np.stack([i.ravel(), j.ravel() * s3], axis=1)
    b = a + np.array([0.5, 0.5 * s3])
    pts = np.concatenate([a, b])
    box = (-0.5, -s3 / 4, nx, ny * s3 - s3 / 4)
    cells = voronoi_cells_in_box(pts, box)
    fixed = pts[:, 0] < 0.75  # the LAMMPS wall region: x < 0.75
    return sj.scene_from_polygons(cells, fixed=fixed, bonds="shared_edges", bond_fixed_pairs=True)


def sheet_model(scene, precision):
    """Params / forcing / config matching in.sheet (lj units read as SI)."""
    import seaice_jax as sj

    area = float(np.median(np.asarray(scene.area)[np.asarray(scene.active)]))  # sqrt(3)/2 m^2
    R = np.sqrt(area / np.pi)
    r_b = 1.0 / np.sqrt(3.0)  # k_s / k_n = 3 r_b^2 / L^2 = 1
    # contact stiffness k_e L ~ E_i h / R * L ~ 1 N/m, as LAMMPS' bpm/spring k = 1
    params = sj.Params(rho_i=1.0 / area, thickness=1.0, E_b=1.0 / (np.pi * r_b**2), beam_radius_ratio=r_b / R,
                       zeta_b=0.25, E_i=1.0)
    n = scene.n_particles
    bf = np.tile([-1.0e-4, -0.5e-4], (n, 1))
    forcing = sj.Forcing(body_force=bf)
    cfg = sj.Config.for_scene(scene, forcing, ocean_drag=False, spin_drag=False, wind=False,
                              relaxation_damping=0.05, precision=precision)
    return params, forcing, cfg


def lammps_exe():
    peer = Path(os.environ.get("LAMMPS_PEER", Path.home() / ".cache" / "lammps-peer"))
    found = sorted(peer.glob("venv/lib/python3*/site-packages/lammps/lmp"))
    return (str(found[0]), str(peer / "lib")) if found else (None, None)


def run_lammps(nx, ny, steps, mode, workdir):
    lmp, lib = lammps_exe()
    env = dict(os.environ, OMP_NUM_THREADS="1", LD_LIBRARY_PATH=f"{lib}:{os.environ.get('LD_LIBRARY_PATH', '')}")
    cmd = [lmp, "-in", str(LAMMPS_DIR / "in.sheet"), "-log", "log.lammps", "-screen", "none", "-nocite",
           "-var", "variant", "base", "-var", "nx", str(nx), "-var", "ny", str(ny),
           "-var", "nsteps", str(steps), "-var", "nwarm", "50"]
    if mode == "mpi2":
        cmd = ["mpirun", "-np", "2"] + cmd
    subprocess.run(cmd, cwd=workdir, env=env, check=True, capture_output=True)
    txt = (Path(workdir) / "log.lammps").read_text()
    loops = re.findall(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", txt)
    t, _, n, atoms = loops[-1]
    bonds = re.findall(r"BENCH_BONDS_START ([0-9.]+)", txt)
    return {"loop_s": float(t), "steps": int(n), "atoms": int(atoms), "bonds": float(bonds[-1]) if bonds else None}


def suite_sheet(args):
    import tempfile

    import jax

    jax.config.update("jax_enable_x64", True)

    have_lammps = args.lammps and lammps_exe()[0] is not None
    if args.lammps and not have_lammps:
        print("LAMMPS peer not found (run ../shared/bench/lammps/setup.sh); timing seaice_jax alone", file=sys.stderr)
    rows = []
    for size in args.sizes:
        nx, ny = SIZES[size]
        scene = hex_sheet(nx, ny)
        print(f"sheet {size}: {scene.n_active} particles, {scene.n_active_bonds} bonds", file=sys.stderr)
        per = {"size": size, "particles": scene.n_active, "bonds": scene.n_active_bonds, "steps": args.steps}
        for rep in range(args.repeats):  # interleaved: each repetition runs every code once
            for prec, with_contact in (("float32", False), ("float64", False), ("float32", True), ("float64", True)):
                params, forcing, cfg = sheet_model(scene, prec)
                name = f"seaice_jax_{prec}" + ("_contact" if with_contact else "")
                if with_contact:  # the contact term on (broad phase every 100 steps; LAMMPS has bpm/spring pairs)
                    cfg = cfg.replace(contact=True)
                c, med, _ = time_chunk(scene, params, forcing, cfg, 0.05, args.steps, 1)
                per.setdefault(f"{name}_steps_per_s", []).append(med)
                per.setdefault(f"{name}_compile_s", []).append(c)
            if have_lammps:
                for mode in ("ser", "mpi2"):
                    with tempfile.TemporaryDirectory() as wd:
                        r = run_lammps(nx, ny, args.steps, mode, wd)
                    per.setdefault(f"lammps_{mode}_steps_per_s", []).append(r["steps"] / r["loop_s"])
                    per["lammps_atoms"], per["lammps_bonds"] = r["atoms"], r["bonds"]
        for k in list(per):
            if isinstance(per[k], list):
                per[k + "_all"] = per[k]
                per[k] = statistics.median(per[k])
        for k in [k for k in per if k.endswith("_steps_per_s")]:
            per[k.replace("_steps_per_s", "_particle_steps_per_s")] = per[k] * scene.n_active
        rows.append(per)
        line = ", ".join(f"{k[:-len('_particle_steps_per_s')]} {per[k]:.3g}" for k in per
                         if k.endswith("_particle_steps_per_s"))
        print(f"sheet {size} particle-steps/s: {line}")
    return {"suite": "sheet", "env": environment(jax), "dt": 0.05, "rows": rows,
            "note": "seaice_jax: bonds + body force + linear drag, without and with the contact term (polygon "
                    "overlap, Hopkins law; broad phase every 100 steps); LAMMPS in.sheet base variant (bonds + "
                    "bpm/spring pair contacts + drag)"}


def suite_precision(args):
    """Speed against accuracy: default scene, 6 h, several dt, dtypes and integrators; error
    against a float64 Verlet reference at dt / 4."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import seaice_jax as sj
    from seaice_jax import runconfig

    spec = runconfig.load(runconfig.default_config_path())
    est = sj.stable_timestep(spec.scene, spec.params, spec.forcing)
    hours = args.hours
    free = np.asarray(spec.scene.active & ~spec.scene.fixed)

    def go(prec, integ, frac):
        cfg = spec.config(prec).replace(integrator=integ)
        t0 = time.perf_counter()
        tr = sj.run(spec.scene, spec.params, spec.forcing, duration=hours * 3600, dt=frac * est.dt_max, config=cfg,
                    output_interval=hours * 3600, progress=False)
        return tr, time.perf_counter() - t0

    ref, _ = go("float64", "verlet", 0.05)
    dref = (ref.positions[-1] - ref.positions[0])[free]
    rows = []
    for integ in ("verlet", "euler"):
        for prec in ("float64", "float32"):
            for frac in (0.9, 0.5, 0.2):
                tr, wall = go(prec, integ, frac)
                d = (tr.positions[-1] - tr.positions[0])[free]
                err = float(np.abs(d - dref).max() / np.abs(dref).max())
                rows.append({"integrator": integ, "precision": prec, "dt_fraction": frac, "dt": frac * est.dt_max,
                             "rel_error": err, "wall_s": wall, "particle_steps_per_s": tr.stats["particle_steps_per_s"]})
                print(f"{integ:7s} {prec} dt = {frac:.2f} x estimate: relative displacement error {err:.2e}, "
                      f"{tr.stats['particle_steps_per_s']:.3g} particle-steps/s, wall {wall:.1f} s")
    return {"suite": "precision", "env": environment(jax), "hours": hours, "dt_estimate": est.dt_max,
            "reference": "float64 verlet, dt = 0.05 x estimate", "rows": rows}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("suite", choices=("default", "sheet", "precision"))
    ap.add_argument("--steps", type=int, default=2000, help="timed steps per repeat")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sizes", nargs="+", default=["2k", "10k"], choices=sorted(SIZES))
    ap.add_argument("--lammps", action="store_true", help="run the LAMMPS peer side by side")
    ap.add_argument("--hours", type=float, default=6.0, help="precision suite: simulated hours")
    ap.add_argument("--out", default=None, help="JSON file (default: out/benchmarks/SUITE.json, or "
                    "benchmarks/results/SUITE.json with --write-results)")
    ap.add_argument("--write-results", action="store_true",
                    help="write the record into benchmarks/results/ (the committed records) instead of out/benchmarks/")
    return ap


def output_paths(args) -> list[Path]:
    """Every file a run with these arguments writes."""
    return [Path(args.out) if args.out else (RESULTS if args.write_results else OUT) / f"{args.suite}.json"]


def main(argv=None):
    args = build_parser().parse_args(argv)
    (out,) = output_paths(args)
    rec = {"default": suite_default, "sheet": suite_sheet, "precision": suite_precision}[args.suite](args)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rec, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
