"""Colour on the host: the one luminance weighting of linear RGB.

Why: the host weighs RGB by brightness in the light CDF (``render/buffers.light_tables``) and in
the radiosity pass's error estimate and pilot (``radiosity/api.py``); both use the weights of the
kernels' ``rcl_luminance`` (``kernels/sampling.h``): the Y row of the linear sRGB (Rec. 709
primaries, D65 white) to CIE XYZ matrix (IEC 61966-2-1), as Mitsuba 3 and pbrt use them.
"""

from __future__ import annotations

import numpy as np

#: Y of linear Rec. 709 RGB (``kernels/sampling.h: rcl_luminance``); they sum to 1 (white is Y = 1)
LUMINANCE_WEIGHTS = (0.212671, 0.715160, 0.072169)


def luminance(rgb) -> np.ndarray:
    """float64 luminance of linear RGB: (..., 3) -> (...)."""
    return np.asarray(rgb, np.float64) @ np.array(LUMINANCE_WEIGHTS)
