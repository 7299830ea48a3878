"""Bitmap textures: PNG/JPEG (pillow), EXR (OpenEXR) and Radiance HDR (RGBE, read here) -> linear
float32 RGB.

Why: Mitsuba's ``bitmap`` with ``raw=false`` decodes 8/16-bit images through the exact sRGB
transfer curve and uses EXR values as they are; the radiosity pass needs the mean albedo and
the renderer the image, so both are computed once here. Image sizes are read from the header
and bounded before any pixel is decoded.
"""

from __future__ import annotations

import re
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
    if path.suffix.lower() in (".hdr", ".rgbe", ".pic"):
        return _load_rgbe(path)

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


# {{{ Radiance RGBE (.hdr)

#: the header of a Radiance picture is at most this long (Radiance's own limit is far below)
RGBE_MAX_HEADER = 1 << 16
_RGBE_RES = re.compile(rb"^([-+])([XY]) ([0-9]+) ([-+])([XY]) ([0-9]+)$")


def _load_rgbe(path: Path) -> np.ndarray:
    """float32 (H, W, 3) of a Radiance picture (Ward 1991, "Real pixels"; the format of
    Radiance's color.c): header lines up to a blank one, then the resolution line, then
    scanlines flat, in the old run-length encoding (a pixel (1, 1, 1, n) repeats the previous
    one n << 8k times, k the number of repeat pixels just before it) or in the new one (2, 2,
    width; each channel in runs: a count c > 128 repeats the next byte c - 128 times, else c
    bytes follow). A texel is m 2^(e - 136) per channel m of exponent e (0 for e = 0), as
    Mitsuba 3 reads it; EXPOSURE is ignored there too. Any orientation of the resolution line
    is brought to row 0 at the top, column 0 at the left."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SceneError(path, f"cannot read Radiance HDR: {exc.strerror}") from None
    if not data.startswith(b"#?"):
        raise SceneError(path, "not a Radiance HDR file (no '#?' signature)")
    end = data.find(b"\n\n", 0, RGBE_MAX_HEADER)
    if end < 0:
        raise SceneError(path, "Radiance HDR header has no end (a blank line) in its first 64 KiB")
    for line in data[:end].split(b"\n")[1:]:
        if line.startswith(b"FORMAT="):
            fmt = line[7:].strip()
            if fmt != b"32-bit_rle_rgbe":
                raise SceneError(
                    path, f"Radiance HDR format {fmt.decode('latin-1')!r} is not supported (RGB only)"
                )
    nl = data.find(b"\n", end + 2, end + 2 + 64)
    m = _RGBE_RES.match(data[end + 2 : nl]) if nl > 0 else None
    if m is None or m[2] == m[5]:
        raise SceneError(path, "Radiance HDR has no valid resolution line (such as '-Y 512 +X 1024')")
    n_lines, n_px = int(m[3]), int(m[6])
    if n_lines * n_px > MAX_TEXTURE_PIXELS or n_lines == 0 or n_px == 0:
        raise SceneError(
            path, f"texture is {n_px} x {n_lines} pixels (allowed: 1 .. {MAX_TEXTURE_PIXELS} pixels)"
        )
    px = _rgbe_scanlines(path, data, nl + 1, n_lines, n_px)
    img = np.where(
        px[..., 3:] > 0, np.ldexp(px[..., :3].astype(np.float32), px[..., 3:].astype(np.int32) - 136), 0
    ).astype(np.float32)
    # rows along the first axis of the resolution line; Y runs upwards and X rightwards
    if m[2] == b"X":
        img = img.transpose(1, 0, 2)
        flip_y, flip_x = m[4] == b"+", m[1] == b"-"
    else:
        flip_y, flip_x = m[1] == b"+", m[4] == b"-"
    if flip_y:
        img = img[::-1]
    if flip_x:
        img = img[:, ::-1]
    return np.ascontiguousarray(img)


def _rgbe_scanlines(path, data, pos, n_lines, n_px) -> np.ndarray:
    """uint8 (n_lines, n_px, 4) decoded from data[pos:]."""
    out = np.empty((n_lines, n_px, 4), np.uint8)
    buf = np.frombuffer(data, np.uint8)
    size = len(data)
    for y in range(n_lines):
        if pos + 4 > size:
            raise SceneError(path, f"Radiance HDR is truncated at scanline {y} of {n_lines}")
        new_rle = 8 <= n_px < 0x8000 and data[pos] == 2 and data[pos + 1] == 2 and not data[pos + 2] & 0x80
        if new_rle:
            if (data[pos + 2] << 8 | data[pos + 3]) != n_px:
                raise SceneError(path, f"Radiance HDR scanline {y} has the wrong length")
            pos += 4
            for c in range(4):
                x = 0
                while x < n_px:
                    if pos >= size:
                        raise SceneError(path, f"Radiance HDR is truncated at scanline {y} of {n_lines}")
                    count = data[pos]
                    if count > 128:
                        count -= 128
                        if x + count > n_px or pos + 1 >= size:
                            raise SceneError(
                                path, f"Radiance HDR has corrupt run-length data in scanline {y}"
                            )
                        out[y, x : x + count, c] = data[pos + 1]
                        pos += 2
                    else:
                        if count == 0 or x + count > n_px or pos + 1 + count > size:
                            raise SceneError(
                                path, f"Radiance HDR has corrupt run-length data in scanline {y}"
                            )
                        out[y, x : x + count, c] = buf[pos + 1 : pos + 1 + count]
                        pos += 1 + count
                    x += count
            continue
        # flat pixels, and the old encoding's repeats: take the flat stretch up to each repeat
        x, shift = 0, 0
        while x < n_px:
            chunk = buf[pos : pos + 4 * (n_px - x)]
            if len(chunk) < 4:
                raise SceneError(path, f"Radiance HDR is truncated at scanline {y} of {n_lines}")
            q = chunk[: len(chunk) // 4 * 4].reshape(-1, 4)
            rep = np.flatnonzero((q[:, 0] == 1) & (q[:, 1] == 1) & (q[:, 2] == 1))
            k = int(rep[0]) if len(rep) else len(q)
            if k:
                out[y, x : x + k] = q[:k]
                x, pos, shift = x + k, pos + 4 * k, 0
            if k == len(q):
                if x < n_px:
                    raise SceneError(path, f"Radiance HDR is truncated at scanline {y} of {n_lines}")
                break
            count = int(q[k, 3]) << shift
            if x == 0 or x + count > n_px:
                raise SceneError(path, f"Radiance HDR has corrupt run-length data in scanline {y}")
            out[y, x : x + count] = out[y, x - 1]
            x, pos, shift = x + count, pos + 4, shift + 8
    return out


# }}}
