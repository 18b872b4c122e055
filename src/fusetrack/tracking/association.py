"""Data association: which detection belongs to which track (SPEC §4: nearest neighbour).

One function, :func:`associate`: global nearest neighbour (GNN) over a cost that is the squared
Mahalanobis distance of each range-bearing detection to each track's predicted measurement, gated
by a chi-square threshold, plus — when the detection carries a colour histogram and the track has a
shoe-colour reference — a colour cost from the Bhattacharyya distance ``D_B`` between them. With a
single track this is plain nearest neighbour within the gate.

Why this cost: ``-2 log`` of the joint likelihood of a detection under a track is
``d_M² + ln|2π S| + (D_B / σ_B)² + const`` when the kinematic part is Gaussian (innovation covariance
``S``) and the colour part is the paper's Eq. 17 ``p(ρ_h | X) ∝ exp(-D_B² / (2σ_B²))``, independent of
the kinematics (Eq. 12). Minimising its sum over the assignment is the maximum-likelihood GNN.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from fusetrack.errors import input_error
from fusetrack.geometry.se2 import wrap_angle

#: Chi-square 99 % quantile for 2 degrees of freedom (range, bearing) [-]: a detection farther than
#: this squared Mahalanobis distance from a track's predicted measurement is not considered for it.
CHI2_GATE_99_2DOF = 9.2103

#: σ_B of the colour cost [-]: the spread of the Bhattacharyya distance of a correct match
#: (the same value plays σ_B in the paper's Eq. 17).
DEFAULT_COLOUR_SIGMA = 0.2

#: Up to this many track-detection pairs, :func:`associate` computes the costs on Python floats (the same
#: operations in the same order as its array code, so the same numbers): a tracker's step has one to a few
#: tracks and detections, where numpy's per-call overhead is most of the work.
_SMALL = 16

#: Cost used in place of "forbidden" so that the assignment solver stays feasible [-]; any pair with
#: this cost is dropped afterwards.
_FORBIDDEN = 1e9


@dataclass(frozen=True)
class Association:
    """The outcome of :func:`associate`.

    ``pairs``: ``(track index, detection index)`` for every accepted assignment, sorted by track;
    ``unassigned_tracks`` / ``unassigned_detections``: indices left over; ``mahalanobis2`` (T, D) the
    squared Mahalanobis distances; ``cost`` (T, D) the combined cost (``inf`` where the pair is gated out).
    """

    pairs: list[tuple[int, int]]
    unassigned_tracks: list[int]
    unassigned_detections: list[int]
    mahalanobis2: NDArray[np.float64]
    cost: NDArray[np.float64]

    def detection_for(self, track_index: int) -> int | None:
        """The detection index assigned to ``track_index``, or ``None``."""
        for t, d in self.pairs:
            if t == track_index:
                return d
        return None


def associate(
    predicted_z: ArrayLike,
    innovation_cov: ArrayLike,
    detections_z: ArrayLike,
    colour_distance: ArrayLike | None = None,
    *,
    gate: float = CHI2_GATE_99_2DOF,
    colour_sigma: float = DEFAULT_COLOUR_SIGMA,
    colour_gate: float | None = None,
    log_det: bool = True,
    beyond_gate: ArrayLike | None = None,
) -> Association:
    """Assign range-bearing detections to tracks by gated global nearest neighbour.

    Parameters
    ----------
    predicted_z:
        (T, 2) each track's predicted measurement ``[r, phi]`` [m, rad] from the current laser pose.
    innovation_cov:
        (T, 2, 2) each track's innovation covariance ``S = J P Jᵀ + R`` [m², rad²]; or (T, D, 2, 2) when
        it differs per detection (each detection carrying its own noise ``R``).
    detections_z:
        (D, 2) detections ``[r, phi]`` [m, rad] in the same laser frame.
    colour_distance:
        optional (T, D) Bhattacharyya distances in [0, 1] between each track's shoe-colour reference and
        each detection's histogram; ``nan`` where either is missing (the pair then has no colour cost).
    gate:
        chi-square threshold on the squared Mahalanobis distance (default: 99 % for 2 dof).
    colour_sigma:
        σ_B: the colour cost is ``(D_B / σ_B)²``.
    colour_gate:
        if given, a pair whose Bhattacharyya distance exceeds it is forbidden (a different person's shoes).
    log_det:
        add ``ln det S`` to the cost (the likelihood's normaliser), so that a confident track is not
        beaten by a vague one at the same Mahalanobis distance.
    beyond_gate:
        optional (T, D) booleans: pairs allowed whatever their Mahalanobis distance (``colour_gate`` still
        applies); their cost is the same sum. The caller's evidence that the detection is the track's person
        although the track's prediction did not expect it there (the tracker's re-anchoring of its target).

    Returns
    -------
    Association
        Pairs maximise first the number of gated assignments, then minimise the summed cost; bearings
        in residuals are wrapped to (-pi, pi].

    Raises
    ------
    InputError
        on shapes that do not match or covariances that are not positive definite.
    """
    zp = np.asarray(predicted_z, dtype=np.float64).reshape(-1, 2)
    zd = np.asarray(detections_z, dtype=np.float64).reshape(-1, 2)
    n_t, n_d = len(zp), len(zd)
    s = np.asarray(innovation_cov, dtype=np.float64)
    if s.shape == (n_t, 2, 2):
        s = np.broadcast_to(s[:, None], (n_t, n_d, 2, 2))
    elif s.shape != (n_t, n_d, 2, 2):
        raise input_error("innovation_cov", f"shape {s.shape}, expected ({n_t}, 2, 2) or ({n_t}, {n_d}, 2, 2)")
    if n_t == 0 or n_d == 0:
        empty = np.zeros((n_t, n_d))
        return Association([], list(range(n_t)), list(range(n_d)), empty, np.full((n_t, n_d), np.inf))
    extra = None
    if beyond_gate is not None:
        extra = np.asarray(beyond_gate, dtype=bool)
        if extra.shape != (n_t, n_d):
            raise input_error("beyond_gate", f"shape {extra.shape}, expected ({n_t}, {n_d})")
    if n_t * n_d <= _SMALL:
        return _associate_small(zp, s, zd, colour_distance, gate, colour_sigma, colour_gate, log_det, extra)
    if not (np.all(np.isfinite(zp)) and np.all(np.isfinite(zd)) and np.all(np.isfinite(s))):
        raise input_error("associate", "non-finite predicted measurement, detection or covariance")

    nu = zd[None, :, :] - zp[:, None, :]  # (T, D, 2) innovations [m, rad]
    nu[..., 1] = wrap_angle(nu[..., 1])
    det = s[..., 0, 0] * s[..., 1, 1] - s[..., 0, 1] * s[..., 1, 0]
    if np.any(det <= 0.0) or np.any(s[..., 0, 0] <= 0.0):
        raise input_error("innovation_cov", "not positive definite")
    # closed-form 2x2 inverse: nuᵀ S⁻¹ nu
    d2 = (s[..., 1, 1] * nu[..., 0] ** 2 - (s[..., 0, 1] + s[..., 1, 0]) * nu[..., 0] * nu[..., 1]
          + s[..., 0, 0] * nu[..., 1] ** 2) / det

    cost = d2.copy()
    if log_det:
        cost = cost + np.log(det)
    allowed = d2 <= gate
    if extra is not None:
        allowed |= extra
    if colour_distance is not None:
        cd = np.asarray(colour_distance, dtype=np.float64)
        if cd.shape != (n_t, n_d):
            raise input_error("colour_distance", f"shape {cd.shape}, expected ({n_t}, {n_d})")
        has = np.isfinite(cd)
        cost = np.where(has, cost + (np.where(has, cd, 0.0) / colour_sigma) ** 2, cost)
        if colour_gate is not None:
            allowed &= ~(has & (cd > colour_gate))

    # Shift so every allowed cost is >= 0 and below _FORBIDDEN: the solver then maximises the number of
    # allowed pairs before it minimises their cost.
    finite_cost = np.where(allowed, cost, np.nan)
    shift = -np.nanmin(finite_cost) if np.any(allowed) else 0.0
    solver_cost = np.where(allowed, cost + max(shift, 0.0), _FORBIDDEN)
    return _solved(solver_cost, lambda r, c: bool(allowed[r, c]), d2, np.where(allowed, cost, np.inf))


def _solved(
    solver_cost: NDArray[np.float64],
    allowed: Callable[[int, int], bool],
    mahalanobis2: NDArray[np.float64],
    cost: NDArray[np.float64],
) -> Association:
    """The optimal assignment of ``solver_cost`` (n_t, n_d), keeping only the ``allowed`` (track, detection) pairs."""
    n_t, n_d = solver_cost.shape
    rows, cols = linear_sum_assignment(solver_cost)
    pairs = sorted((int(r), int(c)) for r, c in zip(rows, cols, strict=True) if allowed(int(r), int(c)))
    used_t = {p[0] for p in pairs}
    used_d = {p[1] for p in pairs}
    return Association(
        pairs=pairs,
        unassigned_tracks=[i for i in range(n_t) if i not in used_t],
        unassigned_detections=[j for j in range(n_d) if j not in used_d],
        mahalanobis2=mahalanobis2,
        cost=cost,
    )


def _wrap(a: float) -> float:
    """``wrap_angle`` of one float (the same numbers: Python's float modulo is numpy's)."""
    return math.pi - ((math.pi - a) % _TWO_PI)


_TWO_PI = 2.0 * math.pi


def _associate_small(
    zp: NDArray[np.float64], s: NDArray[np.float64], zd: NDArray[np.float64], colour_distance: ArrayLike | None,
    gate: float, colour_sigma: float, colour_gate: float | None, log_det: bool,
    beyond_gate: NDArray[np.bool_] | None = None,
) -> Association:
    """:func:`associate` for a few pairs, on Python floats (see ``_SMALL``)."""
    n_t, n_d = len(zp), len(zd)
    # one isfinite per array (the nested generators over the floats cost more at a step's few pairs)
    if not (np.isfinite(zp).all() and np.isfinite(zd).all() and np.isfinite(s).all()):
        raise input_error("associate", "non-finite predicted measurement, detection or covariance")
    zpl, zdl, sl = zp.tolist(), zd.tolist(), s.tolist()
    cd = None
    if colour_distance is not None:
        cda = np.asarray(colour_distance, dtype=np.float64)
        if cda.shape != (n_t, n_d):
            raise input_error("colour_distance", f"shape {cda.shape}, expected ({n_t}, {n_d})")
        cd = cda.tolist()
    d2 = [[0.0] * n_d for _ in range(n_t)]
    cost = [[0.0] * n_d for _ in range(n_t)]
    allowed = [[False] * n_d for _ in range(n_t)]
    for i in range(n_t):
        for j in range(n_d):
            (s00, s01), (s10, s11) = sl[i][j]
            nu0 = zdl[j][0] - zpl[i][0]
            nu1 = _wrap(zdl[j][1] - zpl[i][1])
            det = s00 * s11 - s01 * s10
            if det <= 0.0 or s00 <= 0.0:
                raise input_error("innovation_cov", "not positive definite")
            m2 = (s11 * (nu0 * nu0) - (s01 + s10) * nu0 * nu1 + s00 * (nu1 * nu1)) / det
            c = m2 + math.log(det) if log_det else m2
            ok = m2 <= gate or (beyond_gate is not None and bool(beyond_gate[i, j]))
            if cd is not None and math.isfinite(cd[i][j]):
                q = cd[i][j] / colour_sigma
                c = c + q * q
                if colour_gate is not None and cd[i][j] > colour_gate:
                    ok = False
            d2[i][j], cost[i][j], allowed[i][j] = m2, c, ok
    allowed_costs = [cost[i][j] for i in range(n_t) for j in range(n_d) if allowed[i][j]]
    shift = max(-min(allowed_costs), 0.0) if allowed_costs else 0.0
    solver_cost = np.array([[cost[i][j] + shift if allowed[i][j] else _FORBIDDEN for j in range(n_d)]
                            for i in range(n_t)])
    return _solved(
        solver_cost,
        lambda r, c: bool(allowed[r][c]),
        np.array(d2, dtype=np.float64).reshape(n_t, n_d),
        np.array([[cost[i][j] if allowed[i][j] else np.inf for j in range(n_d)] for i in range(n_t)],
                 dtype=np.float64).reshape(n_t, n_d),
    )


def bhattacharyya_distance(p: ArrayLike, q: ArrayLike) -> float:
    """Bhattacharyya distance ``sqrt(1 - Σ sqrt(p̂ q̂))`` in [0, 1] of two histograms of any equal shape.

    Both are normalised to sum 1 first (OpenCV's ``HISTCMP_BHATTACHARYYA`` on normalised histograms);
    an all-zero histogram is at distance 1 from everything.
    """
    a = np.asarray(p, dtype=np.float64).ravel()
    b = np.asarray(q, dtype=np.float64).ravel()
    if a.shape != b.shape:
        raise input_error("histogram", f"shapes {a.shape} and {b.shape} differ")
    return distance_to_normalised(a, normalised_histogram(b))


def normalised_histogram(q: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """A flat (n,) float64 histogram over its sum, negatives to 0; None when it sums to 0 or less (every distance
    to it is then 1)."""
    sb = q.sum()
    return np.maximum(q / sb, 0.0) if sb > 0.0 else None


def distance_to_normalised(a: NDArray[np.float64], qn: NDArray[np.float64] | None) -> float:
    """:func:`bhattacharyya_distance` of a flat (n,) float64 histogram ``a`` to one already normalised by
    :func:`normalised_histogram` (for many ``a`` against one reference)."""
    sa = a.sum()
    if qn is None or sa <= 0.0:
        return 1.0
    # np.clip(x, 0, None) is np.maximum(x, 0) and np.sum(x) is x.sum() (numpy's dispatch skipped, the same ufuncs);
    # math.sqrt of a float is the correctly rounded root, as np.sqrt's: the same numbers, a few µs less per call
    bc = float(np.sqrt(np.maximum(a / sa, 0.0) * qn).sum())
    return math.sqrt(max(0.0, 1.0 - min(bc, 1.0)))
