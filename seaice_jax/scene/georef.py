"""Georeferencing of a scene: the image's CRS and geotransform, and the CRS of the scene frame.

Scene positions are metres in the *scene frame*: origin at the image's lower-left corner (plus the
builder's ``origin``), ``x`` east along the image rows, ``y`` north up the columns.  For a projected
image that frame is the image's projection shifted by a constant, so it is itself a projected CRS:
the same projection with the false easting and northing moved by the origin
(``x_0' = x_0 - (X_ll - x_origin)``, ``y_0' = y_0 - (Y_ll - y_origin)``, ``(X_ll, Y_ll)`` the projected
lower-left corner).  Scene ``x, y`` *are* projected coordinates in that CRS.

Recorded in the scene's provenance (``scene_*`` attributes of every output file):

* ``crs``: a string ``pyproj.CRS`` accepts for the scene frame (a PROJ string);
* ``crs_wkt``: its WKT (only when pyproj is installed);
* ``crs_source``: the image's own CRS (``EPSG:3413`` for the MODIS tiles, a PROJ string for Nares);
* ``geotransform``: the image's GDAL geotransform, six floats space-separated
  (``x_ul dx row_rot y_ul col_rot dy``, ``dy < 0`` for north-up images);
* ``image_date`` (``YYYY-MM-DD``) when known (given, or an 8-digit date in the file name).

GeoTIFF tags are read with ``tifffile`` when installed, else Pillow (OpenCV ignores them); neither is
required -- without them a GeoTIFF is read as a plain image.  pyproj (the ``geo`` extra) gives the
WKT and PROJ strings of EPSG codes; without it, EPSG:3413 and PROJ strings still work.
"""

from __future__ import annotations

import datetime
import re
import warnings
from pathlib import Path

#: PROJ strings of EPSG codes used without pyproj
KNOWN_EPSG = {
    3413: "+proj=stere +lat_0=90 +lat_ts=70 +lon_0=-45 +x_0=0 +y_0=0 +datum=WGS84 +units=m +no_defs",
    3976: "+proj=stere +lat_0=-90 +lat_ts=-70 +lon_0=0 +x_0=0 +y_0=0 +datum=WGS84 +units=m +no_defs",
}

_TAGS = {"scale": 33550, "tiepoint": 33922, "transform": 34264, "geokeys": 34735}


def _tiff_tags(path) -> dict:
    """The GeoTIFF tags of the first page as ``{name: tuple}`` ({} if unreadable or none)."""
    out = {}
    try:
        import tifffile

        with tifffile.TiffFile(str(path)) as t:
            tags = t.pages[0].tags
            for name, code in _TAGS.items():
                if code in tags:
                    out[name] = tuple(tags[code].value)
        return out
    except ImportError:
        pass
    except Exception:  # not a TIFF, or a TIFF tifffile cannot parse
        return {}
    try:
        from PIL import Image

        with Image.open(str(path)) as im:
            tags = getattr(im, "tag_v2", {})
            for name, code in _TAGS.items():
                if code in tags:
                    v = tags[code]
                    out[name] = tuple(v) if isinstance(v, (tuple, list)) else (v,)
    except Exception:
        return {}
    return out


def read_geotiff(path) -> dict | None:
    """CRS and geotransform of a GeoTIFF, or None (not a GeoTIFF, or no reader installed).

    Returns:
      ``{"crs_source": "EPSG:<code>" or None, "geotransform": (6 floats, GDAL order),
      "raster_type": "area" | "point"}``.  A PixelIsPoint raster's transform is shifted by half a
      pixel so that it gives pixel corners, like GDAL.
    """
    tags = _tiff_tags(path)
    if "geokeys" not in tags or not ({"scale", "tiepoint"} <= tags.keys() or "transform" in tags):
        return None
    keys = tags["geokeys"]
    geo = {int(keys[k]): int(keys[k + 3]) for k in range(4, 4 + 4 * int(keys[3]), 4)
           if k + 3 < len(keys) and int(keys[k + 1]) == 0}
    code = geo.get(3072) or (geo.get(2048) if geo.get(1024) == 2 else None)
    crs = f"EPSG:{code}" if code and code != 32767 else None
    if "transform" in tags:
        m = [float(v) for v in tags["transform"]]
        gt = [m[3], m[0], m[1], m[7], m[4], m[5]]
    else:
        sx, sy = float(tags["scale"][0]), float(tags["scale"][1])
        i, j, _, X, Y, _ = (float(v) for v in tags["tiepoint"][:6])
        gt = [X - i * sx, sx, 0.0, Y + j * sy, 0.0, -sy]
    point = geo.get(1025) == 2
    if point:
        gt[0] -= 0.5 * gt[1] + 0.5 * gt[2]
        gt[3] -= 0.5 * gt[4] + 0.5 * gt[5]
    return {"crs_source": crs, "geotransform": tuple(gt), "raster_type": "point" if point else "area"}


def date_from_name(name) -> str | None:
    """An 8-digit ``YYYYMMDD`` date in a file name (``...-20060704.250m...``) as ``YYYY-MM-DD``, else None."""
    for m in re.finditer(r"(?<!\d)((?:19|20)\d{2})(\d{2})(\d{2})(?!\d)", Path(str(name)).name):
        try:
            return datetime.date(int(m[1]), int(m[2]), int(m[3])).isoformat()
        except ValueError:
            continue
    return None


def proj4_of(crs: str) -> str | None:
    """A PROJ string for ``crs`` (a PROJ string, ``EPSG:<code>``, or anything pyproj reads), or None."""
    s = str(crs).strip()
    if s.startswith("+"):
        return s
    m = re.fullmatch(r"(?i)epsg:(\d+)", s)
    try:
        import pyproj
    except ImportError:
        return KNOWN_EPSG.get(int(m[1])) if m else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "you will likely lose important projection information"
        return pyproj.CRS(s).to_proj4()


def shift_proj4(proj4: str, dx: float, dy: float) -> str:
    """The PROJ string with its false easting/northing moved by ``-dx, -dy`` [m]: a point at
    projected ``(X, Y)`` gets the coordinates ``(X - dx, Y - dy)``."""
    parts = [p for p in proj4.split() if p != "+type=crs"]
    vals = {"x_0": 0.0, "y_0": 0.0}
    for p in parts:
        k, _, v = p.lstrip("+").partition("=")
        if k in vals:
            vals[k] = float(v)
    new = {"x_0": _num(vals["x_0"] - dx), "y_0": _num(vals["y_0"] - dy)}
    out = []
    for p in parts:
        k = p.lstrip("+").partition("=")[0]
        if k in new:
            out.append(f"+{k}={new.pop(k)}")
        else:
            out.append(p)
    out.extend(f"+{k}={v}" for k, v in new.items())  # false easting/northing absent before
    return " ".join(out)


def _num(v: float) -> str:
    """A number for a PROJ string: micrometre precision, no trailing zeros."""
    t = f"{v:.6f}".rstrip("0").rstrip(".")
    return "0" if t in ("-0", "") else t


def scene_georeference(*, crs_source, geotransform, shape, pixel_size: float, origin=(0.0, 0.0),
                       image_date=None) -> dict:
    """Provenance entries georeferencing a scene built from an image (module doc).

    Args:
      crs_source: the image's CRS (PROJ string or ``EPSG:<code>``), or None.
      geotransform: the image's GDAL geotransform (6 numbers), or None.
      shape: ``(rows, columns)`` of the image.
      pixel_size: the pixel size [m] the scene is built with; ``origin``: the scene frame's
        coordinates [m] of the image's lower-left corner.

    The scene-frame ``crs`` is given only when the image is north-up (no rotation terms), its
    pixels are squares of ``pixel_size`` and its CRS has a PROJ form in metres; otherwise a
    warning says why and only the image's own ``crs_source`` and ``geotransform`` are recorded.
    """
    out = {}
    if image_date:
        out["image_date"] = str(image_date)
    if geotransform is not None:
        gt = [float(v) for v in geotransform]
        if len(gt) != 6:
            raise ValueError(f"geotransform = {geotransform!r}: expected 6 numbers (GDAL order)")
        out["geotransform"] = " ".join(repr(v) for v in gt)
    if crs_source is None:
        return out
    out["crs_source"] = str(crs_source)
    if geotransform is None:
        return out
    why = None
    if gt[2] != 0.0 or gt[4] != 0.0 or not gt[5] < 0:
        why = "the image is not north-up (rotation terms or rows going up)"
    elif abs(gt[1] - pixel_size) > 1e-6 * pixel_size or abs(-gt[5] - pixel_size) > 1e-6 * pixel_size:
        why = f"its pixels are {gt[1]:g} x {-gt[5]:g} m, not the pixel_size {pixel_size:g} m the scene is built with"
    p4 = proj4_of(crs_source) if why is None else None
    if why is None and (p4 is None or "+units=m" not in p4):
        why = f"the CRS {crs_source} has no PROJ form in metres here (install pyproj)"
    if why is not None:
        warnings.warn(f"scene georeference: no scene-frame CRS recorded: {why}", stacklevel=3)
        return out
    x_ll, y_ll = gt[0], gt[3] + shape[0] * gt[5]
    crs = shift_proj4(p4, x_ll - float(origin[0]), y_ll - float(origin[1]))
    out["crs"] = crs
    out["projected_lower_left_m"] = f"{x_ll!r} {y_ll!r}"
    try:
        import pyproj

        out["crs_wkt"] = pyproj.CRS(crs).to_wkt()
    except ImportError:
        pass
    return out
