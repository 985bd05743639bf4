"""float32 bond geometry far from the origin (docs/model.md 10.4: 'Bond geometry in float32')."""

import jax.numpy as jnp
import numpy as np
import pytest

import seaice_jax as sj
from seaice_jax import bonds
from seaice_jax.step import make_context
from _builders import square


@pytest.mark.parametrize("x0", [0.0, 1e5, 1e6])
def test_float32_axial_force_independent_of_position(x0):
    a = 2000.0
    scene = sj.scene_from_polygons([square(x0, x0, a), square(x0 + a, x0, a)], bonds=[(0, 1)])
    strain = 1e-6
    u = np.array([[0.0, 0.0], [strain * a, 0.0]])
    out = {}
    for dt in (jnp.float64, jnp.float32):
        sc = scene.astype(dt)
        cfg = sj.Config.for_scene(scene, None, precision="float64" if dt == jnp.float64 else "float32")
        ctx = make_context(cfg, sj.Params().astype(dt), sc, sj.Forcing().astype(dt))
        L = bonds.beam_loads(ctx.beam, sc, jnp.asarray(u, dt), jnp.zeros(2, dt), jnp.zeros((2, 2), dt), jnp.zeros(2, dt))
        out[dt] = float(L["axial"][0])
    rel = abs(out[jnp.float32] - out[jnp.float64]) / abs(out[jnp.float64])
    print(f"x0 = {x0:g} m: float32 axial force relative error {rel:.2e}")
    # measured 1.0e-7 at every x0: float32 round-off of the force itself.  Absolute float32
    # coordinates would give ~0.06 m / 2000 m = 3e-5 strain of error at 1e6 m (30x the signal), and
    # |d| - L0 in float32 loses eps L0 = 1e-4 m, i.e. 2% of this strain, even at the origin.
    assert rel < 1e-6


@pytest.mark.slow  # 30-66 s, two contact compiles in float32; test_float32_axial_force_independent_of_position stays (issue 15 item 3: the default run was 10 min 28 s alone at 82b5016)
@pytest.mark.parametrize("x0", [0.0, 987654.321])
def test_float32_touching_floes_far_from_the_origin(x0):
    """Two unbonded floes that share an edge exactly (as neighbours of a tessellation do once their
    bond breaks), float32, ~1000 km from the origin: no spurious contact force.  The pair offset
    uses the float32 low part of the reference positions (``Scene.x_ref_lo``); without it the two
    rounded positions (float32 spacing 0.0625 m at 1e6 m) overlap by 2.2 cm over 2 km here, and the
    contact force pushes the floes apart (measured with the low part switched off: 2.1e-3 m/s after
    600 s; with it: 0, as at the origin)."""
    a = 1999.96  # float32 rounding of the two centroids at x0 = 987654.321 shortens their distance by 2.2 cm
    if x0:
        assert float(np.float32(x0 + a)) - float(np.float32(x0)) < a - 0.02  # the case is a real one
    polys = [square(x0, x0, a), square(x0 + a, x0, a)]
    scene = sj.scene_from_polygons(polys, bonds="none")
    cfg = sj.Config.for_scene(scene, sj.Forcing(), precision="float32", contact=True, contact_capacity=4,
                              contact_scan_capacity=16, contact_narrow_capacity=4, contact_skin=400.0)
    tr = sj.run(scene, sj.Params(), sj.Forcing(), duration=600.0, config=cfg, progress=False)
    speed = float(np.abs(tr.velocities[-1]).max())
    print(f"x0 = {x0:g} m: float32 speed of touching floes after 600 s {speed:.2e} m/s")
    assert speed < 1e-6
