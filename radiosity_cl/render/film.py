"""Film outputs: linear float32 EXR (with AOV layers and metadata) and an sRGB PNG preview.

Why: the EXR is the measurement (benchmarks and tests read it back), the PNG is for eyes.
Both are written through :func:`radiosity_cl.output.atomic_path`, so a crash or Ctrl-C never
leaves a half-written file. Also the reconstruction filters (Mitsuba's box/tent/gaussian) in
numpy, the reference the device film gather is tested against.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import OpenEXR
from PIL import Image, PngImagePlugin

from ..errors import RadiosityError
from ..output import atomic_path

FILTER_RESOLUTION = 31  # Mitsuba's MI_FILTER_RESOLUTION


def filter_eval(name: str, x, radius: float = 1.0, stddev: float = 0.5, discretized: bool = True):
    """Mitsuba 3's 1-D reconstruction filters (box radius 0.5; gaussian radius 4 stddev).

    *discretized*: the 31-entry table Mitsuba's scalar variants splat with (value at the bin's
    lower end); the device film uses the same (kernels/render.cl filter_eval)."""
    x = np.abs(np.asarray(x, np.float64))
    if name == "box":
        return (x <= 0.5).astype(np.float64)
    if name == "gaussian":
        radius = 4 * stddev
    if discretized:
        idx = np.minimum(np.floor(x * FILTER_RESOLUTION / radius), FILTER_RESOLUTION)
        v = filter_eval(name, radius * idx / FILTER_RESOLUTION, radius, stddev, discretized=False)
        return np.where(idx >= FILTER_RESOLUTION, 0.0, v)
    if name == "tent":
        return np.maximum(0.0, 1.0 - x / radius)
    if name == "gaussian":
        a = -1.0 / (2 * stddev * stddev)
        return np.maximum(0.0, np.exp(a * x * x) - np.exp(a * radius * radius))
    raise RadiosityError(f"unknown reconstruction filter {name!r}")


def srgb_encode(linear):
    x = np.clip(np.asarray(linear, np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def to_png_bytes_array(image, exposure: float = 0.0) -> np.ndarray:
    """uint8 HxWx3 sRGB of a linear image scaled by 2**exposure."""
    img = np.nan_to_num(np.asarray(image, np.float64), nan=0.0, posinf=0.0, neginf=0.0) * (2.0**exposure)
    return (srgb_encode(img) * 255.0 + 0.5).astype(np.uint8)


def write_png(path, image, exposure: float = 0.0, metadata: dict | None = None):

    info = PngImagePlugin.PngInfo()
    for k, v in (metadata or {}).items():
        info.add_text(str(k), v if isinstance(v, str) else json.dumps(v))
    with atomic_path(path) as tmp:
        Image.fromarray(to_png_bytes_array(image, exposure), "RGB").save(tmp, format="PNG", pnginfo=info)


def write_exr(path, image, aovs: dict | None = None, metadata: dict | None = None):
    """Linear float32 RGB EXR; each AOV becomes a layer ``name.R/G/B``; metadata as string attributes."""
    img = np.ascontiguousarray(np.asarray(image, np.float32)[..., :3])
    channels = {"RGB": img}
    for name, a in (aovs or {}).items():
        a = np.asarray(a, np.float32)
        for c, ch in enumerate("RGB"):
            channels[f"{name}.{ch}"] = np.ascontiguousarray(a[..., c])
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for k, v in (metadata or {}).items():
        header[f"radiosity_cl.{k}"] = v if isinstance(v, str) else json.dumps(v)
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, channels) as f:
            f.write(str(tmp))


def read_exr(path) -> tuple[np.ndarray, dict, dict]:
    """(RGB float32 HxWx3, {layer: HxWx3}, header) of an EXR written by :func:`write_exr`."""
    with OpenEXR.File(str(path)) as f:
        chans = f.channels()
        header = dict(f.header())
        rgb = np.asarray(chans["RGB"].pixels, np.float32)
        layers = {}
        for k, ch in chans.items():
            if k != "RGB":
                layers[k] = np.asarray(ch.pixels, np.float32)
    return rgb, layers, header


def write_image(path, image, aovs=None, metadata=None, exposure: float = 0.0):
    """Write by suffix: .exr (float, layers) or .png (sRGB preview; AOVs are not written)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".exr":
        write_exr(path, image, aovs, metadata)
    elif suffix == ".png":
        write_png(path, image, exposure, metadata)
    else:
        raise RadiosityError(f"output {path}: unsupported image type {suffix!r} (use .exr or .png)")
