"""How the measured peak depends on the loading rate (issue 6, requirement 3: the gap between the
pre-failure prediction and the measured peak).  The fitted parameters of fitted_geophysical.toml on
the 4000-particle specimen, full fracture runs in tension and compression at strain rates 1e-8,
1e-7 and 1e-6 /s, each started on the quasi-static path at 0.7 x the predicted failure strain; and
runs started from rest at zero strain (the grips start moving at t = 0), which load through the
start-up transient.

    .venv/bin/python calibration/rate_check.py       # about 4 min on 2 CPU cores
    .venv/bin/python calibration/rate_check.py --out calibration/rate_check.json   # regenerate the committed record

Writes a JSON record to ``--out``; the default is ``out/calibration/rate_check.json`` at the
repository root (git-ignored), so that the committed ``calibration/rate_check.json`` is rewritten
only when named.
"""

import argparse
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE.parent / "out" / "calibration" / "rate_check.json"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(DEFAULT_OUT),
                    help="JSON record to write (default: out/calibration/rate_check.json; "
                         "--out calibration/rate_check.json regenerates the committed one)")
    return ap


def output_paths(args) -> list[Path]:
    """Every file a run with these arguments writes."""
    return [Path(args.out)]


def main(argv=None):
    args = build_parser().parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import seaice_jax as sj
    from seaice_jax import calibrate as cal

    cc = cal.load_config(HERE / "geophysical.toml")
    params = sj.Params.from_toml(HERE / "fitted_geophysical.toml")
    spec = cal.build_specimen(**cc.specimen)
    prob = cal.make_problem(spec)
    rows = []
    for rate, start, rest in ((1e-8, 0.7, False), (1e-7, 0.7, False), (1e-6, 0.7, False), (1e-7, 0.0, True),
                              (1e-8, 0.0, True)):
        for load in ("tension", "compression"):
            r = cal.verify(spec, params, load, strain_rate=rate, start_fraction=start, from_rest=rest, problem=prob)
            row = {k: r[k] for k in ("load", "strain_rate", "start_fraction", "from_rest", "peak_stress",
                                     "predicted_strength",
                                     "gap", "strain_at_peak", "predicted_strain", "first_break_over_predicted",
                                     "steps", "wall_s", "dt")}
            print(json.dumps(row), file=sys.stderr, flush=True)
            rows.append(row)
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(rows, indent=2))
    print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
