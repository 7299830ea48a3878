"""4x4 transforms with Mitsuba 3's conventions (float64, column vectors, ``p' = M @ p``).

Why: ``to_world`` in scene files is a list of operations (``translate``, ``rotate``, ``scale``,
``matrix``, ``lookat``) applied in the order written, each one left-multiplying the result
so far (Mitsuba: ``<translate/><rotate/>`` is ``R @ T``). Kept apart from the XML code so the
dict loader and the tests use the same math.
"""

from __future__ import annotations

import numpy as np


def translate(v) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = np.asarray(v, np.float64)
    return m


def scale(v) -> np.ndarray:
    v = np.broadcast_to(np.asarray(v, np.float64), (3,))
    return np.diag([v[0], v[1], v[2], 1.0])


def rotate(axis, angle_deg: float) -> np.ndarray:
    """Right-handed rotation by *angle_deg* degrees about the unit *axis* (Rodrigues).

    Exactly Mitsuba 3's formula, which does NOT normalise the axis: a non-unit axis gives a
    matrix that is not a rotation (the XML reader warns about it).
    """
    a = np.asarray(axis, np.float64)
    n = np.linalg.norm(a)
    if not np.isfinite(n) or n == 0:
        raise ValueError("rotation axis must be a non-zero vector")
    x, y, z = a
    t = np.radians(angle_deg)
    s, c = np.sin(t), np.cos(t)
    C = 1 - c
    m = np.eye(4)
    m[:3, :3] = [
        [x * x * C + c, x * y * C - z * s, x * z * C + y * s],
        [x * y * C + z * s, y * y * C + c, y * z * C - x * s],
        [x * z * C - y * s, y * z * C + x * s, z * z * C + c],
    ]
    return m


def coordinate_system(n):
    """Two unit vectors orthogonal to unit *n* (Duff et al. 2017, as Mitsuba's ``coordinate_system``)."""
    n = np.asarray(n, np.float64)
    sign = 1.0 if n[2] >= 0 else -1.0
    a = -1.0 / (sign + n[2])
    b = n[0] * n[1] * a
    s = np.array([1 + sign * n[0] * n[0] * a, sign * b, -sign * n[0]])
    t = np.array([b, sign + n[1] * n[1] * a, -n[1]])
    return s, t


def look_at(origin, target, up=None) -> np.ndarray:
    """Mitsuba's ``look_at``: columns (left, up', dir, origin); local +z looks at *target*.

    Local +x is ``normalize(cross(up, dir))``, which is the LEFT of the image for a camera.
    """
    o = np.asarray(origin, np.float64)
    d = np.asarray(target, np.float64) - o
    dn = np.linalg.norm(d)
    if not np.isfinite(dn) or dn == 0:
        raise ValueError("lookat: origin and target coincide")
    d = d / dn
    if up is None:
        up = coordinate_system(d)[0]
    up = np.asarray(up, np.float64)
    left = np.cross(up, d)
    ln = np.linalg.norm(left)
    if not np.isfinite(ln) or ln == 0:
        raise ValueError("lookat: 'up' is parallel to the viewing direction")
    left = left / ln
    new_up = np.cross(d, left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left, new_up, d, o
    return m


def as_matrix(value) -> np.ndarray:
    """A 4x4 float64 matrix from a numpy array, nested lists, a 3x3, or an object with ``.matrix``
    (e.g. ``mitsuba.ScalarTransform4f``)."""
    if hasattr(value, "matrix"):
        value = value.matrix
    m = np.array(value, np.float64)
    if m.size == 9:
        out = np.eye(4)
        out[:3, :3] = m.reshape(3, 3)
        m = out
    elif m.size == 16:
        m = m.reshape(4, 4)
    else:
        raise ValueError(f"a transform needs 16 (or 9) numbers, got {m.size}")
    if not np.all(np.isfinite(m)):
        raise ValueError("transform has non-finite entries")
    return m


def apply_points(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Transform (N, 3) points (homogeneous divide when the last row is not (0, 0, 0, 1))."""
    p = np.asarray(p, np.float64)
    out = p @ m[:3, :3].T + m[:3, 3]
    if not np.array_equal(m[3], [0, 0, 0, 1]):
        w = p @ m[3, :3] + m[3, 3]
        out = out / w[:, None]
    return out


def apply_normals(m: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Transform (N, 3) normals by the inverse transpose of the linear part, renormalised."""
    a = m[:3, :3]
    # cofactor matrix = det(A) * inverse(A)^T, defined for singular A too; keep the inverse-transpose's sign
    cof = np.stack(
        [np.cross(a[:, 1], a[:, 2]), np.cross(a[:, 2], a[:, 0]), np.cross(a[:, 0], a[:, 1])], axis=1
    )
    det = np.linalg.det(a)
    inv_t = cof * (-1.0 if det < 0 else 1.0)
    out = np.asarray(n, np.float64) @ inv_t.T
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, length, out=np.zeros_like(out), where=length > 0)
