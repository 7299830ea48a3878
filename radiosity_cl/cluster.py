"""One render spread over the workers of a Dask cluster (``render --scheduler ADDRESS``).

Why Dask: scheduling, data placement, worker loss and re-runs are what ``dask.distributed`` does
(Rocklin 2015); this module only maps the device pool's interface onto it, so nothing here is a
scheduler or a wire protocol of its own.

How. :class:`ClusterPool` stands where the render's device pool goes (render/tiles.py
``PassRunner`` needs ``map(job, chunks, on_result=)``, ``len()`` and ``figures(since=)``):

- the job (a :class:`~radiosity_cl.render.tiles.PassJob`) goes in two parts
  (``PassJob.parts``): its scene data (the scene, its host BVH, the radiosity values) are
  scattered to every worker (``Client.scatter(broadcast=True)``) once per scene and solution and
  kept there between renders (the last ``HEAVY_KEPT``), the rest (camera, size, seed: a few hundred
  bytes) once per render. Each chunk is one Dask task taking both, so the scene crosses the
  network once per worker, not once per chunk or render, and a worker's device copies of it (BVH,
  scene buffers) serve every render. A worker that joins later gets them from a peer.
- the passes overlap: a render submits its next pass's chunks before it collects this pass's
  (:meth:`ClusterPool.submit`, render/tiles.py ``PassRunner``), so no worker waits at the end of a
  pass for the others; the client still adds the passes in order.
- a task runs :func:`radiosity_cl.device.pool.run_chunks` on the worker: the worker's own devices
  (``device``: anything ``--device`` takes, as the worker sees it), its own device pool, the job's
  device copies kept between the tasks of a render.
- the results come back in chunk order whatever worker ran them, so the client merges them in one
  fixed order: every chunk's result is a function of the chunk alone (render/tiles.py), and the
  image is bit-identical to one process's for the same seed.
- a worker lost mid-render loses only its running tasks; Dask runs them again on another worker
  (up to ``distributed.scheduler.allowed-failures`` times per task) and the render completes with
  the same image.

The radiosity pass runs on the client (its own devices); its solution travels inside the job.
"""

from __future__ import annotations

import itertools
import time

from .errors import RadiosityError

#: seconds to wait for the scheduler before giving up with a one-line error
CONNECT_TIMEOUT_S = 10


def _require():
    try:
        import distributed  # noqa: PLC0415 (an optional extra)
    except ImportError as exc:
        raise RadiosityError(
            "--scheduler needs dask.distributed, which is not installed (pip install 'radiosity-cl[cluster]')"
        ) from exc
    return distributed


def _task(job, index, chunk, device, hook, heavy=None):
    """One chunk of *job* on this worker's devices: (result, figures of the run). *heavy*: the
    job's scene data, scattered apart (``job.parts()``)."""
    from distributed import get_worker  # noqa: PLC0415 (runs on a worker)

    from .device import pool as _pool  # noqa: PLC0415 (as above)

    if heavy is not None:
        job = job.joined(heavy)
    if hook is not None:
        hook(index)
    t0 = time.perf_counter()
    result = _pool.run_chunks(job, [chunk], device)[0]
    busy = time.perf_counter() - t0
    return result, dict(worker=get_worker().address, busy_s=busy, work=int(job.weight(chunk)))


#: scenes whose data the workers keep (scattered once each)
HEAVY_KEPT = 2


class _Batch:
    """The running tasks of one :meth:`ClusterPool.submit`."""

    def __init__(self, pool, futures, index):
        self.pool, self.futures, self.index = pool, futures, index

    def result(self, on_result=None) -> list:
        """The results in chunk order; *on_result(i, result)* as in :meth:`ClusterPool.map`."""
        from distributed import as_completed  # noqa: PLC0415 (an optional extra)

        n = len(self.futures)
        results = [None] * n
        have = [False] * n
        delivered = 0
        figures = self.pool._figures
        try:
            for fut in as_completed(self.futures, loop=self.pool.client.loop):
                res, fig = fut.result()
                i = self.index[fut.key]
                results[i], have[i] = res, True
                f = figures.setdefault(fig["worker"], dict(chunks=0, busy_s=0.0, work=0))
                f["chunks"] += 1
                f["busy_s"] += fig["busy_s"]
                f["work"] += fig["work"]
                while delivered < n and have[delivered]:
                    if on_result is not None:
                        on_result(delivered, results[delivered])
                    delivered += 1
        except BaseException:
            self.cancel()
            raise
        return results

    def cancel(self):
        if self.futures:
            self.pool.client.cancel(self.futures)


class ClusterPool:
    """The workers of a Dask cluster as a device pool for a render's passes.

    *client*: a ``distributed.Client``, or the scheduler's address (``tcp://host:8786``; a client
    is made, and closed by :meth:`close`). *device*: what each worker renders on (``--device``'s
    syntax, read by the worker; None: its default device). *fault_hook(index)*: called on the
    worker before each chunk (index in its map), for tests that kill a worker mid-render."""

    def __init__(self, client, device=None, fault_hook=None):
        distributed = _require()
        self._own = not isinstance(client, distributed.Client)
        if self._own:
            client = connect(client)
        self.client = client
        self.device = device
        self.fault_hook = fault_hook
        # the chunk count of each pass is cut for the workers present now; the cut does not change
        # the image (render/tiles.py), only how evenly the work spreads
        self._threads = max(1, sum(client.nthreads().values()))
        self._job = None  # (job key, future of the scattered job, future of its scene data)
        self._heavy: dict = {}  # scene data key -> future (the last HEAVY_KEPT scenes)
        self._figures: dict = {}
        self._maps = itertools.count()

    def _scattered(self, job):
        """(future of the job, future of its scene data or None). A job with ``parts()`` (a
        render pass) is scattered as its light part, and its scene data once per scene and
        solution: later renders of the same scene send only the camera and the like."""
        if self._job is not None and self._job[0] == job.key:
            return self._job[1], self._job[2]
        if self._job is not None:
            self._job[1].release()
        heavy = None
        if hasattr(job, "parts"):
            hkey, data, light = job.parts()
            hit = self._heavy.pop(hkey, None)
            if hit is None:
                hit = self.client.scatter(data, broadcast=True, hash=False)
            self._heavy[hkey] = hit  # the latest last
            while len(self._heavy) > HEAVY_KEPT:
                self._heavy.pop(next(iter(self._heavy))).release()
            heavy, job = hit, light
        fut = self.client.scatter(job, broadcast=True, hash=False)
        self._job = (job.key, fut, heavy)
        return fut, heavy

    def submit(self, job, chunks) -> _Batch:
        """Every chunk of *job* as a Dask task, started now; the :class:`_Batch`'s ``result()``
        waits for them (chunk order). A render submits its next pass's chunks before it collects
        this pass's, so that no worker idles at the end of a pass (the passes' results are still
        added in pass order)."""
        chunks = list(chunks)
        if not chunks:
            return _Batch(self, [], {})
        jf, hf = self._scattered(job)
        m = next(self._maps)
        futures = [
            self.client.submit(
                _task,
                jf,
                i,
                c,
                self.device,
                self.fault_hook,
                hf,
                key=f"{job.name}-{job.key}-{m}-{i}",
                pure=False,
            )
            for i, c in enumerate(chunks)
        ]
        return _Batch(self, futures, {f.key: i for i, f in enumerate(futures)})

    def map(self, job, chunks, on_result=None) -> list:
        """Every chunk of *job* as a Dask task; the results in chunk order. *on_result(i, result)*
        is called in this thread for i = 0, 1, ... as soon as results 0..i are in."""
        return self.submit(job, chunks).result(on_result)

    def figures(self, since: list[dict] | None = None) -> list[dict]:
        """Per worker: device (its address), kind, chunks, busy_s, rays, rays_per_s, work, share,
        failures (the pool's figure rows; rays are not counted per worker)."""
        old = {r["device"]: r for r in since or ()}
        rows = []
        for w, f in sorted(self._figures.items()):
            o = old.get(f"worker {w}", dict(chunks=0, busy_s=0.0, work=0))
            rows.append(
                dict(
                    device=f"worker {w}",
                    kind="dask",
                    chunks=f["chunks"] - o["chunks"],
                    busy_s=f["busy_s"] - o["busy_s"],
                    rays=0,
                    rays_per_s=None,
                    work=f["work"] - o["work"],
                    failures=0,
                )
            )
        total = sum(r["work"] for r in rows)
        for r in rows:
            r["share"] = r["work"] / total if total > 0 else 0.0
        return rows

    def close(self):
        if self._job is not None:
            self._job[1].release()
            self._job = None
        for fut in self._heavy.values():
            fut.release()
        self._heavy.clear()
        if self._own:
            self.client.close()

    def __len__(self):
        return self._threads

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        return f"ClusterPool({self.client.scheduler.address}, {self._threads} worker thread(s))"


def connect(address: str, timeout: float = CONNECT_TIMEOUT_S):
    """A ``distributed.Client`` of the scheduler at *address*, or a one-line
    :class:`RadiosityError` when dask is missing or the scheduler cannot be reached."""
    distributed = _require()
    try:
        client = distributed.Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise RadiosityError(f"--scheduler {address}: cannot reach the Dask scheduler ({exc})") from exc
    if not client.nthreads():
        try:
            client.wait_for_workers(1, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            client.close()
            raise RadiosityError(f"--scheduler {address}: the scheduler has no workers") from exc
    return client
