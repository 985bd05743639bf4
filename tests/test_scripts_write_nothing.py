"""No documented command writes into the repository's committed files unless asked (issue 15, item 10).

Each script under calibration/, benchmarks/ and experiments/ has ``build_parser()`` and
``output_paths(args)``, the files a run with those arguments writes (``parse_args`` / ``outputs`` for
experiments/specimen/specimen.py, ``output_paths(args, cc)`` for ``seaice-jax calibrate``).  With the
documented arguments and no output flag, none of them may be a file that git tracks; with the flag
that the READMEs name for regenerating the committed records, every one of them must be (so the
check can tell a tracked file when it sees one).  Only parsers run here: no benchmark, no fit.
Paths are resolved from the repository root, where the READMEs' commands run.
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@lru_cache(maxsize=None)
def _tracked() -> frozenset:
    if shutil.which("git") is None:
        pytest.skip("git is not available")
    r = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True)
    if r.returncode != 0 or not r.stdout:
        pytest.skip("not a git checkout")
    return frozenset((ROOT / p).resolve() for p in r.stdout.decode().split("\0") if p)


@lru_cache(maxsize=None)
def _script(rel: str):
    name = "script_" + rel.replace("/", "_").removesuffix(".py")
    spec = importlib.util.spec_from_file_location(name, ROOT / rel)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def _destinations(rel: str, argv: list[str], **kw) -> list[Path]:
    """The files that ``python REL ARGV`` would write, resolved from the current directory."""
    if rel == "seaice-jax calibrate":
        from seaice_jax.calibrate import load_config
        from seaice_jax.cli import build_parser
        from seaice_jax.cli.calibrate import output_paths

        args = build_parser().parse_args(["calibrate", *argv])
        paths = output_paths(args, load_config(args.config))
    elif rel == "experiments/specimen/specimen.py":
        mod = _script(rel)
        paths = mod.outputs(mod.parse_args(argv))
    else:
        mod = _script(rel)
        paths = mod.output_paths(mod.build_parser().parse_args(argv), **kw)
    return [Path(p).resolve() for p in paths if p is not None]


# (script, arguments, keyword arguments of output_paths): the documented commands without an output flag
DEFAULTS = [
    ("calibration/factor2.py", [], {}),
    ("calibration/gradcheck.py", [], {}),
    ("calibration/modulus_study.py", [], {}),
    ("calibration/resolution_study.py", [], {}),
    ("calibration/rate_check.py", [], {}),
    ("benchmarks/bench_broken.py", [], {"platform": "cpu"}),
    ("benchmarks/bench_broken.py", [], {"platform": "gpu"}),
    ("benchmarks/bench_broken.py", ["--sizes", "2k", "10k", "--states", "nares", "--lammps"], {"platform": "cpu"}),
    ("benchmarks/bench_contact.py", [], {"platform": "cpu"}),
    ("benchmarks/bench_contact.py", [], {"platform": "gpu"}),
    ("benchmarks/bench_engine.py", ["default"], {}),
    ("benchmarks/bench_engine.py", ["sheet", "--lammps"], {}),
    ("benchmarks/bench_engine.py", ["precision"], {}),
    ("benchmarks/bench_ensemble.py", [], {}),
    ("benchmarks/bench_grad_memory.py", [], {}),
    ("benchmarks/stability_broken.py", [], {}),
    ("benchmarks/tradeoff.py", [], {}),
    ("benchmarks/tradeoff.py", ["--replot"], {}),
    ("benchmarks/extremes.py", [], {"platform": "cpu"}),
    ("benchmarks/extremes.py", [], {"platform": "gpu"}),
    # analyze needs a run: the documented one, and the scene file whose old default
    # (RUN_results.png beside the run) was the committed channel_results.png
    ("experiments/analyze.py", ["experiments/channel/channel_run.nc", "--preset", "channel"], {}),
    ("experiments/analyze.py", ["experiments/channel/channel.nc", "--preset", "channel"], {}),
    ("experiments/nares/build_kane_basin.py", [], {}),
    ("experiments/nares/summarize_run.py", ["nares_run_part9.nc"], {}),
    ("experiments/scenes/measure.py", [], {}),
    ("experiments/nares/snapshots.py", ["nares_run_part5.nc", "--hours", "24,36"], {}),
    ("experiments/nares/figures.py", [], {}),
    ("experiments/nares/paper_checks.py", [], {}),
    ("experiments/nares/restore_run_scene.py", [], {}),
    ("experiments/channel/summarize.py", ["channel_run.nc"], {}),
    ("experiments/channel/figures.py", [], {}),
    ("experiments/channel/figures.py", ["--compare", "channel_ensemble_m2,channel_local_m0"], {}),
    ("experiments/channel/ensemble_summary.py", ["channel_ensemble.nc"], {}),
    ("experiments/channel/ensemble_summary.py", ["channel_ensemble.nc", "--figure", "out/x.png"], {}),
    ("calibration/local_equal_strength.py", [], {}),
    ("experiments/specimen/specimen.py", [], {}),
    ("experiments/specimen/specimen.py", ["--quick"], {}),
    ("seaice-jax calibrate", ["calibration/geophysical.toml"], {}),
    ("seaice-jax calibrate", ["calibration/unreachable.toml"], {}),
]

# the regeneration commands of calibration/README.md, benchmarks/RESULTS.md and experiments/*/README.md
REGENERATE = [
    ("calibration/factor2.py", ["--out", "calibration/factor2.json"], {}),
    ("calibration/gradcheck.py", ["--out", "calibration/gradcheck.json"], {}),
    ("calibration/modulus_study.py", ["--out", "calibration/modulus_study.json"], {}),
    ("calibration/resolution_study.py", ["--out", "calibration/resolution_study.json"], {}),
    ("calibration/rate_check.py", ["--out", "calibration/rate_check.json"], {}),
    ("benchmarks/bench_broken.py", ["--write-results"], {"platform": "cpu"}),
    ("benchmarks/bench_contact.py", ["--write-results"], {"platform": "cpu"}),
    ("benchmarks/bench_engine.py", ["default", "--write-results"], {}),
    ("benchmarks/bench_engine.py", ["sheet", "--write-results"], {}),
    ("benchmarks/bench_engine.py", ["precision", "--write-results"], {}),
    ("benchmarks/bench_ensemble.py", ["--write-results"], {}),
    ("benchmarks/bench_grad_memory.py", ["--write-results"], {}),
    ("benchmarks/stability_broken.py", ["--out", "benchmarks/results/stability_pack300.json"], {}),
    ("benchmarks/tradeoff.py", ["--write-results"], {}),
    ("benchmarks/extremes.py", ["--write-results"], {"platform": "cpu"}),
    ("experiments/analyze.py", ["experiments/channel/channel_run.nc", "--preset", "channel",
                                "--out", "experiments/channel/channel_results.png"], {}),
    ("experiments/nares/build_kane_basin.py", ["--out", "seaice_jax/data/nares",
                                               "--figure", "experiments/nares/kane_basin_fit.png"], {}),
    ("experiments/nares/summarize_run.py", ["nares_run_part9.nc", "--merge",
                                            "--out", "experiments/nares/nares_run_summary.json"], {}),
    ("experiments/specimen/specimen.py", ["--out-dir", "experiments/specimen"], {}),
    ("experiments/nares/snapshots.py", ["nares_run_part5.nc", "--hours", "24,36",
                                        "--out-dir", "experiments/nares/snapshots"], {}),
    ("experiments/nares/figures.py", ["--out", "experiments/nares/figures"], {}),
    ("experiments/nares/paper_checks.py", ["--write-results"], {}),
    ("calibration/local_equal_strength.py", ["--out", "calibration/local_equal_strength.json"], {}),
    ("experiments/channel/summarize.py", ["channel_run.nc", "--out-dir", "experiments/channel/summary"], {}),
    ("experiments/channel/summarize.py", ["channel_local.nc", "--member", "1", "--out-dir",
                                          "experiments/channel/summary"], {}),
    ("experiments/channel/figures.py", ["--out", "experiments/channel/figures"], {}),
    ("experiments/channel/figures.py", ["--compare", "channel_ensemble_m2,channel_local_m0", "--out",
                                        "experiments/channel/figures"], {}),
    ("experiments/channel/ensemble_summary.py", ["channel_ensemble.nc", "--out", "experiments/channel/ensemble_summary.json",
                                                 "--figure", "experiments/channel/ensemble_arch.png"], {}),
]


def _id(case):
    rel, argv, kw = case
    return " ".join([Path(rel).name, *argv, *(f"{k}={v}" for k, v in kw.items())])


@pytest.mark.parametrize("case", DEFAULTS, ids=_id)
def test_a_documented_command_writes_no_committed_file(case, monkeypatch):
    tracked = _tracked()
    monkeypatch.chdir(ROOT)
    rel, argv, kw = case
    paths = _destinations(rel, argv, **kw)  # [] for a script that only prints
    hit = [str(p.relative_to(ROOT)) for p in paths if p in tracked]
    assert not hit, f"{rel} {' '.join(argv)} would rewrite committed files: {hit}"


@pytest.mark.parametrize("case", REGENERATE, ids=_id)
def test_the_regeneration_flag_writes_the_committed_files(case, monkeypatch):
    tracked = _tracked()
    monkeypatch.chdir(ROOT)
    rel, argv, kw = case
    paths = _destinations(rel, argv, **kw)
    missing = [str(p) for p in paths if p not in tracked]
    assert paths and not missing, f"{rel} {' '.join(argv)}: not committed files: {missing}"


def test_calibrate_from_the_calibration_folder_regenerates_the_committed_files(monkeypatch):
    """``cd calibration && seaice-jax calibrate geophysical.toml`` (calibration/README.md): the
    config's [output] names are relative to the current directory."""
    tracked = _tracked()
    monkeypatch.chdir(ROOT / "calibration")
    paths = _destinations("seaice-jax calibrate", ["geophysical.toml"])
    assert len(paths) == 3 and all(p in tracked for p in paths), paths
