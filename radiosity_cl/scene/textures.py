"""Bitmap textures: PNG/JPEG (pillow) and EXR (OpenEXR) -> linear float32 RGB.

Why: Mitsuba's ``bitmap`` with ``raw=false`` decodes 8/16-bit images through the exact sRGB
transfer curve and uses EXR values as they are; the radiosity pass needs the mean albedo and
the renderer the image, so both are computed once here. Image sizes are read from the header
and bounded before any pixel is decoded.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR
from PIL import Image

from ..errors import SceneError

MAX_TEXTURE_PIXELS = 1 << 27  # 134 M pixels (16k x 8k): 1.5 GiB as float32 RGB


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def load_bitmap(path: Path, raw: bool = False) -> np.ndarray:
    """float32 (H, W, 3) linear RGB; row 0 is the top row of the image file."""
    path = Path(path)
    if not path.is_file():
        raise SceneError(path, "texture file not found")
    if path.suffix.lower() == ".exr":
        return _load_exr(path)

    try:
        with Image.open(path) as im:
            w, h = im.size
            if w * h > MAX_TEXTURE_PIXELS or w == 0 or h == 0:
                raise SceneError(
                    path, f"texture is {w} x {h} pixels (allowed: 1 .. {MAX_TEXTURE_PIXELS} pixels)"
                )
            mode = im.mode
            if mode in ("I;16", "I;16B", "I;16L", "I"):
                a = np.asarray(im, np.float64) / 65535.0
                a = np.repeat(a[..., None], 3, axis=2)
            else:
                # 8-bit: decode through a 256-entry table (exactly the curve below, much faster)
                u8 = np.asarray(im.convert("RGB"), np.uint8)
                lut = np.arange(256) / 255.0
                lut = (lut if raw else srgb_to_linear(lut)).astype(np.float32)
                return np.ascontiguousarray(lut[u8])
    except SceneError:
        raise
    except Exception as exc:
        raise SceneError(path, f"cannot read image: {type(exc).__name__}: {exc}") from None
    if not raw:
        a = srgb_to_linear(a)
    return np.ascontiguousarray(a, np.float32)


def _load_exr(path: Path) -> np.ndarray:
    try:
        with OpenEXR.File(str(path)) as f:
            header = f.header()
            dw = header["dataWindow"]
            w, h = int(dw[1][0] - dw[0][0] + 1), int(dw[1][1] - dw[0][1] + 1)
            if w * h > MAX_TEXTURE_PIXELS or w <= 0 or h <= 0:
                raise SceneError(
                    path, f"texture is {w} x {h} pixels (allowed: 1 .. {MAX_TEXTURE_PIXELS} pixels)"
                )
            ch = f.channels()
            if "RGB" in ch:
                a = np.asarray(ch["RGB"].pixels, np.float32)
            elif "RGBA" in ch:
                a = np.asarray(ch["RGBA"].pixels, np.float32)[..., :3]
            elif "Y" in ch:
                a = np.repeat(np.asarray(ch["Y"].pixels, np.float32)[..., None], 3, axis=2)
            else:
                raise SceneError(path, f"EXR has no RGB or Y channels (has {', '.join(ch)})")
    except SceneError:
        raise
    except Exception as exc:
        raise SceneError(path, f"cannot read EXR: {type(exc).__name__}: {exc}") from None
    return np.ascontiguousarray(a.reshape(h, w, 3), np.float32)
