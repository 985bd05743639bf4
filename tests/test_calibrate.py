"""Calibration (issue 6): seaice_jax.calibrate.

Default run (small Voronoi specimens, float64): the bracketed root against the closed form and the
root of ``mohr_coulomb_margin(...).margin``; the modulus exactly linear in ``E_b``; the Voigt
estimate on a regular triangular lattice; gradients of every macroscopic quantity with respect to
every fitted parameter against central finite differences (rel. err. < 1e-4); a fit from a start a
factor 2 away in every parameter; unreachable targets end with a clear message; the fitted TOML is
accepted by ``seaice-jax run``'s loader; the ``calibrate`` sub-command.  Slow: the full fracture
verification run of a fitted small specimen.
"""

import argparse
import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import seaice_jax as sj
from seaice_jax import calibrate as cal
from seaice_jax import fracture, runconfig
from seaice_jax.cli import calibrate as calibrate_cli

F64 = jnp.float64
NAMES = ("E_b", "beam_radius_ratio", "cohesion_scale", "sigma_Nt", "sigma_Nc")
KEYS = ("modulus", "poisson", "tensile_strength", "compressive_strength")


@pytest.fixture(scope="module")
def small():
    spec = cal.build_specimen(24e3, 48e3, 72, builder="voronoi", seed=3)
    return spec, cal.make_problem(spec)


# ----------------------------------------------------------------------------- root solve
def test_branch_roots_match_closed_form_and_margin_root():
    rng = np.random.default_rng(0)
    n = 50
    s1 = jnp.asarray(rng.uniform(-2e8, 3e8, n))
    s2 = jnp.asarray(np.minimum(np.asarray(s1), rng.uniform(-5e8, 1e8, n)))
    c = jnp.asarray(rng.uniform(40e3, 56e3, n))
    p = sj.Params(sigma_Nt=30e3, sigma_Nc=-100e3).astype(F64)
    lam = np.asarray(cal.branch_failure_strains(p, s1, s2, c))  # [3, N]
    # closed form: every branch is affine in lam along the ray
    q, sig_c = fracture.coulomb_constants(np.asarray(c), p)
    rate = np.stack([-np.asarray(s2) + q * np.asarray(s1), 0.5 * (np.asarray(s1) + np.asarray(s2)),
                     -0.5 * (np.asarray(s1) + np.asarray(s2))])
    thr = np.stack([np.asarray(sig_c), np.full(n, 30e3), np.full(n, 100e3)])
    exact = np.where(rate > 0, thr / np.where(rate > 0, rate, 1.0), 1.0)
    exact = np.where(exact < 1.0, exact, 1.0)
    np.testing.assert_allclose(lam, exact, rtol=1e-12)
    # the root of the envelope's .margin (the maximum of the branches) is the row minimum
    margin_root = cal.bracketed_root(
        lambda l, a: fracture.mohr_coulomb_margin(l * a[0], l * a[1], a[2], p).margin, (s1, s2, c), 1e-12, 1.0, 64)
    np.testing.assert_allclose(np.asarray(margin_root), lam.min(0), rtol=1e-12)
    env = fracture.mohr_coulomb_margin(lam.min(0) * s1 * (1 + 1e-9), lam.min(0) * s2 * (1 + 1e-9), c, p)
    hit = lam.min(0) < 1.0
    assert np.all(np.asarray(env.fails)[hit])


def test_root_implicit_derivative_matches_fd():
    """The implicit (custom_jvp) derivative of every branch root, forward and reverse mode, against
    central differences, w.r.t. mu, sigma_Nt, the stress scale and the cohesion."""
    s1, s2, c = jnp.asarray([2.0e8, 1.0e8]), jnp.asarray([-1.0e8, -4.0e8]), jnp.asarray([45e3, 50e3])
    base = sj.Params(sigma_Nt=60e3, sigma_Nc=-50e3).astype(F64)

    def f(x):
        p = dataclasses.replace(base, mu=x[0], sigma_Nt=x[1])
        return cal.branch_failure_strains(p, s1 * x[2], s2, c * x[3])

    f = jax.jit(f)
    x0 = jnp.asarray([0.7, 60e3, 1.0, 1.0])
    lam = np.asarray(f(x0))
    jf = np.asarray(jax.jacfwd(f)(x0))
    jr = np.asarray(jax.jacrev(f)(x0))
    np.testing.assert_allclose(jf, jr, rtol=1e-12, atol=0)
    n_checked = 0
    for k in range(4):
        h = 1e-6 * float(x0[k])
        e = jnp.zeros(4).at[k].set(h)
        fd = (np.asarray(f(x0 + e)) - np.asarray(f(x0 - e))) / (2 * h)
        found = lam < 1.0
        np.testing.assert_allclose(jr[..., k][found], fd[found], rtol=1e-6, atol=1e-14 * float(x0[k]) ** -1)
        assert np.all(jr[..., k][~found] == 0)  # not reached: no derivative
        n_checked += int(np.sum(found & (np.abs(fd) > 0)))
    assert n_checked >= 6


# ----------------------------------------------------------------------------- elastic response
@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_modulus_exactly_linear_in_E_b_and_solve_converged(small):
    spec, prob = small
    p = sj.Params()
    r1 = prob.response(p)
    r2 = prob.response(p.replace(E_b=3.7 * p.E_b))
    assert float(r1["residual"]) < 1e-10
    assert abs(float(r2["modulus"]) / (3.7 * float(r1["modulus"])) - 1) < 1e-12
    assert abs(float(r2["poisson"]) - float(r1["poisson"])) < 1e-12
    # strengths in Pa do not depend on E_b at all (stresses and strains scale together)
    pr = jax.jit(lambda q: cal.predict(prob, q))
    a, b = pr(p.astype(F64)), pr(p.replace(E_b=3.7 * p.E_b).astype(F64))
    for k in ("tensile_strength", "compressive_strength"):
        assert abs(float(a[k]) / float(b[k]) - 1) < 1e-10


def test_voigt_estimate_on_triangular_lattice():
    """Regular hexagons (a triangular lattice of centroids, bond length a), nearly central forces:
    the uniform-strain (Voigt) estimate of docs/model.md 7 is exact for an infinite Bravais lattice,
    E = 2 k_n / (sqrt(3) h), nu = 1/3.  The network estimate equals B k_n a^2 / (3 A h) (B bonds on
    the area A), and the measured mid-height modulus and Poisson ratio of the clamped block agree
    with the lattice values (no non-affine relaxation in a Bravais lattice)."""
    a = 2000.0
    nx, ny = 12, 24
    r_h = a / math.sqrt(3)
    ang = np.pi / 6 + np.arange(6) * np.pi / 3
    hexes, centres = [], []
    for j in range(ny):
        for i in range(nx):
            cx, cy = (i + 0.5 * (j % 2)) * a, j * a * math.sqrt(3) / 2
            centres.append((cx, cy))
            hexes.append(np.stack([cx + r_h * np.cos(ang), cy + r_h * np.sin(ang)], 1))
    centres = np.array(centres)
    bottom, top = centres[:, 1] < 1.0, centres[:, 1] > centres[:, 1].max() - 1.0
    scene = sj.scene_from_polygons(hexes, fixed=bottom | top)  # grip-grip bonds kept: an isotropic bond set
    y = np.asarray(scene.x_ref)[:, 1]
    # staggered rows: 2 nx - 1 bonds cross a horizontal cut, so the load-bearing width is (nx - 1/2) a
    spec = cal.Specimen(scene=scene, bottom=bottom, top=top, width=(nx - 0.5) * a, height=float(y.max() - y.min()),
                        gauge_length=float(y[top].mean() - y[bottom].mean()), builder="test", info={})
    p = sj.Params(beam_radius_ratio=1e-4)
    sc = scene.to_numpy()
    np.testing.assert_allclose(sc.bond_L0[sc.bond_active], a, rtol=1e-9)
    k_n = float(p.E_b) * math.pi * (1e-4 * sc.radius[0]) ** 2 / a
    v = cal.voigt_estimate(spec, p)
    B, A = int(sc.bond_active.sum()), float(sc.area[sc.active].sum())
    assert abs(v["network"]["modulus"] / (B * k_n * a**2 / (3 * A)) - 1) < 0.02
    assert abs(v["network"]["poisson"] - 1 / 3) < 0.01
    assert abs(v["formula"]["poisson"] - 1 / 3) < 1e-6
    r = cal.make_problem(spec).response(p)
    # finite strip (12 cells): softer free edges carry less than the mean stress, about 2 % here
    assert abs(float(r["modulus_local"]) / (2 * k_n / math.sqrt(3)) - 1) < 0.03
    assert abs(float(r["poisson"]) - 1 / 3) < 0.01


# ----------------------------------------------------------------------------- gradients
@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_gradients_match_central_differences(small):
    """d(modulus, Poisson ratio, tensile and compressive strength) / d(log parameter) by reverse
    mode (implicit through the linear solve and the root) against central differences, float64,
    for every fitted variable (and mu).  Two parameter sets, so that each cut-off decides one of
    them: the tensile cut-off the tensile strength, then the compressive one the compressive."""
    spec, prob = small
    names = NAMES + ("mu",)

    def f(z, base):
        pr = cal.predict(prob, cal.to_params(base, names, z))
        return jnp.stack([pr[k] for k in KEYS])

    fj = jax.jit(f)
    jr = jax.jit(jax.jacrev(f))
    active = set()
    for base in (sj.Params(E_b=2e6, beam_radius_ratio=0.4, sigma_Nt=15e3, sigma_Nc=-500e3),
                 sj.Params(E_b=2e6, beam_radius_ratio=0.4, sigma_Nt=500e3, sigma_Nc=-40e3)):
        b64 = base.astype(F64)
        z0 = jnp.asarray(cal.from_params(base, names, base))
        val = np.asarray(fj(z0, b64))
        J = np.asarray(jr(z0, b64))
        h = 1e-5
        for j, name in enumerate(names):
            e = jnp.zeros(len(names)).at[j].set(h)
            fd = (np.asarray(fj(z0 + e, b64)) - np.asarray(fj(z0 - e, b64))) / (2 * h)
            for i, key in enumerate(KEYS):
                scale = abs(val[i])
                if abs(fd[i]) > 1e-6 * scale:  # a real sensitivity: relative error
                    rel = abs(J[i, j] - fd[i]) / abs(fd[i])
                    print(f"d {key} / d log {name}: grad {J[i, j]:.10e} FD {fd[i]:.10e} rel {rel:.1e}")
                    assert rel < 1e-4, (key, name, J[i, j], fd[i])
                    active.add((key, name))
                else:  # no sensitivity (an inactive branch, or a strength against E_b): both ~0
                    assert abs(J[i, j]) < 1e-6 * scale, (key, name, J[i, j], fd[i])
    # every fitted variable drives at least one quantity, each cut-off its strength
    assert {n for _, n in active} == set(names)
    assert ("tensile_strength", "sigma_Nt") in active and ("compressive_strength", "sigma_Nc") in active
    assert ("modulus", "E_b") in active and ("poisson", "beam_radius_ratio") in active


# ----------------------------------------------------------------------------- fitting
def _targets_of(prob, p):
    pr = jax.jit(lambda q: cal.predict(prob, q))(p.astype(F64))
    return cal.Targets(modulus=float(pr["modulus"]), poisson_ratio=float(pr["poisson"]),
                       tensile_strength=float(pr["tensile_strength"]),
                       compressive_strength=float(pr["compressive_strength"]))


def _away(true, factors):
    z = cal.from_params(true, NAMES, sj.Params()) + np.log(factors)
    p = cal.to_params(sj.Params(), NAMES, z)
    return sj.Params.from_dict({f: float(np.asarray(getattr(p, f))) for f in sj.Params.names()})


@pytest.fixture(scope="module")
def fitted(small):
    spec, prob = small
    true = sj.Params(E_b=2e6, beam_radius_ratio=0.4, sigma_Nt=15e3, sigma_Nc=-500e3)
    targets = _targets_of(prob, true)
    # every fitted parameter a factor 2 off; sigma_Nt starts too high, so the tensile cut-off that
    # decides the answer's tensile strength is inactive at the start (the branch soft-min's job)
    start = _away(true, [0.5, 2.0, 0.5, 2.0, 0.5])
    lines = []
    res = cal.fit(prob, targets, start, cal.FitOptions(parameters=NAMES), progress=lines.append)
    return res, targets, lines


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_fit_from_a_factor_two_away(fitted):
    res, targets, lines = fitted
    print("\n".join(lines[-3:]))
    print(res.message)
    assert res.converged and res.iterations <= 150
    for k, v in res.relative_errors().items():
        assert abs(v) <= targets.tol(k), (k, v)
    assert res.branches["tension"]["deciding_branch"] == "tension_cutoff"
    assert res.branches["compression"]["deciding_branch"] == "coulomb"
    # identifiable parameters come back to the answer; the inactive compressive cut-off is reported
    assert abs(float(res.params.beam_radius_ratio) / 0.4 - 1) < 0.03
    assert abs(float(res.params.sigma_Nt) / 15e3 - 1) < 0.01
    assert abs(float(res.params.c_min) / 40e3 - 1) < 0.01
    assert "sigma_Nc" in res.identifiability["inactive"]
    assert len(res.history) == res.iterations and "relative_errors" in res.history[0]


def test_unreachable_poisson_ratio_ends_with_clear_message(small):
    spec, prob = small
    t = cal.Targets(modulus=5e8, poisson_ratio=0.45, tensile_strength=27e3, compressive_strength=100e3)
    with pytest.raises(cal.CalibrationError, match=r"poisson_ratio = 0.45 cannot be reached.*stays within"):
        cal.fit(prob, t, sj.Params(), cal.FitOptions(parameters=NAMES))


@pytest.mark.slow
def test_unreachable_strength_ratio_ends_with_clear_message(small):
    """Only the cohesion fitted (mu and the cut-offs fixed, the cut-offs out of reach): the ratio of the
    two strengths is fixed by the Coulomb line, so a target pair of another ratio cannot be met."""
    spec, prob = small
    p = sj.Params(sigma_Nt=1e7, sigma_Nc=-1e7)
    t = cal.Targets(tensile_strength=30e3, compressive_strength=200e3)
    opts = cal.FitOptions(parameters=("cohesion_scale",), max_iterations=200, patience=20, anneal_iterations=0,
                          branch_temperature=0.0)
    with pytest.raises(cal.CalibrationError) as e:
        cal.fit(prob, t, p, opts)
    msg = str(e.value)
    print(msg)
    assert "cannot be reached" in msg and "rank 1 < 2 targets" in msg


@pytest.mark.slow  # 35-80 s: the 5-parameter fit of the `fitted` fixture (shared with the slow fit test)
def test_fitted_toml_is_a_run_configuration(small, fitted, tmp_path):
    spec, prob = small
    res = fitted[0]
    path = tmp_path / "fitted.toml"
    path.write_text(cal.fitted_toml(res, spec, command="test"))
    spec_run = runconfig.load(path)
    assert abs(float(spec_run.params.E_b) / float(res.params.E_b) - 1) < 1e-9
    p = sj.Params.from_toml(path).to_dict()
    for k, v in res.params.to_dict().items():
        assert abs(p[k] - v) <= 1e-9 * abs(v), k
    assert abs(float(np.mean(spec_run.scene.area[np.asarray(spec_run.scene.active)])) / spec.mean_cell_area - 1) < 0.05
    assert spec_run.physics == {"beam_section": "circular"}  # the fit's beam section goes with it
    text = path.read_text()
    assert "not determined: sigma_Nc" in text and "tension: decided by the tension_cutoff branch" in text


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_calibrate_command(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # [output] names are relative to the current directory
    cfg = tmp_path / "small.toml"
    (tmp_path / "targets.toml").write_text(
        "[targets]\nmodulus = 5.0e8\ntensile_strength = 2.5e4\n[sources]\nmodulus = 'test'\n")
    cfg.write_text(
        '[specimen]\nbuilder = "voronoi"\nwidth = 24e3\nheight = 48e3\nn_particles = 72\nseed = 3\n'
        '[targets]\nfile = "targets.toml"\n'
        '[fit]\nparameters = ["E_b", "cohesion_scale"]\nmax_iterations = 100\n'
        '[output]\nparams = "fitted.toml"\nreport = "fitted.json"\n')
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    p = calibrate_cli.add_calibrate_parser(sub)
    assert p is not None
    args = parser.parse_args(["calibrate", str(cfg), "--no-verify"])
    assert args.func(args) == 0
    assert (tmp_path / "fitted.toml").is_file() and (tmp_path / "fitted.json").is_file()
    err = capsys.readouterr().err
    assert "converged in" in err and "it    0" in err
    fitted = runconfig.load(tmp_path / "fitted.toml")
    assert fitted.params.E_b != sj.Params().E_b
    # an unreachable target: exit code 3 and the reason on stderr
    (tmp_path / "targets.toml").write_text("[targets]\npoisson_ratio = 0.45\nmodulus = 5e8\n")
    cfg.write_text(cfg.read_text().replace('["E_b", "cohesion_scale"]', '["E_b", "beam_radius_ratio"]'))
    args = parser.parse_args(["calibrate", str(cfg), "--no-verify", "--quiet"])
    assert args.func(args) == 3
    assert "cannot be reached" in capsys.readouterr().err
    # --out: the report follows it; the config's output files elsewhere are not touched
    (tmp_path / "targets.toml").write_text(
        "[targets]\nmodulus = 5.0e8\ntensile_strength = 2.5e4\n[sources]\nmodulus = 'test'\n")
    cfg.write_text(cfg.read_text().replace('["E_b", "beam_radius_ratio"]', '["E_b", "cohesion_scale"]'))
    before = (tmp_path / "fitted.json").read_bytes()
    args = parser.parse_args(["calibrate", str(cfg), "--no-verify", "--quiet", "--out", str(tmp_path / "mine.toml")])
    assert args.func(args) == 0
    assert (tmp_path / "mine.toml").is_file() and (tmp_path / "mine.json").is_file()
    assert (tmp_path / "fitted.json").read_bytes() == before


# ----------------------------------------------------------------------------- full run
@pytest.mark.slow
def test_full_fracture_run_matches_prediction(small):
    """The full non-smooth run (fracture on) of the small specimen: the measured peaks lie within
    2 % of the pre-failure prediction (brittle first failure), and the modulus within 1 %."""
    spec, prob = small
    p = sj.Params()
    for load in ("tension", "compression"):
        r = cal.verify(spec, p, load, strain_rate=1e-8, start_fraction=0.7, end_fraction=2.0, problem=prob)
        print(load, r["peak_stress"], r["predicted_strength"], r["gap"], r["modulus_measured"] / r["modulus_predicted"])
        assert abs(r["gap"]) < 0.02
        assert abs(r["modulus_measured"] / r["modulus_predicted"] - 1) < 0.01
        assert r["broken_bonds_final"] > 0


@pytest.mark.slow  # 40-80 s on 2 CPU cores (the fit compiles its own program); issue 15 item 3
def test_fit_with_the_rectangular_beam_section(small):
    """Calibration works with ``beam_section = "rectangular"``: on the same block, the modulus and
    tensile strength of a known parameter set (rectangular beams) are fitted back from E_b and the
    cohesion scale a factor 2 away; the circular section's modulus at the same E_b differs by the
    closed-form ratio of the two section areas (pi r_b / (2 h), averaged over the bonds) -- the
    fit really used the rectangular beams."""
    spec, prob_c = small
    prob = cal.make_problem(spec, beam_section="rectangular")
    true = sj.Params(E_b=2e8, thickness=2.0)
    t = _targets_of(prob, true)
    targets = cal.Targets(modulus=t.modulus, tensile_strength=t.tensile_strength)
    start = true.replace(E_b=1e8, c_min=2 * true.c_min, c_max=2 * true.c_max)
    res = cal.fit(prob, targets, start, cal.FitOptions(parameters=("E_b", "cohesion_scale")))
    assert res.converged, res.message
    # the modulus is linear in E_b, so E_b is off by exactly the modulus' relative error, which
    # convergence bounds by the target's tolerance (measured: 1.25e-3)
    assert abs(float(res.params.E_b) / 2e8 - 1) <= targets.tol("modulus") * (1 + 1e-6)
    assert abs(float(res.params.c_min) / true.c_min - 1) <= 2 * targets.tol("tensile_strength")
    sc = spec.scene.to_numpy()
    r_b = true.beam_radius_ratio * 0.5 * (sc.radius[sc.bond_i] + sc.radius[sc.bond_j])[sc.bond_active]
    E_circ = float(prob_c.response(true.astype(F64))["modulus"])
    assert E_circ / t.modulus == pytest.approx(np.pi * np.mean(r_b) / (2 * true.thickness), rel=0.05)
