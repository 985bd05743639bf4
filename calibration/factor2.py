"""Requirement 2 of issue 6 on the 4000-particle specimen: from starts a factor 2 away from the
answer in every fitted parameter, the fit reaches the targets.

The "answer" is the fit of `geophysical.toml` (read from fitted_geophysical.toml; run that first).
Two starts: every parameter multiplied by (2, 1/2, 2, 1/2, 2) and by the inverse factors, in the
order E_b, beam_radius_ratio, cohesion scale (c_min and c_max together), sigma_Nt, sigma_Nc.  The
compressive cut-off sigma_Nc decides nothing with these targets (see the README): its start is also
a factor 2 off, and the fit must leave it inactive.

    .venv/bin/python calibration/factor2.py          # about 4-5 min on 2 CPU cores
    .venv/bin/python calibration/factor2.py --out calibration/factor2.json   # regenerate the committed record

Writes a JSON record (iterations, wall time, relative errors, fitted parameters of both starts) to
``--out``; the default is ``out/calibration/factor2.json`` at the repository root (git-ignored), so
that the committed ``calibration/factor2.json`` is rewritten only when named.
"""

import argparse
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE.parent / "out" / "calibration" / "factor2.json"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(DEFAULT_OUT),
                    help="JSON record to write (default: out/calibration/factor2.json; "
                         "--out calibration/factor2.json regenerates the committed one)")
    return ap


def output_paths(args) -> list[Path]:
    """Every file a run with these arguments writes."""
    return [Path(args.out)]


def main(argv=None):
    args = build_parser().parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    import seaice_jax as sj
    from seaice_jax import calibrate as cal

    cc = cal.load_config(HERE / "geophysical.toml")
    answer = sj.Params.from_toml(HERE / "fitted_geophysical.toml")
    names = cc.fit.parameters
    spec = cal.build_specimen(**cc.specimen)
    prob = cal.make_problem(spec)
    out = {"answer": {k: answer.to_dict()[k] for k in ("E_b", "beam_radius_ratio", "c_min", "c_max", "sigma_Nt",
                                                        "sigma_Nc")},
           "targets": dict(cc.targets.items()), "specimen": spec.info, "runs": []}
    for factors in ((2.0, 0.5, 2.0, 0.5, 2.0), (0.5, 2.0, 0.5, 2.0, 0.5)):
        z = cal.from_params(answer, names, answer) + np.log(factors)
        st = cal.to_params(answer, names, z)
        st = sj.Params.from_dict({f: float(np.asarray(getattr(st, f))) for f in sj.Params.names()})
        print(f"start = answer x {factors}", file=sys.stderr)
        t0 = time.perf_counter()
        res = cal.fit(prob, cc.targets, st, cc.fit, progress=lambda s: print(s, file=sys.stderr, flush=True))
        wall = time.perf_counter() - t0
        print(res.message, file=sys.stderr)
        out["runs"].append({
            "factors": factors, "start": {k: st.to_dict()[k] for k in out["answer"]},
            "fitted": {k: res.params.to_dict()[k] for k in out["answer"]},
            "iterations": res.iterations, "fit_wall_s": res.wall_s, "wall_s_incl_compile": wall,
            "relative_errors": res.relative_errors(),
            "branches": {k: v["deciding_branch"] for k, v in res.branches.items()},
            "inactive": res.identifiability["inactive"], "message": res.message})
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(cal._jsonable(out), indent=2))
    print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
