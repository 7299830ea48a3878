"""Denoising a rendered image with Intel Open Image Denoise (the optional ``pyoidn`` package).

Why: at a few samples per pixel a learned denoiser guided by the first hit's albedo and normal
(OIDN's "RT" filter, the one pbrt-v4's ``imgtool denoise``, Blender Cycles and LuxCoreRender use)
turns path tracing's noise into a small bias; the bench measures whether that beats the radiosity
reconstructions at equal time, so its cost is part of the timed work. The render asks for the
``albedo`` and ``normal`` AOVs (first hit, world-space shading normal) and the filter is told the
image is HDR (linear radiance, not clamped to 1).
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import RadiosityError

#: the AOV layers the filter reads
GUIDES = ("albedo", "normal")

INSTALL_HINT = "pip install 'radiosity-cl[denoise]' (or pip install pyoidn)"


def available() -> tuple[bool, str]:
    """Whether pyoidn imports here (and why not)."""
    try:
        import pyoidn  # noqa: F401
    except Exception as exc:  # noqa: BLE001 - any import failure means "not available"
        return False, f"{type(exc).__name__}: {exc}"
    return True, ""


def _require():
    try:
        import pyoidn
    except Exception as exc:  # noqa: BLE001
        raise RadiosityError(
            f"--denoise needs the optional Open Image Denoise package (pyoidn), which does not import "
            f"here ({type(exc).__name__}: {exc}); install it with {INSTALL_HINT}"
        ) from None
    return pyoidn


def _guide(aovs, name, shape):
    g = aovs.get(name)
    if g is None:
        raise RadiosityError(f"denoise: the render has no {name!r} AOV (render with aovs={GUIDES})")
    g = np.ascontiguousarray(np.asarray(g, np.float32)[..., :3])
    if g.shape != shape:
        raise RadiosityError(f"denoise: the {name!r} AOV is {g.shape}, the image {shape}")
    return np.nan_to_num(g, nan=0.0, posinf=0.0, neginf=0.0)


def denoise(image, aovs, quality: str = "high") -> tuple[np.ndarray, float]:
    """``(denoised float32 HxWx3, seconds)`` from *image* and its ``albedo``/``normal`` AOVs."""
    pyoidn = _require()
    color = np.ascontiguousarray(np.asarray(image, np.float32)[..., :3])
    if not np.isfinite(color).all():
        raise RadiosityError("denoise: the image has non-finite pixels (NaN or inf)")
    albedo = np.clip(_guide(aovs, "albedo", color.shape), 0.0, 1.0)
    normal = np.clip(_guide(aovs, "normal", color.shape), -1.0, 1.0)
    t0 = time.perf_counter()
    out = pyoidn.denoise(np.maximum(color, 0.0), albedo, normal, hdr=True, quality=quality)
    seconds = time.perf_counter() - t0
    return np.asarray(out, np.float32), seconds


def with_guides(aovs) -> tuple:
    """*aovs* plus the layers the filter needs, in AOV order, without repeats."""
    return tuple(dict.fromkeys((*aovs, *GUIDES)))
