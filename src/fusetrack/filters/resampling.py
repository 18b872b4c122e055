"""Resampling schemes for the particle filters: systematic, stratified, residual, multinomial.

Each takes normalised weights ``w`` (N,) and a ``numpy.random.Generator`` and returns the indices
(N,) int64 (ascending) of the particles to copy. All four are unbiased: E[count_i] = N·w_i. The
systematic and residual schemes also keep every count within {⌊N w_i⌋, ⌈N w_i⌉}.

Residual resampling here draws the R = N − Σ⌊N w_i⌋ leftover particles from the *normalised*
residual weights (N w_i − ⌊N w_i⌋)/R, systematically (R evenly spaced pointers): each residual
weight R·r_i/R = r_i < 1 then gets 0 or 1 extra copy, which is what keeps count_i ≤ ⌈N w_i⌉.
(filterpy's ``residual_resample`` takes the cumulative sum of the residuals without normalising it
properly; this one does not copy that.)

**Implementation.** Every scheme turns uniform draws from the Generator into ascending pointers u_i
in [0, 1) and finds, for each, the first bin whose cumulative weight exceeds it — what
``np.searchsorted(np.cumsum(w), u, side="right")`` computes (capped at N − 1). Because the pointers
are sorted, a single O(N) merge of pointers and running cumulative sum gives the same indices
(the running sum is accumulated in the same order as ``np.cumsum``, so the comparisons are between
the same floats). The merges are compiled with numba on first use (cached on disk) and are exposed
as :func:`strata_indices` / :func:`sorted_indices` for the filters, which resample weights they
have already normalised.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from types import SimpleNamespace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fusetrack._jit import jit_kernels
from fusetrack.errors import ConfigError, input_error

# --- compiled merges ---------------------------------------------------------------------------------------


def _strata_merge(w, r, idx):  # noqa: ANN001 - numba kernel
    """Indices (N,) into idx for the pointers u_i = (r_i + i)/N, r (N,) or (1,) (one offset for all).

    w (N,) normalised weights. idx_i = the first j with w_0 + … + w_j > u_i, or N − 1.

    One offset (systematic): without a data-dependent inner loop. With C_j = w_0 + … + w_j summed in order, k_j =
    #{i: u_i < C_j} is ⌈N C_j − r⌉ corrected by the exact test (r + k)/N < C_j (the same float operations as
    below, so the same indices, ties included); bin j + 1 starts at pointer k_j, so idx_i = max{j + 1: k_j ≤ i}:
    a scatter of j + 1 to k_j and a running maximum. The merge's while loop, whose exit a predictor cannot
    learn from weights that change at every step, costs ≈ 10-15 ns a particle at N = 10⁵; this ≈ 6-10.
    """
    n = w.shape[0]
    if r.shape[0] == 1:
        r0 = r[0]
        for i in range(n):
            idx[i] = 0
        c = 0.0
        for j in range(n - 1):
            c += w[j]
            k = min(max(np.int64(math.ceil(c * n - r0)), 0), n)
            while k > 0 and (r0 + (k - 1)) / n >= c:  # ceil's estimate is almost always exact
                k -= 1
            while k < n and (r0 + k) / n < c:
                k += 1
            if k < n:
                idx[k] = j + 1
        top = 0
        for i in range(n):
            top = max(top, idx[i])
            idx[i] = top
        return
    j = 0
    c = w[0]
    last = n - 1
    for i in range(n):
        u = (r[i] + i) / n  # the same float operations as (r + np.arange(n)) / n
        while c <= u and j < last:
            j += 1
            c += w[j]
        idx[i] = j


def _sorted_merge(w, u, idx):  # noqa: ANN001 - numba kernel
    """Indices (M,) into idx for ascending pointers u (M,) in [0, 1] over the normalised weights w (N,)."""
    n = w.shape[0]
    j = 0
    c = w[0]
    last = n - 1
    for i in range(u.shape[0]):
        ui = u[i]
        while c <= ui and j < last:
            j += 1
            c += w[j]
        idx[i] = j


@functools.cache
def _kernels() -> SimpleNamespace:
    """The numba-compiled merges (``strata_merge``, ``sorted_merge``), on first use.

    No fastmath: ``(r + i) / n`` must stay a division (not a multiplication by 1/n) and the running
    sum must not be reassociated, so that the indices equal ``np.searchsorted`` on ``np.cumsum``.
    """
    return jit_kernels("resampling", strata_merge=_strata_merge, sorted_merge=_sorted_merge)


def strata_indices(
    w: NDArray[np.float64], r: NDArray[np.float64], out: NDArray[np.int64] | None = None
) -> NDArray[np.int64]:
    """Indices (N,) for pointers (r_i + i)/N over already-normalised weights ``w`` (N,) (no checks).

    ``r`` (1,): one offset for every stratum (systematic); (N,): one draw per stratum (stratified).
    ``out`` (N,) int64 is filled if given.
    """
    idx = np.empty(w.shape[0], dtype=np.int64) if out is None else out
    _kernels().strata_merge(w, r, idx)
    return idx


def sorted_indices(
    w: NDArray[np.float64], u: NDArray[np.float64], out: NDArray[np.int64] | None = None
) -> NDArray[np.int64]:
    """Indices (M,) for ascending pointers ``u`` (M,) in [0, 1] over already-normalised weights ``w`` (N,)."""
    idx = np.empty(u.shape[0], dtype=np.int64) if out is None else out
    _kernels().sorted_merge(w, u, idx)
    return idx


# --- the schemes -------------------------------------------------------------------------------------------


def _weights(w: ArrayLike) -> NDArray[np.float64]:
    w = np.asarray(w, dtype=np.float64).reshape(-1)
    total = w.sum()
    if w.size == 0 or not np.isfinite(total) or total <= 0.0 or (w < 0.0).any():
        raise input_error("resampling weights", "must be non-negative, finite and not all zero")
    return w / total


def systematic(w: ArrayLike, rng: np.random.Generator) -> NDArray[np.int64]:
    """One uniform offset, N evenly spaced pointers (u + i)/N; count_i ∈ {⌊N w_i⌋, ⌈N w_i⌉}."""
    w = _weights(w)
    return strata_indices(w, np.array([rng.random()]))


def stratified(w: ArrayLike, rng: np.random.Generator) -> NDArray[np.int64]:
    """One uniform draw in each stratum [i/N, (i+1)/N)."""
    w = _weights(w)
    return strata_indices(w, rng.random(w.size))


def multinomial(w: ArrayLike, rng: np.random.Generator) -> NDArray[np.int64]:
    """N independent draws from the categorical distribution w."""
    w = _weights(w)
    u = rng.random(w.size)
    u.sort()
    return sorted_indices(w, u)


def residual(w: ArrayLike, rng: np.random.Generator) -> NDArray[np.int64]:
    """⌊N w_i⌋ copies of each particle, then R = N − Σ⌊N w_i⌋ systematic draws from the normalised residuals.

    count_i = ⌊N w_i⌋ + (residual draws of i ∈ {0, 1}); E[count_i] = ⌊N w_i⌋ + R·r_i/R = N w_i with
    r_i = N w_i − ⌊N w_i⌋ (Σ r_i = R).
    """
    w = _weights(w)
    n = w.size
    scaled = n * w
    counts = np.floor(scaled).astype(np.int64)
    left = n - int(counts.sum())
    if left > 0:
        res = scaled - counts
        res_sum = res.sum()
        if res_sum > 0.0:
            u = (rng.random() + np.arange(left)) / left
            extra = sorted_indices(res / res_sum, u)
            counts += np.bincount(extra, minlength=n)
        else:  # only by rounding: Σ⌊N w⌋ fell short although every N w_i is an integer
            counts[np.argmax(w)] += left
    return np.repeat(np.arange(n, dtype=np.int64), counts)


SCHEMES: dict[str, Callable[[ArrayLike, np.random.Generator], NDArray[np.int64]]] = {
    "systematic": systematic,
    "stratified": stratified,
    "residual": residual,
    "multinomial": multinomial,
}


def resample(scheme: str, w: ArrayLike, rng: np.random.Generator) -> NDArray[np.int64]:
    """Indices (N,) drawn from weights ``w`` (N,) by ``scheme`` (a key of :data:`SCHEMES`)."""
    try:
        fn = SCHEMES[scheme]
    except KeyError:
        raise ConfigError(f"resampling scheme {scheme!r}: expected one of {sorted(SCHEMES)}") from None
    return fn(w, rng)
