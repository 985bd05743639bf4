"""Read sea-ice imagery and masks, threshold with Otsu's method, clean the mask (host, numpy/OpenCV).

Conventions
-----------
* Images are ``[H, W]`` (grey) or ``[H, W, C]`` arrays, row 0 at the top (north-up imagery),
  colour bands in **RGB(A)** order (OpenCV's BGR(A) is converted on reading).
* A *mask* is a ``[H, W]`` bool array.
* Grey levels are floats in ``[0, 1]``: integer images are divided by their type's maximum
  (255 for uint8, 65535 for uint16); float images are used as they are.
* Pixel ``(row, col)`` covers ``x in [col s, (col + 1) s]``, ``y in [(H - 1 - row) s, (H - row) s]``
  (metres, ``s`` the pixel size, origin at the image's lower-left corner) -- see
  :mod:`seaice_jax.scene.pipeline`.

Ice is bright: ``ice = grey > threshold`` (Otsu's threshold by default, computed with OpenCV's
``THRESH_OTSU`` over the *valid* pixels only -- pixels that are land, or transparent in an alpha
band, take no part in the histogram).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ConfigError, SceneError

def _cv2():
    import cv2

    return cv2


# ------------------------------------------------------------------------------ reading
def read_image(path) -> np.ndarray:
    """Read an image file (PNG, JPEG, TIFF/GeoTIFF, 8- or 16-bit, grey, RGB, RGBA or multi-band).

    Returns:
      ``[H, W]`` or ``[H, W, C]`` array in its stored dtype, bands in RGB(A) order.

    Raises:
      ConfigError: the file does not exist or OpenCV cannot decode it.
    """
    cv2 = _cv2()
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"image = {str(path)!r}: is a directory, expected an image file")
    if not p.is_file():
        raise ConfigError(f"image = {str(path)!r}: no such file")
    log = cv2.utils.logging
    level = log.getLogLevel()
    log.setLogLevel(log.LOG_LEVEL_ERROR)  # OpenCV warns about every GeoTIFF tag it does not know
    try:
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None:
            # multi-page / multi-band TIFFs that imread refuses: read the pages and stack them
            ok, pages = cv2.imreadmulti(str(p), flags=cv2.IMREAD_UNCHANGED)
            if ok and pages and all(pg.shape[:2] == pages[0].shape[:2] for pg in pages):
                bands = [pg if pg.ndim == 2 else pg[..., 0] for pg in pages]
                img = bands[0] if len(bands) == 1 else np.stack(bands, -1)
    except cv2.error as e:
        raise ConfigError(f"image = {str(path)!r}: unreadable ({e})") from None
    finally:
        log.setLogLevel(level)
    if img is None or img.size == 0:
        raise ConfigError(f"image = {str(path)!r}: unreadable (OpenCV could not decode it as an image)")
    img = np.asarray(img)
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[..., 0]
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = img[..., [2, 1, 0] + ([3] if img.shape[2] == 4 else [])]  # BGR(A) -> RGB(A)
    return np.ascontiguousarray(img)


def as_array(image, *, what: str = "image") -> np.ndarray:
    """``image`` as an array: a path is read with :func:`read_image`, an array is checked."""
    if isinstance(image, (str, Path)):
        return read_image(image)
    a = np.asarray(image)
    if a.ndim not in (2, 3) or a.shape[0] < 1 or a.shape[1] < 1:
        raise ConfigError(f"{what}: expected an [H, W] or [H, W, C] array, got shape {a.shape}")
    if a.dtype == object or not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
        raise ConfigError(f"{what}: dtype {a.dtype} is not numeric")
    return a


def _scale(a: np.ndarray) -> np.ndarray:
    if a.dtype == bool:
        return a.astype(np.float64)
    if np.issubdtype(a.dtype, np.integer):
        return a.astype(np.float64) / float(np.iinfo(a.dtype).max)
    return a.astype(np.float64)


def split_alpha(img: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Split an RGBA (or grey+alpha) image into its colour part and a validity mask (alpha > 0).

    An alpha band that is the same everywhere carries no information and gives ``None``.
    """
    if img.ndim == 3 and img.shape[2] in (2, 4):
        alpha = img[..., -1]
        colour = img[..., :-1]
        if colour.shape[2] == 1:
            colour = colour[..., 0]
        if np.all(alpha == alpha.flat[0]):
            return colour, None if alpha.flat[0] > 0 else np.zeros(alpha.shape, bool)
        return colour, alpha > 0
    return img, None


def to_grey(img: np.ndarray) -> np.ndarray:
    """Grey level in ``[0, 1]`` (float64 ``[H, W]``).

    Grey images are scaled by their dtype; RGB uses the ITU-R BT.601 luma weights that OpenCV's
    ``COLOR_RGB2GRAY`` uses (0.299 R + 0.587 G + 0.114 B); other band counts are averaged.  An
    alpha band is dropped (see :func:`split_alpha`).
    """
    colour, _ = split_alpha(img)
    g = _scale(colour)
    if g.ndim == 3:
        if g.shape[2] == 3:
            g = g @ np.array([0.299, 0.587, 0.114])
        else:
            g = g.mean(axis=2)
    return np.ascontiguousarray(g)


def to_mask(image, *, threshold: float | None = None, what: str = "mask") -> np.ndarray:
    """A ready binary mask (or a land mask) from an image or array: True where "set".

    A bool array is returned as is.  Otherwise the image is reduced to one band: the alpha band of
    an RGBA image where it varies (GeoTIFF masks carry the mask there), else the maximum over the
    colour bands; a pixel is set where that band is above ``threshold`` (default: half way between
    its smallest and largest value, i.e. "at least half covered" for anti-aliased masks; a
    constant image is all set if its value is non-zero, else empty).
    """
    a = as_array(image, what=what)
    if a.dtype == bool:
        return a if a.ndim == 2 else a.any(axis=2)
    colour, alpha_valid = split_alpha(a)
    if a.ndim == 3 and a.shape[2] in (2, 4) and alpha_valid is not None:
        band = _scale(a[..., -1])
    else:
        band = _scale(colour)
        if band.ndim == 3:
            band = band.max(axis=2)
    lo, hi = float(band.min()), float(band.max())
    if threshold is None:
        if hi == lo:
            return np.full(band.shape, hi > 0, dtype=bool)
        threshold = 0.5 * (lo + hi)
    return band > float(threshold)


# ------------------------------------------------------------------------------ Otsu
def otsu_threshold(grey: np.ndarray, valid: np.ndarray | None = None) -> float:
    """Otsu's threshold of a grey image ``[H, W]`` in ``[0, 1]`` over the ``valid`` pixels.

    Computed by OpenCV (``cv2.threshold(..., THRESH_OTSU)``) on the valid pixels quantised to 16
    bits (65536 levels: the same result as a float Otsu to 1.5e-5).  Returns the threshold in
    ``[0, 1]``; ice is ``grey > threshold``.

    Raises:
      SceneError: no valid pixel, or every valid pixel has the same grey level (nothing to split).
    """
    cv2 = _cv2()
    g = np.asarray(grey, dtype=np.float64)
    vals = g[valid] if valid is not None else g.ravel()
    vals = vals[np.isfinite(vals)]
    if vals.size == 0:
        raise SceneError("otsu_threshold: no valid pixel to threshold (all land, transparent or NaN)")
    if float(vals.max()) == float(vals.min()):
        raise SceneError(f"otsu_threshold: every valid pixel has the grey level {float(vals.min()):.4g}; "
                         "there is no ice/water contrast to threshold (give --threshold or a ready mask)")
    q = np.clip(np.round(np.clip(vals, 0.0, 1.0) * 65535.0), 0, 65535).astype(np.uint16).reshape(1, -1)
    t, _ = cv2.threshold(q, 0, 65535, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return float(t) / 65535.0


# ------------------------------------------------------------------------------ cleaning
def _disk(radius: int):
    cv2 = _cv2()
    d = 2 * int(radius) + 1
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (d, d))


def remove_small_components(mask: np.ndarray, min_pixels: int) -> np.ndarray:
    """Drop 8-connected components of ``mask`` with fewer than ``min_pixels`` pixels."""
    cv2 = _cv2()
    if min_pixels <= 1 or not mask.any():
        return mask.copy()
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    keep = stats[:, cv2.CC_STAT_AREA] >= int(min_pixels)
    keep[0] = False
    return keep[lab]


def fill_small_holes(mask: np.ndarray, max_pixels: int) -> np.ndarray:
    """Fill holes (4-connected background components not touching the image border) of fewer
    than ``max_pixels`` pixels."""
    cv2 = _cv2()
    if max_pixels <= 0:
        return mask.copy()
    bg = (~mask).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(bg, connectivity=4)
    h, w = mask.shape
    x, y, ww, hh, area = (stats[:, k] for k in range(5))
    touches = (x == 0) | (y == 0) | (x + ww == w) | (y + hh == h)
    fill = (~touches) & (area < int(max_pixels))
    fill[0] = False
    return mask | fill[lab]


def clean_mask(
    mask: np.ndarray,
    *,
    open_radius: int = 1,
    close_radius: int = 1,
    min_pixels: int = 16,
    hole_pixels: int = 16,
    valid: np.ndarray | None = None,
) -> np.ndarray:
    """Morphological cleaning of a binary ice mask.

    In order: opening with a disk of ``open_radius`` pixels (removes specks and one-pixel
    bridges), closing with a disk of ``close_radius`` pixels (seals cracks narrower than the
    disk), removal of components below ``min_pixels``, filling of holes below ``hole_pixels``,
    and finally ``& valid`` (cleaning never turns land into ice).  Radii of 0 skip a step.
    """
    cv2 = _cv2()
    m = np.asarray(mask, dtype=bool)
    u8 = m.astype(np.uint8)
    if open_radius > 0:
        u8 = cv2.morphologyEx(u8, cv2.MORPH_OPEN, _disk(open_radius))
    if close_radius > 0:
        u8 = cv2.morphologyEx(u8, cv2.MORPH_CLOSE, _disk(close_radius))
    m = u8.astype(bool)
    m = remove_small_components(m, min_pixels)
    m = fill_small_holes(m, hole_pixels)
    if valid is not None:
        m &= valid
    return m


def dilate(mask: np.ndarray, radius_px: float) -> np.ndarray:
    """Dilate a mask by a disk of ``radius_px`` pixels (exact Euclidean distance; 0 = copy)."""
    cv2 = _cv2()
    if radius_px <= 0 or not mask.any():
        return mask.copy()
    dist = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return dist <= float(radius_px)


# ------------------------------------------------------------------------------ the ice mask
def ice_mask(
    image,
    *,
    landmask=None,
    threshold: float | str | None = "otsu",
    invert: bool = False,
    clean: dict | bool | None = True,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """The ice mask of an image: Otsu threshold over the non-land, non-transparent pixels, cleaned.

    Args:
      image: path or array (see :func:`read_image`).  A bool array is taken as a ready ice mask.
      landmask: optional path/array of the same ``[H, W]`` (see :func:`to_mask`): True = land.
      threshold: ``"otsu"`` (default), a grey level in ``[0, 1]``, or None (same as "otsu").
      invert: ice is dark (e.g. a SAR backscatter image with inverted palette).
      clean: keyword arguments of :func:`clean_mask`, True for its defaults, False/None to skip.

    Returns:
      ``(ice [H, W] bool, land [H, W] bool, info)`` with ``info`` holding ``threshold``, the grey
      range, pixel counts and ``ice_fraction`` (ice pixels / non-land valid pixels, after
      cleaning; ``ice_fraction_raw`` before).

    Raises:
      ConfigError: unreadable file; SceneError: mask of another shape than the image, no ice.
    """
    img = as_array(image, what="image")
    h, w = img.shape[:2]
    if landmask is not None:
        land = to_mask(landmask, what="landmask")
        if land.shape != (h, w):
            raise SceneError(f"landmask: shape {land.shape[0]} x {land.shape[1]} (rows x columns) differs from "
                             f"the image's {h} x {w}; they must be on the same pixel grid")
    else:
        land = np.zeros((h, w), dtype=bool)
    info: dict = {"image_shape": [int(h), int(w)], "land_pixels": int(land.sum())}
    if img.dtype == bool:
        raw = img if img.ndim == 2 else img.any(axis=2)
        valid = ~land
        info.update(threshold=None, threshold_method="ready binary mask")
    else:
        _, alpha_valid = split_alpha(img)
        grey = to_grey(img)
        if invert:
            grey = 1.0 - grey
        valid = ~land & np.isfinite(grey)
        if alpha_valid is not None:
            valid &= alpha_valid
        if not valid.any():
            raise SceneError("image: no valid pixel (every pixel is land or transparent)")
        if threshold is None or (isinstance(threshold, str) and threshold.lower() == "otsu"):
            t = otsu_threshold(grey, valid)
            info["threshold_method"] = "otsu (OpenCV THRESH_OTSU over valid non-land pixels)"
        elif isinstance(threshold, str):
            raise ConfigError(f"threshold = {threshold!r}: expected 'otsu' or a grey level in [0, 1]")
        else:
            t = float(threshold)
            if not 0.0 <= t <= 1.0:
                raise ConfigError(f"threshold = {threshold!r}: a grey level must lie in [0, 1]")
            info["threshold_method"] = "fixed"
        raw = (grey > t) & valid
        info.update(threshold=float(t), threshold_uint8=float(t * 255.0), grey_min=float(grey[valid].min()),
                    grey_max=float(grey[valid].max()), invert=bool(invert))
    raw = raw & valid
    n_valid = int(valid.sum())
    info["valid_pixels"] = n_valid
    info["ice_pixels_raw"] = int(raw.sum())
    info["ice_fraction_raw"] = float(raw.sum()) / max(n_valid, 1)
    if clean:
        kw = {} if clean is True else dict(clean)
        ice = clean_mask(raw, valid=valid, **kw)
        info["clean"] = {"open_radius": 1, "close_radius": 1, "min_pixels": 16, "hole_pixels": 16, **kw}
    else:
        ice = raw
        info["clean"] = None
    info["ice_pixels"] = int(ice.sum())
    info["ice_fraction"] = float(ice.sum()) / max(n_valid, 1)
    if not ice.any():
        src = f" in {str(image)!r}" if isinstance(image, (str, Path)) else ""
        raise SceneError(f"image{src}: no ice after thresholding (threshold = {info.get('threshold')}, "
                         f"{info['ice_pixels_raw']} ice pixels before cleaning, {n_valid} valid pixels)")
    return ice, land, info


# ------------------------------------------------------------------------------ floes
def ice_regions(ice: np.ndarray, grey: np.ndarray | None = None, *, method: str = "mask",
                open_radius: int = 1) -> tuple[np.ndarray, dict]:
    """Label the separate ice regions (floes) of an ice mask: ``(labels [H, W] int32, info)``.

    ``labels`` is -1 off the ice, else the region of the pixel.  ``method``:

    * ``"mask"``: the 4-connected components of ``ice`` (regions separated by open water);
    * ``"floes"``: the image's bright floes apart from the greyer ice around them -- a second Otsu
      threshold over the ice pixels of ``grey`` (a two-level Otsu: water / thin or broken ice /
      floes) gives the floes, opened by ``open_radius`` px so that one-pixel bridges do not join
      two floes; each 4-connected floe is a region, and each 4-connected piece of the remaining
      ice is a region of its own.  In the Greenland Sea image of 2018-07-12 the first threshold
      counts the brash between the floes as ice, so the whole mask is one region; the second
      separates the floes about 10 km across.

    Raises:
      ConfigError: unknown method, or ``"floes"`` without a grey image (a ready binary mask).
    """
    cv2 = _cv2()
    ice = np.asarray(ice, bool)
    info: dict = {"method": method}
    if method == "mask":
        n, lab = cv2.connectedComponents(ice.astype(np.uint8), connectivity=4)
        labels = lab.astype(np.int32) - 1
        info["regions"] = int(n - 1)
        return labels, info
    if method != "floes":
        raise ConfigError(f"floe_regions = {method!r}: expected 'mask' or 'floes'")
    if grey is None:
        raise ConfigError("floe_regions = 'floes' needs a grey image (a ready binary mask has no grey levels)")
    g = np.asarray(grey, dtype=np.float64)
    t2 = otsu_threshold(g, ice)
    bright = ice & (g > t2)
    if open_radius > 0:
        bright = cv2.morphologyEx(bright.astype(np.uint8), cv2.MORPH_OPEN, _disk(open_radius)).astype(bool)
    nb, lb = cv2.connectedComponents(bright.astype(np.uint8), connectivity=4)
    nr, lr = cv2.connectedComponents((ice & ~bright).astype(np.uint8), connectivity=4)
    labels = np.full(ice.shape, -1, np.int32)
    labels[bright] = lb[bright] - 1
    rest = ice & ~bright
    labels[rest] = (nb - 1) + lr[rest] - 1
    info.update(floe_threshold=float(t2), floes=int(nb - 1), other_regions=int(nr - 1), regions=int(nb + nr - 2))
    return labels, info
