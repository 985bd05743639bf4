"""The Nares analysis scripts (experiments/nares/snapshots.py, figures.py; issue 12): the power-law
exponent's estimator, the export through a gate, and the compact snapshot files.  No run output or
shared data needed: synthetic samples and toy scenes only."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from _paths import load_script

NARES = Path(__file__).resolve().parents[1] / "experiments" / "nares"


def _load(name):
    return load_script(f"experiments/nares/{name}.py", f"nares_{name}")


snapshots = _load("snapshots")
figures = _load("figures")


def _pareto(rng, alpha, xmin, n):
    """Continuous power law p(x) ~ x^-alpha on [xmin, inf): inverse CDF of a uniform draw."""
    return xmin * (1.0 - rng.random(n)) ** (-1.0 / (alpha - 1.0))


def test_mle_recovers_a_known_exponent():
    rng = np.random.default_rng(12)
    alpha, xmin, n = 1.8, 2.76, 20000
    x = np.concatenate([_pareto(rng, alpha, xmin, n), rng.uniform(0.1, 0.99 * xmin, 5000)])  # + values below xmin
    a, se, m = figures.pareto_mle(x, xmin)
    assert m == n  # only the tail counts
    assert se == pytest.approx((a - 1.0) / np.sqrt(n), rel=1e-12)
    assert abs(a - alpha) < 3 * se, (a, se)
    # a wrong xmin (a tenth of the true one, so every value is 10x above it) gives a biased exponent
    b, se_b, _ = figures.pareto_mle(x[x >= xmin], xmin / 10)
    assert abs(b - alpha) > 10 * se_b


def test_mle_closed_form_and_standard_error():
    # every value e * xmin: sum ln(x / xmin) = n exactly, so alpha = 2 and the error is 1 / sqrt(n)
    n = 400
    a, se, m = figures.pareto_mle(np.full(n, np.e * 3.0), 3.0)
    assert (m, a) == (n, pytest.approx(2.0, rel=1e-12))
    assert se == pytest.approx(1.0 / np.sqrt(n), rel=1e-12)
    # the standard error is the spread of the estimate over samples (200 samples of 500 values)
    rng = np.random.default_rng(5)
    est = np.array([figures.pareto_mle(_pareto(rng, 2.2, 1.0, 500), 1.0)[0] for _ in range(200)])
    assert np.std(est) == pytest.approx((2.2 - 1.0) / np.sqrt(500), rel=0.2)
    # too small a tail: no estimate
    assert np.isnan(figures.pareto_mle([5.0], 1.0)[0])
    with pytest.raises(ValueError):
        figures.pareto_mle([1.0, 2.0], 0.0)


def test_alpha_table_discrete_correction_on_whole_particle_floes():
    # floes of whole particles: a discrete power law p(s) ~ s^-2.5 over s = 1, 2, ... particles
    # (scipy's zipf), areas s x 2.76 km^2.  The continuous MLE with its threshold at 0.99 k cells
    # treats the tail as if it started at k, not at k - 1/2, and is biased; the threshold at k - 1/2
    # cells (Clauset et al. 2009, eq. 3.7) is within a few standard errors for k >= 5.
    from scipy import stats

    alpha, cell = 2.5, 2.76
    s = stats.zipf(alpha).rvs(size=400_000, random_state=np.random.default_rng(3))
    areas = cell * s[s >= 2].astype(np.float64)
    rows = {r["xmin_particles"]: r for r in figures.alpha_table(areas, cell, (5, 10))}
    for k, r in rows.items():
        assert r["n"] == int(np.sum(s >= k))
        assert abs(r["alpha_discrete"] - alpha) < 4 * r["se"], (k, r)
    assert rows[5]["alpha"] - alpha > 8 * rows[5]["se"], rows[5]  # the uncorrected estimate is biased high
    # "without the largest floe" is the same estimator on all but the largest area
    ref = figures.pareto_mle(np.sort(areas)[:-1], 0.99 * 5 * cell)
    assert (rows[5]["alpha_no_largest"], rows[5]["se_no_largest"]) == pytest.approx(ref[:2], rel=1e-12)
    md = figures.alpha_table_markdown(list(rows.values())).splitlines()
    assert len(md) == 4 and md[2].startswith("| 5 | ")


def _toy_scene():
    """Six particles: 0-3 free ice north of a gate along y = 0 (a = (-10, 0) km -> b = (10, 0) km,
    downstream to the south), 4 a fixed coast particle, 5 free ice already south of the gate."""
    x_ref = np.array([[-5e3, 2e3], [0.0, 3e3], [5e3, 1e3], [8e3, 4e3], [-9e3, 1e3], [2e3, -5e3]])
    return SimpleNamespace(x_ref=x_ref, area=np.array([1.0e6, 2.0e6, 3.0e6, 4.0e6, 5.0e6, 6.0e6]),
                           active=np.ones(6, bool), fixed=np.array([False] * 4 + [True, False]))


def test_export_through_a_gate_is_the_mass_of_the_ice_moved_across():
    sc = _toy_scene()
    gate = {"a": (-10e3, 0.0), "b": (10e3, 0.0), "y_max": None}
    assert snapshots.gate_normal(gate["a"], gate["b"]) == pytest.approx([0.0, -1.0])
    rho_h = 900.0 * 1.0
    pos = sc.x_ref.copy()
    assert snapshots.exported_mass(sc, pos, rho_h, gate) == 0.0  # particle 5 started south: not export
    pos[1] = (0.0, -2e3)  # 2 km^2 across
    pos[2] = (5e3, -0.5e3)  # 3 km^2 across
    pos[3] = (8e3, 0.5e3)  # moved south but still north of the gate
    pos[4] = (-9e3, -1e3)  # a fixed particle never counts
    assert snapshots.exported_mass(sc, pos, rho_h, gate) == pytest.approx(rho_h * 5.0e6, rel=1e-15)
    # frames [T, N, 2] give one value per frame; the same as diagnostics.exported_area's net area
    # here (no ice of the first frame downstream moves), times rho h
    from seaice_jax.diagnostics import exported_area

    both = np.stack([sc.x_ref, pos])
    m = snapshots.exported_mass(sc, both, rho_h, gate)
    assert m == pytest.approx([0.0, rho_h * 5.0e6])
    assert rho_h * exported_area(sc, both, gate["a"], snapshots.gate_normal(gate["a"], gate["b"]))[-1] == \
        pytest.approx(m[-1])
    # the y_max bound: ice that crosses the line's extension north of y_max is not export
    tilted = {"a": (-10e3, 0.0), "b": (10e3, -10e3), "y_max": 0.0}  # line y = -x/2 - 5 km; south-west side
    pos2 = sc.x_ref.copy()
    pos2[0] = (-30e3, 8e3)  # across the extended line (y < -x/2 - 5 km) but north of y_max = 0
    pos2[1] = (0.0, -8e3)  # across the gate itself
    assert snapshots.exported(sc, pos2, tilted).tolist() == [False, True, False, False, False, False]
    assert snapshots.exported_mass(sc, pos2, rho_h, tilted) == pytest.approx(rho_h * 2.0e6)


def test_the_nares_gate_geometry():
    # the gate's documented geometry: normal towards Smith Sound within 5 deg of the wind (-122.8 deg)
    n = snapshots.gate_normal(snapshots.GATE["a"], snapshots.GATE["b"])
    assert np.degrees(np.arctan2(n[1], n[0])) == pytest.approx(-125.4, abs=0.1)
    # Smith Sound (south of the gate); the basin north of it; the strait west of the island (beyond the
    # line, south of A: counts); a western inlet of Kane Basin beyond the line's extension but north of A
    pts = np.array([[60e3, 5e3], [60e3, 25e3], [20e3, 30e3], [5e3, 50e3]])
    assert snapshots.downstream(pts).tolist() == [True, False, True, False]


def test_snapshot_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    n, nb = 37, 101  # a bond count that is not a multiple of 8: packbits pads
    bonds = rng.random(nb) < 0.6
    pos = rng.normal(1e5, 3e4, (n, 2))
    theta = rng.normal(0, 1, n)
    labels = rng.integers(-1, 20, n)
    p = snapshots.write_snapshot(tmp_path / "nares_36h.npz", time_s=36 * 3600.0, positions=pos, theta=theta,
                                 bond_intact=bonds, labels=labels, fingerprint="abc", c_min=40e3, c_max=56e3,
                                 rho_h=900.0, source="part.nc")
    s = snapshots.read_snapshot(p)
    assert s["bond_intact"].dtype == bool and s["bond_intact"].shape == (nb,)
    assert np.array_equal(s["bond_intact"], bonds)
    assert np.array_equal(s["floe_labels"], labels)
    assert np.array_equal(s["positions"], pos.astype(np.float32).astype(np.float64))
    assert np.max(np.abs(s["positions"] - pos)) < 0.02  # float32: centimetres at 100 km
    assert np.array_equal(s["theta"], theta.astype(np.float32))
    assert (s["time_s"], s["c_min"], s["c_max"], s["rho_h"], s["fingerprint"], s["source"]) == \
        (36 * 3600.0, 40e3, 56e3, 900.0, "abc", "part.nc")
    assert snapshots.snapshot_name(36) == "nares_36h.npz"


def test_scene_npz_round_trip_keeps_polygons_and_topology(tmp_path):
    from seaice_jax.diagnostics import damage, floe_labels

    # three squares in a row, the first fixed; bonds 0-1, 1-2 and a padding bond
    sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) * 500.0
    tri = np.array([[-1, -1], [1, -1], [0, 1], [0, 1]], float) * 500.0  # 3 real vertices, padded
    sc = SimpleNamespace(x_ref=np.array([[0.0, 0.0], [1e3, 0.0], [2e3, 0.0]]), area=np.array([1e6, 1e6, 5e5]),
                         active=np.ones(3, bool), fixed=np.array([True, False, False]),
                         n_vertices=np.array([4, 4, 3]), vertices=np.stack([sq, sq, tri]),
                         bond_i=np.array([0, 1, 0]), bond_j=np.array([1, 2, 0]), bond_active=np.array([True, True, False]))
    p = snapshots.write_scene_npz(tmp_path / "scene.npz", sc, name="toy")
    r = snapshots.read_scene_npz(p)
    assert r.fingerprint == snapshots.scene_fingerprint(sc) and r.name == "toy"
    assert np.array_equal(r.vertices, sc.vertices.astype(np.float32))  # padding repeats the last vertex
    for k in ("x_ref", "area", "active", "fixed", "n_vertices", "bond_i", "bond_j", "bond_active"):
        assert np.array_equal(getattr(r, k), getattr(sc, k)), k
    intact = np.array([True, False, True])
    assert np.array_equal(damage(r, intact), [0, 1, 1])
    assert floe_labels(r, intact, include_fixed=False)[0] == 2


# ------------------------------------------------------------------ the paper's statements (paper_checks.py)
paper_checks = _load("paper_checks")
SNAPSHOTS = NARES / "snapshots"


def _state(scene, positions, bond_intact, t_h=48.0):
    labels = snapshots.floe_stats(scene, bond_intact)["labels"]
    return {"time_s": t_h * 3600.0, "positions": positions, "bond_intact": bond_intact, "floe_labels": labels,
            "rho_h": 900.0, "c_min": 40e3, "c_max": 56e3}


@pytest.fixture(scope="module")
def nares_scene():
    return snapshots.read_scene_npz(SNAPSHOTS / snapshots.SCENE_NPZ)


def test_paper_checks_at_rest_and_intact(nares_scene):
    """The scene at t = 0, every bond intact: the inlets and Kennedy Channel are landfast, no crack
    separates the constriction from the basin, nothing has crossed the gate."""
    sc = nares_scene
    snap = _state(sc, np.asarray(sc.x_ref, np.float64), np.asarray(sc.bond_active, bool))
    res = paper_checks.check_snapshot(sc, snap, {"frames": []}, snapshots.GATE)
    inlets, kennedy, crack, exit_ = res["statements"]
    assert inlets["holds"] and all(v["fraction_landfast"] == 1.0 for v in inlets["inlets"].values())
    assert all(v["particles"] >= 10 for v in inlets["inlets"].values())  # every box holds an inlet's ice
    assert kennedy["holds"] and kennedy["particles"] > 500
    assert not crack["holds"] and crack["constriction_particles"] > 0
    assert crack["constriction_particles_tied_to_basin"] == crack["constriction_particles"]
    assert not exit_["holds"] and exit_["exported_mass_kg"] == 0.0 and exit_["exported_particles"] == 0


def test_paper_checks_see_a_moved_inlet_and_a_cut(nares_scene):
    """One inlet's ice moved 150 m: that inlet alone fails the landfast test.  Every bond broken: no floe
    reaches from the constriction to the basin, so the crack test holds."""
    sc = nares_scene
    x = np.asarray(sc.x_ref, np.float64).copy()
    name = "western inlet at y = 95 km"
    box = paper_checks._free(sc) & paper_checks._box(x, paper_checks.INLETS[name])
    x[box, 0] += 150.0
    snap = _state(sc, x, np.zeros(len(sc.bond_active), bool))
    inlets, kennedy, crack, _ = paper_checks.check_snapshot(sc, snap, {"frames": []}, snapshots.GATE)["statements"]
    assert not inlets["holds"] and inlets["inlets"][name]["fraction_landfast"] == 0.0
    assert all(v["fraction_landfast"] == 1.0 for k, v in inlets["inlets"].items() if k != name)
    assert kennedy["holds"]
    assert crack["holds"] and crack["constriction_particles_tied_to_basin"] == 0
    assert inlets["inlets"][name]["stayed_median_distance_to_mouth_m"] is None  # every particle moved


def test_mouth_distance_says_where_in_an_inlet_the_ice_moved(nares_scene):
    """Move the half of an inlet's ice nearest the basin: the moved particles' median distance to the
    mouth is below the stayed ones', and both lie within the inlet's depth (the farthest particle)."""
    from scipy.spatial import cKDTree

    sc = nares_scene
    x_ref = np.asarray(sc.x_ref, np.float64)
    free = paper_checks._free(sc)
    box = free & paper_checks._box(x_ref, paper_checks.INLETS["western inlet at y = 58 km"])
    d_mouth = np.full(len(x_ref), np.inf)
    d_mouth[box] = cKDTree(x_ref[free & ~box]).query(x_ref[box])[0]
    outer = box & (d_mouth <= np.median(d_mouth[box]))
    x = x_ref.copy()
    x[outer, 1] -= 500.0
    r = paper_checks.mouth_distance(sc, _state(sc, x, np.asarray(sc.bond_active, bool)), box)
    assert r["moved_median_distance_to_mouth_m"] == pytest.approx(np.median(d_mouth[outer]), rel=1e-12)
    assert r["stayed_median_distance_to_mouth_m"] == pytest.approx(np.median(d_mouth[box & ~outer]), rel=1e-12)
    assert r["moved_median_distance_to_mouth_m"] < r["stayed_median_distance_to_mouth_m"] <= r["inlet_depth_m"]
    assert r["inlet_depth_m"] == pytest.approx(d_mouth[box].max(), rel=1e-12)
    assert r["mouth_particles"] > 0 and r["mouth_median_displacement_m"] == 0.0  # the basin ice did not move
    # now the ice outside the inlet moves 2 km, the inlet's own ice stays: the mouth's ice says 2 km
    x = x_ref.copy()
    x[free & ~box, 0] += 2e3
    r = paper_checks.mouth_distance(sc, _state(sc, x, np.asarray(sc.bond_active, bool)), box)
    assert r["mouth_median_displacement_m"] == pytest.approx(2e3, rel=1e-12)
    assert r["moved_median_distance_to_mouth_m"] is None


def test_paper_checks_on_the_committed_snapshots(tmp_path):
    """The script on the committed snapshots: one run, every snapshot checked, the cohesion statement
    not evaluated with one cohesion range, the JSON and the figure written where asked."""
    out = tmp_path / "results.json"
    paper_checks.main(["--out", str(out)])
    import json

    res = json.loads(out.read_text())
    (run,) = res["runs"]
    assert (run["c_min_kPa"], run["c_max_kPa"]) == (40.0, 56.0)
    assert [c["time_h"] for c in run["checks"]] == pytest.approx([s["time_h"] for s in run["at"]])
    assert res["cohesion"]["evaluated"] is False and res["cohesion"]["holds"] is None
    assert run["latest"]["exported_mass_kg"]["24h"] > 0
    assert (tmp_path / "nares_checks.png").stat().st_size > 10_000


# ------------------------------------------------------------------ across cohesion ranges (issue 12)
def _run_at(c_min, rows):
    """A run record as paper_checks.evaluate makes it: snapshot summaries at the given hours."""
    return {"c_min_kPa": c_min, "c_max_kPa": c_min + 16.0,
            "at": [{"time_h": h, "single_particle_floes": n} for h, n, _ in rows]}


def _table(rows):
    return {"frames": [{"time_h": h, "exported_mass_kg": m} for h, _, m in rows]}


def test_cohesion_comparison_uses_the_latest_shared_time():
    """Ranges standing at different hours are compared at the latest hour all have (24 h here, not
    the 40 kPa run's 72 h, where it would compare against nothing); more crushed ice and more export
    at lower cohesion holds, and one reversal of either makes it fail."""
    weak = [(24.0, 300, 5e11)]
    mid = [(24.0, 200, 3e11), (72.0, 900, 9e12)]
    strong = [(24.0, 100, 1e11)]
    runs = [_run_at(48, strong), _run_at(32, weak), _run_at(40, mid)]
    tables = [_table(strong), _table(weak), _table(mid)]
    res = paper_checks.cohesion_comparison(runs, tables)
    assert res["evaluated"] and res["time_h"] == 24.0 and res["holds"] is True
    assert res["c_kPa"] == [[32, 48], [40, 56], [48, 64]]
    assert res["single_particle_floes"] == [300, 200, 100] and res["exported_mass_kg"] == [5e11, 3e11, 1e11]
    # the strong run exports more than the middle one: no longer holds, and says which part failed
    tables[0] = _table([(24.0, 100, 4e11)])
    res = paper_checks.cohesion_comparison(runs, tables)
    assert res["holds"] is False and res["more_small_floes"] is True and res["more_export"] is False
    # no shared snapshot time: not evaluated
    runs[0] = _run_at(48, [(36.0, 100, 1e11)])
    res = paper_checks.cohesion_comparison(runs, tables)
    assert res["evaluated"] is False and res["holds"] is None


def test_range_figures_from_two_ranges(tmp_path):
    """figures.py --compare: a second 'range' made from the committed 24 h snapshot with its cohesion
    relabelled and half of its intact bonds broken at random; the ranges sort by c_min, share 24 h only, and
    the crushed-ice count printed for the weaker range is the one its labels give."""
    import json
    import shutil

    other = tmp_path / "snapshots_c32-48"
    other.mkdir()
    shutil.copy(SNAPSHOTS / snapshots.SCENE_NPZ, other / snapshots.SCENE_NPZ)
    sc = snapshots.read_scene_npz(SNAPSHOTS / snapshots.SCENE_NPZ)
    s24 = snapshots.read_snapshot(SNAPSHOTS / "nares_24h.npz")
    rng = np.random.default_rng(0)
    b = s24["bond_intact"] & ~(rng.random(s24["bond_intact"].size) < 0.5)
    st = snapshots.floe_stats(sc, b)
    snapshots.write_snapshot(other / "nares_24h.npz", time_s=s24["time_s"], positions=s24["positions"],
                             theta=s24["theta"], bond_intact=b, labels=st["labels"], fingerprint=sc.fingerprint,
                             c_min=32e3, c_max=48e3, rho_h=s24["rho_h"])
    table = json.loads((SNAPSHOTS / snapshots.FRAMES_JSON).read_text())
    table["frames"] = [r for r in table["frames"] if r["time_h"] <= 24.0]
    (other / snapshots.FRAMES_JSON).write_text(json.dumps(table))
    runs = figures.load_ranges([SNAPSHOTS, other])
    assert [r[1][-1]["c_min"] for r in runs] == [32e3, 40e3]
    assert figures.common_time(runs) == pytest.approx(24 * 3600.0)
    out = tmp_path / "figs"
    figures.main(["--compare", str(other), "--out", str(out)])
    for name in figures.RANGE_FIGURES:
        assert (out / name).stat().st_size > 10_000, name
    _, fits = figures.fig7d_ranges(runs, out / "again.png")
    (snap_weak, fit_weak), (_, fit_mid) = fits
    assert fit_weak["areas_single"].size == st["single_particle_floes"]
    assert fit_weak["areas_single"].size > fit_mid["areas_single"].size  # more bonds broken, more singles


def test_snapshots_compare_two_resolutions_at_the_hours_both_have(tmp_path):
    """Two snapshot folders of the same box at two resolutions (1 km and 0.5 km squares), each with
    one straight crack across it at y = 1 km at 24 h; the coarse one also has a 36 h snapshot with
    no match: one row, at 24 h, 3 km of crack in both, and the scenes' total bond lengths
    (7 x 1 km, 38 x 0.5 km).  On the fine scene the ice left of x = 1 km has moved 200 m: in an
    inlet box over the lower half, 4 of its 12 particles moved more than 100 m (none of the coarse
    scene's 3, which did not move)."""
    import seaice_jax as sj

    def folder(name, size, hours):
        n_x, n_y = int(3000 / size), int(2000 / size)
        polys = [np.array([[i, j], [i + 1, j], [i + 1, j + 1], [i, j + 1]], float) * size
                 for j in range(n_y) for i in range(n_x)]
        g = sj.scene_from_polygons(polys).to_numpy()
        d = tmp_path / name
        snapshots.write_scene_npz(d / snapshots.SCENE_NPZ, g)
        x, bi, bj = np.asarray(g.x_ref), np.asarray(g.bond_i), np.asarray(g.bond_j)
        intact = np.asarray(g.bond_active) & ((x[bi, 1] < 1000.0) == (x[bj, 1] < 1000.0))
        (d / snapshots.FRAMES_JSON).write_text('{"frames": []}')
        moved = x + np.where(x[:, :1] < 1000.0, 200.0, 0.0) * (size == 500.0)
        for h in hours:
            snapshots.write_snapshot(d / snapshots.snapshot_name(h), time_s=h * 3600.0, positions=moved,
                                     theta=np.zeros(len(x)), bond_intact=intact, labels=np.zeros(len(x), int),
                                     fingerprint=snapshots.scene_fingerprint(g))
        return d

    fine, coarse = folder("fine", 500.0, [24]), folder("coarse", 1000.0, [24, 36])
    r = paper_checks.compare_snapshots(fine, coarse, inlets={"lower half": (0, 3, 0, 1)})
    assert r["inlets_fraction_landfast"] == [{"time_h": 24.0, "12753": {"lower half": pytest.approx(8 / 12)},
                                              "8691": {"lower half": 1.0}}]
    assert r["total_bond_length_km"] == {"12753": pytest.approx(19.0), "8691": pytest.approx(7.0)}
    assert [row["time_h"] for row in r["crack_length_km"]] == [24.0]
    assert r["crack_length_km"][0]["12753"] == pytest.approx(3.0) == r["crack_length_km"][0]["8691"]
    (s24,) = r["snapshots_12753"]  # the fine folder's one snapshot, summarised as the ranges are
    assert (s24["time_h"], s24["broken_bonds"], s24["floes"]) == (24.0, 6, 2)
    (p24,) = r["power_law_same_cut"]  # the coarse cut: 5 of its 1 km^2 particles less 1 %; no floe above it
    assert p24["xmin_km2"] == pytest.approx(0.99 * 5.0) and (p24["12753"]["n"], p24["8691"]["n"]) == (0, 0)
    (c24,) = r["floe_classes"]  # two 3 km^2 floes in both, below the default 10 km^2
    for side in ("12753", "8691"):
        assert (c24[side]["floes_at_least_min"], c24[side]["smaller_floes"]) == (0, 2)
        assert c24[side]["smaller_floes_area_km2"] == pytest.approx(6.0)
    assert paper_checks.compare_snapshots(tmp_path / "none", coarse) == {}


def test_resolution_figure_draws_the_numbers_of_results_json(tmp_path):
    """figures.py --resolution on the committed folders of both runs: the crack lengths it marks at the
    shared snapshots and its floe counts at the latest one are those paper_checks writes into
    results.json (resolution_check), and the hourly estimate (broken bonds x mean bond length) lies
    within 10 % of the crack length at each snapshot (the broken bonds are a sample of all bonds, not
    biased to long or short ones)."""
    res = paper_checks.RESOLUTION_DIR
    if not list(res.glob("nares_*h.npz")):
        pytest.skip("no committed snapshot of the resolution run")
    drawn = figures.fig_resolution(res, SNAPSHOTS, paper_checks.HERE / "nares_run_summary.json",
                                   tmp_path / "res.png")
    assert (tmp_path / "res.png").stat().st_size > 10_000
    r = paper_checks.compare_snapshots(res, SNAPSHOTS)
    fine, coarse = sorted(drawn, key=lambda k: -drawn[k]["floes"])  # the finer scene has more floes
    for name, key in ((fine, "12753"), (coarse, "8691")):
        marks = dict(drawn[name]["cracks_km"])
        for row in r["crack_length_km"]:
            assert marks[row["time_h"]] == pytest.approx(row[key], rel=1e-12)
        last = r["floe_classes"][-1][key]
        assert (drawn[name]["floes"], drawn[name]["floes_at_least_min"]) == (last["floes"], last["floes_at_least_min"])
    table = {round(f["time_h"]): f for f in figures.load(res)[2]["frames"]}
    mean_km = r["total_bond_length_km"]["12753"] / table[24]["broken_bonds"] * table[24]["broken_fraction"]
    for row in r["crack_length_km"]:
        assert table[round(row["time_h"])]["broken_bonds"] * mean_km == pytest.approx(row["12753"], rel=0.10)


def test_floe_classes_split_the_floes_at_an_area():
    """0.5 km squares over a 3 x 2 km box, cut at y = 1 km, with the corner square at the origin cut
    free as well: floes of 0.25, 2.75 and 3 km^2.  Split at 2.9 km^2: one floe at or above it (3 km^2),
    two below it (3 km^2 in all), one of them a single particle of 0.25 km^2."""
    import seaice_jax as sj

    polys = [np.array([[i, j], [i + 1, j], [i + 1, j + 1], [i, j + 1]], float) * 500.0
             for j in range(4) for i in range(6)]
    g = sj.scene_from_polygons(polys).to_numpy()
    x, bi, bj = np.asarray(g.x_ref), np.asarray(g.bond_i), np.asarray(g.bond_j)
    intact = np.asarray(g.bond_active) & ((x[bi, 1] < 1000.0) == (x[bj, 1] < 1000.0)) & (bi != 0) & (bj != 0)
    c = paper_checks.floe_classes(g, intact, min_km2=2.9)
    assert (c["floes"], c["floes_at_least_min"], c["smaller_floes"], c["single_particle_floes"]) == (3, 1, 2, 1)
    assert c["area_at_least_min_km2"] == pytest.approx(3.0)
    assert c["smaller_floes_area_km2"] == pytest.approx(3.0)
    assert c["single_particle_area_km2"] == pytest.approx(0.25)


def test_coast_anchoring_splits_an_inlets_outline():
    """A row of 1 km squares, x = 0..5 km, with a second row above x = 1..3 km: the inlet is the two
    squares at x = 1..3 km of the bottom row.  The square at x = 0..1 km is coast (fixed), those of
    the top row and the one at x = 3..4 km are free ice outside the inlet, the one at x = 4..5 km is
    ice too (a pentagon, so that the squares' vertex arrays are padded).  The inlet's outline is 6 km (two squares, 8 km of edges, less their shared 1 km twice):
    1 km faces the coast, 3 km free ice (2 km above, 1 km at x = 3 km), 2 km nothing (below).  One of
    its two particles touches the coast.  With the top row removed from the bonds (``bonds``
    explicit), those 2 km count as open water: a contact without a bond does not hold the ice."""
    import seaice_jax as sj

    sq = lambda i, j: np.array([[i, j], [i + 1, j], [i + 1, j + 1], [i, j + 1]], float) * 1000.0
    pentagon = np.array([[4, 0], [5, 0], [5.5, 0.5], [5, 1], [4, 1]], float) * 1000.0  # pads the squares
    polys = [sq(i, 0) for i in range(4)] + [pentagon, sq(1, 1), sq(2, 1)]
    fixed = [True] + [False] * 6
    g = sj.scene_from_polygons(polys, fixed=fixed).to_numpy()
    mask = np.zeros(7, bool)
    mask[[1, 2]] = True
    a = paper_checks.coast_anchoring(g, mask)
    assert a["outline_km"] == pytest.approx(6.0)
    assert (a["coast_share"], a["mouth_share"], a["open_share"]) == pytest.approx((1 / 6, 3 / 6, 2 / 6))
    assert a["mouth_km"] == pytest.approx(3.0)
    assert a["coast_bonded_particles"] == pytest.approx(0.5)
    bottom = [(0, 1), (1, 2), (2, 3), (3, 4), (5, 6)]
    g2 = sj.scene_from_polygons(polys, fixed=fixed, bonds=bottom).to_numpy()
    b = paper_checks.coast_anchoring(g2, mask)
    assert (b["coast_share"], b["mouth_share"], b["open_share"]) == pytest.approx((1 / 6, 1 / 6, 4 / 6))


def test_resolution_check_compares_the_two_runs_at_shared_hours(tmp_path):
    """The 12,753-particle run's progress against the 8,691-particle one: the hours both have
    (every third), the reference's broken fraction from its per-hour summary over its bond count
    (taken from its frame table), the floe-table fields only where that table has the hour, and the
    first hour with a broken bond in each (the reference's counted only up to the new run's end)."""
    import json

    def frame(h, broken, fraction=None, **kw):
        return {"time_h": float(h), "broken_bonds": broken, "floes": 1 + broken, **(
            {} if fraction is None else {"broken_fraction": fraction, "single_particle_floes": broken,
                                         "largest_floe_area_km2": 100.0 - h, "exported_mass_kg": 0.0}), **kw}

    res, ref = tmp_path / "res", tmp_path / "ref"
    res.mkdir(), ref.mkdir()
    (res / "nares_frames.json").write_text(json.dumps({"frames": [
        frame(h, 0 if h < 4 else 20 * h, 0.0 if h < 4 else 20 * h / 2000) for h in range(8)]}))
    (ref / "nares_frames.json").write_text(json.dumps({"frames": [frame(6, 10, 0.01), frame(9, 30, 0.03)]}))
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps({"frames": [frame(h, 0 if h < 5 else 10 * (h - 5)) for h in range(12)]}))
    r = paper_checks.resolution_check(res_dir=res, ref_dir=ref, ref_summary=summary)
    assert r["run"] == "in progress" and r["to_h"] == 7.0
    assert r["first_break_h"] == {"12753": 4.0, "8691": 6.0}  # the summary's 5 h frame has 0 broken bonds
    assert [a["time_h"] for a in r["at"]] == [3.0, 6.0]
    six = r["at"][1]
    assert six["12753"]["broken_fraction"] == pytest.approx(120 / 2000)
    assert six["8691"]["broken_fraction"] == pytest.approx(10 / 1000)  # 1,000 bonds: 10 broken = 0.01
    assert "exported_mass_kg" in six["8691"] and "exported_mass_kg" not in r["at"][0]["8691"]
    assert paper_checks.resolution_check(res_dir=tmp_path / "none")["run"] is False
