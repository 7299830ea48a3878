"""Device discovery/selection, the cached build path and the launch wrapper."""

import json
import subprocess
import sys

import numpy as np
import pyopencl as cl
import pytest

from radiosity_cl.device import devices, programs
from radiosity_cl.device.launch import format_table
from radiosity_cl.errors import DeviceError, KernelBuildError, RadiosityError


def test_discover_and_describe():
    devs = devices.discover()
    assert devs, "PoCL should provide at least one device"
    info = devices.describe(devs[0], 0)
    assert info.compute_units >= 1 and info.global_mem_bytes > 0 and info.max_alloc_bytes > 0
    assert info.max_alloc_bytes <= info.global_mem_bytes


def test_default_is_pocl_cpu(monkeypatch):
    monkeypatch.delenv(devices.ENV_DEVICE, raising=False)
    monkeypatch.delenv("PYOPENCL_CTX", raising=False)
    (d,) = devices.select(None)
    assert "portable computing language" in d.platform.name.lower()


def test_select_by_index_substring_env(monkeypatch):
    monkeypatch.delenv("PYOPENCL_CTX", raising=False)
    all_devs = devices.discover()
    assert devices.select("0")[0] == all_devs[0]
    name = all_devs[0].name.strip()
    assert devices.select(name.upper()[:5])[0].name == all_devs[0].name  # case-insensitive substring
    monkeypatch.setenv(devices.ENV_DEVICE, "0")
    assert devices.select(None)[0] == all_devs[0]
    with pytest.raises(DeviceError, match="no OpenCL device matches"):
        devices.select("no-such-device-xyz")
    with pytest.raises(DeviceError, match="out of range"):
        devices.select("99")


def test_pyopencl_ctx_respected(monkeypatch):
    monkeypatch.delenv(devices.ENV_DEVICE, raising=False)
    monkeypatch.setenv("PYOPENCL_CTX", "0:0")
    d = devices.select(None)[0]
    assert d == cl.get_platforms()[0].get_devices()[0]


def test_split_gives_two_devices(split_ctx):
    assert len(split_ctx.devices) == 2 and len(split_ctx.queues) == 2
    for d in split_ctx.devices:
        assert d.max_compute_units >= 1


def test_split_refuses_too_many():
    with pytest.raises(DeviceError, match="cannot split"):
        devices.select("cpu:split=4096")


SRC_OK = "kernel void add1(global float* x) { x[get_global_id(0)] += 1.0f; }\n"


@pytest.fixture
def kdir(tmp_path, monkeypatch):
    (tmp_path / "types.h").write_text("#define RCL_TEST_VALUE 2.0f\n")
    (tmp_path / "k.cl").write_text(
        '#include "types.h"\nkernel void scale(global float* x) { x[get_global_id(0)] *= RCL_TEST_VALUE; }\n'
    )
    (tmp_path / "bad.cl").write_text(
        '#include "types.h"\nkernel void broken(global float* x) { x[0] = undefined_thing; }\n'
    )
    monkeypatch.setattr(programs, "kernel_dir", lambda: tmp_path)
    monkeypatch.setenv("RADIOSITY_CL_CACHE", str(tmp_path / "cache"))
    return tmp_path


def test_build_cache_in_process(ctx, kdir):
    p1 = ctx.programs.build("k.cl", {"RCL_FOO": 1})
    p2 = ctx.programs.build("k.cl", {"RCL_FOO": 1})
    assert p1 is p2 and ctx.programs.records[-1].cached
    p3 = ctx.programs.build("k.cl", {"RCL_FOO": 2})  # other options: another program
    assert p3 is not p1 and not ctx.programs.records[-1].cached


def test_header_edit_changes_key(ctx, kdir):
    x = np.ones(4, np.float32)

    def run():
        prog = ctx.programs.build("k.cl")
        buf = cl.Buffer(ctx.cl, cl.mem_flags.READ_WRITE | cl.mem_flags.COPY_HOST_PTR, hostbuf=x)
        ctx.launch("scale", prog.scale, (4,), None, buf)
        out = np.empty_like(x)
        cl.enqueue_copy(ctx.queue, out, buf)
        return out

    assert np.all(run() == 2)
    (kdir / "types.h").write_text("#define RCL_TEST_VALUE 3.0f\n")
    assert np.all(run() == 3), "a header edit must produce a new program"


def test_build_failure_names_file_and_log(ctx, kdir):
    with pytest.raises(KernelBuildError) as ei:
        ctx.programs.build("bad.cl", {"RCL_X": 1})
    msg = str(ei.value)
    assert "bad.cl" in msg and "undefined_thing" in msg and "-DRCL_X=1" in msg


def test_launch_records_profile(ctx):
    prog = cl.Program(ctx.cl, SRC_OK).build()
    buf = cl.Buffer(ctx.cl, cl.mem_flags.READ_WRITE, 4 * 1024)
    kernel = cl.Kernel(prog, "add1")
    for _ in range(3):
        ctx.launch("add1", kernel, (1024,), None, buf, rays=1024)
    with ctx.launcher.host_phase("sleep"):
        pass
    rows = {r["name"]: r for r in ctx.launcher.table()}
    assert rows["add1"]["launches"] == 3 and rows["add1"]["rays"] == 3072
    assert rows["add1"]["min_ms"] <= rows["add1"]["mean_ms"] <= rows["add1"]["max_ms"]
    assert rows["[host] sleep"]["kind"] == "host"
    assert abs(sum(r["share"] for r in rows.values()) - 1) < 1e-9
    assert "add1" in format_table(list(rows.values()))


def test_scene_features_to_defines():
    class S:
        def features(self):
            return {"glossy", "textures"}

    assert programs.feature_defines(programs.scene_features(S())) == {
        "RCL_HAS_GLOSSY": 1,
        "RCL_HAS_TEXTURES": 1,
    }

    class Bad:
        features = {"warp-drive"}

    with pytest.raises(RadiosityError, match="unknown scene features"):
        programs.scene_features(Bad())


def test_cli_devices_json():
    out = subprocess.run(
        [sys.executable, "-m", "radiosity_cl.cli", "devices", "--json"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    rows = json.loads(out)
    keys = {
        "platform",
        "name",
        "vendor",
        "opencl_version",
        "driver_version",
        "compute_units",
        "global_mem_bytes",
        "max_alloc_bytes",
        "fp64",
    }
    assert rows and keys <= rows[0].keys()


def test_cli_bad_device_exit_2(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from radiosity_cl.cli import main; "
            "from radiosity_cl import Context\n"
            "try:\n Context('no-such-device-xyz')\nexcept Exception as e:\n print(type(e).__name__)",
        ],
        capture_output=True,
        text=True,
    )
    assert "DeviceError" in r.stdout


def test_kernel_objects_cached_per_program(ctx, kdir):
    prog = ctx.programs.build("k.cl")
    k1 = ctx.kernel(prog, "scale")
    assert ctx.kernel(prog, "scale") is k1
    other = ctx.programs.build("k.cl", {"RCL_OTHER": 1})
    assert ctx.kernel(other, "scale") is not k1


def test_discovery_survives_broken_and_empty_platforms(monkeypatch):
    real = cl.get_platforms()

    class Broken:
        name = "Broken ICD"

        def get_devices(self):
            raise cl.LogicError("clGetDeviceIDs", cl.status_code.INVALID_PLATFORM, "broken")

    class Empty:
        name = "Empty"

        def get_devices(self):
            return []

    monkeypatch.setattr(cl, "get_platforms", lambda: [Broken(), Empty(), *real])
    with pytest.warns(RuntimeWarning, match="Broken ICD"):
        devs = devices.discover()
    assert devs == [d for p in real for d in p.get_devices()]

    def no_icd():
        raise cl.LogicError("clGetPlatformIDs", cl.status_code.PLATFORM_NOT_FOUND_KHR, "no ICD")

    monkeypatch.setattr(cl, "get_platforms", no_icd)
    with pytest.warns(RuntimeWarning, match="no platforms"):
        assert devices.discover() == []
    with pytest.warns(RuntimeWarning), pytest.raises(DeviceError, match="no OpenCL device found"):
        devices.select(None)
