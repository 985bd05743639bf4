"""Issue 6, requirement 4: the effective modulus of the calibration specimen against E_b and
beam_radius_ratio, compared with the uniform-strain (Voigt) estimate of
docs/model.md section 7.

    .venv/bin/python calibration/modulus_study.py     # about 30 s on 2 CPU cores
    .venv/bin/python calibration/modulus_study.py --out calibration/modulus_study.json   # regenerate the committed files

Writes a JSON record to ``--out`` and the figure to ``--figure`` (default: modulus_vs_radius_ratio.png
beside ``--out``).  The default ``--out`` is ``out/calibration/modulus_study.json`` at the repository
root (git-ignored), so that the committed ``calibration/modulus_study.json`` and
``calibration/modulus_vs_radius_ratio.png`` are rewritten only when named.
"""

import argparse
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE.parent / "out" / "calibration" / "modulus_study.json"
FIGURE_NAME = "modulus_vs_radius_ratio.png"
RATIOS = (1e-3, 0.0125, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7, 1.0)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(DEFAULT_OUT),
                    help="JSON record to write (default: out/calibration/modulus_study.json; "
                         "--out calibration/modulus_study.json regenerates the committed record and figure)")
    ap.add_argument("--figure", default=None,
                    help=f"PNG figure to write (default: {FIGURE_NAME} beside --out)")
    return ap


def output_paths(args) -> list[Path]:
    """Every file a run with these arguments writes: the JSON record and the figure."""
    out = Path(args.out)
    return [out, Path(args.figure) if args.figure else out.with_name(FIGURE_NAME)]


def main(argv=None):
    args = build_parser().parse_args(argv)
    json_path, figure_path = output_paths(args)
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    import seaice_jax as sj
    from seaice_jax import calibrate as cal

    cc = cal.load_config(HERE / "geophysical.toml")
    t0 = time.perf_counter()
    out = {}
    for builder, kw in (("pipeline", cc.specimen), ("voronoi", {**cc.specimen, "builder": "voronoi"})):
        spec = cal.build_specimen(**kw)
        out[builder] = cal.modulus_study(spec, sj.Params(), ratios=RATIOS)
    out["wall_s"] = time.perf_counter() - t0
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(cal._jsonable(out), indent=2))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    for builder, mk in (("pipeline", "o"), ("voronoi", "s")):
        rows = out[builder]["by_radius_ratio"]
        r = np.array([x["beam_radius_ratio"] for x in rows])
        ax[0].semilogx(r, [x["ratio_to_network"] for x in rows], "b" + mk + "-", ms=4,
                       label=f"{builder}: E_eff / Voigt of this network")
        ax[0].semilogx(r, [x["ratio_to_formula"] for x in rows], "g" + mk + ":", ms=4,
                       label=f"{builder}: E_eff / Voigt formula (Z, phi = 1)")
        ax[0].semilogx(r, [x["ratio_local_to_network"] for x in rows], "k" + mk + "--", mfc="none", ms=4,
                       label=f"{builder}: mid-height E / Voigt of this network")
        ax[1].semilogx(r, [x["poisson"] for x in rows], "k" + mk + "-", label=f"{builder}: measured", ms=4)
        ax[1].semilogx(r, [x["voigt_network_poisson"] for x in rows], "b" + mk + "--", mfc="none",
                       label=f"{builder}: Voigt, this network", ms=4)
    rows = out["pipeline"]["by_radius_ratio"]
    ax[1].semilogx([x["beam_radius_ratio"] for x in rows], [x["voigt_formula_poisson"] for x in rows], "g:",
                   label="Voigt formula (k_n - k_t) / (3 k_n + k_t)")
    ax[0].set_xlabel("beam_radius_ratio r")
    ax[0].set_ylabel("measured / uniform-strain (Voigt) estimate")
    ax[0].set_title("effective modulus (exactly linear in E_b; E_eff / E_b = 0.573 at r = 0.0125, pipeline)",
                    fontsize=9)
    ax[0].legend(fontsize=7)
    ax[1].set_xlabel("beam_radius_ratio r")
    ax[1].set_ylabel("effective Poisson ratio")
    ax[1].legend(fontsize=7)
    ax[1].set_title("Poisson ratio depends on r only", fontsize=9)
    fig.suptitle("154 km x 308 km specimen, 4000 particles: measured vs physics.md section 7", fontsize=9)
    fig.tight_layout()
    figure_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(figure_path, dpi=120)
    print(f"wrote {json_path} and {figure_path}", file=sys.stderr)


if __name__ == "__main__":
    main()
