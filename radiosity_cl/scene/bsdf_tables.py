"""Tabulated and fitted quantities of the dielectric interfaces of plastics (Mitsuba's models):
Fresnel averages, rough-interface transmittance tables, a plastic's exit albedo.

Why here (the scene package): the renderer packs them into its material buffers
(``render/buffers.py``, read by kernels/materials.h) and the radiosity pass needs the same numbers
for a plastic's diffuse albedo (``Bsdf.diffuse_albedo``): one source for both.
"""

from __future__ import annotations

import numpy as np


def fresnel_diffuse_reflectance(eta: float) -> float:
    """Hemispherical average of the dielectric Fresnel reflectance for relative index *eta*
    (Mitsuba's fits: Egan & Hilgeman 1973 for eta < 1, d'Eon & Irving 2011 for eta > 1)."""
    if eta < 1:
        return -1.4399 * eta * eta + 0.7099 * eta + 0.6681 + 0.0636 / eta
    ie = 1.0 / eta
    return 0.919317 - 3.4793 * ie + 6.75335 * ie**2 - 7.80989 * ie**3 + 4.98554 * ie**4 - 1.36881 * ie**5


ROUGH_TABLE = 64  # RCL_ROUGH_TABLE in kernels/materials.h (Mitsuba's MTS_ROUGH_TRANSMITTANCE_RES)


def _fresnel_np(c, eta):
    """Unpolarised dielectric Fresnel reflectance for cos c > 0 from outside, relative eta (TIR -> 1)."""
    s2 = np.maximum(0.0, 1 - c * c) / (eta * eta)
    tir = s2 >= 1
    ct = np.sqrt(np.maximum(0.0, 1 - s2))
    with np.errstate(invalid="ignore", divide="ignore"):
        rs = (c - eta * ct) / (c + eta * ct)
        rp = (eta * c - ct) / (eta * c + ct)
        r = 0.5 * (rs * rs + rp * rp)
    # np.where(tir, 1, np.nan_to_num(r, nan=1)) without its passes over all of r: for c, ct >= 0 and
    # eta > 0, |rs|, |rp| <= 1 and 0/0 needs ct = 0 (total internal reflection), so only a c < 0
    # out of the domain makes r infinite or NaN
    bad = ~np.isfinite(r)
    if bad.any():
        r[bad] = np.nan_to_num(r[bad], nan=1.0)
    r[tir] = 1.0
    return r


def _smith_g1_np(ggx, alpha, vz, vdm):
    t2 = np.maximum(0.0, 1 - vz * vz) / np.maximum(vz * vz, 1e-300)
    if ggx:
        g = 2 / (1 + np.sqrt(1 + alpha * alpha * t2))
    else:
        a = 1 / (alpha * np.sqrt(np.maximum(t2, 1e-300)))
        g = np.where(a >= 1.6, 1.0, (3.535 * a + 2.181 * a * a) / (1 + 2.276 * a + 2.577 * a * a))
    return np.where(vdm * vz > 0, g, 0.0)


MU_CHUNK = 8  # incident directions evaluated together, as rows of (8, 18432) float64 arrays


def _microfacet_albedo(mu, eta, alpha, ggx, transmit, n_theta=384, n_phi=48):
    """Directional albedo of a rough dielectric interface seen from cos *mu*: reflection
    R(mu) = int F D G / (4 mu) dw_o, or (transmit) the refracted part, E over visible normals of
    (1 - F) G1(wo) as Mitsuba's eval_transmittance. Midpoint quadrature over normals drawn from
    D(m) cos(m) (tan^2 warp), reweighted to the visible-normal density."""
    return _microfacet_albedos(mu, alpha, ggx, [(eta, transmit)], n_theta, n_phi)[0]


def _microfacet_albedos(mu, alpha, ggx, cases, n_theta=384, n_phi=48):
    """:func:`_microfacet_albedo` for each (eta, transmit) of *cases* at one roughness: the
    normals and their visible-normal weights depend on mu and alpha only, so they are computed
    once for all cases. Vectorised over chunks of mu (rows of 2-D arrays): every element goes
    through the same float64 operations as one mu at a time would, and each row's mean is the
    same reduction, so the results are bit-identical to a loop over mu."""
    mu = np.atleast_1d(np.asarray(mu, np.float64))
    u1 = (np.arange(n_theta) + 0.5) / n_theta
    phi = (np.arange(n_phi) + 0.5) / n_phi * 2 * np.pi
    if ggx:
        grid = _ggx_grid(u1, phi)
    else:
        tan2 = -alpha * alpha * np.log(1 - u1)
        ct = 1 / np.sqrt(1 + tan2)
        st = np.sqrt(1 - ct * ct)
        bx = (st[:, None] * np.cos(phi)[None, :]).ravel()
        by = (st[:, None] * np.sin(phi)[None, :]).ravel()
        bz = np.repeat(ct, n_phi)
    out = np.empty((len(cases), len(mu)))
    for a in range(0, len(mu), MU_CHUNK):
        m = mu[a : a + MU_CHUNK, None]
        wx, wz = np.sqrt(np.maximum(0.0, 1 - m * m)), m
        if ggx:  # GGX: visible normals directly (Heitz 2018), the tails converge slowly otherwise
            hx, hy, hz = _ggx_visible_normals(alpha, wx[:, 0], wz[:, 0], grid)
            d = wx * hx + wz * hz
            vis = np.where(d > 0, 1.0, 0.0)
        else:
            hx, hy, hz = bx, by, bz
            d = wx * hx + wz * hz  # wi . h
            vis = np.where(d > 0, _smith_g1_np(ggx, alpha, wz, d) * d / (m * hz), 0.0)  # VNDF / (D cos)
        dc = np.clip(d, 0, 1)
        for k, (eta, transmit) in enumerate(cases):
            f = _fresnel_np(dc, eta)
            if transmit:
                eta_ti = 1.0 / eta
                c_t2 = 1 - eta_ti * eta_ti * (1 - d * d)
                c_t = -np.sqrt(np.maximum(c_t2, 0.0))
                kk = d * eta_ti + c_t
                ox, oy, oz = hx * kk - eta_ti * wx, hy * kk, hz * kk - eta_ti * wz
                odm = ox * hx + oy * hy + oz * hz
                g = _smith_g1_np(ggx, alpha, oz, odm) * (1 - f)
                ok = (oz * wz < 0) & (c_t2 > 0)
            else:
                oz = 2 * d * hz - wz
                g = _smith_g1_np(ggx, alpha, oz, d) * f
                ok = oz > 0
            out[k, a : a + len(m)] = np.where(ok, g * vis, 0.0).mean(axis=1)
    return out


def _ggx_grid(u1, phi):
    """The (u1, phi) grid's disc points of :func:`_ggx_visible_normals` (independent of wi)."""
    r = np.sqrt(u1)[:, None]
    p1 = (r * np.cos(phi)[None, :]).ravel()
    p2 = (r * np.sin(phi)[None, :]).ravel()
    return p1, p2, np.sqrt(np.maximum(0, 1 - p1 * p1))


def _ggx_visible_normals(alpha, wx, wz, grid):
    """Heitz (2018) visible-normal sampling of GGX for wi = (wx, 0, wz) (arrays of m directions)
    on a (u1, phi) grid (:func:`_ggx_grid`): (m, n) arrays of the normals' components."""
    vx, vz = alpha * wx, wz
    ln = np.hypot(vx, vz)
    vx, vz = vx / ln, vz / ln
    t1 = np.where((vx > 0)[:, None], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0])  # (-vy, vx, 0)/|.|
    vh = np.stack([vx, np.zeros_like(vx), vz], 1)
    t2 = np.cross(vh, t1)
    p1, p2, q = grid
    sw = (0.5 * (1 + vz))[:, None]
    p2 = (1 - sw) * q + sw * p2
    p3 = np.sqrt(np.maximum(0, 1 - p1 * p1 - p2 * p2))
    n0, n1, n2 = (p1 * t1[:, j, None] + p2 * t2[:, j, None] + p3 * vh[:, j, None] for j in range(3))
    hx, hy, hz = alpha * n0, alpha * n1, np.maximum(1e-6, n2)
    # |h| bit for bit as np.linalg.norm(axis=-1) sums it, ((+0 + x^2) + y^2) + z^2, which is
    # (x^2 + y^2) + z^2 for squares (never -0); without its strided reduction over an axis of 3
    ln = np.sqrt((hx * hx + hy * hy) + hz * hz)
    return hx / ln, hy / ln, hz / ln


def microfacet_reflectance(mu, eta, alpha, ggx):
    return _microfacet_albedo(mu, eta, alpha, ggx, transmit=False)


def microfacet_transmittance(mu, eta, alpha, ggx):
    return _microfacet_albedo(mu, eta, alpha, ggx, transmit=True)


def rough_plastic_tables(eta, alpha, ggx):
    """(external transmittance table (ROUGH_TABLE,), internal reflectance) as Mitsuba's
    roughplastic precomputes them: t(mu_i) = eval_transmittance(mu_i), mu_i = max(1e-6, i / 63);
    internal = 2 mean(R_{1/eta}(mu_i) mu_i)."""
    mu = np.maximum(1e-6, np.arange(ROUGH_TABLE) / (ROUGH_TABLE - 1))
    ext, refl = _microfacet_albedos(mu, alpha, ggx, [(eta, True), (1 / eta, False)])
    internal = 2 * np.mean(refl * mu)
    return ext.astype(np.float32), float(internal)


_ROUGH_CACHE: dict = {}


def _rough_cached(eta, alpha, ggx):
    key = (round(eta, 7), round(alpha, 7), bool(ggx))
    if key not in _ROUGH_CACHE:
        _ROUGH_CACHE[key] = rough_plastic_tables(eta, alpha, ggx)
    return _ROUGH_CACHE[key]


def plastic_exit_albedo(type, eta, alpha=0.1, ggx=False) -> float:
    """E_o = int w(mu) 2 mu dmu of a plastic's interface weight w: 1 - F (smooth) or the tabulated
    rough transmittance (interpolated as the kernel does)."""
    mu = (np.arange(4096) + 0.5) / 4096
    if type == "plastic":
        w = 1 - _fresnel_np(mu, eta)
    else:
        tab = _rough_cached(eta, alpha, ggx)[0].astype(np.float64)
        x = mu * (ROUGH_TABLE - 1)
        i = np.minimum(x.astype(int), ROUGH_TABLE - 2)
        f = x - i
        w = (1 - f) * tab[i] + f * tab[i + 1]
    return float(np.mean(w * 2 * mu))


def plastic_radiosity_albedo(
    rho, type: str, eta: float, alpha: float = 0.1, ggx: bool = False, nonlinear: bool = False
) -> np.ndarray:
    """What a plastic's diffuse lobe reflects of uniform incident radiance: the hemispherical
    average (1/pi) int int f_d cos_i cos_o dw_i dw_o of kernels/materials.h's diffuse lobe
    f_d = rho_eff (1 - s(mu_i)) (1 - s(mu_o)) / (pi eta^2), s the interface's specular weight
    (Fresnel reflectance, or 1 - the rough interface's transmittance), i.e. rho_eff E^2 / eta^2 with
    E = :func:`plastic_exit_albedo` = int (1 - s(mu)) 2 mu dmu and rho_eff = rho / (1 - rho F_int)
    (nonlinear) or rho / (1 - F_int), F_int the interface's internal diffuse reflectance (Mitsuba's
    plastic and roughplastic). The specular or glossy lobe is not included (the radiosity pass models
    the diffuse part only). *rho*: any shape, the last axis RGB."""
    rho = np.asarray(rho, np.float64)
    alpha = max(float(alpha), 1e-4)
    if eta == 1:
        f_int = 0.0
    elif type == "roughplastic":
        f_int = _rough_cached(eta, alpha, ggx)[1]
    else:
        f_int = fresnel_diffuse_reflectance(1.0 / eta)
    E = plastic_exit_albedo(type, eta, alpha, ggx)
    return rho / (1.0 - (rho * f_int if nonlinear else f_int)) * (E * E / (eta * eta))
