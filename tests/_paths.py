"""Where the test images live: the small crops committed under tests/data, and the MODIS scenes of
../shared/data (tests that need them are skipped where that folder is absent)."""

import importlib.util
import sys
from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"
CROP = DATA / "baffin_crop_160.truecolor.png"
CROP_LAND = DATA / "baffin_crop_160.landmask.png"
SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
BAFFIN = SHARED / "modis" / "baffin_bay-200km-20060704.250m.aqua.truecolor.tiff"
BAFFIN_LAND = SHARED / "modis" / "baffin_bay-200km-20060704.250m.aqua.landmask.tiff"
NARES_JPG = SHARED / "nares" / "NaresStrait_06_26_2003_Trimmed.jpg"
BEAUFORT = SHARED / "modis" / "BeaufortLandfast_MODIS_04_04_2020.jpg"
needs_shared = pytest.mark.skipif(not BAFFIN.is_file(), reason="../shared/data not present")

ROOT = Path(__file__).resolve().parents[1]


def load_script(rel: str, key: str):
    """Import the repository script ``rel`` (e.g. ``experiments/nares/figures.py``) once, as module ``key``."""
    if key not in sys.modules:
        spec = importlib.util.spec_from_file_location(key, ROOT / rel)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[key] = mod
        spec.loader.exec_module(mod)
    return sys.modules[key]

