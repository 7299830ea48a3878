"""The one luminance (radiosity_cl/color.py) that the light CDF, the radiosity pilot and its error
estimate use.

Oracles: the Y row of the linear RGB -> CIE XYZ matrix built from the Rec. 709 primaries and
the D65 white point (ITU-R BT.709 chromaticities; Poynton 2003, ch. 23); the constants of the
kernels' ``rcl_luminance`` (kernels/sampling.h), which weigh the same RGB on the device.
"""

from __future__ import annotations

import re

import numpy as np

from radiosity_cl.color import LUMINANCE_WEIGHTS, luminance
from tests.conftest import ROOT


def _rec709_y_row(white_xy=(0.3127, 0.3290)):
    """Y of each primary in the RGB -> XYZ matrix whose (1, 1, 1) is the white point at Y = 1."""
    prim = np.array([(0.64, 0.33), (0.30, 0.60), (0.15, 0.06)])
    xyz = np.array([[x / y, 1.0, (1 - x - y) / y] for x, y in prim]).T  # columns: R, G, B at Y = 1
    wx, wy = white_xy
    white = np.array([wx / wy, 1.0, (1 - wx - wy) / wy])
    return np.linalg.solve(xyz, white)  # the Y row (row 1 is all ones)


def test_weights_are_the_rec709_y_row():
    w = np.array(LUMINANCE_WEIGHTS)
    # the 4-digit white point of BT.709 fixes the row to about 4e-5
    assert np.allclose(w, _rec709_y_row(), rtol=0, atol=5e-5)
    assert abs(w.sum() - 1.0) < 1e-12


def test_kernels_weigh_rgb_the_same():
    src = (ROOT / "kernels" / "sampling.h").read_text()
    m = re.search(r"float\s+rcl_luminance\s*\(float3\s+c\)\s*\{\s*return\s+([^;]*);", src)
    assert m, "rcl_luminance not found in kernels/sampling.h"
    consts = [float(x) for x in re.findall(r"([0-9]*\.[0-9]+)f\s*\*\s*c\.[xyz]", m.group(1))]
    assert consts == list(LUMINANCE_WEIGHTS)


def test_luminance_shapes_and_values():
    rgb = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 1.0]], np.float32)
    got = luminance(rgb)
    assert got.dtype == np.float64 and got.shape == (4,)
    assert np.array_equal(got[:3], np.array(LUMINANCE_WEIGHTS))
    assert abs(got[3] - 1.0) < 1e-12
    assert luminance(rgb.reshape(2, 2, 3)).shape == (2, 2)
