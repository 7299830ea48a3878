"""The form-factor matrix on the host: a row-compressed sparse matrix (CSR) and its row sums.

Why: a Monte Carlo F has as many nonzeros per row as the elements one element's rays hit, a small
fraction of N, so it is held row-compressed: ``formfactors`` assembles it from the hit counts,
``sell`` lays it out for the device's sweeps, ``solvers`` and ``api`` read it. The row reductions
are float64 and taken in runs of rows (:func:`row_reduce`) so that 10 M-entry matrices need no
float64 copies of whole arrays.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp

from ..errors import RadiosityError


@dataclasses.dataclass
class EstimatorTerms:
    """How the Monte Carlo estimate of each entry of F was made (``formfactors.reciprocity_combined``):
    ``F_ij = direct_weight_ij * c_ij / K + (a term from row j's rays)``, where c_ij counts row i's
    K rays that hit j with probability ``hit_prob_ij``, and the other row's term has variance
    ``other_var_ij``. Aligned with ``SparseRows.cols``."""

    direct_weight: np.ndarray  # float32 (nnz,)
    hit_prob: np.ndarray  # float32 (nnz,)
    other_var: np.ndarray  # float64 (nnz,)


@dataclasses.dataclass
class SparseRows:
    """A row-compressed matrix (CSR): row i's entries are ``vals[row_ptr[i]:row_ptr[i+1]]`` at
    columns ``cols[...]`` (ascending)."""

    row_ptr: np.ndarray  # int32 (n+1,)
    cols: np.ndarray  # int32 (nnz,)
    vals: np.ndarray  # float32 (nnz,)
    estimator: EstimatorTerms | None = None  # None: F_ij = c_ij / K from row i's own rays only

    @property
    def n(self) -> int:
        return len(self.row_ptr) - 1

    @property
    def nnz(self) -> int:
        return int(self.row_ptr[-1])

    def nbytes(self) -> int:
        return int(self.row_ptr.nbytes + self.cols.nbytes + self.vals.nbytes)

    def entry_rows(self) -> np.ndarray:
        """int64 (nnz,): the row of each entry."""
        return np.repeat(np.arange(self.n, dtype=np.int64), np.diff(self.row_ptr))

    def to_dense(self, dtype=np.float64) -> np.ndarray:
        out = np.zeros((self.n, self.n), dtype)
        rows = self.entry_rows()
        out[rows, self.cols] = self.vals
        return out

    def matvec(self, x: np.ndarray) -> np.ndarray:
        """float64 host product (tests, shooting)."""
        rows = self.entry_rows()
        prod = self.vals.astype(np.float64)[:, None] * np.asarray(x, np.float64)[self.cols]
        out = np.zeros((self.n,) + prod.shape[1:])
        np.add.at(out, rows, prod)
        return out

    def check(self, what: str = "form-factor matrix") -> SparseRows:
        """Raise RadiosityError naming a bad row (element) and why, unless this is a CSR matrix the
        solvers can use (checked in this order, the first failing rule reported): n + 1 row
        pointers from 0, non-decreasing, ending at the number of entries; columns in [0, n),
        strictly ascending within each row (the device layout's segments and fixed summation order
        depend on it); values finite and >= 0 (form factors)."""
        rp = np.asarray(self.row_ptr)
        cols, vals = np.asarray(self.cols), np.asarray(self.vals)
        if rp.ndim != 1 or len(rp) < 1 or rp[0] != 0:
            raise RadiosityError(f"{what}: row pointers must start at 0 (got {rp[:1].tolist()})")
        n = len(rp) - 1
        if cols.shape != vals.shape or cols.ndim != 1 or rp[-1] != len(cols):
            raise RadiosityError(
                f"{what}: {len(cols)} columns and {len(vals)} values for row pointers ending at {int(rp[-1])}"
            )
        if np.any(rp[1:] < rp[:-1]):
            i = int(np.flatnonzero(rp[1:] < rp[:-1])[0])
            raise RadiosityError(
                f"{what}: element {i}: row pointers decrease ({int(rp[i])} -> {int(rp[i + 1])})"
            )

        def row_of(k):
            return int(np.searchsorted(rp, k, side="right")) - 1

        if len(cols) and (int(cols.min()) < 0 or int(cols.max()) >= n):
            k = int(np.flatnonzero((cols < 0) | (cols >= n))[0])
            raise RadiosityError(f"{what}: element {row_of(k)}: column {int(cols[k])} outside [0, {n})")
        if len(cols) > 1:
            # a step that does not ascend is allowed only where a row begins
            bad = cols[1:] <= cols[:-1]
            starts = rp[1:-1].astype(np.int64) - 1
            bad[starts[(starts >= 0) & (starts < len(bad))]] = False
            if np.any(bad):
                k = int(np.flatnonzero(bad)[0])
                raise RadiosityError(
                    f"{what}: element {row_of(k)}: columns not strictly ascending "
                    f"({int(cols[k])} then {int(cols[k + 1])})"
                )
        if len(vals) and not (np.all(np.isfinite(vals)) and float(vals.min()) >= 0):
            k = int(np.flatnonzero(~np.isfinite(vals) | (vals < 0))[0])
            raise RadiosityError(
                f"{what}: element {row_of(k)}: entry {float(vals[k])!r} at column {int(cols[k])} "
                f"(form factors are finite and >= 0)"
            )
        return self

    @classmethod
    def from_dense(cls, F) -> SparseRows:
        F = np.asarray(F)
        r, c = np.nonzero(F)
        row_ptr = np.r_[0, np.cumsum(np.bincount(r, minlength=F.shape[0]))].astype(np.int32)
        return cls(row_ptr, c.astype(np.int32), F[r, c].astype(np.float32))


def row_reduce(F: SparseRows, entry_terms, k: int, chunk_entries: int = 1 << 16) -> np.ndarray:
    """float64 (n, k): per row, the sums over its entries of the k terms ``entry_terms(a, e)``
    returns for the entries [a, e) (a (k, e - a) float64 array), rows taken in runs of about
    *chunk_entries* entries (each sum as ``np.add.reduceat`` adds a run: pairwise, so it can differ
    from ``np.bincount``'s sums in order by float64 rounding). Runs
    keep the temporaries small enough to be reused from the heap: float64 copies of whole
    10 M-entry arrays cost 0.1-0.35 s each on this VM, mostly first-touch page faults."""
    n = F.n
    out = np.zeros((n, int(k)))
    rp = np.asarray(F.row_ptr, np.int64)
    if F.nnz == 0:
        return out
    i = 0
    while i < n:
        j = min(n, max(i + 1, int(np.searchsorted(rp, rp[i] + chunk_entries, side="right")) - 1))
        a, e = int(rp[i]), int(rp[j])
        if e > a:
            ne = np.flatnonzero(rp[i + 1 : j + 1] > rp[i:j])
            out[i + ne] = np.add.reduceat(entry_terms(a, e), rp[i + ne] - a, axis=1).T
        i = j
    return out


def row_matvecs(F: SparseRows, products, chunk_entries: int = 1 << 18) -> list[np.ndarray]:
    """Per row, weighted sums of per-element vectors: for each ``(weights, X)`` of *products*,
    float64 (n, m) with row i's entry ``sum_j weights_ij X_jc``, where ``weights(a, e)`` gives the
    float64 weights of the entries [a, e) and X is float64 (n, m). Rows go in runs of about
    *chunk_entries* entries (as in :func:`row_reduce`), each run's products as CSR matrix-vector
    products (scipy: the gather of X and the sum along each row in compiled code, each row's sum
    sequential in column order); every product shares the run's entries, so a weight that several
    sums need is computed once per run by the caller's closure."""
    n = F.n
    outs = [np.zeros((n, np.shape(X)[1])) for _, X in products]
    rp = np.asarray(F.row_ptr, np.int64)
    if F.nnz == 0:
        return outs
    cols = np.asarray(F.cols)
    i = 0
    while i < n:
        j = min(n, max(i + 1, int(np.searchsorted(rp, rp[i] + chunk_entries, side="right")) - 1))
        a, e = int(rp[i]), int(rp[j])
        if e > a:
            ptr = rp[i : j + 1] - a
            for (weights, X), out in zip(products, outs):
                m = sp.csr_matrix((weights(a, e), cols[a:e], ptr), shape=(j - i, n))
                out[i:j] = m @ X
        i = j
    return outs


def row_sums(F: SparseRows) -> np.ndarray:
    """float64 (n,) sum of each row, in float64 (:func:`row_reduce`)."""
    vals = np.asarray(F.vals)
    return row_reduce(F, lambda a, e: vals[a:e].astype(np.float64)[None, :], 1)[:, 0]
