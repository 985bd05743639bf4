"""Issue 6, requirement 1 on the 4000-particle specimen: gradients of the modulus, the Poisson ratio
and the two predicted strengths with respect to every fitted parameter (log space; implicit through
the linear solve and the failure root) against central finite differences, float64.

Two points: the fitted parameters of fitted_geophysical.toml (the tensile cut-off decides the tensile
strength, the Coulomb branch the compressive one), and the same with sigma_Nc = -60 kPa (the
compressive cut-off decides the compressive strength), so that every fitted parameter is active at
one of them.  Step h = 1e-5 in log space.

    .venv/bin/python calibration/gradcheck.py      # about 1-2 min on 2 CPU cores
    .venv/bin/python calibration/gradcheck.py --out calibration/gradcheck.json   # regenerate the committed record

Writes a JSON record to ``--out``; the default is ``out/calibration/gradcheck.json`` at the
repository root (git-ignored), so that the committed ``calibration/gradcheck.json`` is rewritten
only when named.
"""

import argparse
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE.parent / "out" / "calibration" / "gradcheck.json"
KEYS = ("modulus", "poisson", "tensile_strength", "compressive_strength")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(DEFAULT_OUT),
                    help="JSON record to write (default: out/calibration/gradcheck.json; "
                         "--out calibration/gradcheck.json regenerates the committed one)")
    return ap


def output_paths(args) -> list[Path]:
    """Every file a run with these arguments writes."""
    return [Path(args.out)]


def main(argv=None):
    args = build_parser().parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    import seaice_jax as sj
    from seaice_jax import calibrate as cal

    cc = cal.load_config(HERE / "geophysical.toml")
    fitted = sj.Params.from_toml(HERE / "fitted_geophysical.toml")
    names = tuple(cc.fit.parameters) + ("mu",)
    spec = cal.build_specimen(**cc.specimen)
    prob = cal.make_problem(spec)

    def f(z, base):
        pr = cal.predict(prob, cal.to_params(base, names, z))
        return jnp.stack([pr[k] for k in KEYS])

    fj, jr = jax.jit(f), jax.jit(jax.jacrev(f))
    out = {"specimen": spec.info, "h": 1e-5, "points": []}
    t0 = time.perf_counter()
    for label, base in (("fitted", fitted), ("sigma_Nc = -60 kPa", fitted.replace(sigma_Nc=-60e3))):
        b64 = base.astype(jnp.float64)
        z0 = jnp.asarray(cal.from_params(base, names, base))
        val = np.asarray(fj(z0, b64))
        J = np.asarray(jr(z0, b64))
        rows = []
        for j, name in enumerate(names):
            e = jnp.zeros(len(names)).at[j].set(1e-5)
            fd = (np.asarray(fj(z0 + e, b64)) - np.asarray(fj(z0 - e, b64))) / 2e-5
            for i, key in enumerate(KEYS):
                active = abs(fd[i]) > 1e-6 * abs(val[i])
                rows.append({"quantity": key, "parameter": name, "grad": float(J[i, j]), "fd": float(fd[i]),
                             "active": bool(active),
                             "rel_err": float(abs(J[i, j] - fd[i]) / abs(fd[i])) if active else None,
                             "abs_err_over_value": float(abs(J[i, j] - fd[i]) / abs(val[i]))})
        act = [r["rel_err"] for r in rows if r["active"]]
        out["points"].append({"label": label, "values": dict(zip(KEYS, map(float, val))), "rows": rows,
                              "max_rel_err_active": max(act), "n_active": len(act)})
        print(label, "max rel err", max(act), "over", len(act), "active pairs")
    out["wall_s"] = time.perf_counter() - t0
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))
    print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
