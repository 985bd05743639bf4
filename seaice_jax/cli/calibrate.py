"""``seaice-jax calibrate CONFIG.toml [--out fitted.toml]``: fit Params to target uniaxial properties.

The fit itself is :mod:`seaice_jax.calibrate`; this module reads the arguments, runs it (and the
verification runs), and writes the fitted run configuration, the JSON report and the figure.
Exit status: 0 on success, 3 when a target cannot be reached, 4 when the verification misses its
tolerance, 2 on a configuration error.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import jax

from ..calibrate import (CalibrationError, _jsonable, build_specimen, fit, fitted_toml, load_config, make_problem,
                         verify)
from ..errors import ConfigError
from ..plots import stress_strain_figure


def add_calibrate_parser(subparsers):
    """Add ``calibrate CONFIG.toml [--out fitted.toml]`` to an argparse sub-parser collection and
    return the sub-parser (its default ``func`` is :func:`calibrate_command`)."""
    p = subparsers.add_parser(
        "calibrate", help="fit beam and failure parameters to target uniaxial strengths (optax, gradients)",
        description="Fit Params of a uniaxial specimen to target modulus / Poisson ratio / strengths "
                    "(calibration/README.md); writes the fitted Params as a run configuration.")
    p.add_argument("config", help="calibration configuration (TOML), e.g. calibration/geophysical.toml")
    p.add_argument("--out", help="fitted parameters (TOML run configuration); default: the config's output.params "
                   "(relative to the current directory), else CONFIG-STEM_fitted.toml in the current directory")
    p.add_argument("--report", help="JSON report (default: OUT with .json when --out is given, else the config's "
                   "output.report, else OUT with .json)")
    p.add_argument("--verify", dest="verify", action="store_true", default=None,
                   help="run the full fracture verification (default: the config's verify.enabled)")
    p.add_argument("--no-verify", dest="verify", action="store_false", help="skip the verification runs")
    p.add_argument("--max-iterations", type=int, help="override fit.max_iterations")
    p.add_argument("--quiet", action="store_true", help="no per-iteration progress")
    p.set_defaults(func=calibrate_command)
    return p


def output_paths(args, cc) -> tuple[str, str, str | None]:
    """``(params, report, figure)``: the files ``calibrate`` writes (figure None: none), checked
    writable before any work.  With ``--out`` the report and figure go beside it (OUT with .json /
    .png); without it, the config's ``[output]`` names, relative to the *current* directory (so
    that a run from the repository root never rewrites the committed files in ``calibration/``),
    else CONFIG-STEM_fitted.toml in the current directory."""
    from ..runconfig import check_output

    asked = getattr(args, "out", None)
    out = asked or cc.output.get("params") or str(Path.cwd() / (Path(args.config).stem + "_fitted.toml"))
    if asked:  # the report and figure go with the output that was asked for, not to the config's names
        report_path = getattr(args, "report", None) or str(Path(out).with_suffix(".json"))
        figure_path = str(Path(out).with_suffix(".png")) if cc.output.get("figure") else None
    else:
        report_path = getattr(args, "report", None) or cc.output.get("report") or str(Path(out).with_suffix(".json"))
        figure_path = cc.output.get("figure")
    for flag, path in (("--out" if asked else "output.params", out),
                       ("--report" if getattr(args, "report", None) else "report", report_path),
                       ("figure", figure_path)):
        if path is not None:
            check_output(path, True, flag)
    return out, report_path, figure_path


def calibrate_command(args) -> int:
    """``seaice-jax calibrate``: returns 0 on success, 3 when a target cannot be reached (the
    message says why), 4 when the verification misses its tolerance, 2 on a configuration error."""
    jax.config.update("jax_enable_x64", True)  # the application (not the library) chooses
    say = (lambda s: None) if getattr(args, "quiet", False) else (lambda s: print(s, file=sys.stderr, flush=True))
    try:
        cc = load_config(args.config)
    except ConfigError as e:
        print(f"seaice-jax calibrate: error: {e}", file=sys.stderr)
        return 2
    try:
        out, report_path, figure_path = output_paths(args, cc)
    except ConfigError as e:
        print(f"seaice-jax calibrate: error: {e}", file=sys.stderr)
        return 2
    opts = cc.fit
    if getattr(args, "max_iterations", None) is not None and args.max_iterations < 1:
        print(f"seaice-jax calibrate: error: --max-iterations = {args.max_iterations}: must be >= 1", file=sys.stderr)
        return 2
    if getattr(args, "max_iterations", None):
        opts = dataclasses.replace(opts, max_iterations=int(args.max_iterations))
    do_verify = cc.verify.get("enabled", False) if getattr(args, "verify", None) is None else bool(args.verify)
    t0 = time.perf_counter()
    say(f"seaice-jax calibrate {args.config}")
    spec = build_specimen(**cc.specimen)
    say(f"  specimen: {spec.builder}, {spec.width / 1e3:g} x {spec.height / 1e3:g} km, {spec.n_particles} particles "
        f"({spec.info['n_grip_bottom']} + {spec.info['n_grip_top']} in the grips), {spec.scene.n_active_bonds} bonds, "
        f"mean cell area {spec.mean_cell_area / 1e6:.4g} km^2 ({spec.info['build_s']:.1f} s)")
    say("  targets: " + ", ".join(f"{k} = {v:.6g}" for k, v in cc.targets.items()))
    say(f"  fitting {list(opts.parameters)} with {opts.optimizer} (log space)")
    problem = make_problem(spec, beam_section=cc.beam_section)
    if cc.beam_section != "circular":
        say(f"  beam section: {cc.beam_section}")
    report = {"config": str(args.config), "specimen": spec.info, "targets": dict(cc.targets.items()),
              "sources": cc.targets.sources, "fit_options": _jsonable(dataclasses.asdict(opts)), "beam_section": cc.beam_section}
    try:
        res = fit(problem, cc.targets, cc.start, opts, progress=say)
    except CalibrationError as e:
        print(f"seaice-jax calibrate: {e}", file=sys.stderr)
        report["error"] = str(e)
        Path(report_path).write_text(json.dumps(_jsonable(report), indent=2))
        return 3
    say("  " + res.message)
    report["fit"] = _jsonable(res.to_json())
    report["fit"]["history"] = _jsonable(res.history)
    verification = {}
    rc = 0
    if do_verify:
        vt = float(cc.verify.get("tolerance", 0.10))
        for load in cc.verify.get("loads", ["tension", "compression"]):
            r = verify(spec, res.params, load, strain_rate=float(cc.verify.get("strain_rate", 1e-8)),
                       start_fraction=float(cc.verify.get("start_fraction", 0.7)),
                       end_fraction=float(cc.verify.get("end_fraction", 2.0)),
                       frame_strain=cc.verify.get("frame_strain"), contact=bool(cc.verify.get("contact", False)),
                       relaxation_damping=float(cc.verify.get("relaxation_damping", 0.0)), problem=problem,
                       progress=say)
            key = "tensile_strength" if load == "tension" else "compressive_strength"
            tv = getattr(cc.targets, key)
            r["target"] = tv
            r["peak_vs_target"] = None if tv is None else r["peak_stress"] / tv - 1.0
            verification[load] = r
            msg = (f"  full fracture run, {load}: peak {r['peak_stress'] / 1e3:.3f} kPa at strain "
                   f"{r['strain_at_peak']:.4e}; predicted first failure {r['predicted_strength'] / 1e3:.3f} kPa "
                   f"(gap {100 * r['gap']:+.2f} %)")
            if tv is not None:
                msg += f"; target {tv / 1e3:.3f} kPa ({100 * r['peak_vs_target']:+.2f} %)"
                if abs(r["peak_vs_target"]) > vt:
                    rc = 4
                    msg += f"  -- OUTSIDE the verification tolerance {100 * vt:g} %"
            say(msg + f" [{r['wall_s']:.1f} s]")
        report["verification"] = _jsonable({k: {kk: vv for kk, vv in v.items() if not kk.startswith("final_")}
                                            for k, v in verification.items()})
        fig = figure_path
        if fig:
            stress_strain_figure(verification, fig, targets=cc.targets, specimen=spec,
                                 title=f"{Path(args.config).name}: fitted {', '.join(res.names)}")
            say(f"  wrote {fig}")
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(fitted_toml(res, spec, command=f"seaice-jax calibrate {args.config}",
                                     verification=verification or None, beam_section=cc.beam_section))
    report["wall_s"] = time.perf_counter() - t0
    Path(report_path).write_text(json.dumps(_jsonable(report), indent=2))
    say(f"  wrote {out} and {report_path} ({report['wall_s']:.1f} s in all)")
    return rc
