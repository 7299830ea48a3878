"""OpenCL device discovery and selection.

Why: a laptop with only the PoCL CPU device is a first-class user, and a machine with a
broken ICD must not stop the program: every platform is probed on its own and failures
become warnings. Selection understands an index, a case-insensitive substring of the
platform/device name, ``cpu:split=N`` (sub-devices via clCreateSubDevices, so multi-device
code can be tested on a 2-core machine), ``all`` and comma-separated lists (several devices work as
one pool: radiosity_cl/device/pool.py), ``RADIOSITY_CL_DEVICE`` and pyopencl's ``PYOPENCL_CTX``.
"""

from __future__ import annotations

import dataclasses
import os
import re
import warnings

import pyopencl as cl

from ..errors import DeviceError

ENV_DEVICE = "RADIOSITY_CL_DEVICE"


@dataclasses.dataclass(frozen=True)
class DeviceInfo:
    index: int
    platform: str
    name: str
    vendor: str
    opencl_version: str
    driver_version: str
    compute_units: int
    global_mem_bytes: int
    max_alloc_bytes: int
    fp64: bool
    device_type: str

    def as_dict(self):
        return dataclasses.asdict(self)


def _type_name(t: int) -> str:
    names = []
    for flag, name in (
        (cl.device_type.CPU, "cpu"),
        (cl.device_type.GPU, "gpu"),
        (cl.device_type.ACCELERATOR, "accelerator"),
    ):
        if t & flag:
            names.append(name)
    return ",".join(names) or "other"


def discover() -> list[cl.Device]:
    """All devices of all platforms that answer; broken platforms are skipped with a warning."""
    try:
        platforms = cl.get_platforms()
    except cl.Error as exc:  # no ICD at all, or the loader itself fails
        warnings.warn(f"OpenCL: no platforms ({exc})", RuntimeWarning, stacklevel=2)
        return []
    devices = []
    for platform in platforms:
        try:
            devices.extend(platform.get_devices())
        except cl.Error as exc:
            name = getattr(platform, "name", "?")
            warnings.warn(f"OpenCL platform {name!r} skipped: {exc}", RuntimeWarning, stacklevel=2)
    return devices


def describe(device: cl.Device, index: int = -1) -> DeviceInfo:
    return DeviceInfo(
        index=index,
        platform=device.platform.name.strip(),
        name=device.name.strip(),
        vendor=device.vendor.strip(),
        opencl_version=device.version.strip(),
        driver_version=device.driver_version.strip(),
        compute_units=int(device.max_compute_units),
        global_mem_bytes=int(device.global_mem_size),
        max_alloc_bytes=int(device.max_mem_alloc_size),
        fp64=bool(device.double_fp_config),
        device_type=_type_name(device.type),
    )


def _is_pocl_cpu(d: cl.Device) -> bool:
    return "portable computing language" in d.platform.name.lower() and bool(d.type & cl.device_type.CPU)


def split_device(device: cl.Device, parts: int) -> list[cl.Device]:
    """Split *device* into *parts* sub-devices of equal compute units."""
    cu = int(device.max_compute_units)
    if parts < 1 or parts > cu:
        raise DeviceError(
            f"cannot split {device.name.strip()!r} ({cu} compute units) into {parts} sub-devices"
        )
    try:
        subs = device.create_sub_devices([cl.device_partition_property.EQUALLY, cu // parts])
    except cl.Error as exc:
        raise DeviceError(f"{device.name.strip()!r} does not support sub-devices: {exc}") from exc
    return list(subs[:parts])


_SPLIT = re.compile(r"^(?P<sel>.*?):split=(?P<n>\d+)$")


def select(spec: str | int | None = None) -> list[cl.Device]:
    """Resolve a device request to a list of devices: several for ``all`` (every device that
    answers), a comma-separated list of the forms below, or ``:split=N``.

    Precedence: *spec* (``--device``), then ``RADIOSITY_CL_DEVICE``, then ``PYOPENCL_CTX``,
    then the PoCL CPU device (or the first device if PoCL is absent).
    """
    devices = discover()
    if not devices:
        raise DeviceError(
            "no OpenCL device found; install the PoCL CPU device with "
            "`pip install 'pyopencl[pocl]'` (or the project's 'pocl' extra)"
        )
    if spec is None or spec == "":
        spec = os.environ.get(ENV_DEVICE) or None
    if spec is None and os.environ.get("PYOPENCL_CTX"):
        return [_from_pyopencl_ctx(os.environ["PYOPENCL_CTX"])]
    if spec is None:
        pocl = [d for d in devices if _is_pocl_cpu(d)]
        return [(pocl or devices)[0]]
    spec = str(spec).strip()
    if spec.lower() == "all":
        return devices
    if "," in spec:  # a list: every item as above, one pool over all of them
        out = []
        for item in (x.strip() for x in spec.split(",")):
            if not item:
                raise DeviceError(f"empty item in the device list {spec!r}")
            for d in select(item):
                if any(d.int_ptr == o.int_ptr for o in out):
                    raise DeviceError(f"device list {spec!r} names {d.name.strip()!r} twice")
                out.append(d)
        return out
    m = _SPLIT.match(spec)
    if m:
        base = _match_one(devices, m.group("sel") or "cpu", spec)
        return split_device(base, int(m.group("n")))
    return [_match_one(devices, spec, spec)]


def _match_one(devices: list[cl.Device], sel: str, spec: str) -> cl.Device:
    if sel.isdigit():
        i = int(sel)
        if i >= len(devices):
            raise DeviceError(
                f"device index {i} out of range: {len(devices)} device(s); see `radiosity-cl devices`"
            )
        return devices[i]
    needle = sel.lower()
    if needle in ("cpu", "gpu", "accelerator"):
        typed = [d for d in devices if needle in _type_name(d.type)]
        if typed:
            pocl = [d for d in typed if _is_pocl_cpu(d)]
            return (pocl or typed)[0]
    hits = [d for d in devices if needle in d.name.lower() or needle in d.platform.name.lower()]
    if not hits:
        names = "; ".join(f"{i}: {d.platform.name.strip()} / {d.name.strip()}" for i, d in enumerate(devices))
        raise DeviceError(f"no OpenCL device matches {spec!r} (available: {names})")
    return hits[0]


def _from_pyopencl_ctx(value: str) -> cl.Device:
    """Interpret PYOPENCL_CTX as pyopencl does: 'platform[:device]' indices or name substrings."""
    parts = value.split(":")
    platforms = cl.get_platforms()

    def pick(items, key, what):
        if key == "":
            return items[0]
        if key.isdigit():
            if int(key) >= len(items):
                raise DeviceError(f"PYOPENCL_CTX={value!r}: {what} index {key} out of range")
            return items[int(key)]
        for it in items:
            if key.lower() in it.name.lower():
                return it
        raise DeviceError(f"PYOPENCL_CTX={value!r}: no {what} matches {key!r}")

    platform = pick(platforms, parts[0], "platform")
    devs = platform.get_devices()
    return pick(devs, parts[1] if len(parts) > 1 else "", "device")
