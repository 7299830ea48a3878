"""The engine's entry object: one OpenCL context over the selected device(s).

Why: everything that touches a device goes through one :class:`Context` so that program
builds share one cache, every launch is recorded by one :class:`Launcher` (the ``profile``
table), and multi-device work (``--device cpu:split=2``) sees one list of queues.
"""

from __future__ import annotations

import pyopencl as cl

from .device import devices as _devices
from .device.launch import Launcher
from .device.programs import ProgramCache, feature_defines, scene_features
from .device.scene_cache import DeviceScene
from .geometry import raycast
from .radiosity import api as radiosity_api
from .render import api as render_api


class Context:
    """``Context(device=None)``: *device* is anything :func:`radiosity_cl.device.devices.select`
    understands (index, name substring, ``cpu:split=2``), a :class:`pyopencl.Device`, or a list
    of them."""

    def __init__(self, device=None):
        if isinstance(device, cl.Device):
            devs = [device]
        elif isinstance(device, (list, tuple)) and device and all(isinstance(d, cl.Device) for d in device):
            devs = list(device)
        else:
            devs = _devices.select(device)
        self.devices = devs
        # one OpenCL context cannot span platforms (a GPU beside PoCL's CPU): then this context
        # holds the first device's platform, and the device pool (device/pool.py) gives every
        # device a context of its own
        same = [d for d in devs if d.platform.int_ptr == devs[0].platform.int_ptr]
        self.cl = cl.Context(same)
        props = cl.command_queue_properties.PROFILING_ENABLE
        self.queues = [cl.CommandQueue(self.cl, d, properties=props) for d in same]
        self.queue = self.queues[0]
        self.programs = ProgramCache(self.cl)
        self.launcher = Launcher()
        #: the BVHs, scene buffers and gather elements uploaded for the scenes and solutions
        #: this context has worked on (device/scene_cache.py)
        self.device_scene = DeviceScene()

    # {{{ building and launching

    def program(self, name: str, scene=None, defines: dict | None = None, options=()) -> cl.Program:
        """Build kernel file *name* for the variant *scene* needs (plus explicit *defines*)."""
        d = feature_defines(scene_features(scene)) if scene is not None else {}
        d.update(defines or {})
        return self.programs.build(name, d, tuple(options))

    def kernel(self, program: cl.Program, name: str) -> cl.Kernel:
        """The cached kernel *name* of *program* (see :meth:`ProgramCache.kernel`)."""
        return self.programs.kernel(program, name)

    def launch(self, name, kernel, global_size, local_size=None, *args, queue=None, rays=0, wait_for=None):
        return self.launcher.launch(
            name, queue or self.queue, kernel, global_size, local_size, *args, rays=rays, wait_for=wait_for
        )

    def finish(self):
        for q in self.queues:
            q.finish()

    # }}}

    # {{{ engine API (thin: the work lives in the modules named)

    def intersect(self, scene, origins, directions, tmax=None, time=None, frame="scene"):
        """Closest hits of a batch of rays given in the scene file's coordinates (float64 accepted;
        ``frame="render"``: the loader's recentred frame of ``scene.vertices`` and the camera):
        dict of numpy arrays t (inf on miss), prim (-1), u, v and p (float64 hit positions in the
        rays' frame, NaN on miss). See :func:`radiosity_cl.geometry.raycast.intersect`."""
        return raycast.intersect(self, scene, origins, directions, tmax=tmax, time=time, frame=frame)

    def occluded(self, scene, origins, directions, tmax, time=None, frame="scene"):
        """Any-hit test of a batch of rays up to *tmax*, in the frame of :meth:`intersect`: bool
        numpy array."""
        return raycast.occluded(self, scene, origins, directions, tmax, time=time, frame=frame)

    def solve(self, scene, **kwargs):
        """The radiosity pass: see :func:`radiosity_cl.radiosity.api.solve`."""
        return radiosity_api.solve(self, scene, **kwargs)

    def render(self, scene, **kwargs):
        """Render *scene*: see :func:`radiosity_cl.render.api.render`; returns (image, aovs)."""
        return render_api.render(self, scene, **kwargs)

    # }}}

    def describe(self):
        return [_devices.describe(d, i) for i, d in enumerate(self.devices)]

    def __repr__(self):
        names = ", ".join(d.name.strip() for d in self.devices)
        return f"Context({names})"
