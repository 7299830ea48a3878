"""Memory budget of the radiosity pass: refuse requests that cannot fit, before allocating.

Why: a request like ``--elements 1000000000`` must fail with one clear line (RadiosityError,
exit 2 through the CLI), not with a MemoryError traceback, an OpenCL allocation error or the
OOM killer. The pass is checked up front from the estimated element count, again after meshing,
while tracing (F's nonzeros so far, extrapolated: the rays themselves are traced in batches, so
they never limit the size) and before F goes to the device. The per-element and per-nonzero byte
counts are measured bounds (see the constants).
"""

from __future__ import annotations

import os
import resource

from ..errors import RadiosityError
from .sell import MAX_BLOCKS

#: host bytes per element over the whole pass without F (measured ~1.6 kB on the Cornell box at 2e5
#: elements: meshing temporaries, BVH build, solution)
HOST_BYTES_PER_ELEMENT = 2048
#: device bytes per element: refined geometry, BVH, the form-factor inputs, the solver's vectors
#: (float4 E, rho, B x2, packed B x2, change), the partial sums (up to sell.MAX_BLOCKS packed RGB)
#: the layout's chunk tables (116 bytes per 8 rows per block) and, while the layout is built, the
#: row classes and segment slots (8 bytes per element, 16 per element per block)
DEVICE_BYTES_PER_ELEMENT = 1024
#: device bytes per nonzero of F while the solver's layout is built: the CSR staged (int32 column +
#: float32 value) and the SELL layout (16-bit columns, or 32-bit past MAX_BLOCKS * 5119 elements, +
#: a float32 value for the entries outside the row's value classes; padding measured 5-16% of the
#: columns on the Cornell box from 4k to 90k elements): an upper bound for a Monte Carlo F (a
#: matrix built to pad badly can need more; sell.DeviceMatrix checks its planned layout itself);
#: + int32 count and float64 error terms on the host
F_BYTES_PER_NONZERO = 17
F_HOST_BYTES_PER_NONZERO = 24


def host_memory_bytes() -> int:
    """Available memory (MemAvailable, else physical), or the address-space limit (RLIMIT_AS)
    when that is lower."""
    try:
        phys = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        phys = 1 << 62
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    phys = min(phys, int(line.split()[1]) * 1024)
                    break
    except (OSError, ValueError):
        pass
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    return int(min(phys, soft)) if soft not in (resource.RLIM_INFINITY, -1) and soft > 0 else int(phys)


def device_memory_bytes(ctx):
    """(global memory, max single allocation) of the context's first device."""
    dev = ctx.cl.devices[0]
    return int(dev.global_mem_size), int(dev.max_mem_alloc_size)


def _gib(b):
    return f"{b / 2**30:.3g} GiB"


def largest_device_buffer(n_elements: int, nnz: int) -> int:
    """Bytes of the largest single device buffer of a pass: the staged CSR columns or values
    (int32, float32), the layout's columns (16 or 32 bits, with the padding of three segments per
    chunk: 5-16% on the Cornell box, allowed 30% here) or values (only outside the value classes),
    the refined triangles (int4, ~2 per element) or the partial sums (sell.partial_floats at
    MAX_BLOCKS). A bound for a Monte Carlo F; sell.DeviceMatrix checks the exact layout."""
    N, nz = int(n_elements), int(nnz)
    return max(nz * 4 * 13 // 10, N * 2 * 16, 12 * (N * MAX_BLOCKS + 1))


def check_request_fits(ctx, what, n_elements, rays_per_element, nnz=None, host_held=0):
    """Refuse (RadiosityError) a pass whose arrays cannot fit, before anything is allocated.

    *what*: how the user asked (named in the message). Checked: the rays (N K < 2^31, int32
    indices and counts), host memory for the mesh and F, device memory (global and the largest
    single buffer) for the geometry and F. *nnz*: F's nonzeros when known (after tracing); before
    that F is bounded below by one entry per element (the form-factor codes themselves are traced
    in batches of ``formfactors.BATCH_RAYS``, so they never limit N). *host_held*: bytes of that
    total already allocated (no longer counted as available)."""
    N = int(n_elements)
    K = int(rays_per_element)
    if N * K >= 2**31:
        raise RadiosityError(
            f"{what}: {N} elements x {K} rays per element is too many rays (>= 2^31, int32 indices "
            f"and counts); use fewer elements or rays per element"
        )
    nz = N if nnz is None else int(nnz)
    host = N * HOST_BYTES_PER_ELEMENT + nz * F_HOST_BYTES_PER_NONZERO
    have_host = host_memory_bytes() + int(host_held)
    if host > have_host:
        raise RadiosityError(
            f"{what}: {N} elements need about {_gib(host)} of host memory, more than the "
            f"{_gib(have_host)} available; use fewer elements"
        )
    glob, max_alloc = device_memory_bytes(ctx)
    dev = N * DEVICE_BYTES_PER_ELEMENT + nz * F_BYTES_PER_NONZERO
    biggest = largest_device_buffer(N, nz)
    if dev > glob or biggest > max_alloc:
        raise RadiosityError(
            f"{what}: {N} elements{'' if nnz is None else f' ({nz} form-factor entries)'} need "
            f"about {_gib(dev)} of device memory (largest buffer {_gib(biggest)}), beyond the "
            f"device's {_gib(glob)} (max allocation {_gib(max_alloc)}); use fewer elements"
        )
