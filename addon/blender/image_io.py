"""Image files with OpenImageIO (Blender bundles it; the PyPI wheel sits next to pip bpy)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def read_image(path: Path) -> np.ndarray:
    """All channels (height, width, C) of an image file, top row first."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise OSError(f"cannot read {path}: {oiio.geterror()}")
    px = np.asarray(inp.read_image(format="float"), dtype=float)
    inp.close()
    return px


def write_png(path: Path, rgb: np.ndarray) -> None:
    """An 8-bit PNG of ``rgb`` (height, width, C) in 0–1 (clipped)."""
    import OpenImageIO as oiio

    h, w = rgb.shape[:2]
    buf = oiio.ImageBuf(oiio.ImageSpec(w, h, rgb.shape[2], "uint8"))
    buf.set_pixels(oiio.ROI(0, w, 0, h, 0, 1, 0, rgb.shape[2]), np.clip(rgb, 0, 1).astype(np.float32))
    if not buf.write(str(path)):
        raise OSError(f"cannot write {path}: {buf.geterror()}")


def write_exr(path: Path, pixels: np.ndarray) -> None:
    """A 32-bit float EXR of ``pixels`` (height, width, C)."""
    import OpenImageIO as oiio

    h, w, c = pixels.shape
    buf = oiio.ImageBuf(oiio.ImageSpec(w, h, c, "float"))
    buf.set_pixels(oiio.ROI(0, w, 0, h, 0, 1, 0, c), np.ascontiguousarray(pixels, dtype=np.float32))
    if not buf.write(str(path)):
        raise OSError(f"cannot write {path}: {buf.geterror()}")
