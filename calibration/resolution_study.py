"""Issue 13: the effective modulus, Poisson ratio and first-failure strengths of the calibration
block against the particle count, for the two beam sections (``Config.beam_section``).

    .venv/bin/python calibration/resolution_study.py                      # prints; writes out/calibration/
    .venv/bin/python calibration/resolution_study.py --out calibration/resolution_study.json   # the committed record

The block is the calibration specimen (154 x 308 km, power-diagram cells, grips at y = 0 and
y = H) at about ``--sizes`` particles, with the parameters of Table 1 (``Params()``) for both
sections: the same ``E_b`` and ``beam_radius_ratio``, read as a circle of radius ``r_b`` or as a
rectangle ``2 r_b`` wide and the ice thickness deep.  Each row is the exact linear response
(conjugate gradients to 1e-11) and the first failure of ``calibrate.predict``.  The figure
(``--figure``, default beside ``--out``) shows the four quantities against the mean particle
radius, normalised by the value at the largest particle count.
"""

import argparse
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE.parent / "out" / "calibration" / "resolution_study.json"
FIGURE_NAME = "resolution_study.png"
QUANTITIES = ("modulus", "poisson", "tensile_strength", "compressive_strength")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(DEFAULT_OUT),
                    help="JSON record (default: out/calibration/resolution_study.json, git-ignored)")
    ap.add_argument("--figure", default=None, help=f"PNG figure (default: {FIGURE_NAME} beside --out)")
    ap.add_argument("--sizes", default="1000,4000,16000", help="particle counts, comma-separated")
    ap.add_argument("--sections", default="circular,rectangular", help="beam sections, comma-separated")
    ap.add_argument("--seed", type=int, default=0, help="seed of the cell generation")
    ap.add_argument("--replot", action="store_true", help="redraw the figure from the record at --out only")
    ap.add_argument("--uniform-cohesion", action="store_true",
                    help="c_min = c_max = their Table 1 mean: separates the strengths' dependence on the number "
                         "of particles drawn (the weakest of more draws) from that on the network")
    return ap


def output_paths(args) -> list[Path]:
    """Every file a run with these arguments writes: the JSON record and the figure."""
    out = Path(args.out)
    return [out, Path(args.figure) if args.figure else out.with_name(FIGURE_NAME)]


def _figure(rows, sections, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(15, 3.8), constrained_layout=True)
    labels = {"modulus": "effective modulus", "poisson": "Poisson ratio", "tensile_strength": "tensile strength",
              "compressive_strength": "compressive strength"}
    for ax, q in zip(axes, QUANTITIES):
        for sec, mk, ls, ms in zip(sections, "os^", ("-", "--", ":"), (9, 5, 4)):
            rs = sorted((r for r in rows if r["beam_section"] == sec), key=lambda r: r["mean_radius_m"])
            ref = rs[0][q]  # the finest block
            ax.plot([r["mean_radius_m"] / 1e3 for r in rs], [r[q] / ref for r in rs], marker=mk, ls=ls, ms=ms,
                    label=sec)
        ax.axhline(1.0, color="0.6", lw=0.8)
        ax.set_xlabel("mean particle radius [km]")
        ax.set_title(f"{labels[q]} / finest")
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle("calibration block, Table 1 parameters: resolution dependence by beam section "
                 "(where one line shows, the two coincide)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main(argv=None):
    args = build_parser().parse_args(argv)
    json_path, figure_path = output_paths(args)
    if args.replot:  # the figure from the record at --out, no computation
        rec = json.loads(json_path.read_text())
        _figure(rec["rows"], sorted({r["beam_section"] for r in rec["rows"]}), figure_path)
        print(f"wrote {figure_path}", file=sys.stderr)
        return
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    import seaice_jax as sj
    from seaice_jax.calibrate import build_specimen, make_problem, predict

    sizes = [int(s) for s in args.sizes.split(",")]
    sections = [s.strip() for s in args.sections.split(",")]
    params = sj.Params()
    if args.uniform_cohesion:
        c = 0.5 * (params.c_min + params.c_max)
        params = params.replace(c_min=c, c_max=c)
    rows = []
    for n in sizes:
        t0 = time.perf_counter()
        spec = build_specimen(n_particles=n, seed=args.seed)
        t_build = time.perf_counter() - t0
        r_mean = float(np.mean(np.asarray(spec.scene.radius)[np.asarray(spec.scene.active)]))
        for sec in sections:
            t1 = time.perf_counter()
            prob = make_problem(spec, beam_section=sec)
            out = predict(prob, params)
            row = {"n_particles": spec.info["n_particles"], "n_bonds": spec.info["n_bonds"], "beam_section": sec,
                   "mean_radius_m": r_mean, "build_s": t_build}
            row.update({q: float(abs(out[q])) for q in QUANTITIES})
            row["cg_iterations"] = int(out["response"]["cg_iterations"])
            row["solve_s"] = time.perf_counter() - t1
            rows.append(row)
            print(f"N = {row['n_particles']:6d} (R = {r_mean / 1e3:.2f} km) {sec:11s}: E = {row['modulus']:.4g} Pa, "
                  f"nu = {row['poisson']:.4f}, tension {row['tensile_strength'] / 1e3:.2f} kPa, compression "
                  f"{row['compressive_strength'] / 1e3:.2f} kPa [{row['solve_s']:.1f} s]", file=sys.stderr, flush=True)
    summary = {}
    for sec in sections:
        rs = sorted((r for r in rows if r["beam_section"] == sec), key=lambda r: r["n_particles"])
        summary[sec] = {q: {"coarse_over_fine": rs[0][q] / rs[-1][q],
                            "spread_rel": (max(r[q] for r in rs) - min(r[q] for r in rs)) / rs[-1][q]}
                        for q in QUANTITIES}
    rec = {"script": "calibration/resolution_study.py",
           "params": "Table 1 (Params())" + (", c_min = c_max = 48 kPa" if args.uniform_cohesion else ""), "seed": args.seed,
           "jax": jax.__version__, "device": str(jax.devices()[0]), "dtype": "float64", "rows": rows,
           "summary": summary}
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(rec, indent=1) + "\n")
    _figure(rows, sections, figure_path)
    for sec in sections:
        print(f"{sec}: coarse / fine " + ", ".join(f"{q} {summary[sec][q]['coarse_over_fine']:.3f}" for q in QUANTITIES),
              file=sys.stderr)
    print(f"wrote {json_path} and {figure_path}", file=sys.stderr)


if __name__ == "__main__":
    main()
