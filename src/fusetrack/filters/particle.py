"""Particle filters: FPF (optimal importance function, paper §4.2), its one-sensor forms LPF / VPF,
the bootstrap filter BF, and the regularised variant RPF.

**Proposal (FPF).** The optimal importance function p(X_t | X_{t−1}, Z_t) linearised per particle
(Doucet, Godsill & Andrieu 2000), in Kalman-gain form, with J = ∂H/∂X at f(X_{t−1}):
S = J Σ_P Jᵀ + Σ_Z, K = Σ_P Jᵀ S⁻¹, μ = f(X) + K(Z − H(f(X))), Σ = (I − K J) Σ_P, X_t ~ N(μ, Σ).
This is the paper's Eq. 15-16 with its Σ_P⁻¹ → Σ_Z⁻¹ typo fixed (information form ⇔ gain form by the
matrix inversion lemma). Two exact simplifications make it cheap:

* H depends on the position only, so J = [A 0] (A is 2×2) and Σ_P is diagonal: the proposal leaves
  (v, φ) at their prior N(f_vφ, diag(q_v, q_φ)) and is a 2-D Kalman update of the position; the
  (v, φ) factors of p(X|X′)/q(X) cancel exactly.
* Σ_Z is block-diagonal over sensors (independent noise), so the stacked update equals sequential
  2-D updates that all use the same linearisation point f(X_{t−1}) — closed-form 2×2 inverses.

The per-particle loop is compiled with numba (imported lazily on first use).

**Weights.** ``weight_form="ratio"`` (default): w̃_t = w̃_{t−1}·p(Z|X)·p(X|X′)/q(X) at the drawn X,
with the exact nonlinear likelihood, the exact importance weight for this proposal.
``"predictive"``: w̃_t = w̃_{t−1}·N(Z; H(f(X′)), S), the linearised optimal weight. Both are multiplied
by the colour likelihood p(ρ_h|X) (Eq. 17) when colour evidence is given. Weights are kept as logs
and normalised with log-sum-exp.

**Time.** :meth:`predict` only accumulates the time to propagate; the move happens in
:meth:`update`, because the optimal proposal needs Z. Accumulating is exact for the deterministic
part (f over a then b equals f over a + b) and for Σ_P(dt) = Q·dt. :meth:`estimate` between the two
reports the predicted moments (particles pushed through f, plus Σ_P) without drawing anything; it is computed
once per state (kept until the next predict, update, resampling or initialisation), and
:meth:`ParticleFilter.gating_moments` gives its position block alone (what a tracker's gate needs before the
update), to the bit, at a fraction of its cost.
An update with no measurements (and no colour) changes nothing; an update at the same stamp as the
last one (dt = 0, e.g. the camera after the laser) reweights the particles in place, the exact
Bayes update of a state that did not move.

**Speed and heading.** Eq. 10 is symmetric: f(x, y, v, φ) = f(x, y, −v, φ + π). Unchecked, a cloud started
with v ~ N(0, σ²) (a tracker's birth) keeps two mirrored modes and its mean speed mixes +v with −v. Every
particle is therefore *folded* to v ≥ 0 — v < 0 → (|v|, φ + π), the same motion — at initialisation, in the
move kernels and after any respreading. :meth:`ParticleFilter.estimate` reports the speed-weighted mean heading
(the minimiser of Σ w v wrap(φ − φ̂)², reached from the direction of the weighted mean velocity vector
Σ w v (cos φ, sin φ)) and the weighted mean speed Σ w v (the vector's length would be the speed shrunk by the
heading spread), both Rao-Blackwellised over the last move's fresh noise, see :func:`velocity_moments`.

**Recovery.** Before every move with measurements, :func:`_gate` tests each measurement against the predicted
cloud (weighted position mean and covariance of f(X′), plus Σ_P): squared Mahalanobis innovation
d² = yᵀ(A P Aᵀ + R)⁻¹y. When every measurement of ``config.recovery_misses`` (3) updates in a row lies outside
the ``config.recovery_gate_probability`` (99.9 %) χ² gate, the filter has lost the target: it warns and
re-initialises the positions on the measurement (its Gaussian, the laser's first), each particle keeping its
own v, φ (:meth:`ParticleFilter._recover`). This is the only recovery that fires in practice: a collapse of
every weight to zero (also handled) does not occur with finite Gaussian log likelihoods.

**Resampling and diversity.** When N_eff = 1/Σw² < N_threshold the particles are resampled
(:mod:`fusetrack.filters.resampling`), then (``diversity="paper"``) the paper's diversity step: with
μ, σ the per-axis mean and standard deviation of the resampled positions and k = N_threshold/N_eff
capped at ``diversity_k_cap``, every particle gets a new position uniform in ER = (μ − kσ, μ + kσ)
and *keeps its own resampled v and φ* (the paper only respreads positions; a particle's speed and
heading stay a sample of their marginal posterior, so the motion prediction keeps its information).
The box's σ is floored so that its standard deviation kσ/√3 is at least the one-step posterior spread of
the optimal proposal, √(½ tr (I − KJ)Σ_P) at the cloud's mean (from :func:`_gate`): a cloud collapsed onto
one particle (N_eff → 1) is respread to the spread a healthy cloud would have, not to a ±3 mm box.
``diversity="regularised"`` instead jitters all four components with a Gaussian kernel of the
optimal bandwidth h = (4/(d+2))^{1/(d+4)} N^{−1/(d+4)} (d = 4) scaled by the particle covariance
(Musso, Oudjane & Le Gland 2001).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from types import SimpleNamespace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fusetrack.errors import MissingDependencyError, input_error
from fusetrack.filters import models
from fusetrack.filters.base import (
    ColourEvidence,
    Estimate,
    PersonFilter,
    PositionMeasurement,
    RangeBearing,
)
from fusetrack.filters.config import FilterConfig
from fusetrack.filters.resampling import resample
from fusetrack.geometry.se2 import Pose2D, wrap_angle

_MIN_SPREAD = 1e-3  # [m] floor of the diversity step's per-axis σ
_NO_COLOUR = np.zeros(0)  # "no colour evidence" for the normalisation kernel
_NO_UNIFORMS = np.zeros((0, 2))  # "no diversity step" for the resampling kernel
_ZIGGURAT: list = [None, None, None]  # the ziggurat's tables (kn, wn, fn), set with the kernels
#: From this many particles on, the weights' exp runs as numpy's vectorised ufunc (≈ 2x faster a
#: particle than a compiled scalar loop, but ≈ 2 µs of call overhead).
_NUMPY_EXP_MIN_N = 1024
#: Fixed-point steps θ ← θ + Σ w v′ wrap(φ′ − θ) / Σ w v′ of the reported heading (:func:`velocity_moments`); each
#: step is a Newton step of the weighted squared error, so a few reach it to round-off from the vector's direction.
_HEADING_STEPS = 5

@functools.cache
def _kernels() -> SimpleNamespace:
    """The numba-compiled kernels (:mod:`fusetrack.filters.particle_kernels`), by name without the underscore
    (``_kernels().fpf_move``, …), compiled (and cached on disk) on first use."""
    try:
        from fusetrack.filters import particle_kernels
    except ImportError as exc:  # pragma: no cover - numba is a declared dependency
        raise MissingDependencyError("the particle filters need numba: pip install 'numba>=0.59'") from exc
    _ZIGGURAT[:] = particle_kernels.ziggurat_tables()
    return particle_kernels.compiled()


def standard_normals(rng: np.random.Generator, out: NDArray[np.float64]) -> NDArray[np.float64]:
    """Fill ``out`` (any shape, C-contiguous float64) with standard normals from ``rng``'s bit generator, by the
    compiled ziggurat (:func:`fusetrack.filters.particle_kernels._fill_normals`, 32 random bits a normal); returns
    ``out``.

    The move's noise of every particle filter: ≈ 4× faster than ``rng.standard_normal`` here (which spends ≈ 11 ns
    a normal in per-value calls through the bit generator), from the same stream, so a seed reproduces a run.
    Each call takes ⌈K/2⌉ + ⌊K/16⌋ + 64 64-bit words for K normals (the ≈ 1.5 % rejected candidates draw
    from the words past ⌈K/2⌉; in the rare case they run out, more words are drawn).
    """
    flat = out.reshape(-1)
    kern = _kernels()
    bits = rng.bit_generator
    k, total = 0, flat.size
    while k < total:
        m = total - k
        k = kern.fill_normals(bits.random_raw((m + 1) // 2 + m // 16 + 64), flat, k, *_ZIGGURAT)
    return out


def weighted_moments(
    X: NDArray[np.float64], w: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Weighted mean (4,) and covariance (4, 4) of states ``X`` (N, 4) with weights ``w`` (N,) summing to 1.

    The heading is a circular mean (atan2 of the weighted mean sine and cosine) and its residuals are
    wrapped about it.
    """
    mean = w @ X
    mean[3] = math.atan2(float(w @ np.sin(X[:, 3])), float(w @ np.cos(X[:, 3])))
    d = X - mean
    d[:, 3] = wrap_angle(d[:, 3])
    cov = (d * w[:, None]).T @ d
    return mean, 0.5 * (cov + cov.T)


def _fold(X: NDArray[np.float64]) -> None:
    """In place on states X (N, 4): every v < 0 becomes (|v|, φ + π), the same motion (Eq. 10 is symmetric
    under (v, φ) → (−v, φ + π)), so the cloud has one speed mode, not two mirrored ones."""
    neg = X[:, 2] < 0.0
    if neg.any():
        X[neg, 2] = -X[neg, 2]
        X[neg, 3] = wrap_angle(X[neg, 3] + math.pi)


def velocity_moments(
    X: NDArray[np.float64], w: NDArray[np.float64], vphi: NDArray[np.float64] | None = None, speed_std: float = 0.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Weighted mean (4,) and covariance (4, 4) of states X (N, 4) (speeds folded to v ≥ 0), weights w (N,)
    summing to 1: the heading φ̂ is the speed-weighted mean heading, the minimiser of Σ w v wrap(φ − φ̂)² found
    from the direction of the weighted mean velocity vector Σ w v (cos φ, sin φ) (a few Newton steps), the speed
    v̂ the weighted mean speed Σ w v.

    On folded particles the mean speed mixes no signs; the mean velocity vector weighs each particle's
    heading by its speed (a slow particle's heading says little about the motion). Its *length* is not
    used as the speed: it is the mean speed shrunk by the heading spread (× E[cos(φ − φ̂)]), measured
    0.05 m/s low on the simulated walker at 0.25 m/s. The covariance is about this mean (heading residuals
    wrapped).

    ``vphi`` (N, 2) [m/s, rad]: each particle's (v′, φ′) before the last move's fresh noise ε_v ~ N(0,
    speed_std²), ε_φ (:meth:`ParticleFilter.estimate`), which the weights cannot depend on (they depend on the
    position, which moved with v′, φ′): the *Rao-Blackwellised* means, with the noise integrated out instead of
    sampled. The velocity vector's mean is v′ E[cos ε_φ] (cos φ′, sin φ′) (the fold leaves the vector as it is), so
    the vector's direction is that of Σ w v′ (cos φ′, sin φ′), and the speed-weighted mean heading, linear in the
    noise to first order (E[(v′ + ε_v)(φ′ + ε_φ − θ)] = v′(φ′ − θ); not for a slow particle the fold turns by π),
    that of the (v′, φ′); the speed after the fold is |v′ + ε_v|, whose mean is the folded normal's
    σ√(2/π) exp(−v′²/2σ²) + v′ (1 − 2Φ(−v′/σ)), σ = speed_std [m/s] (v′ itself would drop the fold's lift of slow
    particles).
    """
    V = X[:, 2:] if vphi is None else vphi
    vx = float(w @ (V[:, 0] * np.cos(V[:, 1])))
    vy = float(w @ (V[:, 0] * np.sin(V[:, 1])))
    mean = np.empty(4)
    mean[:2] = w @ X[:, :2]
    if vphi is None or not speed_std > 0.0:
        mean[2] = float(w @ np.abs(V[:, 0]))
    else:  # E|v′ + ε|, ε ~ N(0, speed_std²): the folded normal's mean, each particle's speed after the fold
        from scipy.special import ndtr

        v, sd = V[:, 0], float(speed_std)
        folded = sd * math.sqrt(2.0 / math.pi) * np.exp(-0.5 * (v / sd) ** 2) + v * (1.0 - 2.0 * ndtr(-v / sd))
        mean[2] = float(w @ folded)
    heading = math.atan2(vy, vx) if vx != 0.0 or vy != 0.0 else math.atan2(float(w @ np.sin(V[:, 1])),
                                                                           float(w @ np.cos(V[:, 1])))
    # from the vector's direction to the minimiser of Σ w v′ wrap(φ′ − θ)², the speed-weighted mean heading: the
    # estimate of least squared heading error (the vector's direction solves Σ w v′ sin(φ′ − θ) = 0, which
    # discounts the far headings of a skewed cloud, e.g. in a turn)
    sw = float(w @ V[:, 0])
    if sw > 0.0 and math.isfinite(heading):
        wv = (w * V[:, 0]) / sw
        for _ in range(_HEADING_STEPS):
            step = float(wv @ wrap_angle(V[:, 1] - heading))
            heading = math.remainder(heading + step, 2.0 * math.pi)
            if not abs(step) > 1e-12:
                break
    mean[3] = heading
    d = X - mean
    d[:, 3] = wrap_angle(d[:, 3])
    cov = (d * w[:, None]).T @ d
    return mean, 0.5 * (cov + cov.T)


def _sample_gaussian(
    mean: NDArray[np.float64], cov: NDArray[np.float64], n: int, rng: np.random.Generator
) -> NDArray[np.float64]:
    """n draws (n, d) from N(mean, cov) for a symmetric PSD (possibly singular) ``cov``."""
    vals, vecs = np.linalg.eigh(cov)
    root = vecs * np.sqrt(np.maximum(vals, 0.0))
    return mean + rng.standard_normal((n, mean.size)) @ root.T


def check_initial(
    mean: ArrayLike, covariance: ArrayLike, name: str
) -> tuple[NDArray[np.float64], NDArray[np.float64], list[str]]:
    """Validate an initial Gaussian: mean (4,) finite (else InputError); covariance (4, 4) finite (else
    InputError), symmetrised, negative eigenvalues clipped to 0 with a warning. Returns mean, cov, warnings."""
    m = np.asarray(mean, dtype=np.float64)
    c = np.asarray(covariance, dtype=np.float64)
    if m.shape != (4,) or not np.all(np.isfinite(m)):
        raise input_error(f"{name} initial mean", f"must be 4 finite numbers [x, y, v, phi], got {m.tolist()}")
    if c.shape != (4, 4) or not np.all(np.isfinite(c)):
        raise input_error(f"{name} initial covariance", "must be a finite 4x4 matrix")
    m = m.copy()
    m[3] = wrap_angle(m[3])
    notes: list[str] = []
    c = 0.5 * (c + c.T)
    vals, vecs = np.linalg.eigh(c)
    if vals.min() < -1e-12 * max(1.0, abs(vals).max()):
        notes.append(f"{name} initial covariance not positive semi-definite (eigenvalues {vals.tolist()}); clipped")
        c = (vecs * np.maximum(vals, 0.0)) @ vecs.T
    return m, c, notes


class ParticleFilter(PersonFilter):
    """FPF / LPF / VPF / BF / RPF behind :class:`PersonFilter`.

    ``proposal``: "optimal" (linearised optimal importance function, FPF) or "bootstrap" (BF).
    ``sensors``: the sensor names fused (``None`` = all; LPF = ("laser",), VPF = ("camera",)).
    ``diversity``: overrides ``config.diversity`` ("paper", "regularised", "none").
    Particles (N, 4) and log weights (N,) are :attr:`particles` and :attr:`log_weights`. A step writes the
    new particles into one of three work arrays that the filter reuses (a step later or two) and updates the
    log weights in place: copy either to keep a snapshot.
    """

    def __init__(
        self,
        n_particles: int,
        config: FilterConfig,
        rng: np.random.Generator,
        *,
        proposal: str = "optimal",
        sensors: tuple[str, ...] | None = None,
        diversity: str | None = None,
        name: str = "FPF",
    ) -> None:
        if n_particles < 1:
            raise input_error(name, f"n_particles must be >= 1, got {n_particles}")
        if proposal not in ("optimal", "bootstrap"):
            raise input_error(name, f"proposal must be 'optimal' or 'bootstrap', got {proposal!r}")
        self.name = name
        self.n = int(n_particles)
        self.config = config
        self.rng = rng
        self.proposal = proposal
        self.sensors = None if sensors is None else tuple(sensors)
        self.diversity = config.diversity if diversity is None else diversity
        if self.diversity not in ("paper", "regularised", "none"):
            raise input_error(name, f"diversity must be 'paper', 'regularised' or 'none', got {self.diversity!r}")
        self.n_threshold = config.n_threshold_fraction * self.n
        self.particles = np.zeros((self.n, 4))
        self.log_weights = np.full(self.n, -math.log(self.n))
        self._stamp: int | None = None
        self._pending = 0.0  # [s] time predicted but not yet propagated
        self._n_eff = float(self.n)
        self._used: set[str] = set()
        self._notes: list[str] = []
        self._last_good: Estimate | None = None
        self.n_resampled = 0  # how many times the filter resampled (diagnostics)
        self.n_recovered = 0  # how many times it re-initialised on the measurements (diagnostics)
        # per-filter constants and work buffers (the config is frozen; N is fixed), so a step allocates
        # no small arrays: q2 = diag Σ_P per second, Σ_P(dt) = q2·dt (config.process_variances)
        self._q2 = config.process_variances(1.0)
        self._ratio = config.weight_form == "ratio"
        self._sigma_b = float(config.sigma_b)
        self._cnorm = math.log(math.sqrt(2.0 * math.pi) * self._sigma_b)  # log(√(2π)σ_B) of Eq. 17
        self._eps = np.empty((self.n, 4))  # the standard normals of one move (standard_normals)
        self._w = np.empty(self.n)  # normalised weights
        self._idx = np.empty(self.n, dtype=np.int64)  # resampling indices
        # (N, 2) each particle's (v, φ) before the last move added its fresh noise (None: not known), for the
        # Rao-Blackwellised speed and heading of estimate()
        self._vphi: NDArray[np.float64] | None = None
        # (N,) int64 rows of _vphi that the resampled particles took, not yet gathered (None: _vphi is current):
        # the gather waits for estimate(), so a step that nobody reads the report of does not pay for it
        self._vphi_idx: NDArray[np.int64] | None = None
        self._vphi_speed_std = 0.0  # [m/s] the last move's speed noise, √(q_v² dt)
        self._r = np.empty(self.n if config.resampling == "stratified" else 1)  # resampling uniforms
        self._u = np.empty((self.n, 2))  # the diversity step's uniforms
        self._fxy = np.empty((2, self.n))  # [m] f(X)'s positions
        # work arrays for the moved / resampled particles (N, 4) and the gathered (v′, φ′) (N, 2), reused from
        # step to step (_buffer): a fresh array of megabytes every step costs its page faults again (≈ 12 ns a
        # particle at N = 10⁴-10⁵, more than resampling itself)
        self._pool4: list[NDArray[np.float64]] = []
        self._pool2: list[NDArray[np.float64]] = []
        self._dxy = np.empty((2, self.n))  # [m] positions − the laser's (rows contiguous)
        self._w.fill(1.0 / self.n)
        # recovery (config.recovery): consecutive updates whose every measurement failed the innovation gate
        self._misses = 0
        self._gate_d2 = -2.0 * math.log(1.0 - config.recovery_gate_probability)  # χ²(2 dof) quantile
        self._spread_floor = _MIN_SPREAD  # [m] the diversity step's σ floor: the last proposal spread
        self._kern = _kernels()
        # the report of the current state, kept until predict / update / resample / initialize change it
        # (_invalidate): a tracker asks for a track's position moments before its update (the gate) and for the
        # full estimate after it, some tracks several times a step. Each holds the particles array it was taken
        # of, as a guard against a caller who assigns :attr:`particles` directly.
        # (particles, moved positions' cloud (N, 4), weights (N,), dt [s]) of :meth:`_cloud`
        self._cloud_memo: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float] | None = None
        # (particles, mean (2,), covariance (2, 2)) of :meth:`gating_moments`
        self._gating_memo: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None = None
        self._estimate_memo: tuple[NDArray[np.float64], Estimate] | None = None  # (particles, estimate())

    # --- bookkeeping --------------------------------------------------------------------------------------
    def _invalidate(self) -> None:
        """Forget the kept report (:meth:`estimate`, :meth:`gating_moments`): the state is about to change."""
        self._cloud_memo = None
        self._gating_memo = None
        self._estimate_memo = None

    def _buffer(self, pool: list[NDArray[np.float64]], width: int) -> NDArray[np.float64]:
        """A work array (N, width) from ``pool`` that is neither :attr:`particles` nor holds the (v′, φ′) of the
        Rao-Blackwellised report (``_vphi`` or the array it is a view of); a new one only when all are busy."""
        p, v = self.particles, self._vphi
        vb = None if v is None else v.base
        for b in pool:  # identity tests written out: a generator a buffer costs ≈ 0.3 µs a step at small N
            if b is not p and b is not v and b is not vb:
                return b
        b = np.empty((self.n, width))
        pool.append(b)
        return b

    def _vphi_rows(self) -> NDArray[np.float64] | None:
        """Each particle's (v′, φ′) (N, 2) [m/s, rad] before the last move's fresh noise (None: not known), the
        resampling's pending gather (``_vphi_idx``) done first."""
        idx = self._vphi_idx
        if idx is not None:
            vout = self._buffer(self._pool2, 2)
            self._kern.gather_rows(self._vphi, idx, vout)
            self._vphi = vout
            self._vphi_idx = None
        return self._vphi

    # --- interface ----------------------------------------------------------------------------------------
    def initialize(self, mean: NDArray[np.float64], covariance: NDArray[np.float64], stamp_ns: int) -> None:
        m, c, notes = check_initial(mean, covariance, self.name)
        self._invalidate()
        self._notes = []
        for note in notes:
            self._warn(note)
        X = _sample_gaussian(m, c, self.n, self.rng)
        X[:, 3] = wrap_angle(X[:, 3])
        _fold(X)
        self.particles = X
        self._vphi = None
        self._vphi_idx = None
        self.log_weights = np.full(self.n, -math.log(self.n))
        self._w.fill(1.0 / self.n)
        self._misses = 0
        self._spread_floor = _MIN_SPREAD
        self._stamp = int(stamp_ns)
        self._pending = 0.0
        self._n_eff = float(self.n)
        self._used = set()
        self._last_good = None

    def predict(self, stamp_ns: int) -> None:
        dt = self._advance_clock(stamp_ns)
        if dt == 0.0:
            return
        self._invalidate()
        before = self._pending
        self._pending += dt
        if before <= self.config.max_gap_s + self.GAP_TOLERANCE_S < self._pending:
            self._warn_gap(self._pending, self.config.max_gap_s)

    def _take_dt(self) -> float:
        dt = min(self._pending, self.config.max_gap_s)
        self._pending = 0.0
        return dt

    def update(
        self,
        measurements: Sequence[RangeBearing | PositionMeasurement],
        laser_pose: Pose2D,
        colour: ColourEvidence | None = None,
    ) -> None:
        if self._stamp is None:
            self._require_init("update")
        self._invalidate()  # even an update that fuses nothing may add notes (a measurement rejected)
        prep = models.prepare_measurements(measurements, self.config, self.sensors)
        for note in prep.warnings:
            self._warn(note)
        m = len(prep)
        if m == 0 and colour is None:
            return
        kern = self._kern
        xl, yl, tl = float(laser_pose.x), float(laser_pose.y), float(laser_pose.theta)
        dt = self._take_dt()
        X = self.particles
        logw = self.log_weights
        dxy = self._dxy
        weigh = m > 0  # add log p(Z | X) at the (new) particles below
        lik_done = False  # log p(Z | X) added, and top its largest log weight, in the move (the BF)
        top = -math.inf
        sym = False  # R's off-diagonal as models.gaussian_logpdf_2d takes it (the FPF's move symmetrises it)
        q0, q1 = self._q2[0] * dt, self._q2[1] * dt  # [m²] Σ_P(dt) of the position
        if dt > 0.0:
            out = self._buffer(self._pool4, 4)
            eps = standard_normals(self.rng, self._eps)  # drawn up front: a recovery below skips the move
            if self.proposal == "optimal" and m > 0:
                kern.motion_offsets(X, dt, xl, yl, self._fxy, dxy)
                # the innovation test on f(X′) + Σ_P before the move (the FPF's proposal needs f(X′) anyway)
                if self._lost(kern.gate(self._fxy[0], self._fxy[1], self._w, q0, q1, q0, q1, prep.kinds, prep.z,
                                        prep.R, xl, yl, tl), prep, xl, yl, tl, dt):
                    return
                kern.fpf_move(X, dt, self._q2, prep.kinds, prep.z, prep.R, xl, yl, tl, eps, self._ratio,
                              self._fxy, dxy, out, logw)
                weigh = self._ratio  # the predictive weight is complete without it
                sym = True
            elif m > 0:  # the bootstrap filter: the motion prior is the proposal; move, weigh and the cloud's
                # moments in one pass (the moved particles are draws of f(X′) + noise: their moments hold Σ_P)
                top, *moments = kern.bf_step(X, dt, self._q2, xl, yl, eps, out, prep.kinds, prep.z, prep.R, tl,
                                             self._w, logw)
                if self._lost(kern.gate_test(*moments, q0, q1, prep.kinds, prep.z, prep.R, xl, yl, tl), prep, xl, yl,
                              tl, dt):
                    return
                weigh = False
                lik_done = True
            else:  # no measurement (colour only): the motion prior is the proposal
                kern.bf_move(X, dt, self._q2, xl, yl, eps, out, dxy)
            # the (v, φ) before this move's fresh noise, which Z_t cannot have seen (it depends on the position
            # only, and the position moved with the old v, φ): the Rao-Blackwellised speed and heading of estimate()
            self._vphi = X[:, 2:]
            self._vphi_idx = None
            self._vphi_speed_std = math.sqrt(self._q2[2] * dt)
            X = out
        elif weigh:  # dt = 0: reweight in place
            if self._lost(kern.gate(X[:, 0], X[:, 1], self._w, 0.0, 0.0, 0.0, 0.0, prep.kinds, prep.z, prep.R,
                                    xl, yl, tl), prep, xl, yl, tl, dt):
                return
            np.subtract(X[:, 0], xl, out=dxy[0])
            np.subtract(X[:, 1], yl, out=dxy[1])
        if weigh:  # the likelihood kernel also finds the largest log weight (NaN → −inf)
            top = kern.add_loglik(X, dxy, prep.kinds, prep.z, prep.R, tl, sym, logw)
        self.particles = X
        w = self._w
        n_eff = 0.0
        normalised = False
        if colour is not None or not (weigh or lik_done):  # the colour term, or the max of the predictive weights
            d = _NO_COLOUR if colour is None else self._colour_distances(colour, X)
            if self.n < _NUMPY_EXP_MIN_N:  # and the normalisation in the same call (one dispatch less)
                top, bad, n_eff = kern.colour_normalise(logw, d, self._sigma_b, self._cnorm, w)
                normalised = True  # unless top is not finite (then n_eff is NaN and the recovery below runs)
            else:
                top, bad = kern.colour_top(logw, d, self._sigma_b, self._cnorm)
            if bad:
                self._warn(f"colour evidence: {bad} non-finite Bhattacharyya distances taken as 1 (no match)")
        if not top > -math.inf or top == math.inf:
            self._recover(prep, np.array([xl, yl, tl]), 0.0, "all particle weights vanished")
            n_eff = float(self.n)
        elif not normalised:
            s = 0.0
            if self.n >= _NUMPY_EXP_MIN_N:
                np.subtract(logw, top, out=w)
                np.exp(w, out=w)
                s = float(w.sum())
            n_eff = kern.normalise(logw, w, top, s)
        self._n_eff = float(n_eff)
        self._used.update(prep.sensors)
        if n_eff < self.n_threshold:
            self._resample(n_eff, w)

    def _lost(self, gate: tuple[float, float, float], prep: models.PreparedMeasurements, xl: float, yl: float,
              tl: float, dt: float) -> bool:
        """Book the innovation test ``gate`` = (min d², proposal var_x, var_y) of :func:`_gate`; after
        ``recovery_misses`` failed updates in a row re-initialise on the measurements and return True."""
        d2, pvx, pvy = gate
        if dt > 0.0:
            self._spread_floor = max(math.sqrt(0.5 * (pvx + pvy)), _MIN_SPREAD)
        self._misses = self._misses + 1 if d2 > self._gate_d2 else 0
        if not (self.config.recovery and self._misses >= self.config.recovery_misses):
            return False
        self._recover(prep, np.array([xl, yl, tl]), dt,
                      f"lost the target: {self._misses} updates in a row outside the "
                      f"{self.config.recovery_gate_probability:.1%} innovation gate (d² = {d2:.0f})")
        self._used.update(prep.sensors)
        return True

    def _colour_distances(self, colour: ColourEvidence, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """The Bhattacharyya distances (N,) of the colour evidence at the positions X[:, :2] (N, 2) [m]."""
        d = np.asarray(colour(X[:, :2]), dtype=np.float64)
        if d.shape != (self.n,):
            raise input_error("colour evidence", f"must return ({self.n},) distances, got shape {d.shape}")
        return d

    def _colour_log_likelihood(self, colour: ColourEvidence, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """log p(ρ_h | X) (N,) (Eq. 17) at the positions X[:, :2]; non-finite distances taken as 1 (no match)."""
        d = self._colour_distances(colour, X)
        bad = ~np.isfinite(d)
        if bad.any():
            self._warn(f"colour evidence: {int(bad.sum())} non-finite Bhattacharyya distances taken as 1 (no match)")
            d = np.where(bad, 1.0, d)
        return models.colour_log_likelihood(d, self.config.sigma_b)

    def _recover(self, prep: models.PreparedMeasurements, pose: NDArray[np.float64], dt: float, why: str) -> None:
        """Re-initialise on the measurements: the target is lost (``why``) or every weight vanished.

        With measurements, the positions are re-drawn from the first one's position Gaussian (laser first:
        its inverse range-bearing with the linearised covariance, or the position fix) and each particle
        keeps its own speed and heading, moved over ``dt`` [s] with the motion prior; without, the weights
        only are reset. Weights become uniform; a warning says which.
        """
        self._invalidate()
        X = self.particles
        if len(prep) > 0:
            j = 0
            if prep.kinds[j] == models.KIND_RANGE_BEARING:
                p, c = models.range_bearing_to_position(prep.z[j], prep.R[j], pose)
            else:
                p, c = prep.z[j].copy(), prep.R[j].copy()
            X = X.copy()
            if dt > 0.0:
                q = self._q2 * dt
                X[:, 2] += np.sqrt(q[2]) * self.rng.standard_normal(self.n)
                X[:, 3] += np.sqrt(q[3]) * self.rng.standard_normal(self.n)
            X[:, :2] = _sample_gaussian(p, c, self.n, self.rng)
            _fold(X)
            self._warn(f"{why}; re-initialised around the {prep.sensors[j]} measurement")
        else:
            self._warn(f"{why}; weights reset to uniform")
        bad = ~np.all(np.isfinite(X), axis=1)
        if bad.any():
            good = np.flatnonzero(~bad)
            X = X.copy()
            X[bad] = X[self.rng.choice(good, bad.sum())] if good.size else 0.0
        self.particles = X
        self._vphi = None
        self._vphi_idx = None
        self.log_weights[:] = -math.log(self.n)
        self._w.fill(1.0 / self.n)
        self._n_eff = float(self.n)
        self._misses = 0
        self.n_recovered += 1

    def _resample(self, n_eff: float, w: NDArray[np.float64]) -> None:
        """Resample by the normalised weights w (N,), then the diversity step; the weights become uniform.

        Systematic and stratified indices come from the compiled merge (resampling.py's, the same indices
        for the same draws), in the same kernel as the copy and the paper's diversity step; residual and
        multinomial from :func:`~fusetrack.filters.resampling.resample`. The draws, in order: the
        resampling uniforms, then the diversity step's (N, 2) uniforms — as ``rng.uniform`` would take them.
        """
        self._invalidate()
        scheme = self.config.resampling
        if self._vphi_idx is not None:  # a second resampling before the next move: it overwrites the indices
            self._vphi_rows()
        idx = self._idx
        have_idx = scheme not in ("systematic", "stratified")
        if have_idx:
            idx[:] = resample(scheme, w, self.rng)
        else:
            self.rng.random(out=self._r)
        paper = self.diversity == "paper"
        if paper:
            k = min(max(self.n_threshold / n_eff, self.config.diversity_k_floor), self.config.diversity_k_cap)
            u = self._u
            self.rng.random(out=u)
        else:
            k = 0.0
            u = _NO_UNIFORMS
        X = self._buffer(self._pool4, 4)
        # the diversity step's σ is floored at 1 mm (_MIN_SPREAD): a cloud collapsed onto one particle
        # (N_eff → 1) would otherwise give a zero-width ER and a singular covariance; 1 mm is far below
        # any posterior spread here
        # the σ floor: a cloud collapsed onto a few particles (N_eff → 1) is respread so that the uniform box
        # (std kσ/√3) has at least the one-step posterior spread of the proposal (_spread_floor, from the
        # innovation gate), not a zero width; 1 mm below that for round-off only
        floor = max(self._spread_floor * math.sqrt(3.0) / k, _MIN_SPREAD) if paper else _MIN_SPREAD
        # the (v, φ) before the last move's noise go with their particles by the same indices, gathered when
        # estimate() asks for them (_vphi_rows), not here
        self._kern.resample_into(self.particles, w, self._r, idx, have_idx, u, k, floor, X, _NO_UNIFORMS,
                                 _NO_UNIFORMS)
        if self._vphi is not None:
            self._vphi_idx = idx
        if self.diversity == "regularised" and self.n > 1:
            mean, cov = weighted_moments(X, np.full(self.n, 1.0 / self.n))
            d = 4
            h = (4.0 / (d + 2)) ** (1.0 / (d + 4)) * self.n ** (-1.0 / (d + 4))
            # Liu & West (2001) shrinkage: pull each particle towards the mean by a = √(1 − h²) before
            # the jitter, so the cloud keeps its mean and covariance (plain jitter inflates it by h²
            # at every resampling, which biases a filter that resamples often).
            a = math.sqrt(max(1.0 - h * h, 0.0))
            dev = X - mean
            dev[:, 3] = wrap_angle(dev[:, 3])
            X = mean + a * dev + h * _sample_gaussian(np.zeros(4), cov, self.n, self.rng)
            X[:, 3] = wrap_angle(X[:, 3])
            _fold(X)
            self._vphi = None  # the jitter moved v, φ too
            self._vphi_idx = None
        self.particles = X
        self.log_weights.fill(-math.log(self.n))
        self._w.fill(1.0 / self.n)
        self.n_resampled += 1

    def _cloud(self) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """The cloud the report is taken of: the particles (N, 4) moved by the motion's deterministic part over the
        time predicted but not yet propagated (dt [s], capped at ``max_gap_s``; the particles themselves when dt =
        0), their normalised weights (N,) and dt; computed once per state (:meth:`gating_moments` and
        :meth:`estimate` share it)."""
        memo = self._cloud_memo
        if memo is not None and memo[0] is self.particles:
            return memo[1], memo[2], memo[3]
        w = np.exp(self.log_weights)
        X = self.particles
        dt = min(self._pending, self.config.max_gap_s)
        if dt > 0.0:
            X = models.motion(X, dt)
        self._cloud_memo = (self.particles, X, w, dt)
        return X, w, dt

    def gating_moments(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The position mean (2,) [m] and covariance (2, 2) [m²] of :meth:`estimate`, to the bit, without its speed
        and heading moments (the Rao-Blackwellised speed, the heading's Newton steps: most of its cost); read-only,
        kept until the state changes.

        The same floating-point operations on the same numbers as :func:`velocity_moments`' position block and
        :meth:`estimate`'s Σ_P(dt): the mean by the same product ``w @ X[:, :2]``; the covariance by the same
        (4, N) × (N, 4) BLAS product of the deviations laid out as the estimate's, whose speed and heading columns
        (the particles' own here, not centred nor wrapped) do not enter the position block (a (2, N) × (N, 2)
        product would be summed in another order by some BLAS kernels: OpenBLAS's SSE ones, the last bit on most
        clouds); then the symmetrisation ½ (c + cᵀ) and the added diagonal on the block's four floats (IEEE
        double arithmetic in Python is numpy's element by element). A non-finite result is the estimate's own block
        (its fallback to the last finite estimate, and its warning)."""
        self._require_init("gating_moments")
        if self._estimate_memo is not None and self._estimate_memo[0] is self.particles:
            est = self._estimate_memo[1]
            return est.mean[:2], est.covariance[:2, :2]
        memo = self._gating_memo
        if memo is not None and memo[0] is self.particles:
            return memo[1], memo[2]
        X, w, dt = self._cloud()
        mean = w @ X[:, :2]
        d = X.copy()
        d[:, :2] -= mean
        cov = (d * w[:, None]).T @ d
        # the whole product finite (the speed and heading columns too: they are the particles' own) → the estimate
        # is finite, and its block is this one
        total = float(cov.sum())
        mx, my = mean.tolist()
        if not (math.isfinite(total) and math.isfinite(mx) and math.isfinite(my)):
            est = self.estimate()
            return est.mean[:2], est.covariance[:2, :2]
        (c00, c01, _, _), (c10, c11, _, _) = cov[:2].tolist()
        a, b, c, e = 0.5 * (c00 + c00), 0.5 * (c01 + c10), 0.5 * (c10 + c01), 0.5 * (c11 + c11)
        if dt > 0.0:  # + np.diag(_q2 · dt), its zeros too (0.0 turns a −0.0 into +0.0)
            a, b, c, e = a + float(self._q2[0]) * dt, b + 0.0, c + 0.0, e + float(self._q2[1]) * dt
        block = np.array([[a, b], [c, e]])
        self._gating_memo = (self.particles, mean, block)
        return mean, block

    def estimate(self) -> Estimate:
        """The current estimate (:func:`velocity_moments` of the cloud predicted to the last stamp), computed once
        per state: a second call before the next predict / update returns the same :class:`Estimate`."""
        self._require_init("estimate")
        memo = self._estimate_memo
        if memo is not None and memo[0] is self.particles:
            return memo[1]
        X, w, dt = self._cloud()
        mean, cov = velocity_moments(X, w, self._vphi_rows(), self._vphi_speed_std)
        if dt > 0.0:
            cov = cov + np.diag(self._q2 * dt)  # config.process_variances(dt), the same numbers (gating_moments)
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
            self._warn("non-finite estimate; the last finite estimate is returned")
            if self._last_good is not None:
                mean, cov = self._last_good.mean, self._last_good.covariance
            else:
                mean, cov = np.zeros(4), np.eye(4) * 1e6
        est = Estimate(
            stamp_ns=int(self._stamp),
            mean=mean,
            covariance=cov,
            n_eff=self._n_eff,
            used=tuple(sorted(self._used)),
            warnings=tuple(self._notes),
        )
        self._last_good = est
        self._estimate_memo = (self.particles, est)
        self._cloud_memo = None  # the estimate answers both from now on; the moved cloud (N, 4) need not stay
        return est
