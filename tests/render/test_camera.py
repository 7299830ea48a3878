"""The device camera against the numpy reference (Camera.generate_ray, Mitsuba's convention),
and the blur widths of depth of field and motion blur against the thin-lens and shutter formulas.

Oracles: the scene module's numpy pinhole/thin-lens camera (written independently from Mitsuba's
perspective/thinlens plugins); for blur, closed forms: a thin lens of aperture radius A focused
at distance f images a point at depth z as a disk of radius A |1 - z/f| (in world units at that
depth), so a straight edge becomes the disk's cumulative profile; an edge moving by D during
the shutter becomes a linear ramp of width D. The pixel box is integrated numerically.
Tolerance: 4 binomial standard errors per column (each sample sees the emitter or not) + 0.01.
"""

from __future__ import annotations

import numpy as np
import pytest

from radiosity_cl.render import api, methods
from radiosity_cl.scene.scene import Camera
from scenes import Builder, lookat


def test_device_camera_matches_reference(ctx, rng):
    cam = Camera(
        to_world=lookat([0.3, -0.2, 1.5], [0.1, 0.4, -2.0], [0.2, 1, 0]),
        fov=47.0,
        fov_axis="y",
        width=37,
        height=23,
        near_clip=0.05,
    )
    film = rng.random((500, 2))
    o, d, tmax = api.camera_rays(ctx, cam, film)
    ro, rd = cam.generate_ray(film[:, 0] * cam.width, film[:, 1] * cam.height)
    assert np.allclose(d, rd, atol=2e-6)
    local_z = (rd @ np.asarray(cam.to_world)[:3, :3])[:, 2]  # d . forward
    assert np.allclose(o, ro + rd * (cam.near_clip / local_z)[:, None], atol=2e-6)
    # thin lens
    lens = Camera(
        kind="thinlens",
        to_world=cam.to_world,
        fov=30.0,
        width=16,
        height=16,
        aperture_radius=0.2,
        focus_distance=3.0,
        near_clip=1e-4,
    )
    ap = rng.random((500, 2))
    o, d, _ = api.camera_rays(ctx, lens, film, ap)
    ro, rd = lens.generate_ray(film[:, 0] * 16, film[:, 1] * 16, ap)
    assert np.allclose(d, rd, atol=2e-6)
    assert np.allclose(o, ro, atol=1e-4)


def disk_cdf(t):
    """Fraction of the unit disk with x < t."""
    t = np.clip(t, -1, 1)
    return 0.5 + (t * np.sqrt(1 - t * t) + np.arcsin(t)) / np.pi


def edge_scene(camera, move=None):
    """An emitter covering world x > 0 at depth Z (normal towards the camera at the origin)."""
    b = Builder()
    Z = 4.0
    b.quad("edge", [0, 10, Z], [10, 10, Z], [10, -10, Z], [0, -10, Z], b.bsdf(0.0), emission=1.0)
    s = b.scene(camera)
    if move is not None:
        s.vertices_close = s.vertices + np.asarray(move, np.float32)
        s.shapes[0].moving = True
    return s, Z


METHODS = methods.names(debug=False)  # DOF and motion blur work in every method
#: the camera's rays are the same code in every method: the default suite checks direct (shadow rays
#: only), the others (a kernel build each for each feature) run with -m slow
CAMERA_METHODS = [m if m == "direct" else pytest.param(m, marks=pytest.mark.slow) for m in METHODS]


def column_profile(ctx, scene, spp, method="direct"):
    kw = dict(elements=8) if methods.get(method).needs_solution else {}
    img = api.render(ctx, scene, method=method, spp=spp, max_depth=1, seed=3, **kw)[0]
    return img[..., 0].mean(0), img.shape[0] * spp


def predicted(W, tan_x, Z, frac_of_x):
    """Mean over each pixel column of frac_of_x(world x at depth Z of the pinhole ray)."""
    sub = (np.arange(W)[:, None] + (np.arange(64) + 0.5)[None, :] / 64) / W
    X = (1 - 2 * sub) * tan_x * Z  # camera +x is image left (Mitsuba)
    return frac_of_x(X).mean(1)


@pytest.mark.parametrize("method", CAMERA_METHODS)
def test_depth_of_field_edge_width(ctx, method):
    W, H, spp = 64, 4, 256
    A, f = 0.05, 2.0
    cam = Camera(
        kind="thinlens",
        to_world=lookat([0, 0, 0], [0, 0, 1], [0, 1, 0]),
        fov=10.0,
        width=W,
        height=H,
        aperture_radius=A,
        focus_distance=f,
        rfilter="box",
    )
    scene, Z = edge_scene(cam)
    prof, n = column_profile(ctx, scene, spp, method)
    r = A * abs(1 - Z / f)
    tan_x = np.tan(np.radians(5.0))
    assert r / (2 * tan_x * Z / W) > 3  # the blur spans several pixels
    pred = predicted(W, tan_x, Z, lambda X: disk_cdf(X / r))
    se = np.sqrt(np.maximum(pred * (1 - pred), 1e-4) / n)
    assert np.all(np.abs(prof - pred) <= 4 * se + 0.01), np.max(np.abs(prof - pred))
    # and a pinhole renders the sharp edge (the check above is not satisfied by any blur)
    sharp = predicted(W, tan_x, Z, lambda X: (X > 0).astype(float))
    assert np.max(np.abs(sharp - pred)) > 0.3


@pytest.mark.parametrize("method", CAMERA_METHODS)
def test_motion_blur_edge_width(ctx, method):
    W, H, spp = 64, 4, 256
    D = 0.2
    cam = Camera(
        to_world=lookat([0, 0, 0], [0, 0, 1], [0, 1, 0]),
        fov=10.0,
        width=W,
        height=H,
        rfilter="box",
        shutter_open=0.0,
        shutter_close=1.0,
    )
    scene, Z = edge_scene(cam, move=[D, 0, 0])
    assert "motion" in scene.features()
    prof, n = column_profile(ctx, scene, spp, method)
    tan_x = np.tan(np.radians(5.0))
    pred = predicted(W, tan_x, Z, lambda X: np.clip(X / D, 0, 1))  # edge at x = t D, t in [0, 1)
    se = np.sqrt(np.maximum(pred * (1 - pred), 1e-4) / n)
    assert np.all(np.abs(prof - pred) <= 4 * se + 0.01), np.max(np.abs(prof - pred))
    # without a shutter interval the edge stays where it is at shutter open
    cam.shutter_close = 0.0
    prof0, _ = column_profile(ctx, scene, 16, method)
    sharp = predicted(W, tan_x, Z, lambda X: (X > 0).astype(float))
    assert np.max(np.abs(prof0 - sharp)) < 0.02 + 1e-6 and np.max(np.abs(sharp - pred)) > 0.3
