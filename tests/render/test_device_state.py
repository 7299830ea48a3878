"""Device state lives in the Context, not in the scene and solution objects; a render leaves the
solution it is given as it was; the library's errors name its parameters, not CLI flags.

Oracle: the objects' own attributes before and after (nothing added whose name starts with
``_rcl``, the solution's scene keeps its camera, here None), the context's
:class:`~radiosity_cl.device.scene_cache.DeviceScene` holding the uploads instead (and giving the
same buffers to a second render), and weak references showing that the cache does not keep a
scene alive.
"""

from __future__ import annotations

import dataclasses
import gc
import weakref

import numpy as np
import pytest
from conftest import DATA

import radiosity_cl
from radiosity_cl.errors import RadiosityError
from radiosity_cl.geometry import raycast
from radiosity_cl.render import api, buffers, methods

SCENE = str(DATA / "render" / "cornell_small.xml")


def _attrs(obj):
    return set(vars(obj))


def _rcl(*objs):
    return sorted(k for o in objs for k in vars(o) if k.startswith("_rcl"))


def test_solve_and_render_store_nothing_on_scene_or_solution(ctx):
    s = radiosity_cl.load_file(SCENE)
    # a solution of the geometry without a camera: rendering *s* with it must take s's camera
    # without giving one to the solution's scene
    sol = ctx.solve(dataclasses.replace(s, camera=None), elements=40, seed=1, solver="jacobi")
    geo = sol.mesh.scene
    assert geo.camera is None
    before = {id(o): _attrs(o) for o in (s, sol, sol.mesh, geo)}
    for m in methods.names():
        img, _ = api.render(
            ctx,
            s,
            method=m,
            spp=1,
            width=8,
            height=8,
            seed=1,
            solution=sol if methods.get(m).needs_solution else None,
        )
        assert np.all(np.isfinite(img)) and img.max() > 0, m
    assert geo.camera is None, "a render gave the solution's scene a camera"
    assert _rcl(s, sol, sol.mesh, geo) == []
    assert {id(o): _attrs(o) for o in (s, sol, sol.mesh, geo)} == before
    # the uploads are the context's: the BVH and scene buffers of the scene rendered, the BVH of the
    # scene the first pass traced, the light tree of sol; nothing traces the refined triangles
    dev = ctx.device_scene
    assert dev.holds("bvh", s) and dev.holds("scene_buffers", s)
    assert dev.holds("bvh", sol.mesh.source_scene)
    assert not dev.holds("bvh", geo) and not dev.holds("scene_buffers", geo)
    assert dev.holds("lightcut", sol)  # reichert gathers through the lightcut by default
    assert raycast.device_bvh(ctx, geo) is raycast.device_bvh(ctx, geo)
    first = buffers.scene_buffers(ctx, geo).args
    assert all(a is b for a, b in zip(first[:9], buffers.scene_buffers(ctx, geo).args[:9]))


def test_device_cache_does_not_keep_scenes_alive(ctx):
    s = radiosity_cl.load_file(SCENE)
    api.render(ctx, s, method="direct", spp=1, width=4, height=4)
    assert ctx.device_scene.holds("bvh", s)
    ref = weakref.ref(s)
    del s
    gc.collect()
    assert ref() is None


def test_host_bvh_follows_replaced_arrays(ctx):
    """A replaced vertex array rebuilds the host BVH and re-uploads it on the next call."""
    s = radiosity_cl.load_file(SCENE)
    a = raycast.device_bvh(ctx, s)
    s.vertices = s.vertices + np.float32(0.5)
    b = raycast.device_bvh(ctx, s)
    assert b is not a and b.host is not a.host
    np.testing.assert_allclose(b.host.nodes["origin"][0, :3], a.host.nodes["origin"][0, :3] + 0.5, atol=1e-4)


@pytest.mark.parametrize(
    "kw,word",
    [
        ({"spp": 0}, "spp"),
        ({"shadow_rays": 0}, "shadow_rays"),
        ({"max_depth": 0}, "max_depth"),
        ({"max_depth": -2}, "max_depth"),
    ],
)
def test_library_errors_name_parameters_not_flags(ctx, kw, word):
    s = radiosity_cl.load_file(SCENE)
    with pytest.raises(RadiosityError) as exc:
        api.render(ctx, s, method="direct", width=4, height=4, **kw)
    msg = str(exc.value)
    assert word in msg and "--" not in msg, msg
