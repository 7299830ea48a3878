"""Stochastic Jacobi radiosity: rays where the power is, no stored form-factor matrix.

Why: the stored-F pass spends K rays on every element and keeps ~5 KB of F per element; here
(Neumann et al. 1994; Bekaert 1999; Dutre, Bekaert, Bala 2006, ch. 6.3) each iteration shoots a
fixed number of rays from elements chosen with probability proportional to the power they shoot,
and the device keeps O(1) state per element (``device_bytes_per_element`` in the stats).

One shot (:meth:`Shooter.shoot`) of per-element power ``Phi`` (RGB) with R rays estimates the
power every element receives: a ray from element i (picked with probability p_i, proportional to
the mean over channels of Phi_i, from an integer table summing to 2^32, see kernels/stochastic.cl)
carries ``Phi_i / (R p_i)``; its first hit j receives it. Dividing by A_j gives an unbiased
estimate of the irradiance ``H_j = sum_i F_ji Phi_i / A_j`` (reciprocity: ``A_i F_ij = A_j F_ji``).
The carried power is fixed point (int32 per channel, a per-shot power of 2 scale), summed with
integer atomics: a solve is bit-identical from run to run, and for any batching or device split.

The solve:
1. Incremental shooting (Bekaert's "incremental stochastic Jacobi"): shot 0 shoots the emitted
   power ``A E``; its irradiance is the first estimate of H_direct. Then the unshot power
   ``A dB`` (dB = rho x the last shot's irradiance) is shot, with rays in proportion to its
   power, adding to H_indirect, until the unshot power is below ``INCREMENTAL_STOP`` of the
   emitted power.
2. Regular stochastic Jacobi iterations: iteration k shoots the emitted power (a fresh estimate
   of H_direct, averaged with all earlier ones by their rays) with ``DIRECT_SHARE`` of the R
   rays, and the reflected power ``A rho (H_direct + H_indirect_{k-1})`` (the running average of
   H_direct, the previous iterate's H_indirect) with the rest; its irradiance is the iterate
   H_indirect_k. The H_indirect iterates are averaged, which averages the noise away, and the
   returned ``B = E + rho (H_direct + H_indirect)``. Why a small fixed share: the two-pass
   renderer uses only H_indirect, and the noise of H_direct reaches it averaged over every
   element a receiver sees. On the Cornell box at 1085 elements (rays x true error^2 per element,
   lower is better, power-weighted against a converged reference): 1.48 at a share of 0.05,
   1.59 at 0.1, 1.91 at 0.25, 2.9-3.1 with the rays split by power between the two and each
   iteration's own H_direct fed on (*direct_share* ``None``, kept as an option).

Variance reduction, measured on the Cornell box at 1085 elements (rays x true error^2 per element,
10 iterations of 69k rays; true error power-weighted against the converged reference above):
- *bidirectional* (default on): every line between i and j carries power both ways, each end's
  share by the balance heuristic over the two ends that can generate it (kernels/stochastic.cl):
  0.98-1.00 against 1.48-1.51 one-way. Kept.
- *control_variate* (option, off; Bekaert, Neumann, Sbert): shoot B - beta (beta the area-weighted
  median), the environment's -beta gathered by the lines that leave the scene, so that no form-factor
  sum is needed in an open scene. Unbiased, but its noise is absolute (~beta / sqrt(lines)) where
  the plain shot's falls with the irradiance: on the 1030 lit elements (95% of the power-weighted
  error's support) it gave 3.34-3.45% against 3.54% bidirectional (4% less variance; one-way
  3.6-3.9% against 4.4-4.6%), on all elements 10-35% against 3.6%, carried by the 55 elements under
  the blocks and above the light that receive almost nothing. Lost.
- sources picked by power plus a share by area (a defensive mixture, lambda x the mean power per
  area x the area): 1.02 at lambda 0.5, 1.06 at 2, 1.40 at 100 (by area alone), against 0.98 by
  power alone. Lost; not kept.
- *view_importance* (option, off by default; Smits, Arvo, Salesin 1992; Bekaert 1999, ch. 6): rays
  where the camera looks. Before the shots, camera rays traced as first-pass rays (through mirrors,
  glass and glossy lobes) give each element's share W_j of the image (:func:`camera_importance`),
  and a few Jacobi shots of the adjoint equation on the same shooter give V_i, the share of the
  image a unit of power shot from i reaches (:func:`_view_importance`); every shot then picks its
  sources by power x (V + ``VIEW_FLOOR`` x the mean V), the floor keeping every element with
  power to shoot sampled (no element's estimate is biased, seen or not). The kernel's weights are
  the selection probabilities whatever they are, so nothing else changes. The stop's estimate is
  then weighted by what the camera sees (rho x W: ``rel_error_view``). Measured by
  ``benchmarks/radiosity.py --sections importance`` (the error of H_indirect weighted by the image,
  against a reference 64x the rays; rays x error^2, by power / by importance): Cornell box 0.93x,
  office 1.38x (floor 1; 1.25x at 0.3, 1.04x at 3), bathroom 0.78x (its quarter in view is lit
  through the unseen rest, and the importance's own noise adds to the selection's). Not the
  default for that reason.

Estimated error (stats ``rel_error_indirect``): per element the standard error of the mean of the
luminance of its H_indirect iterates, ``s_j^2 / M`` times the integrated autocorrelation time
``tau = 1 + 2 sum_l r_l`` (an iterate depends on the previous ones through the reflected power):
r_l the lag-l autocorrelation pooled over the elements (relative deviations, power weights), summed
over l <= ``MAX_LAG`` (and <= M / 3) up to the first r_l <= 0 (Geyer's initial positive sequence,
1992); divided by the mean. Over the elements, the power-weighted RMS (weights A_j x mean, the
elements with a mean > 0), the measure the stored-F pass reports (api module doc): an area-weighted
RMS is carried by elements that receive almost no light. The frozen noise of the running H_direct
average is not in the spread; on the Cornell box the estimate was within 5% of the true error.

Non-area lights (point, spot, directional, constant, envmap; radiosity/light_deposit.py): their
direct irradiance H_L on each element, estimated once, is direct light like the area emitters'
(the renderer's shadow rays recompute it: kernels/README.md's path classes, ``L D``), so it is
added to H_direct, never shot into it; what the elements reflect of it, ``A rho H_L``, is their
unshot power from the start, as if they emitted it: the incremental shots and every regular
iteration's reflected power ``A rho (H_direct + H_indirect)`` carry it to H_indirect, the stored-F
pass's source term ``E + rho H_L`` (api.solve) on its own path. The stops' reference power is
``A (E + rho H_L)``.

Stops: after at least ``MIN_ITERATIONS`` regular iterations, when the estimated error is at most
*target_error*, when the next iteration would pass *time_budget* seconds of solve (after two at
least; the incremental shots stop at half the budget), or at *max_iterations*.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pyopencl as cl

from ..color import luminance
from ..device import pool as _pool
from ..device.launch import LOCAL_SIZE, padded
from ..errors import RadiosityError
from ..geometry.elements import build_elements, estimate_element_count
from . import light_deposit
from . import pooled as _pooled
from .formfactors import DeviceMesh
from .memory import check_request_fits
from .solution import Solution

#: rays per launch (rays are independent of the batching: Philox counter = ray index)
BATCH_RAYS = 1 << 20
#: incremental shooting ends when the unshot power is below this fraction of the emitted power
INCREMENTAL_STOP = 1e-3
#: incremental shots get rays in proportion to their power, but at least this fraction of R
INCREMENTAL_MIN_FRACTION = 1.0 / 16
#: regular iterations before the error estimate may stop the solve (the spread needs a few)
MIN_ITERATIONS = 6
DEFAULT_MAX_ITERATIONS = 10000
#: default rays per iteration: this many per element, clamped to [MIN_RAYS, MAX_RAYS]
RAYS_PER_ELEMENT = 64
MIN_RAYS, MAX_RAYS = 1 << 13, 1 << 23
#: the largest fixed-point deposit (per channel) of a shot: 2^24 keeps rounding below 2^-25
#: relative of the strongest channel, and R (< 2^31) deposits of it fit a 64-bit sum
FIXED_MAX = float(1 << 24)
#: counter streams of the two kinds of shot (a ray of iteration k is keyed (seed, k), counter (ray, stream))
STREAM_EMITTED, STREAM_REFLECTED = 0, 1
#: or'ed into a stream: the launch keeps only the direct-like deposits, or only those reached by way
#: of a non-diffuse scattering (kernels/stochastic.cl ST_KEEP_*; the same rays either way)
KEEP_DIRECT, KEEP_EXT = 1 << 16, 2 << 16
#: share of a regular iteration's rays that re-shoot the emitted power (module doc)
DIRECT_SHARE = 0.05
#: reflected shots carry power both ways along each line (kernels/stochastic.cl; module doc)
BIDIRECTIONAL = True
#: constant control variate (module doc): off by default, see there
CONTROL_VARIATE = False
#: with a control variate, every element's selection weight is at least this x beta x its area
CV_FLOOR = 0.1
#: view importance (option, off by default; module doc): camera rays for its direct term (a film of
#: about this many pixels with the camera's aspect, one jittered ray each)
VIEW_PIXELS = 1 << 14
#: Jacobi shots of the importance's propagation, each of this fraction of a regular iteration's rays
VIEW_ITERATIONS, VIEW_RAY_FRACTION = 4, 0.25
#: an element's selection weight is its power x (its importance + this x the mean importance): a
#: defensive floor, so that no element with power to shoot goes unsampled (the estimate stays
#: unbiased for every element, not only for what the camera sees)
VIEW_FLOOR = 1.0
#: the importance's own counter stream and its shots' Philox iterations (apart from the solve's)
STREAM_VIEW, VIEW_ITERATION0 = 2, 1 << 30


def default_rays_per_iteration(n_elements: int) -> int:
    return int(np.clip(RAYS_PER_ELEMENT * n_elements, MIN_RAYS, MAX_RAYS))


def int64_atomics(ctx) -> bool:
    return all("cl_khr_int64_base_atomics" in d.extensions for d in ctx.devices)


class Shooter:
    """The stochastic shot on the device for one element mesh (its DeviceMesh: BVH + element
    buffers). Device state of its own: one 64-bit accumulator per channel per element per queue,
    the source table (start, element: 8 bytes per element at most) and each element's shot record
    (radiosity to shoot, selection weight per area: float4)."""

    def __init__(self, ctx, mesh, device_mesh, batch_rays: int = BATCH_RAYS, int64=None):
        self.ctx, self.mesh, self.dm = ctx, mesh, device_mesh
        self.batch_rays = int(batch_rays)
        self.int64 = int64_atomics(ctx) if int64 is None else bool(int64)
        n = mesh.n_elements
        self.queues = list(getattr(ctx, "queues", None) or [ctx.queue])
        self.device_bytes = 24 * n * len(self.queues) + 24 * n
        self.kernel = None  # the program and buffers of this context, made by the first _trace (a
        # pool's members shoot with their own, radiosity/pooled.py, and this context needs none)
        self.area = np.asarray(mesh.area, np.float64)
        #: per-element factor of the selection weight (view importance), or None: by power alone
        self.view_weight = None
        self.rays = 0
        self.seconds = 0.0

    def shoot(
        self, radiosity, n_rays: int, seed: int, iteration: int, stream: int, bidirectional=False, beta=None
    ):
        """Received power (float64 (N, 3)) estimated from *n_rays* rays shooting *radiosity* (N, 3:
        power per area); *bidirectional*: each line carries power both ways; *beta* (RGB): a
        constant control variate (kernels/stochastic.cl)."""
        return self.shoot_many([(radiosity, n_rays, seed, iteration, stream, bidirectional, beta)])[0]

    def shoot_many(self, shots):
        """:meth:`shoot` of each ``(radiosity, n_rays, seed, iteration, stream, bidirectional,
        beta)`` of *shots* (independent shots: none reads another's result). On a device pool
        their rays go out in one round of chunks, so the devices wait for each other once for all
        of them (a regular iteration's emitted and reflected shots)."""
        t0 = time.perf_counter()
        plans = [self._plan(*shot) for shot in shots]
        live = [p for p in plans if p is not None]
        totals = _pooled.shoot_many(self, [p["tables"] for p in live]) if live else None
        out = []
        for p in plans:
            if p is None:
                out.append(np.zeros((self.mesh.n_elements, 3)))
                continue
            total = totals.pop(0) if totals is not None else self._trace(p)
            self.rays += int(p["n_rays"])
            got = total.astype(np.float64) / p["scale"]
            out.append(got if p["beta"] is None else got + self.area[:, None] * p["beta"])
        self.seconds += time.perf_counter() - t0
        return out

    def _plan(self, radiosity, n_rays, seed, iteration, stream, bidirectional=False, beta=None):
        """The shot's tables (the pool's chunks carry them) and fixed-point scale; None where
        nothing shoots."""
        n = self.mesh.n_elements
        b = np.asarray(radiosity, np.float64)
        if beta is not None:
            beta = np.asarray(beta, np.float64)
            b = b - beta
            # every element shoots (its line to the environment carries -beta): the floor
            w = (np.abs(b).mean(1) + CV_FLOOR * float(beta.mean())) * self.area
        else:
            w = b.mean(1) * self.area
        if self.view_weight is not None:
            w = w * self.view_weight
        src = np.flatnonzero(w > 0)
        if len(src) == 0 or n_rays <= 0:
            return None
        if n_rays >= 2**31:
            raise RadiosityError(f"{n_rays} rays in one shot exceeds 2^31")
        # integer selection counts summing to exactly 2^32, every source at least 1
        ws = w[src]
        free = (1 << 32) - len(src)
        counts = np.floor(ws / ws.sum() * free).astype(np.int64) + 1
        counts[int(np.argmax(ws))] += (1 << 32) - int(counts.sum())
        start = np.r_[0, np.cumsum(counts)[:-1]].astype(np.uint32)
        rec = np.zeros((n, 4), np.float32)
        rec[:, :3] = b
        rec[src, 3] = counts / self.area[src]
        env = np.zeros(4, np.float32)
        if beta is not None:
            env[:3] = -beta
        # the largest deposit (g |B_c| / q of a source, or g beta_c / q; it bounds the bidirectional
        # ones too) <= FIXED_MAX
        # (the channels' max column by column: numpy's reduction over a 3-wide axis is ~10x slower)
        bs = np.abs(b[src])
        top = np.maximum(np.maximum(np.maximum(bs[:, 0], bs[:, 1]), bs[:, 2]), float(np.abs(env).max()))
        carried = (1 << 32) / float(n_rays) * float((top / rec[src, 3]).max())
        scale = 2.0 ** math.floor(math.log2(FIXED_MAX / carried)) if carried > 0 else 1.0
        g = np.float32(scale * (1 << 32) / float(n_rays))
        tables = (start, src, rec, env, g, bidirectional, int(n_rays), seed, iteration, stream)
        return dict(tables=tables, scale=scale, beta=beta, n_rays=int(n_rays))

    def _trace(self, plan):
        """The shot's signed fixed-point power per element (int64 (N, 3)) on this context's
        queues."""
        start, src, rec, _, _, _, n_rays, *_ = plan["tables"]
        n = self.mesh.n_elements
        if self.kernel is None:
            ctx, mf = self.ctx, cl.mem_flags
            defines = {"RCL_INT64_ATOMICS": 1} if self.int64 else {}
            self.program = ctx.program("stochastic.cl", scene=self.mesh.scene, defines=defines)
            self.kernel = cl.Kernel(self.program, "stochastic_shoot")
            self.acc = [cl.Buffer(ctx.cl, mf.READ_WRITE, max(24 * n, 24)) for _ in self.queues]
            self.src_start = cl.Buffer(ctx.cl, mf.READ_ONLY, max(4 * n, 4))
            self.src_elem = cl.Buffer(ctx.cl, mf.READ_ONLY, max(4 * n, 4))
            self.shot_b = cl.Buffer(ctx.cl, mf.READ_ONLY, max(16 * n, 16))
        buffers = (self.src_start, self.src_elem, self.shot_b)
        q = self.queues[0]
        cl.enqueue_copy(q, self.src_start, start)
        cl.enqueue_copy(q, self.src_elem, src.astype(np.int32))
        cl.enqueue_copy(q, self.shot_b, rec)
        zero = np.zeros(1, np.uint64)
        for acc in self.acc:
            cl.enqueue_fill_buffer(q, acc, zero, 0, 24 * n)
        q.finish()
        dm = self.dm
        for k_b, first in enumerate(range(0, n_rays, self.batch_rays)):
            nb = min(self.batch_rays, n_rays - first)
            k = k_b % len(self.queues)
            self.ctx.launch(
                "stochastic_shoot",
                self.kernel,
                (padded(nb),),
                (LOCAL_SIZE,),
                *_pooled.shoot_args(dm, buffers, plan["tables"], first, nb, self.acc[k]),
                queue=self.queues[k],
                rays=nb,
            )
            self.queues[k].flush()
        total = np.zeros((n, 3), np.int64)
        out = np.empty((n, 3), np.int64)
        for qq, acc in zip(self.queues, self.acc):
            cl.enqueue_copy(qq, out, acc)
            total += out  # two's complement: wraps as the device's sums do
        return total


def camera_rays(camera, pixels=VIEW_PIXELS, seed=0):
    """One jittered ray per pixel of a film of about *pixels* pixels with *camera*'s aspect, in the
    render frame: (origins, directions) float32 (n, 4) each (pinhole at the lens centre: a thin
    lens's defocus moves the importance by less than its noise)."""
    aspect = camera.width / camera.height
    w = max(1, round(math.sqrt(pixels * aspect)))
    h = max(1, round(pixels / w))
    cam = camera.for_image(w, h)
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x56494557])
    py, px = np.mgrid[0:h, 0:w]
    jx, jy = rng.random((2, h, w))
    o, d = cam.generate_ray((px + jx).ravel(), (py + jy).ravel())
    n = d.shape[0]
    org = np.zeros((n, 4), np.float32)
    dirs = np.zeros((n, 4), np.float32)
    org[:, :3] = np.broadcast_to(o, (n, 3))
    dirs[:, :3] = d
    return org, dirs


def camera_importance(ctx, mesh, device_mesh, camera, seed=0, pixels=VIEW_PIXELS, int64=None):
    """W (float64 (N,)): the share of the image whose first diffuse deposit is each element, from
    :func:`camera_rays` traced as first-pass rays (kernels/stochastic.cl ``stochastic_view``:
    through mirrors, glass and glossy lobes, weighted by the chain's throughput). Sums to the share
    of the image that lands on diffuse surfaces."""
    N = mesh.n_elements
    org, dirs = camera_rays(camera, pixels, seed)
    n = len(org)
    int64 = int64_atomics(ctx) if int64 is None else bool(int64)
    prog = ctx.program("stochastic.cl", scene=mesh.scene, defines={"RCL_INT64_ATOMICS": 1} if int64 else {})
    kern = cl.Kernel(prog, "stochastic_view")
    mf = cl.mem_flags
    b_o = cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=org)
    b_d = cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=dirs)
    acc = cl.Buffer(ctx.cl, mf.READ_WRITE, max(24 * N, 24))
    cl.enqueue_fill_buffer(ctx.queue, acc, np.zeros(1, np.uint64), 0, max(24 * N, 24))
    g = float(VIEW_FIXED)
    dm = device_mesh
    ctx.launch(
        "stochastic_view",
        kern,
        (padded(n),),
        (LOCAL_SIZE,),
        *dm.bvh.args,
        *dm.ff_args,
        dm.tri_element,
        dm.tri_element_back,
        b_o,
        b_d,
        np.float32(g),
        np.uint32(seed & 0xFFFFFFFF),
        np.uint32(VIEW_ITERATION0),
        np.int32(n),
        acc,
        rays=n,
    )
    out = np.empty((N, 3), np.int64)
    cl.enqueue_copy(ctx.queue, out, acc)
    return out[:, 0].astype(np.float64) / (g * n)


#: fixed-point scale of the camera pass's deposits (a chain's throughput of up to 2^15 fits an int)
VIEW_FIXED = 1 << 16


def _view_importance(sh, W, rho, rays, seed, iterations=VIEW_ITERATIONS):
    """V (float64 (N,)): the share of the image that a unit of power shot from each element reaches,
    by the adjoint of the radiosity equation (Smits, Arvo, Salesin 1992; Bekaert 1999, ch. 6),
    ``V_i = sum_j F_ij rho_j (W_j / A_j + V_j)``: power arriving at j becomes j's radiosity
    (rho_j / A_j of it per area), which the camera sees in W_j of the image and which j reflects on.
    Estimated by *iterations* Jacobi shots of *rays* rays on the solve's own shooter *sh*:
    shooting the radiosity X_j = rho_j (W_j / A_j + V_j) delivers ``sum_j F_ji A_j X_j = A_i V_i``
    to i (reciprocity), with bidirectional lines."""
    A = sh.area
    Ainv = np.where(A > 0, 1.0 / np.where(A > 0, A, 1.0), 0.0)
    r = np.asarray(rho, np.float64).mean(1)
    direct = r * W * Ainv
    V = np.zeros_like(direct)
    for k in range(int(iterations)):
        X = direct + r * V
        got = sh.shoot(np.repeat(X[:, None], 3, 1), rays, seed, VIEW_ITERATION0 + 1 + k, STREAM_VIEW, True)
        V = got.mean(1) * Ainv
    return V


def view_selection_weight(V, area, floor=None):
    """The selection weight's factor per element: V + *floor* x the area-weighted mean of V (module
    doc), or None where no element's power reaches the image (then power alone)."""
    floor = VIEW_FLOOR if floor is None else float(floor)
    A = np.asarray(area, np.float64)
    mean = float((A * V).sum() / A.sum()) if A.sum() > 0 else 0.0
    if not mean > 0:
        return None
    return V + floor * mean


#: lags of the pooled autocorrelation of the iterates (the integrated autocorrelation time)
MAX_LAG = 4


class ErrorTracker:
    """Running sums of the iterates x_k (luminance of H_indirect per element) for the standard error
    of their mean (see the module doc): S1, S2, the lag products P_l = sum_k x_k x_(k-l) for l <=
    MAX_LAG, and the first and last MAX_LAG iterates (the lag sums' end corrections). O(MAX_LAG N)
    host memory, nothing per iteration."""

    def __init__(self, area):
        self.a = np.asarray(area, np.float64)
        n = len(self.a)
        self.M = 0
        self.S1, self.S2 = np.zeros(n), np.zeros(n)
        self.P = np.zeros((MAX_LAG + 1, n))
        self.head, self.tail = [], []

    def add(self, x):
        x = np.asarray(x, np.float64)
        self.S1 += x
        self.S2 += x * x
        for lag in range(1, min(MAX_LAG, len(self.tail)) + 1):
            self.P[lag] += x * self.tail[-lag]
        if len(self.head) < MAX_LAG:
            self.head.append(x)
        self.tail = (self.tail + [x])[-MAX_LAG:]
        self.M += 1

    def estimate(self):
        """(per-element relative standard errors of the mean, their power-weighted RMS, tau)."""
        M, n = self.M, len(self.S1)
        if M < 2:
            return np.full(n, np.nan), float("inf"), 1.0
        m = self.S1 / M
        c0 = np.maximum(self.S2 - M * m * m, 0.0)  # sum_k (x_k - m)^2
        ok = m > 0
        if not ok.any():
            return np.full(n, np.nan), 0.0, 1.0
        # pooled over elements, relative deviations with power weights: A m (d / m)^2 = A d^2 / m
        w = self.a[ok] / m[ok]
        den = float((w * c0[ok]).sum())
        tau = 1.0
        for lag in range(1, min(MAX_LAG, M // 3) + 1):
            head = sum(self.head[:lag])  # x_1..x_lag
            tail = sum(self.tail[-lag:])  # x_(M-lag+1)..x_M
            # sum_(k > lag) (x_k - m)(x_(k-lag) - m)
            ck = self.P[lag] - m * ((self.S1 - head) + (self.S1 - tail)) + (M - lag) * m * m
            r = float((w * ck[ok]).sum()) / den if den > 0 else 0.0
            if r <= 0:  # initial positive sequence (Geyer 1992): later lags are noise
                break
            tau += 2.0 * r
        var_mean = c0 / (M - 1) / M * tau
        rel = np.full(n, np.nan)
        rel[ok] = np.sqrt(var_mean[ok]) / m[ok]
        return rel, power_rms(rel, m, self.a), tau


def _cv_beta(b, area):
    """The control variate's constant per channel: the area-weighted median of the radiosity to
    shoot (it minimises sum_i A_i |B_i - beta|, the selection weight's total)."""
    out = np.zeros(3)
    for c in range(3):
        o = np.argsort(b[:, c])
        cum = np.cumsum(area[o])
        out[c] = b[o[np.searchsorted(cum, 0.5 * cum[-1])], c]
    return out * CV_SCALE


#: the control variate's beta as a multiple of the median (measured, module doc)
CV_SCALE = 1.0


def power_rms(rel, level, area):
    """The power-weighted RMS of per-element relative errors *rel* of a quantity at *level* (weights
    area x level, over the elements with level > 0 and a finite rel): the stored-F pass's measure
    (api module doc), so that the two solvers' estimates compare."""
    level = np.asarray(level, np.float64)
    ok = np.isfinite(rel) & (level > 0)
    if not ok.any():
        return 0.0
    p = np.asarray(area, np.float64)[ok] * level[ok]
    return float(np.sqrt((p * rel[ok] ** 2).sum() / p.sum()))


def solve(
    ctx,
    mesh,
    device_mesh,
    rays_per_iteration=None,
    seed=0,
    target_error=0.05,
    time_budget=None,
    max_iterations=DEFAULT_MAX_ITERATIONS,
    min_iterations=MIN_ITERATIONS,
    batch_rays=BATCH_RAYS,
    int64=None,
    direct_share=DIRECT_SHARE,
    bidirectional=BIDIRECTIONAL,
    control_variate=CONTROL_VARIATE,
    H_lights=None,
    camera=None,
    view_importance=False,
    view_floor=None,
):
    """Stochastic Jacobi on *mesh* (see the module doc); *H_lights*: the non-area lights' direct
    irradiance per element (N, 3), or None; *view_importance*: rays by power x importance for
    *camera* (module doc; the estimated error that stops the solve is then weighted by what the
    camera sees, ``rel_error_view``), *view_floor* its defensive floor (default ``VIEW_FLOOR``).
    Returns ``(B, H_direct, H_indirect, info)``
    (float32 (N, 3) each); info has ``iterations`` (regular), ``incremental_shots``, ``rays``,
    ``rel_error_indirect``, ``rel_errors`` (per element), ``autocorrelation_time``, ``stop``
    (``target_error`` | ``time_budget`` | ``max_iterations``), ``device_bytes_per_element``,
    ``seconds``, ``residuals`` (estimated error after each regular iteration)."""
    N = mesh.n_elements
    R = default_rays_per_iteration(N) if rays_per_iteration is None else int(rays_per_iteration)
    if R < 1:
        raise RadiosityError(f"rays per iteration must be >= 1 (got {rays_per_iteration})")
    if time_budget is not None and not time_budget > 0:
        raise RadiosityError(f"time budget must be > 0 seconds (got {time_budget})")
    if target_error is not None and not target_error > 0:
        raise RadiosityError(f"target error must be > 0 (got {target_error})")
    max_iterations = max(int(max_iterations), 1)
    min_iterations = min(max(int(min_iterations), 2), max_iterations)
    E = mesh.emission.astype(np.float64)
    rho = mesh.rho.astype(np.float64)
    A = mesh.area.astype(np.float64)
    Ainv = np.where(A > 0, 1.0 / np.where(A > 0, A, 1.0), 0.0)[:, None]
    sh = Shooter(ctx, mesh, device_mesh, batch_rays=batch_rays, int64=int64)
    H_L = np.zeros((N, 3)) if H_lights is None else np.asarray(H_lights, np.float64)
    # emitter light that reached an element by way of a non-diffuse surface (L S+ D) is not what the
    # renderer's shadow rays recompute: it is booked with H_indirect (as the stored-F pass does,
    # api.solve), from a second launch of the emitted shot's rays that keeps only those deposits
    split_ext = bool(mesh.scene.features() & {"glossy", "specular"})

    def emitted_shots(r, k):
        """The emitted shot(s) of *r* rays: direct-like deposits, then (split_ext) those reached by
        way of a non-diffuse surface."""
        if not split_ext:
            return [(E, r, seed, k, STREAM_EMITTED, False, None)]
        return [(E, r, seed, k, STREAM_EMITTED | m, False, None) for m in (KEEP_DIRECT, KEEP_EXT)]

    t0 = time.perf_counter()
    W = None
    if view_importance:
        if camera is None:
            raise RadiosityError("view importance needs a camera (the scene has none)")
        dmv = device_mesh if device_mesh is not None else DeviceMesh(ctx, mesh)
        W = camera_importance(ctx, mesh, dmv, camera, seed=seed, int64=sh.int64)
        V = _view_importance(sh, W, rho, max(1, round(R * VIEW_RAY_FRACTION)), seed)
        sh.view_weight = view_selection_weight(V, A, view_floor)
    it = 0  # the Philox key's iteration: one per shot
    P_area = float((A[:, None] * E).mean(1).sum())
    # the power the elements emit or reflect first from the non-area lights (module doc)
    P_e = P_area + float((A[:, None] * rho * H_L).mean(1).sum())
    # 1. incremental shooting
    if P_area > 0:
        got = sh.shoot_many(emitted_shots(R, it))
        Hd_0, Hx_0 = got[0] * Ainv, (got[1] * Ainv if split_ext else 0.0)
    else:
        Hd_0, Hx_0 = np.zeros((N, 3)), 0.0
    Hd_sum, Hx_sum = Hd_0 * R, Hx_0 * R
    Hd_rays = R
    H_last = (Hd_sum + Hx_sum) / R + H_L
    Hi = np.zeros((N, 3))
    shots = 0
    while P_e > 0:
        dB = rho * H_last
        frac = float((A[:, None] * dB).mean(1).sum()) / P_e
        if frac < INCREMENTAL_STOP or shots >= 1000:
            break
        if time_budget is not None and time.perf_counter() - t0 > 0.5 * time_budget:
            break  # leave the budget's other half to the averaged iterations
        it += 1
        shots += 1
        r = math.ceil(R * max(min(frac, 1.0), INCREMENTAL_MIN_FRACTION))
        H_last = sh.shoot(dB, r, seed, it, STREAM_REFLECTED, bidirectional) * Ainv
        Hi += H_last
    Hd_prev, Hi_prev = (Hd_sum + Hx_sum) / Hd_rays + H_L, Hi
    # 2. regular iterations, averaged
    S = np.zeros((N, 3))
    track = ErrorTracker(A)
    # the error the camera sees: each element's H_indirect weighted by its share of the image x rho
    view_w = None if W is None else rho.mean(1) * W
    track_view = None if view_w is None or not (view_w > 0).any() else ErrorTracker(view_w)
    err_view = float("inf")
    M = 0
    rel, err, tau = np.full(N, np.nan), float("inf"), 1.0
    residuals = []
    stop = "max_iterations"
    t_loop = time.perf_counter()
    while P_e > 0 and M < max_iterations:
        reflected = rho * (Hd_prev + Hi_prev)
        P_r = float((A[:, None] * reflected).mean(1).sum())
        share = P_area / (P_area + P_r) if direct_share is None else float(direct_share)
        R_e = round(R * share) if P_r > 0 else R
        R_e = min(max(R_e, 1), R - 1) if R > 1 and P_r > 0 else R_e
        R_e = R_e if P_area > 0 else 0  # only non-area lights: no emitted power to re-shoot
        it += 1
        beta = _cv_beta(reflected, A) if control_variate else None
        got = sh.shoot_many(
            emitted_shots(R_e, it) + [(reflected, R - R_e, seed, it, STREAM_REFLECTED, bidirectional, beta)]
        )
        Hd_k, Hi_k = got[0] * Ainv, got[-1] * Ainv
        Hx_k = got[1] * Ainv if split_ext else 0.0
        Hd_sum += Hd_k * R_e
        Hx_sum += Hx_k * R_e
        Hd_rays += R_e
        S += Hi_k
        track.add(luminance(Hi_k))
        if track_view is not None:
            track_view.add(luminance(Hi_k))
        M += 1
        Hd_prev, Hi_prev = (Hd_k + Hx_k if direct_share is None else (Hd_sum + Hx_sum) / Hd_rays) + H_L, Hi_k
        if M >= 2:
            rel, err, tau = track.estimate()
            if track_view is not None:
                err_view = track_view.estimate()[1]
        residuals.append(err)
        now = time.perf_counter()
        err_stop = err if track_view is None else err_view
        if M >= min_iterations and target_error is not None and err_stop <= target_error:
            stop = "target_error"
            break
        if time_budget is not None and M >= 2 and (now - t0) + (now - t_loop) / M > time_budget:
            stop = "time_budget"
            break
    if P_e <= 0:
        stop, err = "no_emission", 0.0
    H_direct = Hd_sum / Hd_rays + H_L
    H_indirect = (S / M if M else Hi_prev) + Hx_sum / Hd_rays
    B = E + rho * (H_direct + H_indirect)
    seconds = time.perf_counter() - t0
    info = {
        "iterations": M,
        "incremental_shots": shots,
        "rays": sh.rays,
        "rays_per_iteration": R,
        "rel_error_indirect": float(err),
        "rel_error_view": None if track_view is None else float(err_view),
        "view_importance": bool(view_importance),
        "rel_errors": rel,
        "autocorrelation_time": float(tau),
        "stop": stop,
        "device_bytes": int(sh.device_bytes),
        "device_bytes_per_element": sh.device_bytes / max(N, 1),
        "int64_atomics": sh.int64,
        "seconds": seconds,
        "trace_seconds": sh.seconds,
        "residuals": residuals,
        "converged": stop in ("target_error", "no_emission"),
    }
    return (B.astype(np.float32), H_direct.astype(np.float32), H_indirect.astype(np.float32), info)


def solve_scene(
    ctx,
    scene,
    elements=None,
    element_size=None,
    mesh=None,
    rays_per_element=None,
    seed=0,
    target_error=0.05,
    time_budget=None,
    max_iterations=DEFAULT_MAX_ITERATIONS,
    view_importance=False,
):
    """``api.solve(..., solver="stochastic")``: mesh, device mesh, :func:`solve`, Solution (no pilot and
    no form factors: *rays_per_element* x elements is the rays per iteration)."""

    if rays_per_element is not None and not rays_per_element >= 1:
        raise RadiosityError(f"rays per element must be >= 1 (got {rays_per_element})")
    t_all = time.perf_counter()
    pool_mark = _pool.mark(ctx)  # several devices: what each did of this pass (stats "devices")
    timings = {}
    launcher = ctx.launcher
    t0 = time.perf_counter()
    # the stored-F pass's up-front refusal (memory.py) with one ray per element: no F here, and the
    # rays per iteration are checked per shot
    what = (
        f"elements={elements}"
        if elements is not None
        else (f"element_size={element_size}" if element_size is not None else "the radiosity pass")
    )
    if mesh is None:
        check_request_fits(ctx, what, estimate_element_count(scene, elements, element_size), 1)
    with launcher.host_phase("radiosity: meshing"):
        if mesh is None:
            mesh = build_elements(scene, elements=elements, element_size=element_size)
    check_request_fits(ctx, what, mesh.n_elements, 1)
    timings["meshing"] = time.perf_counter() - t0
    N = mesh.n_elements
    t0 = time.perf_counter()
    with launcher.host_phase("radiosity: BVH + upload"):
        # several devices: the pool's members shoot, each with its own copy (radiosity/pooled.py)
        dm = None if _pool.of(ctx) is not None else DeviceMesh(ctx, mesh)
    timings["bvh_upload"] = time.perf_counter() - t0
    R = None if rays_per_element is None else int(rays_per_element) * max(N, 1)
    t0 = time.perf_counter()
    # the non-area lights' direct light on the elements (None without such lights)
    H_lights = light_deposit.irradiance(ctx, mesh, seed=seed)
    if H_lights is not None:
        timings["light_deposit"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    B, H_direct, H_indirect, info = solve(
        ctx,
        mesh,
        dm,
        rays_per_iteration=R,
        seed=seed,
        target_error=target_error,
        time_budget=time_budget,
        max_iterations=max_iterations,
        H_lights=H_lights,
        camera=getattr(scene, "camera", None),
        view_importance=view_importance,
    )
    timings["solve"] = time.perf_counter() - t0
    timings["trace"] = info["trace_seconds"]
    timings["total"] = time.perf_counter() - t_all
    rel = info.pop("rel_errors")
    E = mesh.emission
    stats = dict(
        solver="stochastic",
        # how many elements each meshing rule made, and what the contact cut did (build_elements)
        element_rules=getattr(mesh, "element_rules", None),
        split=getattr(mesh, "split_stats", None),
        seed=int(seed),
        n_elements=N,
        n_triangles=len(mesh.scene.triangles),
        rays_per_element=info["rays_per_iteration"] / max(N, 1),
        rays_per_second=info["rays"] / info["trace_seconds"] if info["trace_seconds"] > 0 else None,
        timings=timings,
        target_error=target_error,
        time_budget=time_budget,
        pilot={},
        rel_error_total=_total_error(rel, H_direct, H_indirect, mesh.area),
        devices=_pool.since(ctx, pool_mark),
        **info,
    )
    mesh_bytes = int(mesh.nbytes())
    sol = Solution.from_arrays(mesh, E, B, H_direct, H_indirect, stats)
    solution_bytes = sum(
        a.nbytes
        for a in (sol.E, sol.B, sol.H_direct, sol.H_indirect, sol.vertex_H_indirect, sol.vertex_B_reflected)
    )
    total = mesh_bytes + solution_bytes
    # the scene on the device (BVH, element geometry, triangle -> element), beside the solver's state
    # (None on a pool: each member holds a copy of its own, not this process)
    scene_dev = (
        None
        if dm is None
        else int(dm.bvh.nbytes + sum(b.size for b in (*dm.ff_args, dm.tri_element, dm.tri_element_back)))
    )
    stats["device_scene_bytes_per_element"] = None if dm is None else scene_dev / max(N, 1)
    stats["memory"] = {
        "bytes_per_element": total / max(N, 1),
        "total_bytes": int(total),
        "form_factor_bytes": 0,
        "device_scene_bytes": scene_dev,
        "mesh_bytes": mesh_bytes,
        "solution_bytes": int(solution_bytes),
        "device_solver_bytes": info["device_bytes"],
    }
    return sol


def _total_error(rel_indirect, H_direct, H_indirect, area):
    """The indirect part's estimated error carried over to H_direct + H_indirect (the direct part's own
    noise is not included): power-weighted RMS of rel_j * Hi_j / (Hd_j + Hi_j)."""
    hi, hd = luminance(H_indirect).astype(np.float64), luminance(H_direct).astype(np.float64)
    tot = hi + hd
    r = np.where(tot > 0, rel_indirect * hi / np.where(tot > 0, tot, 1.0), np.nan)
    return power_rms(r, tot, area)
