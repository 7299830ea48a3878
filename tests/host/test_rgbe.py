"""The Radiance HDR (RGBE) reader (scene/textures.py _load_rgbe), used by envmap and bitmap files.

Oracles: Mitsuba 3's own reader (mi.Bitmap, scalar_rgb) on the same bytes, for files Mitsuba
writes (new run-length encoding) and for files written here flat and in the new encoding with
literal and repeat runs; the old encoding (repeat pixels) against Mitsuba reading the same pixels
flat (its reader has no old encoding); every orientation of the resolution line against the
standard one, with the file's scanline order derived here pixel by pixel from the Radiance
format's definition; corrupt and unsupported files refused with one-line reasons, and with exit
code 2 through the CLI.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from radiosity_cl.errors import SceneError
from radiosity_cl.scene.textures import load_bitmap

mi = pytest.importorskip("mitsuba")
mi.set_variant("scalar_rgb")


def random_pixels(h, w, seed=0, runs=True):
    """uint8 (h, w, 4) RGBE pixels: mantissas >= 2 (no (1, 1, 1, e) pixel, which the old encoding
    reads as a repeat), exponents near 128, some zero pixels, and horizontal runs of equal pixels."""
    rng = np.random.default_rng(seed)
    px = rng.integers(2, 256, (h, w, 4)).astype(np.uint8)
    px[..., 3] = rng.integers(118, 140, (h, w))
    px[rng.random((h, w)) < 0.05] = 0
    if runs:
        for y in range(h):
            for _ in range(3):
                a = int(rng.integers(0, w))
                px[y, a : a + int(rng.integers(2, 200))] = px[y, a]
    return px


def decode(px):
    """Mitsuba's conversion, done here: m 2^(e - 136), 0 where e = 0."""
    m, e = px[..., :3].astype(np.float64), px[..., 3:].astype(np.int64)
    return np.where(e > 0, m * np.exp2(e - 136.0), 0.0)


def header(res, fmt=b"FORMAT=32-bit_rle_rgbe\n"):
    return b"#?RADIANCE\n# written by the test\n" + fmt + b"EXPOSURE=1.0\n\n" + res + b"\n"


def encode_new_rle(line):
    """One scanline (w, 4) in the new encoding: runs of >= 3 equal bytes as repeats (<= 127),
    the rest as literals (<= 128)."""
    w = len(line)
    out = bytearray([2, 2, w >> 8, w & 255])
    for c in range(4):
        v = line[:, c]
        x = 0
        while x < w:
            r = 1
            while x + r < w and r < 127 and v[x + r] == v[x]:
                r += 1
            if r >= 3:
                out += bytes([128 + r, v[x]])
                x += r
                continue
            a = x
            while x < w and x - a < 128:
                if x + 2 < w and v[x] == v[x + 1] == v[x + 2]:
                    break
                x += 1
            out += bytes([x - a]) + v[a:x].tobytes()
    return bytes(out)


def encode_old_rle(line):
    """One scanline in the old encoding: a pixel, then its repeats as (1, 1, 1, n) pixels, n in
    base 256 from the lowest byte (each further repeat pixel counts n << 8 more)."""
    out = bytearray()
    x = 0
    while x < len(line):
        r = 1
        while x + r < len(line) and np.array_equal(line[x + r], line[x]):
            r += 1
        out += line[x].tobytes()
        n = r - 1
        while n > 0:
            out += bytes([1, 1, 1, n & 255])
            n >>= 8
        x += r
    return bytes(out)


def write(tmp_path, name, data):
    p = tmp_path / name
    p.write_bytes(data)
    return p


def mitsuba(path):
    return np.array(mi.Bitmap(str(path)), np.float64)


def test_file_written_by_mitsuba(tmp_path):
    img = np.random.default_rng(1).lognormal(0, 2, (37, 64, 3)).astype(np.float32)
    img[3:9, 10:50] = 2.5  # long runs
    p = tmp_path / "m.hdr"
    mi.Bitmap(img).write(str(p))
    data = p.read_bytes()
    assert b"\n\n-Y 37 +X 64\n\x02\x02\x00\x40" in data  # new run-length encoding
    ours = load_bitmap(p)
    assert ours.dtype == np.float32 and ours.shape == (37, 64, 3)
    assert np.array_equal(ours, mitsuba(p).astype(np.float32))
    # 8-bit mantissas under the pixel's shared exponent
    assert np.all(np.abs(ours - img) <= img.max(2, keepdims=True) * 2.0**-7)


@pytest.mark.parametrize("w", [4, 8, 300])
def test_flat_and_new_rle_match_mitsuba(tmp_path, w):
    """w = 4 is below the encoding's minimum width: always flat."""
    px = random_pixels(5, w, seed=w)
    res = f"-Y 5 +X {w}".encode()
    flat = write(tmp_path, "flat.hdr", header(res) + px.tobytes())
    rle = write(tmp_path, "rle.hdr", header(res) + b"".join(encode_new_rle(line) for line in px))
    ref = mitsuba(flat)
    np.testing.assert_array_equal(ref, decode(px))
    np.testing.assert_array_equal(load_bitmap(flat), ref)
    if w >= 8:
        assert len(rle.read_bytes()) < len(flat.read_bytes())  # runs were used
        np.testing.assert_array_equal(mitsuba(rle), ref)
        np.testing.assert_array_equal(load_bitmap(rle), ref)


def test_old_rle(tmp_path):
    px = random_pixels(6, 700, seed=3)
    px[2] = random_pixels(1, 700, seed=4, runs=False)[0]
    px[2, 4:600] = px[2, 4]  # 595 repeats: two repeat pixels (595 = 83 + 2 << 8)
    res = b"-Y 6 +X 700"
    old = write(tmp_path, "old.hdr", header(res) + b"".join(encode_old_rle(line) for line in px))
    assert b"\x01\x01\x01\x53\x01\x01\x01\x02" in old.read_bytes()
    flat = write(tmp_path, "flat.hdr", header(res) + px.tobytes())
    np.testing.assert_array_equal(load_bitmap(old), mitsuba(flat))


ORIENTATIONS = [
    "-Y {h} +X {w}",
    "+Y {h} +X {w}",
    "-Y {h} -X {w}",
    "+Y {h} -X {w}",
    "+X {w} -Y {h}",
    "+X {w} +Y {h}",
    "-X {w} -Y {h}",
    "-X {w} +Y {h}",
]


@pytest.mark.parametrize("res", ORIENTATIONS)
def test_orientations(tmp_path, res):
    """Radiance's resolution line: the first axis is the scanlines' order, the second the pixels'
    within each; -Y runs down from the top row, +Y up from the bottom, +X from the left."""
    h, w = 9, 13
    px = random_pixels(h, w, seed=5, runs=False)
    tok = res.split()
    (s1, a1), (s2, a2) = (tok[0][0], tok[0][1]), (tok[2][0], tok[2][1])
    n1, n2 = (h, w) if a1 == "Y" else (w, h)
    body = np.zeros((n1, n2, 4), np.uint8)
    for i in range(n1):
        for j in range(n2):
            k1 = i if (s1 == "-") == (a1 == "Y") else n1 - 1 - i
            k2 = j if (s2 == "-") == (a2 == "Y") else n2 - 1 - j
            row, col = (k1, k2) if a1 == "Y" else (k2, k1)
            body[i, j] = px[row, col]
    p = write(tmp_path, "o.hdr", header(res.format(h=h, w=w).encode()) + body.tobytes())
    np.testing.assert_array_equal(load_bitmap(p), decode(px).astype(np.float32))


CORRUPT = {
    "signature": (b"RADIANCE\n\n-Y 1 +X 8\n" + bytes(32), "no '#?' signature"),
    "no end of header": (b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n", "has no end"),
    "xyze": (
        header(b"-Y 1 +X 8", b"FORMAT=32-bit_rle_xyze\n") + bytes(32),
        "'32-bit_rle_xyze' is not supported",
    ),
    "resolution": (header(b"-Y 2 -Y 8") + bytes(64), "no valid resolution line"),
    "resolution text": (header(b"512 x 256") + bytes(64), "no valid resolution line"),
    "zero size": (header(b"-Y 0 +X 8"), "texture is 8 x 0 pixels"),
    "huge": (header(b"-Y 100000 +X 100000"), "texture is 100000 x 100000 pixels"),
    "truncated flat": (header(b"-Y 2 +X 4") + bytes(20), "truncated at scanline 1 of 2"),
    "truncated rle": (header(b"-Y 1 +X 8") + bytes([2, 2, 0, 8, 136, 7]), "truncated at scanline 0 of 1"),
    "rle width": (header(b"-Y 1 +X 8") + bytes([2, 2, 0, 9]) + bytes(40), "scanline 0 has the wrong length"),
    "rle zero count": (
        header(b"-Y 1 +X 8") + bytes([2, 2, 0, 8, 0, 5]),
        "corrupt run-length data in scanline 0",
    ),
    "rle overrun": (
        header(b"-Y 1 +X 8") + bytes([2, 2, 0, 8, 137, 5]),
        "corrupt run-length data in scanline 0",
    ),
    "old repeat first": (header(b"-Y 1 +X 4") + bytes([1, 1, 1, 3]), "corrupt run-length data in scanline 0"),
    "old repeat overrun": (header(b"-Y 1 +X 4") + bytes([9, 9, 9, 9, 1, 1, 1, 4]), "corrupt run-length data"),
}


@pytest.mark.parametrize("case", list(CORRUPT))
def test_corrupt_files_are_refused(tmp_path, case):
    data, reason = CORRUPT[case]
    p = write(tmp_path, "bad.hdr", data)
    with pytest.raises(SceneError) as exc:
        load_bitmap(p)
    assert reason in str(exc.value) and "\n" not in str(exc.value)


def test_corrupt_envmap_through_the_cli(tmp_path, capsys):
    from radiosity_cl import cli

    write(tmp_path, "sky.hdr", header(b"-Y 4 +X 8") + bytes([2, 2, 0, 8, 0]))
    xml = tmp_path / "s.xml"
    xml.write_text(
        '<scene version="3.0.0"><emitter type="envmap"><string name="filename" value="sky.hdr"/>'
        '</emitter><shape type="rectangle"><bsdf type="diffuse"/></shape></scene>'
    )
    rc = cli.main(["render", str(xml), "-o", str(tmp_path / "x.exr")])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert "sky.hdr" in lines[0] and "corrupt run-length data in scanline 0" in lines[0], err
    assert not (tmp_path / "x.exr").exists()


def test_texture_path_suffixes(tmp_path):
    """.hdr, .rgbe and .pic all name Radiance pictures."""
    px = random_pixels(2, 8, runs=False)
    for suffix in (".hdr", ".rgbe", ".pic"):
        p = write(tmp_path, "t" + suffix, header(b"-Y 2 +X 8") + px.tobytes())
        np.testing.assert_array_equal(load_bitmap(Path(p)), decode(px).astype(np.float32))


def test_old_rle_long_run(tmp_path):
    """A run that needs three repeat pixels: 69,999 = 0x6F + 0x11 << 8 + 0x01 << 16."""
    px = random_pixels(1, 70002, seed=6, runs=False)
    px[0, 1:70001] = px[0, 1]
    res = b"-Y 1 +X 70002"
    old = write(tmp_path, "old.hdr", header(res) + encode_old_rle(px[0]))
    assert b"\x01\x01\x01\x6f\x01\x01\x01\x11\x01\x01\x01\x01" in old.read_bytes()
    flat = write(tmp_path, "flat.hdr", header(res) + px.tobytes())
    np.testing.assert_array_equal(load_bitmap(old), mitsuba(flat))
