"""Covariance intersection of a laser-only and a camera-only EKF (the paper's CI baseline, §5.3).

Two EKFs run side by side, one per sensor. The output fuses their estimates (a, P_a), (b, P_b) by
covariance intersection, which is consistent whatever their (unknown) cross-correlation — here
they share the process noise and the initial state:

    P⁻¹ = ω P_a⁻¹ + (1 − ω) P_b⁻¹,   x = P (ω P_a⁻¹ a + (1 − ω) P_b⁻¹ b),   ω ∈ [0, 1],

with ω minimising the trace (or determinant) of P, found by particle swarm optimisation as Luo &
Lai (2012) do (``optimiser="pso"``), or by a bounded scalar search (``optimiser="scalar"``,
scipy ``minimize_scalar``). The heading of b is unwrapped next to a's before fusing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from fusetrack.errors import input_error
from fusetrack.filters.base import (
    CAMERA,
    LASER,
    ColourEvidence,
    Estimate,
    PersonFilter,
    PositionMeasurement,
    RangeBearing,
)
from fusetrack.filters.config import FilterConfig
from fusetrack.filters.ekf import ExtendedKalmanFilter
from fusetrack.filters.pso import pso_minimize
from fusetrack.geometry.se2 import Pose2D, wrap_angle


def _inverse_spd(P: NDArray[np.float64]) -> NDArray[np.float64]:
    P = 0.5 * (P + P.T)
    vals, vecs = np.linalg.eigh(P)
    vals = np.maximum(vals, 1e-12 * max(vals.max(), 1e-300))
    return (vecs / vals) @ vecs.T


def ci_objective(
    omega: NDArray[np.float64], Ia: NDArray[np.float64], Ib: NDArray[np.float64], kind: str
) -> NDArray[np.float64]:
    """trace or det of the fused covariance (ω Ia + (1−ω) Ib)⁻¹ for weights ``omega`` (S,); informations (d, d)."""
    w = np.asarray(omega, dtype=np.float64).reshape(-1, 1, 1)
    info = w * Ia + (1.0 - w) * Ib
    if kind == "det":
        return 1.0 / np.linalg.det(info)
    return np.trace(np.linalg.inv(info), axis1=1, axis2=2)


def covariance_intersection(
    a: NDArray[np.float64],
    Pa: NDArray[np.float64],
    b: NDArray[np.float64],
    Pb: NDArray[np.float64],
    omega: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The CI fusion (mean (d,), covariance (d, d)) of (a, Pa) and (b, Pb) for a given ω."""
    Ia, Ib = _inverse_spd(Pa), _inverse_spd(Pb)
    P = _inverse_spd(omega * Ia + (1.0 - omega) * Ib)
    x = P @ (omega * Ia @ a + (1.0 - omega) * Ib @ b)
    return x, 0.5 * (P + P.T)


class CovarianceIntersectionFilter(PersonFilter):
    """CI of two per-sensor EKFs behind :class:`PersonFilter`; :attr:`omega` is the last weight found."""

    def __init__(
        self, config: FilterConfig, rng: np.random.Generator, *, optimiser: str = "pso", name: str = "CI"
    ) -> None:
        if optimiser not in ("pso", "scalar"):
            raise input_error(name, f"optimiser must be 'pso' or 'scalar', got {optimiser!r}")
        self.name = name
        self.config = config
        self.rng = rng
        self.optimiser = optimiser
        self.estimate_draws = optimiser == "pso"  # the PSO's swarm is drawn from rng at every estimate
        self.laser = ExtendedKalmanFilter(config, sensors=(LASER,), name=f"{name}/laser")
        self.camera = ExtendedKalmanFilter(config, sensors=(CAMERA,), name=f"{name}/camera")
        self.omega = 0.5
        self._cache: Estimate | None = None

    def initialize(self, mean: NDArray[np.float64], covariance: NDArray[np.float64], stamp_ns: int) -> None:
        self.laser.initialize(mean, covariance, stamp_ns)
        self.camera.initialize(mean, covariance, stamp_ns)
        self._cache = None

    def predict(self, stamp_ns: int) -> None:
        self.laser.predict(stamp_ns)
        self.camera.predict(stamp_ns)
        self._cache = None

    def update(
        self,
        measurements: Sequence[RangeBearing | PositionMeasurement],
        laser_pose: Pose2D,
        colour: ColourEvidence | None = None,
    ) -> None:
        self.laser.update(measurements, laser_pose, colour)
        self.camera.update(measurements, laser_pose, colour)
        self._cache = None

    def _find_omega(self, Ia: NDArray[np.float64], Ib: NDArray[np.float64]) -> float:
        kind = self.config.ci_objective
        if self.optimiser == "scalar":
            from scipy.optimize import minimize_scalar

            res = minimize_scalar(
                lambda w: float(ci_objective(np.array([w]), Ia, Ib, kind)[0]),
                bounds=(0.0, 1.0),
                method="bounded",
                options={"xatol": 1e-6},
            )
            return float(res.x)
        best, _ = pso_minimize(
            lambda w: ci_objective(w[:, 0], Ia, Ib, kind),
            [0.0],
            [1.0],
            self.rng,
            n_particles=self.config.pso_particles,
            n_iterations=self.config.pso_iterations,
        )
        return float(best[0])

    def estimate(self) -> Estimate:
        if self._cache is not None:
            return self._cache
        ea, eb = self.laser.estimate(), self.camera.estimate()
        a, b = ea.mean, eb.mean.copy()
        b[3] = a[3] + wrap_angle(b[3] - a[3])
        Ia, Ib = _inverse_spd(ea.covariance), _inverse_spd(eb.covariance)
        self.omega = self._find_omega(Ia, Ib)
        x, P = covariance_intersection(a, ea.covariance, b, eb.covariance, self.omega)
        x[3] = wrap_angle(x[3])
        self._cache = Estimate(
            stamp_ns=ea.stamp_ns,
            mean=x,
            covariance=P,
            n_eff=math.nan,
            used=tuple(sorted(set(ea.used) | set(eb.used))),
            warnings=tuple(dict.fromkeys(ea.warnings + eb.warnings)),
        )
        return self._cache
