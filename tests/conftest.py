"""Test tiers and device fixtures.

- tests/host: no OpenCL (scene parsing, mesh validation, BVH build).
- tests/kernels: run on every available OpenCL device; RADIOSITY_CL_TEST_DEVICES narrows the
  set (comma-separated list of anything ``--device`` accepts, e.g. ``0`` or ``pocl,cpu:split=2``).
- tests/render: image comparisons against references with noise-aware tolerances.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).resolve().parent / "data"
SHARED = ROOT.parent / "shared"


def _device_specs():
    env = os.environ.get("RADIOSITY_CL_TEST_DEVICES")
    if env:
        return [s.strip() for s in env.split(",") if s.strip()]
    try:
        from radiosity_cl.device.devices import discover

        n = len(discover())
    except Exception:  # no pyopencl at all: kernel tests are skipped below
        n = 0
    return [str(i) for i in range(n)]


# a device pool's worker processes (``cpu:split=N``, radiosity_cl/device/pool.py) take seconds to
# start: tests that split the CPU use thread members unless they ask for processes (test_pool.py)
os.environ.setdefault("RADIOSITY_CL_POOL", "threads")

DEVICE_SPECS = _device_specs()
_CONTEXTS: dict[str, object] = {}


def get_context(spec: str):
    """One Context per device spec for the whole session (program builds are cached there)."""
    from radiosity_cl import Context

    if spec not in _CONTEXTS:
        _CONTEXTS[spec] = Context(spec)
    return _CONTEXTS[spec]


def pytest_generate_tests(metafunc):
    if "ctx" in metafunc.fixturenames:
        ids = DEVICE_SPECS or ["none"]
        metafunc.parametrize("ctx", ids, indirect=True, ids=[f"dev{s}" for s in ids])


@pytest.fixture
def ctx(request):
    if request.param == "none":
        pytest.skip("no OpenCL device available")
    c = get_context(request.param)
    c.launcher.clear()
    return c


@pytest.fixture
def split_ctx():
    """The CPU device split into two sub-devices (multi-device code on a 2-core machine)."""
    from radiosity_cl.errors import DeviceError

    try:
        return get_context("cpu:split=2")
    except DeviceError as exc:
        pytest.skip(str(exc))


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
