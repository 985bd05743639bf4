"""Model only what the scene requires (issue 2, item 7): a term that is off is not traced.

The evidence is the lowered XLA program itself: every term runs under a ``jax.named_scope``,
and ``rollout.traced_terms`` lists the scopes present in the program's debug locations.
"""


import seaice_jax as sj
from seaice_jax.rollout import traced_terms
from _builders import square


def test_scene_without_bonds_traces_no_bond_code():
    polys = [square(0, 0, 1000.0), square(3000, 0, 1000.0)]
    scene = sj.scene_from_polygons(polys, bonds="none")
    forcing = sj.Forcing(wind=sj.forcing.constant(10.0, 0.0))
    cfg = sj.Config.for_scene(scene, forcing, contact=False)
    assert not cfg.bonds
    terms = traced_terms(cfg, sj.Params(), scene, forcing)
    assert "bond_forces" not in terms and "wind_drag" in terms and "ocean_drag" in terms


def test_scene_without_wind_traces_no_wind_code():
    scene = sj.sheet(nx=4, ny=3, wall="east")
    cfg = sj.Config.for_scene(scene, sj.Forcing())
    assert not cfg.wind
    terms = traced_terms(cfg, sj.Params(), scene, sj.Forcing())
    assert "wind_drag" not in terms and "bond_forces" in terms


def test_full_scene_traces_its_terms_and_the_switches_remove_them():
    scene = sj.sheet(nx=4, ny=3, wall="east")
    forcing = sj.Forcing(wind=sj.forcing.ramp(22.0, 0.0))
    cfg = sj.Config.for_scene(scene, forcing)
    assert {"bond_forces", "wind_drag", "ocean_drag", "spin_drag"} <= traced_terms(cfg, sj.Params(), scene, forcing)
    off = cfg.replace(spin_drag=False, ocean_drag=False)
    t_off = traced_terms(off, sj.Params(), scene, forcing)
    assert "spin_drag" not in t_off and "ocean_drag" not in t_off
    # the choice is printed and written into the output attributes
    assert "spin drag" in cfg.describe() and "spin drag" not in off.describe()


def test_choice_is_written_into_the_output(tmp_path):
    scene = sj.sheet(nx=4, ny=3, wall="east")
    forcing = sj.Forcing(wind=sj.forcing.constant(5.0, 0.0))
    sj.run(scene, sj.Params(), forcing, duration=600.0, out=tmp_path / "r.nc", progress=False)
    attrs = sj.read_trajectory(tmp_path / "r.nc").stats["attributes"]
    assert "beam bonds" in attrs["physics"] and "wind drag" in attrs["physics"]
    assert '"bonds": true' in attrs["config_json"]
