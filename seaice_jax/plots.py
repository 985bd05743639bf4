"""Figures (matplotlib; the optional ``plot`` extra).  Every figure of the package is drawn here.

* :func:`particles` -- the polygons of one frame, coloured by a per-particle field;
* :func:`frame_figure` -- map panels of one output frame coloured by fields of :data:`FIELDS`
  (speed, damage, principal stresses, ...; ``seaice-jax plot RUN.nc [--var NAME --vmin A --vmax B]``);
* :func:`animate` -- a GIF / MP4 of one field over the frames (``seaice-jax animate RUN.nc``);
* :func:`color_limits` -- colour ranges robust to round-off (a constant field is shown as its value,
  not as a ``1e-15``-wide range; stresses below a millionth of the tensile cut-off are drawn as 0);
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


#: the per-particle fields a frame can be coloured by (``seaice-jax plot --var``, ``animate --var``):
#: name -> (label, display units, colour map, kind).  kind: "positive" (>= 0), "signed" (a symmetric
#: range about 0), "count" (integers from 0), "category" (labels)
FIELDS = {
    "damage": ("beam damage (broken bonds)", "", "magma_r", "count"),
    "speed": ("speed", "m/s", "viridis", "positive"),
    "displacement": ("displacement from the reference", "m", "cividis", "positive"),
    "sigma_1": ("most tensile principal stress", "kPa", "RdBu_r", "signed"),
    "sigma_2": ("most compressive principal stress", "kPa", "RdBu_r", "signed"),
    "u": ("velocity x", "m/s", "RdBu_r", "signed"),
    "v": ("velocity y", "m/s", "RdBu_r", "signed"),
    "omega": ("spin (counter-clockwise)", "rad/s", "RdBu_r", "signed"),
    "theta": ("rotation (counter-clockwise)", "deg", "RdBu_r", "signed"),
    "floe_id": ("floe label", "", "tab20", "category"),
}

#: the fields of :func:`frame_figure` by default (those the file has)
DEFAULT_FIELDS = ("speed", "displacement", "damage", "sigma_1", "sigma_2")

#: relative span below which a field is taken as constant (its differences are round-off)
ROUND_OFF = 1e-9


def field_floor(name: str, params: dict | None = None) -> float:
    """The smallest value of field ``name`` (display units) that means something physically: below
    it differences are round-off, and stresses below it are drawn as 0."""
    params = params or {}
    if name in ("sigma_1", "sigma_2"):  # a millionth of the tensile cut-off (80 kPa: 0.08 Pa)
        return 1e-6 * abs(float(params.get("sigma_Nt", 80e3))) / 1e3
    return {"speed": 1e-6, "u": 1e-6, "v": 1e-6, "displacement": 1e-6, "omega": 1e-12,
            "theta": 1e-9}.get(name, 0.0)


def scene_label(traj, path=None) -> str:
    """A scene's name for titles: its provenance ``name`` or ``scene`` (``sheet``, ``channel``,
    ``nares``, ...), else the image it was built from, else the file's stem."""
    prov = dict(getattr(traj, "scene", traj).provenance or ())
    for key in ("name", "scene", "image"):
        if prov.get(key):
            return str(prov[key])
    return Path(path).stem if path is not None else "scene"


def time_label(t: float) -> str:
    """``t = 1.50 h`` (or minutes / days where that reads better)."""
    t = float(t)
    if abs(t) < 3600.0:
        return f"t = {t / 60:.1f} min"
    if abs(t) >= 10 * 86400.0:
        return f"t = {t / 86400:.2f} d"
    return f"t = {t / 3600:.2f} h"


def available_fields(traj) -> list:
    """The names of :data:`FIELDS` that ``traj`` can be coloured by."""
    diag = set(traj.diagnostics)
    return [k for k in FIELDS if k not in ("damage", "sigma_1", "sigma_2", "floe_id") or k in diag]


def field_values(traj, frame: int, name: str) -> np.ndarray:
    """Field ``name`` of :data:`FIELDS` at frame ``frame`` of ``traj``, per particle, in display units;
    stresses below :func:`field_floor` (round-off of a zero stress) are set to 0."""
    fr = traj.frame(frame)
    if name == "speed":
        return np.hypot(*np.asarray(fr["velocities"], np.float64).T)
    if name == "displacement":
        return np.hypot(*(np.asarray(fr["positions"]) - np.asarray(traj.scene.x_ref)).T)
    if name == "u":
        return np.asarray(fr["velocities"][:, 0], np.float64)
    if name == "v":
        return np.asarray(fr["velocities"][:, 1], np.float64)
    if name == "omega":
        return np.asarray(fr["spins"], np.float64)
    if name == "theta":
        return np.degrees(np.asarray(fr["angles"], np.float64))
    if name not in traj.diagnostics:
        from .errors import ConfigError

        raise ConfigError(f"--var = {name!r}: not in this output (can colour by {', '.join(available_fields(traj))})")
    vals = np.asarray(fr[name], np.float64)
    if name in ("sigma_1", "sigma_2"):
        vals = vals / 1e3
        vals = np.where(np.abs(vals) < field_floor(name, traj.params), 0.0, vals)
    return vals


def color_limits(values, kind: str = "positive", floor: float = 0.0, vmin=None, vmax=None,
                 percentile: float = 1.0) -> tuple[float, float]:
    """Colour limits ``(vmin, vmax)`` of ``values`` that round-off cannot blow up.

    * ``count``: ``0`` to the largest value (at least 1); ``category``: the range of the labels;
    * ``signed``: symmetric about 0, ``+-`` the largest magnitude (at least ``floor``);
    * ``positive`` (and others): the ``percentile`` to ``100 - percentile`` range (the extremes for
      fewer than 50 values); a field whose span is below ``ROUND_OFF`` of its magnitude or below
      ``floor`` is constant: the range is its value +- 5 % (or ``floor``), never ``1e-15``-wide.

    ``vmin`` / ``vmax`` (not None) replace the computed limits.
    """
    v = np.asarray(values, np.float64).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        lo, hi = 0.0, 1.0
    elif kind == "count":
        lo, hi = 0.0, max(1.0, float(v.max()))
    elif kind == "category":
        lo, hi = float(v.min()), float(v.max())
        if hi <= lo:
            lo, hi = lo - 0.5, hi + 0.5
    else:
        if v.size >= 50 and percentile > 0:
            lo, hi = (float(x) for x in np.percentile(v, [percentile, 100.0 - percentile]))
        else:
            lo, hi = float(v.min()), float(v.max())
        if kind == "signed":
            lim = max(abs(lo), abs(hi))
            if lim <= max(floor, 0.0) or lim == 0.0:  # zero up to round-off: a range 1000 x the floor
                lim = 1e3 * floor if floor > 0 else 1.0
            lo, hi = -lim, lim
        else:
            mag = max(abs(lo), abs(hi))
            if hi - lo <= max(ROUND_OFF * mag, floor):
                c = 0.5 * (lo + hi)
                half = max(0.05 * abs(c), floor) or 1.0
                lo, hi = c - half, c + half
                if kind == "positive" and c >= 0:
                    lo = max(lo, 0.0)
    if vmin is not None:
        lo = float(vmin)
    if vmax is not None:
        hi = float(vmax)
    if not hi > lo:
        from .errors import ConfigError

        raise ConfigError(f"colour limits vmin = {lo:g}, vmax = {hi:g}: vmax must be greater than vmin")
    return lo, hi


def is_uniform(values, floor: float = 0.0) -> bool:
    """Whether a field is one value up to round-off (span below ``ROUND_OFF`` of its magnitude or ``floor``)."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return True
    span = float(v.max() - v.min())
    return span <= max(ROUND_OFF * float(np.abs(v).max()), floor)


def plain_colorbar(cb):
    """No offset notation ("1e-15+1.575e-2") on a colour bar."""
    from matplotlib.ticker import ScalarFormatter

    fmt = ScalarFormatter(useOffset=False)
    fmt.set_powerlimits((-3, 4))
    cb.formatter = fmt
    cb.update_ticks()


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


def _field_label(name: str) -> str:
    """The colour bar's label: the field's name and units (its title says what it is)."""
    unit = FIELDS[name][1]
    return f"{name} [{unit}]" if unit else name


def _panel_size(traj) -> tuple[float, float]:
    """(width, height) [in] of one map panel: the scene's aspect, a colour bar beside it."""
    x = np.asarray(traj.positions)[:, np.asarray(traj.scene.active)].reshape(-1, 2)
    w, h = np.ptp(x[:, 0]) + 1.0, np.ptp(x[:, 1]) + 1.0
    aspect = float(np.clip(h / w, 0.25, 3.0))
    return 4.6, min(max(3.6 * aspect, 2.6), 8.0) + 0.9


def frame_figure(traj, frame: int = -1, path: str | Path | None = None, *, fields=None, vmin=None, vmax=None,
                 title: str | None = None, dpi: int = 130):
    """Map panels of one frame of a trajectory, each coloured by a field of :data:`FIELDS`
    (default: speed, displacement, then damage and the principal stresses where the output has them).

    Colour limits come from :func:`color_limits` (robust to round-off; stresses are symmetric about
    0 and zero below a millionth of the tensile cut-off); ``vmin`` / ``vmax`` replace them.  The
    figure's title gives the scene (:func:`scene_label`, or ``title``) and the time; the layout is
    constrained, so no label is clipped.  Written to ``path`` (PNG) if given, atomically.
    """
    plt, _ = _mpl()
    n = traj.n_frames
    if not -n <= frame < n:
        from .errors import ConfigError

        raise ConfigError(f"frame = {frame}: the output has {n} frames (0 to {n - 1}, or -1 for the last)")
    k = frame % n
    avail = available_fields(traj)
    if fields is None:
        fields = [f for f in DEFAULT_FIELDS if f in avail]
    elif isinstance(fields, str):
        fields = [fields]
    for f in fields:
        if f not in FIELDS:
            from .errors import ConfigError

            raise ConfigError(f"--var = {f!r}: unknown field (one of {', '.join(FIELDS)})")
    fr = traj.frame(k)
    ncol = min(len(fields), 3)
    nrow = math.ceil(len(fields) / ncol)
    pw, ph = _panel_size(traj)
    fig, axes = plt.subplots(nrow, ncol, figsize=(pw * ncol, ph * nrow + 0.4), squeeze=False,
                             layout="constrained")
    for ax in axes.ravel()[len(fields):]:
        ax.set_axis_off()
    scene = title or scene_label(traj)
    for ax, name in zip(axes.ravel(), fields):
        label, unit, cmap, kind = FIELDS[name]
        vals = field_values(traj, k, name)
        free = np.asarray(traj.scene.active) & ~np.asarray(traj.scene.fixed)
        floor = field_floor(name, traj.params)
        lo, hi = color_limits(vals[free], kind, floor, vmin, vmax)
        pc = particles(ax, traj.scene, fr["positions"], fr["angles"], vals, cmap=cmap, vmin=lo, vmax=hi)
        cb = fig.colorbar(pc, ax=ax, label=_field_label(name), shrink=0.85)
        plain_colorbar(cb)
        head = label
        if kind in ("positive", "signed") and is_uniform(vals[free], floor):
            head = f"{label}: uniform {np.nanmean(vals[free]):.4g} {unit}".rstrip()
        ax.set_title(head if len(fields) > 1 else f"{scene}, {time_label(fr['time'])}\n{head}", fontsize=10)
    fig.suptitle(f"{scene}: {time_label(fr['time'])} (frame {k} of 0-{n - 1})")
    if path is not None:
        try:
            with atomic_path(Path(path), Path(path).suffix or ".png") as tmp:
                fig.savefig(tmp, dpi=dpi, format=Path(path).suffix.lstrip(".") or "png", bbox_inches="tight")
        finally:
            plt.close(fig)
    return fig


def animate(traj, path, *, field: str = "damage", fps: float = 4.0, vmin=None, vmax=None, every: int = 1,
            title: str | None = None, dpi: int = 100, progress=None) -> Path:
    """An animation of ``field`` (:data:`FIELDS`) over the frames of ``traj``: a GIF (``.gif``, with
    Pillow) or an MP4 (``.mp4``, needs ffmpeg).  One colour range for all frames (:func:`color_limits`
    over every frame; ``vmin`` / ``vmax`` replace it); every frame's title gives the scene and the
    time.  ``every``: use every k-th frame (the last one always).  ``progress(k, n)`` is called after
    each frame is drawn.  Written to a temporary file and renamed.  Returns the path.
    """
    plt, PolyCollection = _mpl()
    from matplotlib import animation

    from .errors import ConfigError

    path = Path(path)
    kind_ext = path.suffix.lower()
    if kind_ext not in (".gif", ".mp4"):
        raise ConfigError(f"--out = {str(path)!r}: an animation is a .gif or an .mp4")
    if kind_ext == ".mp4" and not animation.writers.is_available("ffmpeg"):
        raise ConfigError(f"--out = {str(path)!r}: an MP4 needs ffmpeg, which is not installed; write a .gif")
    if field not in FIELDS:
        raise ConfigError(f"--var = {field!r}: unknown field (one of {', '.join(FIELDS)})")
    if field not in available_fields(traj):
        raise ConfigError(f"--var = {field!r}: not in this output (can colour by {', '.join(available_fields(traj))})")
    if not fps > 0:
        raise ConfigError(f"--fps = {fps!r}: must be > 0")
    if not int(every) >= 1:
        raise ConfigError(f"--every = {every!r}: must be >= 1")
    n = traj.n_frames
    if n == 0:
        raise ConfigError("the output has no frames to animate")
    idx = list(range(0, n, int(every)))
    if idx[-1] != n - 1:
        idx.append(n - 1)
    label, unit, cmap, kind = FIELDS[field]
    s = traj.scene.to_numpy()
    act = np.flatnonzero(np.asarray(s.active))
    fixed = np.asarray(s.fixed)[act]
    free = np.asarray(s.active) & ~np.asarray(s.fixed)
    values = [field_values(traj, k, field) for k in idx]
    floor = field_floor(field, traj.params)
    lo, hi = color_limits(np.stack([v[free] for v in values]), kind, floor, vmin, vmax)
    scene = title or scene_label(traj)

    pw, ph = _panel_size(traj)
    fig, ax = plt.subplots(figsize=(pw + 0.6, ph + 0.3), layout="constrained")
    polys0 = [p / 1e3 for p in world_polygons(s, traj.positions[idx[0]], traj.angles[idx[0]])]
    coast = [p for p, f in zip(polys0, fixed) if f]
    if coast:
        ax.add_collection(PolyCollection(coast, facecolors="0.55", edgecolors="none"))
    pc = PolyCollection([p for p, f in zip(polys0, fixed) if not f], edgecolors="k", linewidths=0.1, cmap=cmap)
    pc.set_array(values[0][act][~fixed])
    pc.set_clim(lo, hi)
    ax.add_collection(pc)
    # the extent of every frame: centroids +- the largest vertex distance
    reach = float(np.max(np.hypot(*np.moveaxis(np.asarray(s.vertices)[act], -1, 0)))) / 1e3
    c = np.asarray(traj.positions)[idx][:, act].reshape(-1, 2) / 1e3
    ax.set_xlim(c[:, 0].min() - reach, c[:, 0].max() + reach)
    ax.set_ylim(c[:, 1].min() - reach, c[:, 1].max() + reach)
    ax.set_aspect("equal")
    ax.set_xlabel("x [km]")
    ax.set_ylabel("y [km]")
    cb = fig.colorbar(pc, ax=ax, label=_field_label(field), shrink=0.85)
    plain_colorbar(cb)
    head = ax.set_title("")

    def draw(j):
        k = idx[j]
        polys = [p / 1e3 for p, f in zip(world_polygons(s, traj.positions[k], traj.angles[k]), fixed) if not f]
        pc.set_verts(polys)
        pc.set_array(values[j][act][~fixed])
        head.set_text(f"{scene}: {time_label(traj.times[k])} (frame {k} of 0-{n - 1})")

    writer = animation.PillowWriter(fps=fps) if kind_ext == ".gif" else animation.FFMpegWriter(fps=fps)
    try:
        draw(len(idx) - 1)  # lay the figure out once, for the widest title, then freeze it
        fig.canvas.draw()
        fig.set_layout_engine("none")
        with atomic_path(path, kind_ext) as tmp:
            with writer.saving(fig, tmp, dpi):
                for j in range(len(idx)):
                    draw(j)
                    writer.grab_frame()
                    if progress is not None:
                        progress(j + 1, len(idx))
    finally:
        plt.close(fig)
    return path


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
