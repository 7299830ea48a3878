"""The one launch wrapper: every kernel launch goes through :meth:`Launcher.launch`.

Why: it names the launch and keeps its OpenCL profiling event, so ``radiosity-cl profile``
can print a per-kernel table (launches, total, mean, min, max, share, rays/s) of exactly
what ran, and host phases can sit in the same table (:meth:`Launcher.host_phase`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import time

import pyopencl as cl

#: work-group size of every launch. One fixed size because PoCL compiles a work-group function per
#: local size (~0.7 s each: a size picked per launch would recompile for every new N), and small
#: because PoCL keeps each work-item's private arrays (the ray kernels' traversal stack) in a
#: per-work-group block: its default of thousands of work-items streams MiBs of stack through the
#: cache, 64 keeps it in L2 (measured ~10% faster on camera rays).
LOCAL_SIZE = 64


def padded(n: int) -> int:
    """Global size for *n* work-items: whole work-groups of :data:`LOCAL_SIZE`, at least one (a
    zero global size is invalid before OpenCL 2.1); the kernels guard their tails."""
    return max(1, -(-int(n) // LOCAL_SIZE)) * LOCAL_SIZE


@dataclasses.dataclass
class LaunchRecord:
    name: str
    event: cl.Event | None
    global_size: tuple
    rays: int = 0  # rays traced by this launch (0 if not a ray kernel)
    host_seconds: float | None = None  # for host phases (no event)

    def seconds(self) -> float:
        if self.host_seconds is not None:
            return self.host_seconds
        self.event.wait()
        return (self.event.profile.end - self.event.profile.start) * 1e-9


class Launcher:
    def __init__(self):
        self.records: list[LaunchRecord] = []

    def launch(
        self,
        name: str,
        queue: cl.CommandQueue,
        kernel: cl.Kernel,
        global_size,
        local_size=None,
        *args,
        rays: int = 0,
        wait_for=None,
        global_offset=None,
    ) -> cl.Event:
        """Enqueue *kernel* with *args* and record it under *name*. Returns the event.
        *global_offset*: added to ``get_global_id`` (a launch over a part of a range)."""
        global_size = tuple(
            int(g) for g in (global_size if isinstance(global_size, (tuple, list)) else (global_size,))
        )
        if args:
            kernel.set_args(*args)
        event = cl.enqueue_nd_range_kernel(
            queue,
            kernel,
            global_size,
            None if local_size is None else tuple(local_size),
            global_work_offset=None if global_offset is None else tuple(global_offset),
            wait_for=wait_for,
        )
        self.records.append(LaunchRecord(name, event, global_size, rays))
        return event

    @contextlib.contextmanager
    def host_phase(self, name: str):
        """Time a host-side phase (loading, BVH build, meshing) into the same table."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.records.append(LaunchRecord(f"[host] {name}", None, (), 0, time.perf_counter() - t0))

    def clear(self):
        self.records.clear()

    def table(self) -> list[dict]:
        """Per-name aggregate rows, sorted by total time (descending)."""
        groups: dict[str, list[LaunchRecord]] = {}
        for r in self.records:
            groups.setdefault(r.name, []).append(r)
        rows = []
        total_all = 0.0
        for name, recs in groups.items():
            secs = [r.seconds() for r in recs]
            rays = sum(r.rays for r in recs)
            total = sum(secs)
            total_all += total
            rows.append(
                dict(
                    name=name,
                    # host phases are named "[host] ..."; a pool's worker processes send their
                    # launches back as timed records without events
                    kind="host" if recs[0].name.startswith("[host]") else "kernel",
                    launches=len(recs),
                    total_ms=total * 1e3,
                    mean_ms=total * 1e3 / len(recs),
                    min_ms=min(secs) * 1e3,
                    max_ms=max(secs) * 1e3,
                    rays=rays,
                    rays_per_s=(rays / total) if rays and total > 0 else None,
                )
            )
        for row in rows:
            row["share"] = row["total_ms"] / (total_all * 1e3) if total_all > 0 else 0.0
        rows.sort(key=lambda r: -r["total_ms"])
        return rows


def format_table(rows: list[dict]) -> str:
    head = (
        f"{'name':<34} {'kind':<6} {'launches':>8} {'total ms':>10} {'mean ms':>9} {'min ms':>9} "
        f"{'max ms':>9} {'share':>6} {'Mrays/s':>8}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        mr = f"{r['rays_per_s'] / 1e6:8.2f}" if r.get("rays_per_s") else " " * 8
        lines.append(
            f"{r['name'][:34]:<34} {r['kind']:<6} {r['launches']:>8} {r['total_ms']:>10.3f} "
            f"{r['mean_ms']:>9.3f} "
            f"{r['min_ms']:>9.3f} {r['max_ms']:>9.3f} {r['share'] * 100:>5.1f}% {mr}"
        )
    return "\n".join(lines)
