"""Radiosity solvers over a sparse form-factor matrix: Jacobi on the device, Southwell shooting.

Why: the radiosity system B = E + rho * (F B) (RGB, per element) is solved two ways.
- :func:`jacobi` sweeps on the device (``kernels/solve.cl``: ``sell_gather`` then ``jacobi_finish``
  over F in the :class:`~.sell.SellRows` layout, which :class:`~.sell.DeviceMatrix` builds on the
  device), float32, fixed-order row sums (bit-reproducible), and stops on the a-posteriori bound
  ``||B_k - B*|| <= q/(1-q) ||B_k - B_{k-1}||`` in the max norm, with ``q = max rho``
  (``||rho F||_inf <= q`` because every row of F sums to at most 1; where a row combined by
  reciprocity sums to more, q = max_i rho_i * rowsum_i). It keeps the residual of
  every sweep and warns when it reaches the iteration cap.
- :func:`shooting` is progressive refinement in Southwell order (always shoot the element with
  the most unshot power), on the host: shooting element i spreads its unshot power
  ``A_i dB_i`` over its own row of F (the rays that left i), which conserves energy exactly
  even though a Monte Carlo F is only approximately reciprocal. It stops when the fraction of
  energy distributed ``1 - (unshot power)/(emitted power)`` reaches *fraction* (default 80%),
  then adds the ambient term for what is left (Cohen et al. 1988):
  ``B += rho * R * sum(A dB)/sum(A)`` with ``R = 1/(1 - area-weighted mean rho)``.

Reflectance >= 1 in any channel is rejected (the iteration would not converge).
"""

from __future__ import annotations

import logging
import time
import warnings

import numpy as np
import pyopencl as cl
import scipy.sparse as sp

from ..errors import RadiosityError
from .sell import DeviceMatrix
from .sparse import SparseRows, row_sums

log = logging.getLogger(__name__)

DEFAULT_TOLERANCE = 1e-4
DEFAULT_MAX_ITERATIONS = 20000
DEFAULT_SHOOT_FRACTION = 0.8


def check_reflectance(rho, what="element"):
    """Reject rho >= 1 (or negative, or not finite) in any channel with a clear message."""
    rho = np.asarray(rho)
    bad = ~np.isfinite(rho) | (rho >= 1.0) | (rho < 0.0)
    if np.any(bad):
        i = int(np.flatnonzero(bad.any(axis=1) if rho.ndim == 2 else bad)[0])
        raise RadiosityError(
            f"{what} {i}: diffuse reflectance {np.asarray(rho[i]).tolist()} must be in [0, 1) in "
            f"every channel (rho >= 1 makes the radiosity iteration diverge)"
        )


def _weighted_bound(F: SparseRows, r, terms: int = 64):
    """(q, max w / min w): q = ||diag(r) F||_w, the max norm weighted by w = sum_{k < terms}
    (diag(r) F)^k 1 (a partial Neumann series, so that (r F w)_i / w_i < 1 wherever the series
    converges); the iteration's error in the plain max norm is then at most max w / min w times
    q / (1 - q) times its last change."""
    n = F.n
    M = sp.csr_matrix((np.asarray(F.vals, np.float64), F.cols, F.row_ptr), shape=(n, n))
    M = sp.diags(np.asarray(r, np.float64)) @ M
    term = np.ones(n)
    w = np.ones(n)
    for _ in range(terms - 1):
        term = M @ term
        w += term
    mw = M @ w
    return float((mw / w).max()), float(w.max() / w.min())


def _check_sizes(F: SparseRows, E, rho, area=None):
    sizes = {"F": F.n, "E": len(E), "rho": len(rho)} | ({} if area is None else {"area": len(area)})
    if len(set(sizes.values())) > 1:
        raise RadiosityError(
            "element counts disagree: " + ", ".join(f"{k} has {v}" for k, v in sizes.items())
        )


def jacobi(
    ctx,
    F: SparseRows,
    E,
    rho,
    tol: float = DEFAULT_TOLERANCE,
    max_iterations: int = DEFAULT_MAX_ITERATIONS,
    device_matrix: DeviceMatrix | None = None,
):
    """Solve B = E + rho * (F B) by Jacobi sweeps on the device from B_0 = E.

    Stops at the first k with ``q/(1-q) * ||B_k - B_{k-1}||_inf <= tol * ||B_k||_inf``
    (q = max rho): then the relative max-norm error against the exact solution of this F is
    at most *tol* (up to float32 rounding). Returns ``(B float32 (N,3), info)`` where info has
    ``iterations``, ``residuals`` (``||B_k - B_{k-1}||_inf`` per sweep), ``error_bound``,
    ``converged``, ``seconds``.
    """
    E = np.asarray(E, np.float32)
    rho = np.asarray(rho, np.float32)
    check_reflectance(rho)
    if not np.all(np.isfinite(E)) or np.any(E < 0):
        raise RadiosityError("emission must be finite and >= 0 in every element")
    n = len(E)
    if device_matrix is None:
        device_matrix = DeviceMatrix(ctx, F)  # checks F
    elif device_matrix.F is not F:
        raise RadiosityError("jacobi: device_matrix was built from another form-factor matrix than F")
    _check_sizes(F, E, rho)
    # q bounds ||rho F||_inf: max rho when every row of F sums to <= 1 (rays counted once); rows
    # combined by reciprocity (formfactors) may exceed 1 by noise, then max_i rho_i * rowsum_i
    q = float(rho.max()) if n else 0.0
    spread = 1.0  # max w / min w of the weighted max norm that q bounds (1: the plain max norm)
    if n:
        q = max(q, float((rho.max(axis=1) * row_sums(F)).max()))
    if q >= 1.0 and n:
        # extended form factors (chains through non-diffuse surfaces deposit more than once a ray)
        # make rows sum past 1 although the transport is contractive: bound rho F in the max norm
        # weighted by w = sum_{k <= 64} (rho F)^k 1, where ||rho F||_w = max_i (rho F w)_i / w_i
        q, spread = _weighted_bound(F, rho.max(axis=1))
    if q >= 1.0:
        raise RadiosityError(
            f"the radiosity iteration cannot converge: max_i rho_i * (row sum of F)_i = {q:.6g} >= 1"
        )
    if n == 0:
        return np.zeros((0, 3), np.float32), dict(
            iterations=0,
            residuals=[],
            error_bound=0.0,
            relative_error_bound=0.0,
            converged=True,
            seconds=0.0,
            q=q,
        )
    dm = device_matrix
    eb, rb = dm.buffer(E), dm.buffer(rho)
    b_in, b_out = dm.buffer(E), dm.buffer()
    x_in, x_out = dm.packed(E), dm.packed()
    change_buf = cl.Buffer(ctx.cl, cl.mem_flags.READ_WRITE, max(8 * n, 8))
    change = np.empty((n, 2), np.float32)
    residuals = []
    factor = spread * q / (1.0 - q)
    converged = False
    bound = float("inf")
    t0 = time.perf_counter()
    it = 0
    ctx.finish()  # the uploads (first queue) before any device reads them
    for it in range(1, max_iterations + 1):
        # the blocking read of the change below orders the next sweep's gathers after this finish
        dm.launch_sweep(eb, rb, b_in, b_out, x_in, x_out, change_buf)
        cl.enqueue_copy(ctx.queue, change, change_buf)
        d = float(change[:, 0].max())
        bmax = float(change[:, 1].max())
        if not (np.isfinite(d) and np.isfinite(bmax)):
            raise RadiosityError(f"Jacobi iteration produced a non-finite radiosity at sweep {it}")
        residuals.append(d)
        b_in, b_out = b_out, b_in
        x_in, x_out = x_out, x_in
        bound = factor * d
        if bound <= tol * bmax or d == 0.0:
            converged = True
            break
    seconds = time.perf_counter() - t0
    B = np.empty((n, 4), np.float32)
    cl.enqueue_copy(ctx.queue, B, b_in)
    if not converged:
        msg = (
            f"Jacobi stopped at the iteration cap ({max_iterations}) with error bound {bound:.3g} "
            f"> tol {tol:g} x max B (max rho = {q:.4g})"
        )
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
        log.warning(msg)
    info = dict(
        iterations=it,
        residuals=residuals,
        error_bound=bound,
        relative_error_bound=bound / max(float(np.abs(B[:, :3]).max()), 1e-300),
        converged=converged,
        seconds=seconds,
        q=q,
    )
    return B[:, :3].copy(), info


def shooting(
    F: SparseRows,
    E,
    rho,
    area,
    fraction: float = DEFAULT_SHOOT_FRACTION,
    max_shots: int | None = None,
    ambient: bool = True,
):
    """Progressive refinement (Southwell order) on the host; see the module docstring.

    Returns ``(B float32 (N,3), info)``; info has ``shots``, ``distributed`` (fraction of
    energy distributed at the stop), ``ambient`` (the RGB ambient exitance added, times rho),
    ``unshot_power``, ``residuals`` (unshot power fraction after each shot), ``seconds``.
    """
    E = np.asarray(E, np.float64)
    rho = np.asarray(rho, np.float64)
    check_reflectance(rho)
    area = np.asarray(area, np.float64)
    n = len(E)
    F.check()
    _check_sizes(F, E, rho, area)
    if not 0.0 < fraction <= 1.0:
        raise RadiosityError(f"shooting fraction must be in (0, 1] (got {fraction})")
    B = E.copy()
    dB = E.copy()
    emitted = float((area[:, None] * E).sum())
    t0 = time.perf_counter()
    shots = 0
    residuals = []
    if max_shots is None:
        max_shots = max(100 * n, 10000)
    row_ptr, cols, vals = F.row_ptr, F.cols, F.vals.astype(np.float64)
    power = area * dB.sum(1)
    unshot = float(power.sum())
    distributed = 1.0 if emitted <= 0 else 1.0 - unshot / emitted
    while emitted > 0 and distributed < fraction and shots < max_shots:
        i = int(np.argmax(power))
        if power[i] <= 0:
            break
        s, e = row_ptr[i], row_ptr[i + 1]
        j = cols[s:e]
        # power landing on j: A_i dB_i F_ij; its radiosity grows by rho_j * that / A_j
        inc = (area[i] * vals[s:e] / area[j])[:, None] * dB[i][None, :] * rho[j]
        shot = dB[i].copy()
        dB[i] = 0.0
        B[j] += inc  # columns of a row are unique
        dB[j] += inc
        power[i] = 0.0
        power[j] = area[j] * dB[j].sum(1)
        unshot += float(area[j] @ inc.sum(1)) - area[i] * float(shot.sum())
        shots += 1
        distributed = 1.0 - unshot / emitted
        residuals.append(1.0 - distributed)
        if shots % 4096 == 0:  # re-sum to keep the running total honest
            unshot = float(power.sum())
    unshot_rgb = (area[:, None] * dB).sum(0)
    amb = np.zeros(3)
    if ambient and area.sum() > 0:
        rho_avg = (area[:, None] * rho).sum(0) / area.sum()
        amb = unshot_rgb / area.sum() / (1.0 - rho_avg)
        B = B + rho * amb[None, :]
    info = dict(
        shots=shots,
        distributed=distributed,
        ambient=amb.tolist(),
        unshot_power=unshot_rgb.tolist(),
        residuals=residuals,
        seconds=time.perf_counter() - t0,
        converged=distributed >= fraction or emitted <= 0,
    )
    if not info["converged"]:
        msg = f"shooting stopped at {shots} shots having distributed {distributed:.3%} < {fraction:.0%}"
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
        log.warning(msg)
    return B.astype(np.float32), info
