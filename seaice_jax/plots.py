"""Figures (matplotlib; the optional ``plot`` extra).  Every figure of the package is drawn here.

* :func:`particles` -- the polygons of one frame, coloured by a per-particle field;
* :func:`frame_figure` -- speed, damage and principal stress panels of one output frame;
* ``seaice-jax plot RUN.nc`` -- the same from the command line;
* :func:`figure_png` -- the Figure-2-like PNG of a scene build (image, mask, power diagram,
  particles; ``seaice-jax init --figure``, :func:`seaice_jax.scene.pipeline.build_scene_from_image`);
* :func:`stress_strain_figure` -- the calibration's verification runs (``seaice-jax calibrate``).

matplotlib is imported inside the figure functions: it is an optional extra, so the rest of the
package (which imports this module) works without it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .geometry import signed_area
from .io import atomic_path


def _mpl():
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
        from matplotlib.collections import PolyCollection
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("plotting needs matplotlib: pip install 'seaice-jax[plot]'") from e
    return plt, PolyCollection


def world_polygons(scene, positions, angles):
    """Polygons ``[N_active][V_k, 2]`` [m] of the real particles at the given positions / angles."""
    s = scene.to_numpy()
    out = []
    for k in np.flatnonzero(np.asarray(s.active)):
        m = int(s.n_vertices[k])
        c, sn = np.cos(angles[k]), np.sin(angles[k])
        v = s.vertices[k, :m]
        rot = np.stack([c * v[:, 0] - sn * v[:, 1], sn * v[:, 0] + c * v[:, 1]], axis=1)
        out.append(rot + positions[k])
    return out


def particles(ax, scene, positions, angles, values=None, *, cmap="viridis", vmin=None, vmax=None,
              fixed_color="0.55", km=True, edgecolor="k", linewidth=0.1):
    """Draw the particles of one frame on ``ax`` coloured by ``values [N]`` (None: plain).

    Fixed (boundary) particles are drawn grey.  Returns the PolyCollection of the free particles.
    """
    _, PolyCollection = _mpl()
    s = scene.to_numpy()
    polys = world_polygons(s, positions, angles)
    act = np.flatnonzero(np.asarray(s.active))
    fixed = np.asarray(s.fixed)[act]
    scale = 1e-3 if km else 1.0
    polys = [p * scale for p in polys]
    ice = [p for p, f in zip(polys, fixed) if not f]
    coast = [p for p, f in zip(polys, fixed) if f]
    if coast:
        ax.add_collection(PolyCollection(coast, facecolors=fixed_color, edgecolors="none"))
    pc = PolyCollection(ice, edgecolors=edgecolor, linewidths=linewidth, cmap=cmap)
    if values is not None:
        pc.set_array(np.asarray(values)[act][~fixed])
        pc.set_clim(vmin, vmax)
    else:
        pc.set_facecolor("#cfe3f3")
    ax.add_collection(pc)
    allp = np.concatenate(polys)
    ax.set_xlim(allp[:, 0].min(), allp[:, 0].max())
    ax.set_ylim(allp[:, 1].min(), allp[:, 1].max())
    ax.set_aspect("equal")
    unit = "km" if km else "m"
    ax.set_xlabel(f"x [{unit}]")
    ax.set_ylabel(f"y [{unit}]")
    return pc


def frame_figure(traj, frame: int = -1, path: str | Path | None = None):
    """Speed, beam damage and (if present) principal stresses of one frame of a trajectory."""
    plt, _ = _mpl()
    fr = traj.frame(frame)
    disp = fr["positions"] - np.asarray(traj.scene.x_ref)
    panels = [("speed [m/s]", np.hypot(*fr["velocities"].T), "viridis"),
              ("displacement [m]", np.hypot(*disp.T), "cividis")]
    if "damage" in traj.diagnostics and np.any(fr["damage"] > 0):
        panels.append(("beam damage (broken bonds)", fr["damage"], "magma_r"))
    for name, label in (("sigma_1", "sigma_1 [kPa]"), ("sigma_2", "sigma_2 [kPa]")):
        if name in traj.diagnostics:
            panels.append((label, fr[name] / 1e3, "RdBu_r"))
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.2), squeeze=False)
    for ax, (label, vals, cmap) in zip(axes[0], panels):
        vmin = vmax = None
        if cmap == "RdBu_r":
            lim = float(np.nanmax(np.abs(vals))) or 1.0
            vmin, vmax = -lim, lim
        pc = particles(ax, traj.scene, fr["positions"], fr["angles"], vals, cmap=cmap, vmin=vmin, vmax=vmax)
        fig.colorbar(pc, ax=ax, label=label, shrink=0.8)
    fig.suptitle(f"t = {fr['time'] / 3600:.2f} h")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=130)
        plt.close(fig)
    return fig


def figure_png(path, q, cl: dict, *, image=None, ice=None, land=None, box=None, title: str = "",
               dpi: int = 110):
    """A Figure-2-like PNG: (a) image, (b) ice mask, (c) the whole diagram with the ice outline in
    red, (d) the final particles (ice coloured by area, boundary particles grey, bonds optional).

    ``q``: the :class:`seaice_jax.scene.quantize.Quantization` of the build; ``cl``: its
    classification (:func:`seaice_jax.scene.pipeline.particles_from_cells`).
    Written to a temporary file and renamed (never half-written).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    # the scene package imports this module (scene.pipeline re-exports figure_png): its helpers
    # are imported here, at call time, so that neither import order makes a cycle
    from .scene import image as _image
    from .scene.quantize import _shapely

    shapely = _shapely()
    box = q.density.box if box is None else box
    x0, y0, x1, y1 = box
    ext = [x0 / 1e3, x1 / 1e3, y0 / 1e3, y1 / 1e3]
    with_image = image is not None or ice is not None
    aspect = (y1 - y0) / max(x1 - x0, 1e-300)
    npan = 4 if with_image else 2
    fig, axs = plt.subplots(1, npan, figsize=(5 * npan, min(max(4.0 * aspect, 3.0), 9.0) + 1.6),
                            constrained_layout=True)
    if not with_image:
        axs = [None, None, *axs]
    ax = axs[0]
    if image is not None:
        im = np.asarray(image)
        if im.dtype == bool:
            ax.imshow(im, cmap="gray", extent=ext)
        else:
            g = _image._scale(_image.split_alpha(im)[0])
            ax.imshow(g if g.ndim == 3 else g, cmap=None if g.ndim == 3 else "gray", extent=ext,
                      vmin=0, vmax=1)
    if ax is not None:
        ax.set_title("(a) image")
    ax = axs[1]
    if ice is not None:
        rgb = np.zeros(ice.shape + (3,))
        rgb[ice] = (1.0, 1.0, 1.0)
        rgb[~ice] = (0.05, 0.15, 0.35)
        if land is not None:
            rgb[land] = (0.45, 0.35, 0.25)
        ax.imshow(rgb, extent=ext)
    if ax is not None:
        ax.set_title("(b) ice mask (white), water (blue), land (brown)")

    def outline(ax):
        for g in shapely.get_parts(q.density.domain):
            for ring in [g.exterior, *g.interiors]:
                c = np.asarray(ring.coords) / 1e3
                ax.plot(c[:, 0], c[:, 1], color="red", lw=0.6)

    ax = axs[2]
    allc = [c / 1e3 for c in q.cells if len(c) >= 3]
    ax.add_collection(PolyCollection(allc, facecolors="none", edgecolors="k", linewidths=0.2))
    outline(ax)
    lab = ("c", "d") if with_image else ("a", "b")
    what = "equal-ice-area" if q.info.get("targets") == "uniform" else "target-area"
    ax.set_title(f"({lab[0]}) power diagram, {len(q.cells)} {what} cells")
    ax = axs[3]
    polys = cl["polygons"]
    fixed = cl["fixed"]
    ice_polys = [p / 1e3 for p, f in zip(polys, fixed) if not f]
    fx_polys = [p / 1e3 for p, f in zip(polys, fixed) if f]
    areas = np.array([abs(signed_area(p)) for p, f in zip(polys, fixed) if not f]) / 1e6
    pc = PolyCollection(ice_polys, array=areas, cmap="viridis", edgecolors="k", linewidths=0.15)
    ax.add_collection(pc)
    if fx_polys:
        ax.add_collection(PolyCollection(fx_polys, facecolors="0.55", edgecolors="k", linewidths=0.15))
    fig.colorbar(pc, ax=ax, shrink=0.7, label="ice particle area [km$^2$]")
    ax.set_title(f"({lab[1]}) {len(ice_polys)} ice (colour) + {len(fx_polys)} boundary (grey) particles")
    axs = [a for a in axs if a is not None]
    for ax in axs:
        ax.set_xlim(ext[0], ext[1])
        ax.set_ylim(ext[2], ext[3])
        ax.set_aspect("equal")
        ax.set_xlabel("x [km]")
    axs[0].set_ylabel("y [km]")
    if title:
        fig.suptitle(title)
    path = Path(path)
    try:
        with atomic_path(path, ".png") as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)
    return path


def stress_strain_figure(runs: dict, path, *, targets=None, title: str = "", specimen=None):
    """Effective stress against nominal strain of the verification runs (one column per load),
    with the linear elastic solution, the predicted first failure, the measured peak and the
    target; with ``specimen``, a second row shows the specimen at the end of each run (broken bonds
    red, the first particle to fail ringed).  Written to ``path`` (PNG).

    ``runs``: load -> the dict of :func:`seaice_jax.calibrate.verify`; ``targets``: a
    :class:`seaice_jax.calibrate.Targets`; ``specimen``: a :class:`seaice_jax.calibrate.Specimen`.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection, PolyCollection

    loads_ = [k for k in ("tension", "compression") if k in runs]
    maps = specimen is not None and all("final_positions" in runs[k] for k in loads_)
    nrow = 2 if maps else 1
    fig, axs = plt.subplots(nrow, len(loads_), figsize=(5.8 * len(loads_), 4.2 + (5.6 if maps else 0)),
                            squeeze=False, gridspec_kw={"height_ratios": [1, 1.6] if maps else [1]})
    for col, load in enumerate(loads_):
        ax = axs[0, col]
        r = runs[load]
        eps = np.asarray(r["strain"]) * 1e3
        ax.plot(eps, np.asarray(r["stress"]) / 1e3, "k-", lw=1.2, label="full fracture run")
        E = r["modulus_predicted"]
        e_lin = np.array([0.0, r["predicted_strain"]])
        ax.plot(e_lin * 1e3, E * e_lin / 1e3, "b--", lw=1, label="linear elastic solve")
        ax.plot([r["predicted_strain"] * 1e3], [r["predicted_strength"] / 1e3], "bo",
                label=f"predicted first failure {r['predicted_strength'] / 1e3:.2f} kPa")
        ax.plot([r["strain_at_peak"] * 1e3], [r["peak_stress"] / 1e3], "rx", ms=9,
                label=f"measured peak {r['peak_stress'] / 1e3:.2f} kPa ({100 * r['gap']:+.2f} %)")
        key = "tensile_strength" if load == "tension" else "compressive_strength"
        tv = getattr(targets, key) if targets is not None else None
        if tv is not None:
            ax.axhline(tv / 1e3, color="g", ls=":", lw=1, label=f"target {tv / 1e3:.2f} kPa")
        ax.set_xlabel(f"nominal {load} strain [1e-3]")
        ax.set_ylabel(f"effective {load} stress [kPa]")
        ax.set_title(f"{load}, strain rate {r['strain_rate']:g}/s (run starts at {r['start_fraction']:g} x)",
                     fontsize=9)
        ax.set_xlim(0, None)
        ax.set_ylim(0, None)
        ax.legend(fontsize=7, loc="lower right")
        if maps:
            ax = axs[1, col]
            sc = specimen.scene.to_numpy()
            pos, th = np.asarray(r["final_positions"]), np.asarray(r["final_angles"])
            polys = []
            for k in range(sc.n_particles):
                if not sc.active[k]:
                    continue
                m = int(sc.n_vertices[k])
                c, s_ = math.cos(th[k]), math.sin(th[k])
                v = sc.vertices[k, :m] @ np.array([[c, s_], [-s_, c]])
                polys.append((v + pos[k]) / 1e3)
            colors = np.where(sc.fixed[sc.active], "0.55", "0.9")
            ax.add_collection(PolyCollection(polys, facecolors=colors, edgecolors="0.6", linewidths=0.1))
            br = sc.bond_active & ~np.asarray(r["final_bond_intact"])
            seg = np.stack([pos[sc.bond_i[br]], pos[sc.bond_j[br]]], 1) / 1e3
            ax.add_collection(LineCollection(seg, colors="r", linewidths=0.8))
            fp = r.get("first_particle")
            if fp is not None:
                ax.plot([pos[fp, 0] / 1e3], [pos[fp, 1] / 1e3], "o", mfc="none", mec="b", ms=10, mew=1.5)
            ax.set_aspect("equal")
            ax.autoscale()
            ax.set_xlabel("x [km]")
            ax.set_ylabel("y [km] (load axis; grips dark)")
            ax.set_title(f"end of the run: {int(br.sum())} of {r['n_bonds']} bonds broken (red); "
                         f"first failure ringed", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
