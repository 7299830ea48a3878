"""The radiosity pass's ray work on a device pool (radiosity_cl/device/pool.py).

Why: with several devices the form-factor rays (``formfactor_trace``) go out as ranges of elements,
one range per chunk to whichever device is free, each device with its own copy of the element mesh
and BVH (a :class:`~radiosity_cl.radiosity.formfactors.DeviceMesh` on its context). A ray's
random numbers are keyed by (seed, element, ray), so a range traces the same rays wherever it
runs; each range's hit codes are assembled into its rows on the device's thread (the host sort,
which then runs side by side too), and the rows are joined in element order: the same F as on one
device, bit for bit.
"""

from __future__ import annotations

import itertools
import weakref

import numpy as np
import pyopencl as cl

from ..device import pool as _pool
from ..device.launch import LOCAL_SIZE, padded
from ..device.scene_cache import IdentityWeakMap
from ..geometry import raycast

#: chunks per device: enough for a faster device to take more of them
CHUNKS_PER_DEVICE = 6
#: the fewest rays in a chunk (fewer spend their time in launch overhead)
MIN_RAYS = 1 << 15


_DEVICE_MESHES = IdentityWeakMap()  # mesh -> {id(context): (weakref to it, DeviceMesh)}


def device_mesh(ctx, mesh):
    """The member's DeviceMesh of *mesh* (element buffers, BVH, kernels), built once per mesh and
    context: the pilot, the full pass and every stochastic iteration reuse it."""
    from .formfactors import DeviceMesh  # noqa: PLC0415 (formfactors imports this module)

    per = _DEVICE_MESHES.get(mesh)
    if per is None:
        per = {}
        _DEVICE_MESHES.set(mesh, per)
    hit = per.get(id(ctx))
    if hit is not None and hit[0]() is ctx:
        return hit[1]
    for k in [k for k, (ref, _) in per.items() if ref() is None]:
        del per[k]
    dm = DeviceMesh(ctx, mesh)
    per[id(ctx)] = (weakref.ref(ctx), dm)
    return dm


class FormFactorJob(_pool.Job):
    """Trace K rays from each element of a range: chunk ``(first, nb)`` (the job's K, strata and
    seed) or ``(first, nb, K, strata, seed)``, result the range's rows as
    :func:`~radiosity_cl.radiosity.formfactors.assemble` gives them. One job serves every pass
    over a mesh (the pilot and the full pass): its mesh and BVH are pickled and sent to a worker
    once."""

    name = "form factors"

    def __init__(self, mesh, K, strata, seed):
        super().__init__()
        self.mesh, self.K, self.strata, self.seed = mesh, int(K), int(strata), int(seed)

    def __getstate__(self):
        d = dict(self.__dict__)
        d["_token"] = _pool.token(self.mesh)  # a worker that has the mesh keeps it (and its uploads)
        d["_host_bvh"] = raycast.host_bvh(self.mesh.source_scene)  # what DeviceMesh traces
        return d

    def __setstate__(self, d):
        wide, tok = d.pop("_host_bvh"), d.pop("_token")
        self.__dict__.update(d)
        self.mesh, new = _pool.received(tok, self.mesh)
        if new:
            g = self.mesh.source_scene
            key = (id(g.vertices), id(g.triangles), id(g.vertices_close), len(g.triangles))
            raycast._HOST_BVH.set(g, (key, wide))

    def _params(self, chunk):
        return tuple(chunk) if len(chunk) == 5 else (*chunk, self.K, self.strata, self.seed)

    def weight(self, chunk) -> int:
        _, nb, K, _, _ = self._params(chunk)
        return nb * K

    def setup(self, ctx):
        return dict(dm=device_mesh(ctx, self.mesh), buf=None)

    def run(self, ctx, st, chunk):
        from .formfactors import assemble  # noqa: PLC0415 (as in setup)

        first, nb, K, strata, seed = self._params(chunk)
        dm = st["dm"]
        slots = dm.slots
        nbytes = 4 * nb * K * slots
        if st["buf"] is None or st["buf"].size < nbytes:
            st["buf"] = cl.Buffer(ctx.cl, cl.mem_flags.WRITE_ONLY, nbytes)
        ctx.launch(
            "formfactor_trace",
            dm.k_trace,
            (padded(K), nb),
            (LOCAL_SIZE, 1),
            *dm.bvh.args,
            *dm.ff_args,
            dm.tri_element,
            dm.tri_element_back,
            np.int32(first),
            np.int32(K),
            np.int32(strata),
            np.uint32(seed & 0xFFFFFFFF),
            np.int32(nb),
            np.int32(slots),
            st["buf"],
            rays=nb * K,
        )
        codes = np.empty((nb, K, slots), np.int32)
        cl.enqueue_copy(ctx.queue, codes, st["buf"])
        return assemble(codes, first, self.mesh.n_elements, self.mesh.emission)


def trace(ctx, mesh, K, strata, seed, per):
    """The rows (nnz per row, cols, counts, escaped, absorbed, extended emission) of every element
    range in element order, traced over the pool of *ctx*; None where *ctx* has one device (the
    caller's loop traces). *per*: the most elements in one range (the caller's batch)."""
    pool = _pool.of(ctx)
    if pool is None:
        return None
    N = mesh.n_elements
    parts = CHUNKS_PER_DEVICE * len(pool)
    ranges = _pool.chunk_ranges(N, max(parts, -(-N // max(per, 1))), max(1, MIN_RAYS // max(K, 1)))
    chunks = []
    for a, e in ranges:  # no range above *per* elements (the caller's memory bound per launch)
        for f in range(a, e, per):
            chunks.append((f, min(per, e - f), int(K), int(strata), int(seed)))
    job = _FF_JOB[0]
    if job is None or job.mesh is not mesh:  # the pilot's and the full pass's chunks share one job
        job = _FF_JOB[0] = FormFactorJob(mesh, K, strata, seed)
    return pool.map(job, chunks)


#: the last mesh's FormFactorJob (it keeps that mesh alive until another mesh's pass, as the
#: solution of the pass does)
_FF_JOB: list = [None]


class ShootJob(_pool.Job):
    """Stochastic Jacobi's shots (radiosity/stochastic.py) for one element mesh. A chunk is a piece
    of one round of shots: a tuple of segments ``(shot, tables, first, nb)``, each tracing rays
    first..first+nb of the shot named *shot*, whose *tables* are the source start and element, each
    element's shot record, the control variate's environment term, the fixed-point gain g,
    bidirectional, the shot's rays, seed, iteration and stream (``Shooter._plan``). Its result: per
    segment, the signed fixed-point power each element received (int64 (N, 3), two's complement).
    Integer sums: the host adds the pieces' results in any order and gets the single device's total
    exactly, however the round is cut."""

    name = "stochastic shots"

    def __init__(self, mesh, int64: bool):
        super().__init__()
        self.mesh, self.int64 = mesh, bool(int64)

    __getstate__ = FormFactorJob.__getstate__
    __setstate__ = FormFactorJob.__setstate__

    def weight(self, chunk) -> int:
        return sum(seg[-1] for seg in chunk)

    def setup(self, ctx):
        dm = device_mesh(ctx, self.mesh)
        defines = {"RCL_INT64_ATOMICS": 1} if self.int64 else {}
        prog = ctx.program("stochastic.cl", scene=self.mesh.scene, defines=defines)
        n = self.mesh.n_elements
        mf = cl.mem_flags
        return dict(
            dm=dm,
            kernel=ctx.kernel(prog, "stochastic_shoot"),
            acc=cl.Buffer(ctx.cl, mf.READ_WRITE, max(24 * n, 24)),
            start=cl.Buffer(ctx.cl, mf.READ_ONLY, max(4 * n, 4)),
            elem=cl.Buffer(ctx.cl, mf.READ_ONLY, max(4 * n, 4)),
            shot_b=cl.Buffer(ctx.cl, mf.READ_ONLY, max(16 * n, 16)),
            shot=None,
        )

    def run(self, ctx, st, chunk):
        q, n, dm = ctx.queue, self.mesh.n_elements, st["dm"]
        outs = []
        # one in-order queue: each segment's copies, fill and launch are enqueued behind the last
        # segment's read-back, and the host waits once for the piece
        for shot, tables, first, nb in chunk:
            start, src, rec = tables[:3]
            if st["shot"] != shot:  # the shot's tables, once per shot on this device
                cl.enqueue_copy(q, st["start"], start, is_blocking=False)
                cl.enqueue_copy(q, st["elem"], src, is_blocking=False)
                cl.enqueue_copy(q, st["shot_b"], rec, is_blocking=False)
                st["shot"] = shot
            cl.enqueue_fill_buffer(q, st["acc"], np.zeros(1, np.uint64), 0, 24 * n)
            ctx.launch(
                "stochastic_shoot",
                st["kernel"],
                (padded(nb),),
                (LOCAL_SIZE,),
                *shoot_args(dm, (st["start"], st["elem"], st["shot_b"]), tables, first, nb, st["acc"]),
                rays=nb,
            )
            out = np.empty((n, 3), np.int64)
            cl.enqueue_copy(q, out, st["acc"], is_blocking=False)
            outs.append(out)
        q.finish()
        return outs


_SHOOT_JOBS: dict = {}
_SHOTS = itertools.count()
#: a round's pieces per device, at most: more let a faster (or less loaded) device take more of
#: the round, but every piece costs a round trip (0.3-0.5 ms with an idle client, more on a busy
#: machine) and the devices wait for each other at the round's end; two keep a device that another
#: process preempts from holding the round up by half of it (measured on a loaded machine: one
#: piece per device and round left the other device idle 0.16 s of a 0.6 s pass)
SHOT_CHUNKS_PER_DEVICE = 2
#: a round gets a second piece per device only where each piece then has at least this many rays
#: (about 10 ms of one core on the Cornell box: a round trip is a few percent of it)
SHOT_PIECE_RAYS = 1 << 14
#: the fewest rays in a piece (a round of fewer goes out whole to one device)
SHOT_MIN_RAYS = 1 << 11


def round_pieces(sizes, devices: int) -> list[list[tuple[int, int, int]]]:
    """The pieces of one round of shots of *sizes* rays on *devices* devices: each piece a list of
    ``(shot index, first ray, rays)``, the shots' rays laid end to end and cut into about equal
    ranges. How many pieces: *devices* (fewer where a piece would have under SHOT_MIN_RAYS rays),
    up to SHOT_CHUNKS_PER_DEVICE per device where every piece keeps SHOT_PIECE_RAYS."""
    total = int(sum(sizes))
    if total <= 0:
        return []
    per = max(1, min(SHOT_CHUNKS_PER_DEVICE, total // max(devices * SHOT_PIECE_RAYS, 1)))
    pieces = []
    ends = np.cumsum([0, *sizes])
    for a, b in _pool.chunk_ranges(total, devices * per, SHOT_MIN_RAYS):
        segs = []
        for k, n in enumerate(sizes):
            lo, hi = max(a, int(ends[k])), min(b, int(ends[k]) + int(n))
            if hi > lo:
                segs.append((k, lo - int(ends[k]), hi - lo))
        pieces.append(segs)
    return pieces


def shoot_args(dm, buffers, tables, first, nb, acc):
    """``stochastic_shoot``'s arguments after its sizes (kernels/stochastic.cl), for rays
    first..first+nb of a shot: *buffers* the device copies of the shot's (start, elem, shot_b)
    tables, *tables* the shot's plan (``stochastic.Shooter._plan``), *acc* the
    accumulator. One list for the single-context pass and the pool's members."""
    _, src, _, env, g, bidirectional, _, seed, iteration, stream = tables
    return (
        *dm.bvh.args,
        *dm.ff_args,
        dm.tri_element,
        dm.tri_element_back,
        *buffers,
        cl.cltypes.make_float4(*(float(x) for x in env)),
        np.float32(g),
        np.int32(bool(bidirectional)),
        np.int32(len(src)),
        np.uint32(seed & 0xFFFFFFFF),
        np.uint32(iteration),
        np.uint32(stream),
        np.uint32(first),
        np.int32(nb),
        acc,
    )


def shoot_many(shooter, shots):
    """The signed fixed-point power received per element (int64 (N, 3)) from each shot of
    *shots* (``Shooter._plan``'s tables) traced over the pool of the shooter's context, the shots
    in one round (:func:`round_pieces`); None where it has one device."""
    pool = _pool.of(shooter.ctx)
    if pool is None:
        return None
    job = _SHOOT_JOBS.get(id(shooter))
    if job is None or job[0]() is not shooter:
        _SHOOT_JOBS.clear()  # one solve at a time holds its job
        job = _SHOOT_JOBS[id(shooter)] = (weakref.ref(shooter), ShootJob(shooter.mesh, shooter.int64))
    job = job[1]
    named = []
    for start, src, rec, env, g, bidirectional, n_rays, seed, iteration, stream in shots:
        tables = (start, src.astype(np.int32), rec, np.asarray(env, np.float32), float(g))
        tables += (bool(bidirectional), int(n_rays), int(seed), int(iteration), int(stream))
        named.append((next(_SHOTS), tables))  # the name: a device uploads the tables once per shot
    pieces = round_pieces([t[6] for _, t in named], len(pool))
    chunks = [tuple((named[k][0], named[k][1], a, nb) for k, a, nb in segs) for segs in pieces]
    totals = [np.zeros((shooter.mesh.n_elements, 3), np.int64) for _ in shots]
    for segs, parts in zip(pieces, pool.map(job, chunks)):
        for (k, _, _), part in zip(segs, parts):
            totals[k] += part  # two's complement: wraps as the device's sums do
    return totals
