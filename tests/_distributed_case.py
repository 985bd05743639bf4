"""The ensemble of tests/test_distributed.py, built the same way in the test and in its workers:
a small sheet against a wall that tears off it under a ramped wind (fracture on, no contact, so the
program compiles in seconds), two members with different cohesion ranges."""

import seaice_jax as sj


def case():
    scene = sj.sheet(5, 4, spacing=2000.0, wall="east")
    forcing = sj.Forcing(wind=sj.forcing.ramp(-30.0, 5.0, 300.0))
    config = sj.Config.for_scene(scene, forcing).replace(fracture=True, contact=False, frames_per_chunk=2)
    members = [sj.Params(c_min=4e3, c_max=8e3), sj.Params(c_min=2e3, c_max=3e3)]
    kw = dict(duration=600.0, dt=0.25, output_interval=150.0, config=config)
    return scene, members, forcing, kw
