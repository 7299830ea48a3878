"""A pool of devices sharing one job: the job's chunks go out one at a time to whichever device is
free, and the results come back in the chunks' order.

Why: a render or a radiosity pass on several devices (``--device all``, a list, ``cpu:split=N``)
should finish sooner than on the fastest alone, and give the same image and solution as one device.
A static split (device k takes chunk k, k + n, ...) waits for the slowest device; handing chunks out
dynamically lets a faster device take more of them (the self-scheduling of Polychronopoulos and
Kuck 1987; LuxCoreRender hands out tiles the same way). The merge never depends on who ran what:
every chunk's result is a function of the chunk alone (counter-based random numbers keyed by pixel,
sample and element, not by launch), and :meth:`DevicePool.map` returns them in chunk order, so the
caller combines them in one fixed order.

Members. Each device of the context is one member with its own queue and its own copy of the job's
read-only data (the BVH, scene buffers, element mesh): a member holds a
:class:`~radiosity_cl.context.Context` of its own, whose ``device_scene`` keeps those uploads
between jobs. Two kinds:

- thread members (the default): one host thread per device in this process. Right for a GPU beside
  the CPU, or devices of different platforms (one OpenCL context cannot span platforms).
- process members (``cpu:split=N`` of the PoCL CPU device, or ``RADIOSITY_CL_POOL=processes``): one
  worker process per sub-device, pinned to its own cores, its PoCL limited to as many threads. PoCL
  3.0's CPU device runs the work-groups of every sub-device on one process-wide thread pool of the
  root device's size (its ``pthread_scheduler``: a sub-device only reports fewer compute units), so
  in one process a 1-unit sub-device alone already keeps every core busy and two of them are no
  faster than one (measured: both pool threads run a 1-unit sub-device's kernel). Only a process
  of its own, ``POCL_MAX_PTHREAD_COUNT`` and a CPU affinity give a sub-device its own cores.

Jobs. A :class:`Job` says how to set a member up (``setup(ctx)``: its device copies, once per job
and member) and how to run one chunk there (``run(ctx, state, chunk)``); for process members it
must pickle (it is sent once to each worker, the chunks on their own). A Dask worker can run "these
chunks of this job" with its own pool (:func:`run_chunks`) and the client merges the lists in chunk
order; the render's pass driver (render/tiles.py ``PassRunner``) takes anything with ``map(job,
chunks)`` and ``len()``, so a cluster's map can stand in for the pool.

Faults. A chunk that raises on a device is put back and re-run on another device; the device takes
no more chunks (for the pool's life, see :meth:`DevicePool.readmit`), a :class:`DeviceFaultWarning`
names it, and only the successful run of each chunk is kept (its result, its rays, its launches in
the ``profile`` table), so nothing is lost or counted twice. ``fault_hook(device, k)`` is called
before each device's k-th chunk of a map (k from 0) and may raise to inject a fault in tests.

Figures. Per device: chunks taken, busy seconds (wall time inside its chunks, transfers included),
of them the seconds of the chunks' own work on the device's side (compute: busy - compute is the
cost of handing chunks out and back), idle seconds (in the pool's maps but in none of its chunks:
waiting for the other devices at a map's end), rays and rays/s, its share of the work (the job's
``weight`` of the chunks it ran: samples, rays), and failures: :meth:`DevicePool.figures` and
:func:`format_figures` (the model is LuxCoreRender's console, one line per device with its rate
and share).
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import logging
import multiprocessing
import os
import pickle
import signal
import threading
import time
import uuid
import warnings
import weakref

import pyopencl as cl

from ..errors import DeviceError
from . import devices as _devices
from .launch import LaunchRecord
from .scene_cache import IdentityWeakMap

log = logging.getLogger(__name__)

ENV_POOL = "RADIOSITY_CL_POOL"
MODES = ("threads", "processes")


class DeviceFaultWarning(RuntimeWarning):
    """A device of the pool failed a chunk; the chunk ran again on another device."""


class Job:
    """One piece of work for the pool. Subclasses set ``name`` and implement :meth:`run` (and
    :meth:`setup` when members need device copies of read-only data). ``key`` identifies the job's
    setup on the members: a new job object gets a new key."""

    name = "job"

    def __init__(self):
        self.key = uuid.uuid4().hex

    def setup(self, ctx):
        """The member's state for this job (device buffers, kernels), built once per member."""
        return None

    def run(self, ctx, state, chunk):
        """The result of *chunk* on the member whose context is *ctx*. Must not depend on which
        member runs it (beyond the device's arithmetic)."""
        raise NotImplementedError

    def weight(self, chunk) -> int:
        """Work units of *chunk* for the share column (samples, rays); 1 each by default."""
        return 1


@dataclasses.dataclass
class DeviceFigures:
    """What one device of the pool did (cumulative until :meth:`DevicePool.reset_figures`)."""

    device: str
    kind: str
    chunks: int = 0
    busy_s: float = 0.0
    rays: int = 0
    work: int = 0
    failures: int = 0
    #: seconds inside the job's chunks on the device's side (its worker process: no transfers,
    #: no round trip): busy_s - compute_s is what handing chunks out and back cost
    compute_s: float = 0.0
    #: seconds of the pool's maps this device spent in none of its chunks: waiting for the others
    #: at a map's end (or for a chunk to fail elsewhere)
    idle_s: float = 0.0

    def as_dict(self, total_work: int) -> dict:
        d = dataclasses.asdict(self)
        d["rays_per_s"] = self.rays / self.busy_s if self.rays and self.busy_s > 0 else None
        d["share"] = self.work / total_work if total_work > 0 else 0.0
        return d


# {{{ members


def _device_name(d: cl.Device) -> str:
    return d.name.strip()


class _ThreadMember:
    """A device driven by a host thread of this process, with a context of its own."""

    kind = "thread"

    def __init__(self, index: int, device: cl.Device, ctx=None):
        from ..context import Context  # noqa: PLC0415 (context.py imports the modules using the pool)

        self.index = index
        self.ctx = ctx if ctx is not None else Context(device)
        cu = int(device.max_compute_units)
        self.name = f"{index}: {_device_name(device)} ({cu} CU)"
        self._states: dict = {}

    def run(self, job: Job, chunk):
        ctx = self.ctx
        if job.key not in self._states:
            self._states.clear()  # one job's device data at a time: the context keeps the uploads
            self._states[job.key] = job.setup(ctx)
        records = ctx.launcher.records
        n0 = len(records)
        t0 = time.perf_counter()
        try:
            result = job.run(ctx, self._states[job.key], chunk)
            ctx.finish()
            done = records[n0:]
        finally:
            del records[n0:]
        return result, done, time.perf_counter() - t0

    def close(self):
        self._states.clear()


_WORKER: dict = {}


def _worker_init(spec, threads: int, cores):
    """Runs first in a worker process: PoCL's thread count and the CPU affinity must be set before
    PoCL starts its thread pool (the first platform query)."""
    # Ctrl-C reaches the whole process group: the parent stops handing out chunks and returns
    # what it has; a worker that died of the signal would look like a failed device
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ["POCL_MAX_PTHREAD_COUNT"] = str(int(threads))
    if cores and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, set(cores))
    from ..context import Context  # noqa: PLC0415 (as in _ThreadMember)

    _WORKER["ctx"] = Context(spec)
    _WORKER["jobs"] = {}


def _worker_run(key: str, payload: bytes | None, chunk):
    ctx = _WORKER["ctx"]
    jobs = _WORKER["jobs"]
    if key not in jobs:
        if payload is None:
            raise DeviceError("pool worker: job data missing (worker restarted)")
        jobs.clear()
        job = pickle.loads(payload)
        jobs[key] = (job, job.setup(ctx))
    job, state = jobs[key]
    records = ctx.launcher.records
    n0 = len(records)
    t0 = time.perf_counter()
    try:
        result = job.run(ctx, state, chunk)
        ctx.finish()
        rows = [(r.name, r.global_size, r.rays, r.seconds()) for r in records[n0:]]
    finally:
        del records[n0:]
    return result, rows, time.perf_counter() - t0


def _worker_ping():
    return os.getpid(), len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None


def _worker_main(conn, spec, threads: int, cores):
    """A worker process's loop: ``(function name, args)`` in, ``(True, result)`` or ``(False,
    exception)`` out, on one pipe; None ends it. Why a pipe of its own rather than a
    ProcessPoolExecutor: the member's thread sends and receives itself, where the executor hands
    every call through a queue-management thread and a feeder thread (three thread wake-ups and
    about 0.6 ms more per round trip, measured; the short rounds of stochastic Jacobi pay it each
    time)."""
    try:
        _worker_init(spec, threads, cores)
        ok = (True, None)
    except Exception as exc:  # reported on the first call: the member then fails as a device
        ok = (False, exc)
    calls = {"run": _worker_run, "ping": _worker_ping}
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return  # the parent is gone
        if msg is None:
            return
        name, args = msg
        if not ok[0]:
            reply = ok
        else:
            try:
                reply = (True, calls[name](*args))
            except Exception as exc:
                reply = (False, exc)
        try:
            conn.send(reply)
        except Exception as exc:  # an unpicklable result or exception: say what it was
            conn.send(
                (False, DeviceError(f"pool worker: cannot send the reply ({type(exc).__name__}: {exc})"))
            )


_PAYLOAD: list = [None, None]  # (job key, its pickle): the last job sent, pickled once for every worker
_PAYLOAD_LOCK = threading.Lock()


def _payload(job: Job) -> bytes:
    """The pickle of *job* for a worker process, made once however many workers it goes to."""
    with _PAYLOAD_LOCK:
        if _PAYLOAD[0] != job.key:
            _PAYLOAD[:] = [job.key, pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL)]
        return _PAYLOAD[1]


class WorkerDied(DeviceError):
    """A pool member's worker process ended (killed, crashed) while it had a chunk."""


#: why a worker that dies before its first reply usually did: spawn runs the main module again in
#: the worker, and a script that makes its multi-device context at top level starts a pool there
START_UP_HINT = (
    " before its first reply: if the caller is a script, it must make a multi-device Context under "
    '`if __name__ == "__main__":` (the pool\'s workers are spawned processes, which import the main '
    "module again; see the worker's own error above)"
)


class _ProcessMember:
    """A device in a worker process of its own (one core or more, pinned), spoken to over a pipe
    by one thread at a time (``_lock``)."""

    kind = "process"

    def __init__(self, index: int, device: cl.Device, spec, threads: int, cores):
        self.index = index
        self.spec, self.threads, self.cores = spec, int(threads), tuple(cores or ())
        where = f"cores {','.join(map(str, self.cores))}" if self.cores else "unpinned"
        self.name = f"{index}: {_device_name(device)} (process, {self.threads} thread(s), {where})"
        self._sent: set = set()
        self._proc = None
        self._conn = None
        self._answered = False  # the current worker has replied once (it got through its start-up)
        self._lock = threading.Lock()

    def _ensure(self):
        if self._proc is None:
            mp = multiprocessing.get_context("spawn")
            mine, theirs = mp.Pipe()
            proc = mp.Process(
                target=_worker_main,
                args=(theirs, self.spec, self.threads, self.cores),
                name=f"radiosity-cl pool member {self.index}",
                daemon=True,
            )
            proc.start()
            theirs.close()
            self._proc, self._conn = proc, mine
            self._sent.clear()
            self._answered = False

    def _call(self, name: str, *args, job: Job | None = None):
        """The worker's reply to *name(*args)*; with *job*, the args start with the job's key and
        its pickle (None where this worker has it)."""
        with self._lock:
            self._ensure()
            if job is not None:
                args = (job.key, None if job.key in self._sent else _payload(job), *args)
            try:
                self._conn.send((name, args))
                ok, value = self._conn.recv()
            except (EOFError, OSError) as exc:
                started = self._answered
                code = self._drop()
                hint = "" if started else START_UP_HINT
                raise WorkerDied(
                    f"worker process ended (exit code {code}): {type(exc).__name__}{hint}"
                ) from exc
            self._answered = True
            if job is not None and ok:
                self._sent = {job.key}  # set up there (a failed call sends it again: harmless)
        if not ok:
            raise value
        return value

    def _drop(self):
        """Forget a dead worker (a fresh one on the next call, after readmit); its exit code."""
        proc, self._proc = self._proc, None
        self._sent.clear()
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if proc is None:
            return None
        proc.join(1.0)
        if proc.is_alive():
            proc.kill()
            proc.join(1.0)
        return proc.exitcode

    def start(self):
        """Start the worker (its imports and device set-up) without waiting for it; the future's
        result is (pid, cores it may run on)."""
        fut = concurrent.futures.Future()

        def ping():
            try:
                fut.set_result(self._call("ping"))
            except BaseException as exc:  # the caller's result() raises it
                fut.set_exception(exc)

        with self._lock:
            self._ensure()  # spawned from the caller's thread; its set-up overlaps the caller
        threading.Thread(target=ping, daemon=True).start()
        return fut

    def run(self, job: Job, chunk):
        result, rows, compute = self._call("run", chunk, job=job)
        return result, [LaunchRecord(n, None, gs, rays, secs) for n, gs, rays, secs in rows], compute

    def close(self):
        with self._lock:
            if self._proc is None:
                return
            try:
                self._conn.send(None)
            except (OSError, ValueError):
                pass
            proc, self._proc = self._proc, None
            self._conn.close()
            self._conn = None
        proc.join(5.0)
        if proc.is_alive():
            proc.kill()
            proc.join(1.0)


# }}}


def _pocl_split(devices) -> bool:
    """True for several sub-devices of one PoCL CPU device (``cpu:split=N``)."""
    if len(devices) < 2:
        return False
    try:
        parents = {d.parent_device.int_ptr if d.parent_device is not None else None for d in devices}
    except cl.Error:
        return False
    pocl = all("portable computing language" in d.platform.name.lower() for d in devices)
    cpu = all(d.type & cl.device_type.CPU for d in devices)
    return pocl and cpu and None not in parents and len(parents) == 1


def default_mode(devices) -> str:
    mode = os.environ.get(ENV_POOL, "").strip().lower()
    if mode:
        if mode not in MODES:
            raise DeviceError(f"{ENV_POOL}={mode!r}: choose {' or '.join(MODES)}")
        return mode
    return "processes" if _pocl_split(devices) else "threads"


class DevicePool:
    """The devices of *ctx* as a pool (see the module docstring). ``mode``: ``"threads"`` or
    ``"processes"`` (default: processes for a PoCL CPU split, else threads; ``RADIOSITY_CL_POOL``
    overrides). ``devices``: indices into ``ctx.devices`` to use (default all)."""

    def __init__(self, ctx, mode: str | None = None, devices=None):
        # the pool keeps the context's launcher (the profile table), not the context: the context
        # holds the pool (``of``), and is freed with it
        self.launcher = ctx.launcher
        idx = list(range(len(ctx.devices))) if devices is None else [int(i) for i in devices]
        if not idx:
            raise DeviceError("a device pool needs at least one device")
        devs = [ctx.devices[i] for i in idx]
        self.mode = mode or default_mode(devs)
        if self.mode not in MODES:
            raise DeviceError(f"pool mode {self.mode!r}: choose {' or '.join(MODES)}")
        self.members = []
        if self.mode == "threads":
            for i, d in zip(idx, devs):
                # a one-device context works as its own member (its uploads are reused); such a
                # pool is only ever attached by hand (``of`` makes none), and detached the same way
                own = ctx if len(ctx.devices) == 1 else None
                self.members.append(_ThreadMember(i, d, own))
        else:
            cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
            at = 0
            for i, d in zip(idx, devs):
                n = int(d.max_compute_units)
                mine = cores[at : at + n] if len(cores) >= at + n else []
                at += n
                spec = _root_spec(d)
                self.members.append(_ProcessMember(i, d, spec, n, mine))
        self.fault_hook = None
        self._threads: dict = {}  # member index -> its map thread (one ThreadPoolExecutor each)
        self._failed: set[int] = set()
        self._figures = {m.index: DeviceFigures(m.name, m.kind) for m in self.members}

    # {{{ running

    def map(self, job: Job, chunks, on_result=None) -> list:
        """Run every chunk of *job* on the pool; the results in chunk order. *on_result(i,
        result)* is called in the main thread for i = 0, 1, ... as soon as results 0..i are in."""
        chunks = list(chunks)
        n = len(chunks)
        results = [None] * n
        have = [False] * n
        pending = collections.deque(range(n))
        cond = threading.Condition()
        state = dict(stop=False, delivered=0, left=n)
        faults = []  # (member, chunk index, exception), warned about from the main thread
        started = {m.index: 0 for m in self.members}
        busy = {m.index: 0.0 for m in self.members}  # seconds in this map's chunks, per device
        t_map = time.perf_counter()

        def live():
            return [m for m in self.members if m.index not in self._failed]

        def work(m):
            while True:
                with cond:
                    while not pending and state["left"] and not state["stop"] and m.index not in self._failed:
                        cond.wait()
                    if state["stop"] or not pending or m.index in self._failed:
                        return
                    i = pending.popleft()
                    k = started[m.index]
                    started[m.index] += 1
                t0 = time.perf_counter()
                try:
                    if self.fault_hook is not None:
                        self.fault_hook(m.index, k)
                    res, recs, compute = m.run(job, chunks[i])
                except Exception as exc:  # the device failed this chunk: another one re-runs it
                    with cond:
                        pending.appendleft(i)
                        self._failed.add(m.index)
                        self._figures[m.index].failures += 1
                        faults.append((m, i, exc))
                        cond.notify_all()
                    return
                dt = time.perf_counter() - t0
                with cond:
                    results[i], have[i] = res, True
                    state["left"] -= 1
                    f = self._figures[m.index]
                    f.chunks += 1
                    f.busy_s += dt
                    f.compute_s += compute
                    busy[m.index] += dt
                    f.rays += sum(int(r.rays) for r in recs)
                    f.work += int(job.weight(chunks[i]))
                    self.launcher.records.extend(recs)
                    cond.notify_all()

        if not live():
            raise DeviceError(self._all_failed_message(job))
        # each member's loop on its own thread, kept from map to map (a thread start costs about a
        # millisecond on a busy machine, and stochastic Jacobi maps a few dozen short rounds)
        took = live()
        threads = [self._thread(m).submit(work, m) for m in took]
        warned = 0
        try:
            while True:
                with cond:
                    while (
                        state["delivered"] < n
                        and not have[state["delivered"]]
                        and len(faults) == warned
                        and not all(t.done() for t in threads)
                    ):
                        cond.wait(0.5)
                    new_faults = faults[warned:]
                    warned = len(faults)
                    ready = []
                    while state["delivered"] < n and have[state["delivered"]]:
                        ready.append(state["delivered"])
                        state["delivered"] += 1
                    alive = not all(t.done() for t in threads)
                for m, i, exc in new_faults:
                    msg = (
                        f"device {m.name!r} failed on chunk {i} of {job.name} ({type(exc).__name__}: "
                        f"{exc}); it takes no more chunks and the chunk re-runs on another device"
                    )
                    log.warning(msg)
                    warnings.warn(msg, DeviceFaultWarning, stacklevel=2)
                if on_result is not None:
                    for i in ready:
                        on_result(i, results[i])
                if state["delivered"] == n:
                    break
                if not alive and not ready and not new_faults:
                    with cond:
                        if state["left"] and all(t.done() for t in threads):
                            raise DeviceError(self._all_failed_message(job, faults))
        except BaseException:
            with cond:
                state["stop"] = True
                cond.notify_all()
            concurrent.futures.wait(threads)
            raise
        for t in threads:
            t.result()  # a member loop's own error (not a device's: those are faults)
        dt = time.perf_counter() - t_map
        for m in took:
            self._figures[m.index].idle_s += max(dt - busy[m.index], 0.0)
        return results

    def _thread(self, m) -> concurrent.futures.ThreadPoolExecutor:
        ex = self._threads.get(m.index)
        if ex is None:
            ex = self._threads[m.index] = concurrent.futures.ThreadPoolExecutor(
                1, thread_name_prefix=f"radiosity-cl pool {m.index}"
            )
        return ex

    def _all_failed_message(self, job, faults=()):
        last = f": last error {type(faults[-1][2]).__name__}: {faults[-1][2]}" if faults else ""
        names = ", ".join(repr(m.name) for m in self.members)
        return f"every device of the pool failed ({names}); {job.name} cannot complete{last}"

    # }}}

    def start(self):
        """Start process members' workers now (their set-up then overlaps the caller's work)."""
        return [m.start() for m in self.members if hasattr(m, "start")]

    def readmit(self):
        """Let failed devices take chunks again."""
        self._failed.clear()

    @property
    def failed(self) -> list[str]:
        return [m.name for m in self.members if m.index in self._failed]

    def figures(self, since: list[dict] | None = None) -> list[dict]:
        """Per device (cumulative since :meth:`reset_figures`, or since the earlier result
        *since* of this call): device, kind, chunks, busy_s, rays, rays_per_s, work, share,
        failures, compute_s, idle_s (see :class:`DeviceFigures`)."""
        figs = [dataclasses.replace(self._figures[m.index]) for m in self.members]
        if since is not None:
            old = {r["device"]: r for r in since}
            for f in figs:
                o = old.get(f.device)
                if o is not None:
                    for k in ("chunks", "busy_s", "rays", "work", "failures", "compute_s", "idle_s"):
                        setattr(f, k, getattr(f, k) - o[k])
        total = sum(f.work for f in figs)
        return [f.as_dict(total) for f in figs]

    def reset_figures(self):
        self._figures = {m.index: DeviceFigures(m.name, m.kind) for m in self.members}

    def close(self):
        for ex in self._threads.values():
            ex.shutdown(wait=False)
        self._threads.clear()
        for m in self.members:
            m.close()

    def __len__(self):
        return len(self.members)

    def __repr__(self):
        return f"DevicePool({self.mode}: {', '.join(m.name for m in self.members)})"


def _root_spec(d: cl.Device):
    """What a worker process passes to ``devices.select`` for the device *d* is a part of: the
    index of its root device among all discovered devices."""
    root = d
    while root.parent_device is not None:
        root = root.parent_device
    for i, x in enumerate(_devices.discover()):
        if x.int_ptr == root.int_ptr or (
            _device_name(x) == _device_name(root) and x.platform.name == root.platform.name
        ):
            return str(i)
    raise DeviceError(f"pool: cannot find the root device of {_device_name(d)!r}")


# {{{ read-only data sent to worker processes once

_TOKENS = IdentityWeakMap()  # parent side: object -> token
_RECEIVED: collections.OrderedDict = collections.OrderedDict()  # worker side: token -> object
RECEIVED_KEPT = 4


def token(obj) -> str:
    """A name for *obj* (a scene, an element mesh) that stays the same while it lives: a worker
    that has unpickled it once gets the same object back from :func:`received`, so the uploads its
    context keeps for that object (BVH, scene buffers) are reused by the next job."""
    t = _TOKENS.get(obj)
    if t is None:
        t = uuid.uuid4().hex
        if not _TOKENS.set(obj, t):
            return t  # not weakly referenceable: a new name each time, nothing reused
    return t


def received(tok: str, obj):
    """The object first received under *tok* in this process (*obj* if none: it is kept)."""
    hit = _RECEIVED.get(tok)
    if hit is not None:
        _RECEIVED.move_to_end(tok)
        return hit, False
    _RECEIVED[tok] = obj
    while len(_RECEIVED) > RECEIVED_KEPT:
        _RECEIVED.popitem(last=False)
    return obj, True


# }}}

_POOLS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def of(ctx, create: bool = True) -> DevicePool | None:
    """The pool of *ctx* (made on first use), or None where *ctx* has one device and no pool was
    attached: the engine's single-device code paths stay as they are."""
    pool = _POOLS.get(ctx)
    if pool is None and create and len(ctx.devices) > 1:
        pool = _POOLS[ctx] = DevicePool(ctx)
        pool.start()  # worker processes come up (seconds) while the caller prepares its first job
        weakref.finalize(ctx, pool.close)
    return pool


def mark(ctx):
    """A mark for :func:`since` (None where *ctx* has no pool)."""
    pool = of(ctx, create=False)
    return None if pool is None else pool.figures()


def since(ctx, before) -> list[dict] | None:
    """The pool's per-device figures of the work done since *before* (:func:`mark`); None where
    *ctx* has no pool or the pool did nothing."""
    pool = of(ctx, create=False)
    if pool is None:
        return None
    rows = pool.figures(since=before)
    return rows if any(r["chunks"] or r["failures"] for r in rows) else None


def attach(ctx, pool: DevicePool | None, close_old: bool = True):
    """Make *pool* the pool of *ctx* (tests, benchmarks: a chosen mode or subset of devices;
    None: the default pool on next use). Returns the pool it replaces (closed unless
    *close_old* is False)."""
    old = _POOLS.pop(ctx, None)
    if old is not None and old is not pool and close_old:
        old.close()
    if pool is not None:
        _POOLS[ctx] = pool
    return old


def detach(ctx):
    pool = _POOLS.pop(ctx, None)
    if pool is not None:
        pool.close()


def chunk_ranges(n: int, parts: int, minimum: int = 1) -> list[tuple[int, int]]:
    """[a, b) ranges covering 0..n in about *parts* pieces of at least *minimum* (but at least one
    piece): the cuts depend only on the arguments, not on the devices that run them."""
    n = int(n)
    if n <= 0:
        return []
    parts = max(1, min(int(parts), n // max(int(minimum), 1) or 1))
    step = -(-n // parts)
    return [(a, min(a + step, n)) for a in range(0, n, step)]


def format_figures(rows: list[dict]) -> str:
    """The per-device table: device, kind, chunks, busy s, of it in the device's own work
    (compute s), idle s (waiting for the others in a map), Mrays/s, share, failures."""
    head = (
        f"{'device':<60} {'kind':<7} {'chunks':>6} {'busy s':>8} {'compute':>8} {'idle s':>7} "
        f"{'Mrays/s':>8} {'share':>6} {'failed':>6}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        mr = f"{r['rays_per_s'] / 1e6:8.2f}" if r.get("rays_per_s") else " " * 8
        comp = f"{r['compute_s']:8.3f}" if "compute_s" in r else " " * 8
        idle = f"{r['idle_s']:7.3f}" if "idle_s" in r else " " * 7
        lines.append(
            f"{r['device'][:60]:<60} {r['kind']:<7} {r['chunks']:>6} {r['busy_s']:>8.3f} {comp} {idle} {mr} "
            f"{r['share'] * 100:>5.1f}% {r['failures']:>6}"
        )
    return "\n".join(lines)


_LOCAL: dict = {}


def run_chunks(job: Job, chunks, device=None) -> list:
    """Run *chunks* of *job* on this process's pool over *device* (anything ``--device``
    takes; one context per spec, kept for the process): the results in chunk order. The entry
    point for a task of a cluster scheduler (a Dask worker runs "these chunks of this job" with its
    own devices, and the client merges the lists it gets back in chunk order)."""
    from ..context import Context  # noqa: PLC0415 (as in _ThreadMember)

    key = None if device is None else str(device)
    ctx = _LOCAL.get(key)
    if ctx is None:
        ctx = _LOCAL[key] = Context(device)
    pool = of(ctx)
    if pool is None:  # one device: a pool of it, so that every job runs the same way
        pool = DevicePool(ctx)
        attach(ctx, pool)
    return pool.map(job, chunks)
