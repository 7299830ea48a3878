"""The rough interfaces' albedo tables (``scene.bsdf_tables``), vectorised over incident
directions and shared between the transmittance and the internal reflectance, against a plain
loop over one incident direction at a time (the quadrature as written in its docstring, with
numpy's own reductions): bit-identical, so the vectorisation changes no table, no albedo and
no image. Their accuracy is checked against Mitsuba 3 in test_radiosity_albedo.py and
tests/kernels/test_materials.py."""

from __future__ import annotations

import numpy as np
import pytest

from radiosity_cl.scene import bsdf_tables as bt


def _ggx_vn_one(alpha, wx, wz, u1, phi):
    vx, vz = alpha * wx, wz
    ln = np.hypot(vx, vz)
    vx, vz = vx / ln, vz / ln
    t1 = np.array([0.0, 1.0, 0.0]) if vx > 0 else np.array([1.0, 0.0, 0.0])
    vh = np.array([vx, 0.0, vz])
    t2 = np.cross(vh, t1)
    r = np.sqrt(u1)[:, None]
    p1 = (r * np.cos(phi)[None, :]).ravel()
    p2 = (r * np.sin(phi)[None, :]).ravel()
    sw = 0.5 * (1 + vz)
    p2 = (1 - sw) * np.sqrt(np.maximum(0, 1 - p1 * p1)) + sw * p2
    p3 = np.sqrt(np.maximum(0, 1 - p1 * p1 - p2 * p2))
    n = p1[:, None] * t1 + p2[:, None] * t2 + p3[:, None] * vh
    h = np.stack([alpha * n[:, 0], alpha * n[:, 1], np.maximum(1e-6, n[:, 2])], 1)
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    return h[:, 0], h[:, 1], h[:, 2]


def _fresnel_one(c, eta):
    s2 = np.maximum(0.0, 1 - c * c) / (eta * eta)
    tir = s2 >= 1
    ct = np.sqrt(np.maximum(0.0, 1 - s2))
    with np.errstate(invalid="ignore", divide="ignore"):
        rs = (c - eta * ct) / (c + eta * ct)
        rp = (eta * c - ct) / (eta * c + ct)
        return np.where(tir, 1.0, np.nan_to_num(0.5 * (rs * rs + rp * rp), nan=1.0))


def _albedo_loop(mu, eta, alpha, ggx, transmit, n_theta, n_phi):
    """One incident direction at a time."""
    u1 = (np.arange(n_theta) + 0.5) / n_theta
    phi = (np.arange(n_phi) + 0.5) / n_phi * 2 * np.pi
    tan2 = -alpha * alpha * np.log(1 - u1)
    ct = 1 / np.sqrt(1 + tan2)
    st = np.sqrt(1 - ct * ct)
    bx = (st[:, None] * np.cos(phi)[None, :]).ravel()
    by = (st[:, None] * np.sin(phi)[None, :]).ravel()
    bz = np.repeat(ct, n_phi)
    out = []
    for m in np.atleast_1d(mu):
        wx, wz = np.sqrt(max(0.0, 1 - m * m)), m
        if ggx:
            hx, hy, hz = _ggx_vn_one(alpha, wx, wz, u1, phi)
            d = wx * hx + wz * hz
            vis = np.where(d > 0, 1.0, 0.0)
        else:
            hx, hy, hz = bx, by, bz
            d = wx * hx + wz * hz
            vis = np.where(d > 0, bt._smith_g1_np(ggx, alpha, wz, d) * d / (m * hz), 0.0)
        f = _fresnel_one(np.clip(d, 0, 1), eta)
        if transmit:
            eta_ti = 1.0 / eta
            c_t2 = 1 - eta_ti * eta_ti * (1 - d * d)
            c_t = -np.sqrt(np.maximum(c_t2, 0.0))
            k = d * eta_ti + c_t
            ox, oy, oz = hx * k - eta_ti * wx, hy * k, hz * k - eta_ti * wz
            odm = ox * hx + oy * hy + oz * hz
            g = bt._smith_g1_np(ggx, alpha, oz, odm) * (1 - f)
            ok = (oz * wz < 0) & (c_t2 > 0)
        else:
            oz = 2 * d * hz - wz
            g = bt._smith_g1_np(ggx, alpha, oz, d) * f
            ok = oz > 0
        out.append(np.where(ok, g * vis, 0.0).mean())
    return np.array(out)


# the bathroom's three GGX plastics, Beckmann, eta < 1 (total internal reflection), near-smooth
PARAMS = [
    (1.5 / 1.000277, 0.1, True),
    (1.5 / 1.000277, 0.2, True),
    (1.4 / 1.000277, 0.3, False),
    (1 / 1.5, 0.3, True),
    (1.6, 1e-4, False),
]


@pytest.mark.parametrize("eta,alpha,ggx", PARAMS)
@pytest.mark.parametrize("transmit", [False, True])
def test_vectorised_albedo_is_the_loop_bit_for_bit(eta, alpha, ggx, transmit):
    # 21 directions: not a multiple of the chunk, and mu = 1 (the other tangent of the GGX frame)
    mu = np.r_[np.maximum(1e-6, np.arange(20) / 19), 0.37]
    with np.errstate(over="ignore", invalid="ignore"):
        want = _albedo_loop(mu, eta, alpha, ggx, transmit, 48, 12)
        got = bt._microfacet_albedos(mu, alpha, ggx, [(eta, transmit)], 48, 12)[0]
    assert got.tobytes() == want.tobytes()


def test_tables_are_the_loop_bit_for_bit_at_full_resolution():
    """rough_plastic_tables (both quantities from one pass over the normals) at the default
    quadrature (384 x 48 normals, 64 directions), the bathroom's commonest plastic."""
    eta, alpha = 1.5 / 1.000277, 0.1
    mu = np.maximum(1e-6, np.arange(bt.ROUGH_TABLE) / (bt.ROUGH_TABLE - 1))
    ext, internal = bt.rough_plastic_tables(eta, alpha, True)
    want_ext = _albedo_loop(mu, eta, alpha, True, True, 384, 48).astype(np.float32)
    want_int = float(2 * np.mean(_albedo_loop(mu, 1 / eta, alpha, True, False, 384, 48) * mu))
    assert ext.tobytes() == want_ext.tobytes()
    assert internal == want_int


def test_fresnel_edges():
    """Grazing incidence, total internal reflection (eta < 1) and, out of the domain, a c < 0 for
    which the formula's denominators vanish (inf, nan_to_num's largest float): as the loop."""
    c = np.r_[0.0, -0.0, np.linspace(0, 1, 1001), 1.0]
    for eta in (1.5, 1 / 1.5, 1.0, 0.9, 2.4):
        assert bt._fresnel_np(c, eta).tobytes() == _fresnel_one(c, eta).tobytes()
    assert bt._fresnel_np(np.array([0.0]), 1 / 1.5)[0] == 1.0
    c = np.array([-0.7071067811865476, -0.7071067811865475, 0.5])  # c + ct = 0 at eta = 1
    with np.errstate(invalid="ignore", divide="ignore"):
        got, want = bt._fresnel_np(c, 1.0), _fresnel_one(c, 1.0)
    assert got.tobytes() == want.tobytes() and want[0] == np.finfo(np.float64).max
