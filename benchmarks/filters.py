"""Time one particle-filter step of fusetrack's BF and FPF against Stone Soup, pfilter and particles.

Run ``python benchmarks/filters.py`` (``--quick`` for a short run, ``--json`` for one JSON object).
The peers come from the optional ``bench`` extra (``pip install -e ".[bench]"``); ``particles``
pins ``numpy < 2`` and runs in its own virtual environment ``.venv-particles`` through
``benchmarks/_particles_worker.py`` (see ``docs/benchmarks.md``). A peer that is not installed is
reported as ``null`` with the reason.

The model (SPEC §4, paper Eq. 10, 11), the same for every library:

* state ``[x, y, v, phi]`` [m, m, m/s, rad] in the world frame;
* motion per step ``dt`` [s]: ``x += v dt cos phi``, ``y += v dt sin phi``, ``v``, ``phi`` kept, plus
  additive Gaussian noise ``N(0, Q)`` (``Q`` diagonal, per step);
* measurement: range and bearing [m, rad] of the person from a known laser pose, Gaussian noise,
  bearing residual wrapped to (-pi, pi].

A fixed trajectory is drawn from that model and its laser (and, for the FPF, camera) measurements
from a seeded ``numpy.random.Generator``. One bootstrap step is predict + weight by the laser
likelihood + systematic resampling when ``N_eff < N/2`` (the same policy for every library; each
library's own ESS test). fusetrack's FPF step is predict + the optimal-importance update with both the
laser and the camera measurement and a colour-evidence function (the paper's target).

Timing: the same process for fusetrack, Stone Soup and pfilter (particles in its worker, which times
its own blocks); ``time.perf_counter``; at each N every library is built and runs ``warmup`` steps
(numba compilation, caches), then ``reps`` blocks of ``block`` consecutive steps along the trajectory,
round-robin over the libraries so that a change of machine load falls on all of them, with the
garbage collector off inside a block (as ``timeit`` does); ms/step is the median over blocks of block
time / block (the fastest block and the process CPU time are reported too). One core and one BLAS
thread: ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``, ``MKL_NUM_THREADS`` are set to 1 before numpy is
imported and the process is pinned to CPU 0 with ``os.sched_setaffinity`` where the OS has it. ``OPENBLAS_CORETYPE`` /
``OPENBLAS_L2_SIZE`` are left as the environment has them (reported under ``env``).
"""

from __future__ import annotations

import os

# Before numpy is imported anywhere in this process: one BLAS / OpenMP thread.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import datetime as _dt  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from importlib import metadata  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
WORKER = Path(__file__).resolve().with_name("_particles_worker.py")
PARTICLES_PYTHON = REPO / ".venv-particles" / "bin" / "python"
LIBRARIES = ("fusetrack_BF", "fusetrack_FPF", "stonesoup", "pfilter", "particles")
PEERS = ("stonesoup", "pfilter", "particles")
N_VALUES = (100, 1_000, 10_000, 100_000)
TARGET_FPF_MS = {100: 0.1, 10_000: 3.0}  # [ms] per FPF step, the targets
TARGET_FASTEST_PEER_RATIO = 3.0  # the BF step this many times faster than the fastest peer, at every N
CPU = 0  # the core every timing runs on


# --------------------------------------------------------------------------------------------------
# The model and the synthetic run


@dataclass(frozen=True)
class BenchModel:
    """Everything that defines the tracking problem; every library is built from these numbers.

    The noise figures are fusetrack's ``FilterConfig`` defaults (see :func:`bench_model`), so
    fusetrack runs on its own default configuration and the peers on the same numbers.
    """

    dt: float  # time step [s]
    q_std: tuple[float, float, float, float]  # per-step motion noise std [m, m, m/s, rad]
    laser_std: tuple[float, float]  # laser range [m], bearing [rad]
    camera_std: tuple[float, float]  # camera-in-laser-frame range [m], bearing [rad]
    laser_pose: tuple[float, float, float] = (0.5, -0.3, 0.2)  # laser pose in the world [m, m, rad]
    x0: tuple[float, float, float, float] = (3.0, -2.0, 0.6, 1.2)  # initial truth [m, m, m/s, rad]
    p0_std: tuple[float, float, float, float] = (0.2, 0.2, 0.2, 0.3)  # initial spread [m, m, m/s, rad]
    colour_scale: float = 0.3  # [m] distance at which the synthetic colour distance reaches 1 - e^-1/2
    seed: int = 20240611

    @property
    def Q(self) -> NDArray[np.float64]:
        """(4, 4) per-step motion noise covariance."""
        return np.diag(np.square(self.q_std))

    @property
    def P0(self) -> NDArray[np.float64]:
        """(4, 4) initial covariance."""
        return np.diag(np.square(self.p0_std))

    @property
    def R_laser(self) -> NDArray[np.float64]:
        """(2, 2) laser range-bearing covariance [m², rad²]."""
        return np.diag(np.square(self.laser_std))

    @property
    def R_camera(self) -> NDArray[np.float64]:
        """(2, 2) camera range-bearing covariance [m², rad²]."""
        return np.diag(np.square(self.camera_std))


def bench_model() -> BenchModel:
    """The benchmark model from fusetrack's default ``FilterConfig`` (Σ_P(dt) = diag(std²)·dt)."""
    from fusetrack.filters.config import FilterConfig

    cfg = FilterConfig()
    root_dt = float(np.sqrt(cfg.dt))
    q = tuple(float(s) * root_dt for s in cfg.process_noise_std)
    return BenchModel(dt=cfg.dt, q_std=q, laser_std=tuple(cfg.laser_sigma), camera_std=tuple(cfg.camera_sigma))


def wrap(angle: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angles [rad] to (-pi, pi] (fusetrack's convention, written out so the peers need no fusetrack)."""
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)


def motion(x: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
    """Noise-free motion of states ``x`` (N, 4) over ``dt`` [s]."""
    out = x.copy()
    step = x[:, 2] * dt
    out[:, 0] += step * np.cos(x[:, 3])
    out[:, 1] += step * np.sin(x[:, 3])
    return out


def range_bearing(x: NDArray[np.float64], pose: tuple[float, float, float]) -> NDArray[np.float64]:
    """Range [m] and bearing [rad] (N, 2) of positions ``x[:, :2]`` (world) seen from ``pose``."""
    dx = x[:, 0] - pose[0]
    dy = x[:, 1] - pose[1]
    return np.stack([np.hypot(dx, dy), wrap(np.arctan2(dy, dx) - pose[2])], axis=1)


@dataclass(frozen=True)
class Scenario:
    """A run of ``n_steps`` steps after the initial state.

    ``truth`` (n_steps + 1, 4) world states; ``z_laser``, ``z_camera`` (n_steps + 1, 2) [m, rad]
    (row 0 is used only by ``particles``, which weights its initial particles too).
    """

    model: BenchModel
    truth: NDArray[np.float64]
    z_laser: NDArray[np.float64]
    z_camera: NDArray[np.float64]

    @property
    def n_steps(self) -> int:
        return self.truth.shape[0] - 1


def make_scenario(model: BenchModel, n_steps: int) -> Scenario:
    """Draw the truth from the motion model and the measurements from the sensor models (seeded)."""
    rng = np.random.default_rng(model.seed)
    truth = np.empty((n_steps + 1, 4))
    truth[0] = model.x0
    for k in range(1, n_steps + 1):
        truth[k] = motion(truth[k - 1 : k], model.dt)[0] + rng.normal(0.0, model.q_std)
    clean = range_bearing(truth, model.laser_pose)
    z_laser = clean + rng.normal(0.0, model.laser_std, size=clean.shape)
    z_camera = clean + rng.normal(0.0, model.camera_std, size=clean.shape)
    z_laser[:, 1] = wrap(z_laser[:, 1])
    z_camera[:, 1] = wrap(z_camera[:, 1])
    return Scenario(model, truth, z_laser, z_camera)


def colour_evidence(person_xy: NDArray[np.float64], scale: float) -> Callable[[NDArray[np.float64]], np.ndarray]:
    """A synthetic colour evidence: Bhattacharyya distance (N,) in [0, 1] growing with the distance of
    each position (N, 2) [m] to the person. Stands in for the histogram comparison, whose cost lies in
    the vision stage, not in the filter."""
    px, py = float(person_xy[0]), float(person_xy[1])
    k = -0.5 / (scale * scale)

    def distance(xy: NDArray[np.float64]) -> NDArray[np.float64]:
        d2 = (xy[:, 0] - px) ** 2 + (xy[:, 1] - py) ** 2
        return 1.0 - np.exp(k * d2)

    return distance

# --------------------------------------------------------------------------------------------------
# Timing: every library at one N in turn, block by block


@dataclass(frozen=True)
class Plan:
    """How many steps to run and when to give up on a slow peer."""

    warmup: int = 10
    reps: int = 15
    block: int = 10
    budget_s: float = 1.0  # [s] a peer whose last warm-up step at N >= budget_min_n is slower is skipped
    budget_min_n: int = 100_000

    @property
    def n_steps(self) -> int:
        return self.warmup + self.reps * self.block


@dataclass
class Result:
    """One library at one N."""

    ms_per_step: float | None = None
    final_error_m: float | None = None  # |estimated - true position| at the last step [m]
    note: str | None = None
    extra: dict[str, float] = field(default_factory=dict)


class Skip(Exception):
    """A library could not run (not installed, too slow, failed): the message says why."""


class Contender:
    """One library's filter at one N, stepped in this process: ``step(k)`` runs step k (k = 1, 2, …)
    and ``finish()`` gives the final position error [m] and the diagnostics once the run is over."""

    def __init__(self, step: Callable[[int], None], finish: Callable[[], tuple[float, dict]]) -> None:
        self._step = step
        self._finish = finish
        self._k = 1

    def warmup(self, count: int) -> float:
        """Run ``count`` steps; return the seconds of the last one."""
        last = 0.0
        for _ in range(count):
            t0 = time.perf_counter()
            self._step(self._k)
            last = time.perf_counter() - t0
            self._k += 1
        return last

    def block(self, count: int) -> tuple[float, float]:
        """Run ``count`` consecutive steps with the garbage collector off; return their wall-clock and
        process CPU seconds."""
        step, k = self._step, self._k
        gc.disable()
        try:
            c0 = time.process_time()
            t0 = time.perf_counter()
            for i in range(k, k + count):
                step(i)
            elapsed = time.perf_counter() - t0
            cpu = time.process_time() - c0
        finally:
            gc.enable()
        self._k = k + count
        return elapsed, cpu

    def finish(self) -> tuple[float, dict]:
        return self._finish()

    def close(self) -> None:
        """Nothing to release for an in-process filter."""


def compare_at(n: int, factories: dict[str, Callable[[int], Contender]], plan: Plan) -> dict[str, Result]:
    """Time every library at ``n`` particles.

    Each is built and warmed up, then the timed blocks run round-robin (library A's block 1, B's
    block 1, …, A's block 2, …, the starting library rotating), so a change of machine load during the
    run falls on every library alike instead of on whichever ran at the time. ms/step = the median over
    blocks of block seconds / block; ``ms_min`` = the fastest block; ``cpu_ms`` = the median of the
    blocks' process CPU time per step (time the process was preempted by other load is not in it).
    """
    results: dict[str, Result] = {}
    live: dict[str, Contender] = {}
    for name, make in factories.items():
        print(f"{name}: N={n} …", file=sys.stderr, flush=True)
        try:
            c = make(n)
            last = c.warmup(plan.warmup)
            if not name.startswith("fusetrack_") and n >= plan.budget_min_n and last > plan.budget_s:
                c.close()
                raise Skip(f"{name} N={n}: {last * 1e3:.0f} ms for one step > budget {plan.budget_s:g} s")
            live[name] = c
        except Skip as exc:
            results[name] = Result(note=str(exc))
    times: dict[str, list[float]] = {name: [] for name in live}
    cpu: dict[str, list[float]] = {name: [] for name in live}
    gc.collect()
    names = list(live)
    for rep in range(plan.reps):
        shift = rep % max(len(names), 1)
        for name in names[shift:] + names[:shift]:
            if name in times:
                try:
                    wall, used = live[name].block(plan.block)
                    times[name].append(wall / plan.block)
                    cpu[name].append(used / plan.block)
                except Skip as exc:
                    results[name] = Result(note=str(exc))
                    del times[name]
    for name, c in live.items():
        if name not in times:
            c.close()
            continue
        try:
            err, extra = c.finish()
        except Skip as exc:
            results[name] = Result(note=str(exc))
            continue
        extra["ms_min"] = min(times[name]) * 1e3
        extra["cpu_ms"] = statistics.median(cpu[name]) * 1e3
        results[name] = Result(statistics.median(times[name]) * 1e3, err, None, extra)
    return {name: results[name] for name in factories}


def position_error(mean_xy: NDArray[np.float64], sc: Scenario) -> float:
    return float(np.hypot(*(np.asarray(mean_xy, dtype=np.float64)[:2] - sc.truth[-1, :2])))


# --------------------------------------------------------------------------------------------------
# Stone Soup


def stonesoup_contender(sc: Scenario, n: int, plan: Plan) -> Contender:
    """ParticlePredictor + ParticleUpdater(ESSResampler(SystematicResampler)), CartesianToBearingRange
    with the laser pose as its offsets, and the motion model as a custom GaussianTransitionModel."""
    try:
        from stonesoup.base import Property
        from stonesoup.models.base import TimeVariantModel
        from stonesoup.models.measurement.nonlinear import CartesianToBearingRange
        from stonesoup.models.transition.nonlinear import GaussianTransitionModel
        from stonesoup.predictor.particle import ParticlePredictor
        from stonesoup.resampler.particle import ESSResampler, SystematicResampler
        from stonesoup.types.angle import Bearing
        from stonesoup.types.array import CovarianceMatrix, StateVector, StateVectors
        from stonesoup.types.detection import Detection
        from stonesoup.types.hypothesis import SingleHypothesis
        from stonesoup.types.state import ParticleState
        from stonesoup.updater.particle import ParticleUpdater
    except ImportError as exc:
        raise Skip(f"stonesoup not installed ({exc}): pip install -e '.[bench]'") from exc

    m = sc.model

    class ConstantSpeedHeading(GaussianTransitionModel, TimeVariantModel):
        """x += v dt cos(phi), y += v dt sin(phi); v, phi kept; additive N(0, Q) per step."""

        noise_covar: CovarianceMatrix = Property(doc="(4, 4) per-step noise covariance")

        @property
        def ndim_state(self):
            return 4

        def function(self, state, noise=False, **kwargs):
            dt = kwargs["time_interval"].total_seconds()
            sv = state.state_vector
            step = sv[2, :] * dt
            out = StateVectors([sv[0, :] + step * np.cos(sv[3, :]), sv[1, :] + step * np.sin(sv[3, :]),
                                sv[2, :], sv[3, :]])
            if isinstance(noise, bool) or noise is None:
                noise = self.rvs(num_samples=sv.shape[1], **kwargs) if noise else 0
            return out + noise

        def covar(self, **kwargs):
            return self.noise_covar

    seed = m.seed + n
    transition = ConstantSpeedHeading(noise_covar=CovarianceMatrix(m.Q), seed=seed)
    xl, yl, tl = m.laser_pose
    measurement = CartesianToBearingRange(
        ndim_state=4, mapping=(0, 1), noise_covar=CovarianceMatrix(np.diag(np.square(m.laser_std[::-1]))),
        translation_offset=StateVector([xl, yl]), rotation_offset=StateVector([0.0, 0.0, tl]))
    predictor = ParticlePredictor(transition_model=transition)
    updater = ParticleUpdater(measurement_model=measurement,
                              resampler=ESSResampler(threshold=n / 2, resampler=SystematicResampler()))
    t0 = _dt.datetime(2024, 1, 1)
    stamps = [t0 + _dt.timedelta(seconds=k * m.dt) for k in range(sc.n_steps + 1)]
    # Stone Soup orders a bearing-range measurement [bearing, range].
    detections = [Detection(StateVector([[Bearing(z[1])], [z[0]]]), timestamp=stamps[k], measurement_model=measurement)
                  for k, z in enumerate(sc.z_laser)]
    rng = np.random.default_rng(seed)
    samples = rng.multivariate_normal(np.asarray(m.x0), m.P0, size=n).T
    np.random.seed(seed % 2**32)  # noqa: NPY002 -- the systematic resampler draws from numpy's global generator
    uniform = np.log(1 / n)  # exactly what SystematicResampler writes
    state = {"s": ParticleState(StateVectors(samples), log_weight=np.full(n, uniform), timestamp=stamps[0]), "rs": 0}

    def step(k: int) -> None:
        prediction = predictor.predict(state["s"], timestamp=stamps[k])
        post = updater.update(SingleHypothesis(prediction, detections[k]))
        state["s"] = post
        # O(1) sign of a resampling: the resampler resets the weights to exactly 1/N
        state["rs"] += post.log_weight[0] == uniform and post.log_weight[-1] == uniform

    def finish() -> tuple[float, dict]:
        return (position_error(np.asarray(state["s"].mean).ravel(), sc),
                {"resampled_fraction": state["rs"] / plan.n_steps})

    return Contender(step, finish)


# --------------------------------------------------------------------------------------------------
# pfilter


def pfilter_contender(sc: Scenario, n: int, plan: Plan) -> Contender:
    """pfilter.ParticleFilter with prior_fn, observe_fn, weight_fn, dynamics_fn, noise_fn;
    its ``systematic_resample`` when ``n_eff < 0.5`` (pfilter's n_eff is normalised by N)."""
    try:
        from pfilter import ParticleFilter, gaussian_noise, systematic_resample
    except ImportError as exc:
        raise Skip(f"pfilter not installed ({exc}): pip install -e '.[bench]'") from exc

    m = sc.model
    seed = m.seed + n
    rng = np.random.default_rng(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 -- pfilter draws its noise and resampling from numpy's global generator
    x0, P0, q_std = np.asarray(m.x0), m.P0, np.asarray(m.q_std)
    sr, sb = m.laser_std

    def prior_fn(count: int) -> NDArray[np.float64]:
        return rng.multivariate_normal(x0, P0, size=count)

    def dynamics_fn(x: NDArray[np.float64], **kwargs) -> NDArray[np.float64]:
        return motion(x, m.dt)

    def noise_fn(x: NDArray[np.float64], **kwargs) -> NDArray[np.float64]:
        return gaussian_noise(x, q_std)

    def observe_fn(x: NDArray[np.float64], **kwargs) -> NDArray[np.float64]:
        return range_bearing(x, m.laser_pose)

    def weight_fn(hyp: NDArray[np.float64], obs: NDArray[np.float64], **kwargs) -> NDArray[np.float64]:
        er = (hyp[:, 0] - obs[0, 0]) / sr
        eb = wrap(hyp[:, 1] - obs[0, 1]) / sb
        return np.exp(-0.5 * (er * er + eb * eb))

    pf = ParticleFilter(prior_fn=prior_fn, observe_fn=observe_fn, weight_fn=weight_fn, dynamics_fn=dynamics_fn,
                        noise_fn=noise_fn, resample_fn=systematic_resample, n_particles=n, n_eff_threshold=0.5)
    count = [0]

    def step(k: int) -> None:
        pf.update(sc.z_laser[k])
        count[0] += pf.n_eff < 0.5  # the test pfilter itself applies before resampling

    def finish() -> tuple[float, dict]:
        return position_error(pf.mean_state, sc), {"resampled_fraction": count[0] / plan.n_steps}

    return Contender(step, finish)


# --------------------------------------------------------------------------------------------------
# particles: a worker process in its own numpy<2 environment, driven block by block over a pipe


class ParticlesWorker(Contender):
    """``_particles_worker.py`` under the numpy<2 interpreter, stepping on command.

    The worker times its own blocks (the pipe round trip is not counted) and runs on the same CPU.
    """

    def __init__(self, python: Path, job: dict) -> None:
        if not python.exists():
            raise Skip(f"particles: no interpreter at {python}; create it with: python3 -m venv .venv-particles && "
                       ".venv-particles/bin/pip install particles 'numpy<2'")
        try:
            self._proc = subprocess.Popen([str(python), str(WORKER)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                          stderr=subprocess.PIPE, text=True)
        except OSError as exc:
            raise Skip(f"particles worker could not start: {exc}") from exc
        self.versions: dict = self._ask({"cmd": "setup", "job": job}).get("versions", {})

    def _ask(self, msg: dict) -> dict:
        try:
            self._proc.stdin.write(json.dumps(msg) + "\n")
            self._proc.stdin.flush()
            line = self._proc.stdout.readline()
        except (OSError, ValueError) as exc:
            line = ""
            err = str(exc)
        else:
            err = ""
        if not line:
            self._proc.kill()
            tail = (self._proc.stderr.read().strip().splitlines() or [err or "(no output)"])[-1]
            raise Skip(f"particles worker failed: {tail}")
        return json.loads(line)

    def warmup(self, count: int) -> float:
        return self._ask({"cmd": "warmup", "count": count})["last_s"]

    def block(self, count: int) -> tuple[float, float]:
        out = self._ask({"cmd": "block", "count": count})
        return out["s"], out["cpu_s"]

    def finish(self) -> tuple[float, dict]:
        out = self._ask({"cmd": "finish"})
        self.close()
        return out["final_error_m"], {"resampled_fraction": out["resampled_fraction"]}

    def close(self) -> None:
        if self._proc.poll() is None:
            try:
                self._proc.stdin.close()
                self._proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                self._proc.kill()


PARTICLES_VERSIONS: dict = {}


def particles_contender(sc: Scenario, n: int, plan: Plan, python: Path) -> Contender:
    """Chopin's ``particles``: StateSpaceModel (PX0, PX, PY), Bootstrap, SMC(systematic, ESSrmin=0.5)."""
    m = sc.model
    job = {
        "n": n, "seed": m.seed + n, "dt": m.dt, "x0": list(m.x0), "P0": m.P0.tolist(), "Q": m.Q.tolist(),
        "laser_pose": list(m.laser_pose), "laser_std": list(m.laser_std), "z_laser": sc.z_laser.tolist(),
        "truth_last": sc.truth[-1].tolist(), "n_steps": plan.n_steps, "cpu": CPU,
    }
    worker = ParticlesWorker(python, job)
    PARTICLES_VERSIONS.update(worker.versions)
    return worker


# --------------------------------------------------------------------------------------------------
# fusetrack


def _fusetrack_filter(sc: Scenario, n: int, name: str):  # noqa: ANN202 - (filter, step, resample counter)
    """A fusetrack filter from ``make_filter``, ``step(k)`` for it, and a one-element resampling counter.

    BF: predict + update with the laser measurement. FPF: predict + update with the laser and the
    camera measurement and a colour-evidence function (the paper's configuration).
    """
    try:
        from fusetrack.filters import make_filter
        from fusetrack.filters.base import CAMERA, LASER, RangeBearing
        from fusetrack.filters.config import FilterConfig
        from fusetrack.geometry.se2 import Pose2D
    except ImportError as exc:
        raise Skip(f"fusetrack filters not importable: {exc}") from exc
    m = sc.model
    # The BF is compared with plain bootstrap filters: systematic resampling and nothing else, so its
    # diversity step (the paper's uniform respread, meant for the FPF) is off. The FPF runs as configured.
    cfg = FilterConfig(diversity="none") if name == "BF" else FilterConfig()
    filt = make_filter(name, n, cfg, np.random.default_rng(m.seed + n))
    dt_ns = round(m.dt * 1e9)
    stamps = [k * dt_ns for k in range(sc.n_steps + 1)]
    pose = Pose2D(*m.laser_pose)
    R_laser, R_camera = m.R_laser, m.R_camera
    laser = [[RangeBearing(LASER, z, R_laser, stamps[k])] for k, z in enumerate(sc.z_laser)]
    both = [[RangeBearing(LASER, zl, R_laser, stamps[k]), RangeBearing(CAMERA, zc, R_camera, stamps[k])]
            for k, (zl, zc) in enumerate(zip(sc.z_laser, sc.z_camera, strict=True))]
    colours = [colour_evidence(t[:2], m.colour_scale) for t in sc.truth]
    filt.initialize(np.asarray(m.x0, dtype=np.float64), m.P0, stamps[0])
    uniform = -math.log(n)  # what the filter writes into every log weight when it resamples
    resampled = [0]
    chosen = both if name == "FPF" else laser
    no_colour = [None] * len(colours)
    evidence = colours if name == "FPF" else no_colour

    def step(k: int) -> None:
        filt.predict(stamps[k])
        filt.update(chosen[k], pose, evidence[k])
        lw = filt.log_weights  # O(1) sign of a resampling: the weights reset to exactly 1/N
        resampled[0] += lw[0] == uniform and lw[-1] == uniform

    return filt, step, resampled


def fusetrack_contender(sc: Scenario, n: int, plan: Plan, name: str) -> Contender:
    filt, step, resampled = _fusetrack_filter(sc, n, name)

    def finish() -> tuple[float, dict]:
        return position_error(filt.estimate().position, sc), {"resampled_fraction": resampled[0] / plan.n_steps}

    return Contender(step, finish)


def profile_fusetrack(sc: Scenario, plan: Plan, n: int, name: str, top: int = 25) -> None:
    """cProfile one fusetrack filter over the timed steps; print the functions by own time."""
    import cProfile
    import pstats

    _, step, _ = _fusetrack_filter(sc, n, name)
    for k in range(1, plan.warmup + 1):
        step(k)
    prof = cProfile.Profile()
    prof.enable()
    for k in range(plan.warmup + 1, plan.n_steps + 1):
        step(k)
    prof.disable()
    steps = plan.n_steps - plan.warmup
    print(f"profile of fusetrack_{name}, N={n}, {steps} steps (cumulative times include profiler overhead)")
    pstats.Stats(prof).sort_stats("tottime").print_stats(top)


# --------------------------------------------------------------------------------------------------
# Report


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def environment() -> dict:
    affinity = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            cpu = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return {
        "python": platform.python_version(), "cpu": cpu, "affinity": affinity,
        "threads": {v: os.environ.get(v) for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")},
        "openblas_env": {v: os.environ.get(v) for v in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")},
        "loadavg_after": os.getloadavg() if hasattr(os, "getloadavg") else None,
        "versions": {"numpy": np.__version__, "fusetrack": _version("fusetrack"), "numba": _version("numba"),
                     "stonesoup": _version("stonesoup"), "pfilter": _version("pfilter"),
                     "particles": PARTICLES_VERSIONS.get("particles"),
                     "numpy_particles_env": PARTICLES_VERSIONS.get("numpy")},
    }


def _fmt(x: float | None, spec: str = ".3f") -> str:
    return "—" if x is None else format(x, spec)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    parser.add_argument("--quick", action="store_true", help="few steps per N: a smoke run, figures are rough")
    parser.add_argument("--n", type=int, nargs="+", default=list(N_VALUES), help="particle counts")
    parser.add_argument("--only", nargs="+", choices=LIBRARIES, default=list(LIBRARIES), help="libraries to run")
    parser.add_argument("--particles-python", type=Path,
                        default=Path(os.environ.get("FUSETRACK_PARTICLES_PYTHON", PARTICLES_PYTHON)),
                        help="interpreter of the numpy<2 environment that has `particles` (default %(default)s)")
    parser.add_argument("--profile", nargs=2, metavar=("FILTER", "N"),
                        help="cProfile fusetrack's FILTER (BF or FPF) at N particles instead of the comparison")
    args = parser.parse_args(argv)

    if hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {CPU})
        except OSError:
            pass
    plan = Plan(warmup=3, reps=3, block=4) if args.quick else Plan()
    sc = make_scenario(bench_model(), plan.n_steps)
    if args.profile:
        profile_fusetrack(sc, plan, int(args.profile[1]), args.profile[0])
        return 0
    n_values = list(args.n)
    makers: dict[str, Callable[[int], Contender]] = {
        "fusetrack_BF": lambda n: fusetrack_contender(sc, n, plan, "BF"),
        "fusetrack_FPF": lambda n: fusetrack_contender(sc, n, plan, "FPF"),
        "stonesoup": lambda n: stonesoup_contender(sc, n, plan),
        "pfilter": lambda n: pfilter_contender(sc, n, plan),
        "particles": lambda n: particles_contender(sc, n, plan, args.particles_python),
    }
    factories = {lib: makers[lib] for lib in LIBRARIES if lib in args.only}
    results: dict[str, list[Result]] = {lib: [] for lib in factories}
    for n in n_values:
        for lib, res in compare_at(n, factories, plan).items():
            results[lib].append(res)

    base = results.get("fusetrack_BF")
    ratios: dict[str, list[float | None]] = {}
    for peer in PEERS:
        if peer in results and base is not None:
            ratios[peer] = [None if (p.ms_per_step is None or b.ms_per_step is None) else p.ms_per_step / b.ms_per_step
                            for p, b in zip(results[peer], base, strict=True)]
    # the same ratios by process CPU time: what a loaded machine's preemption leaves out of the wall clock
    cpu_ratios: dict[str, list[float | None]] = {}
    for peer in PEERS:
        if peer in results and base is not None:
            cpu_ratios[peer] = [None if (p.extra.get("cpu_ms") is None or b.extra.get("cpu_ms") is None)
                                else p.extra["cpu_ms"] / b.extra["cpu_ms"]
                                for p, b in zip(results[peer], base, strict=True)]
    targets = []
    fpf = results.get("fusetrack_FPF")
    for n_t, limit in TARGET_FPF_MS.items():
        ms = None
        if fpf is not None and n_t in n_values:
            ms = fpf[n_values.index(n_t)].ms_per_step
        targets.append({"what": f"FPF step (laser + camera + colour), N={n_t}", "limit_ms": limit, "ms": ms,
                        "pass": None if ms is None else ms <= limit})
    for peer, rs in ratios.items():
        for n, r in zip(n_values, rs, strict=True):
            if n >= 1_000:
                targets.append({"what": f"BF faster than {peer}, N={n}", "ratio": r,
                                "pass": None if r is None else r > 1.0})
    # the target: the bootstrap step at least TARGET_FASTEST_PEER_RATIO x faster than the fastest peer
    for i, n in enumerate(n_values):
        known = [rs[i] for rs in ratios.values() if rs[i] is not None]
        r = min(known) if known else None
        targets.append({"what": f"BF >= {TARGET_FASTEST_PEER_RATIO:g}x faster than the fastest peer, N={n}",
                        "ratio": r, "pass": None if r is None else r >= TARGET_FASTEST_PEER_RATIO})
    notes = [r.note for rs in results.values() for r in rs if r.note]
    env = environment()
    out = {
        "N": n_values,
        "ms_per_step": {lib: [r.ms_per_step for r in rs] for lib, rs in results.items()},
        "ratios": ratios,
        "cpu_ratios": cpu_ratios,
        "ms_min": {lib: [r.extra.get("ms_min") for r in rs] for lib, rs in results.items()},
        "cpu_ms_per_step": {lib: [r.extra.get("cpu_ms") for r in rs] for lib, rs in results.items()},
        "final_error_m": {lib: [r.final_error_m for r in rs] for lib, rs in results.items()},
        "resampled_fraction": {lib: [r.extra.get("resampled_fraction") for r in rs] for lib, rs in results.items()},
        "targets": targets,
        "notes": notes,
        "plan": {"warmup": plan.warmup, "reps": plan.reps, "block": plan.block, "quick": args.quick,
                 "resampling": "systematic when N_eff < N/2", "order": "round-robin blocks at each N"},
        "env": env,
    }
    if args.json:
        print(json.dumps(out))
        return 0

    print(f"ms per step (median of {plan.reps} blocks of {plan.block} steps after {plan.warmup} warm-up; "
          "one core; blocks round-robin across libraries)")
    head = f"{'library':<15}" + "".join(f"{'N=' + str(n):>12}" for n in n_values)
    print(head)
    print("-" * len(head))
    for lib, rs in results.items():
        print(f"{lib:<15}" + "".join(f"{_fmt(r.ms_per_step):>12}" for r in rs))
    if ratios:
        print("\nratio peer / fusetrack_BF (> 1: fusetrack faster)")
        for peer, rs in ratios.items():
            print(f"{peer:<15}" + "".join(f"{_fmt(r, '.1f'):>12}" for r in rs))
    if cpu_ratios:
        print("\nratio peer / fusetrack_BF by process CPU time")
        for peer, rs in cpu_ratios.items():
            print(f"{peer:<15}" + "".join(f"{_fmt(r, '.1f'):>12}" for r in rs))
    print("\nms per step, fastest block (least disturbed by other load)")
    for lib, rs in results.items():
        print(f"{lib:<15}" + "".join(f"{_fmt(r.extra.get('ms_min')):>12}" for r in rs))
    print("\nCPU ms per step (median; process CPU time, without the time other load took the core)")
    for lib, rs in results.items():
        print(f"{lib:<15}" + "".join(f"{_fmt(r.extra.get('cpu_ms')):>12}" for r in rs))
    print("\nfinal position error [m] (sanity: every filter tracks)")
    for lib, rs in results.items():
        print(f"{lib:<15}" + "".join(f"{_fmt(r.final_error_m, '.3f'):>12}" for r in rs))
    print("\nfraction of steps that resampled (sanity: the same N_eff < N/2 policy)")
    for lib, rs in results.items():
        print(f"{lib:<15}" + "".join(f"{_fmt(r.extra.get('resampled_fraction'), '.2f'):>12}" for r in rs))
    print("\ntargets")
    for t in targets:
        verdict = {True: "PASS", False: "FAIL", None: "N/A "}[t["pass"]]
        if "limit_ms" in t:
            print(f"  {verdict}  {t['what']}: {_fmt(t['ms'])} ms <= {t['limit_ms']} ms")
        else:
            print(f"  {verdict}  {t['what']}: ratio {_fmt(t['ratio'], '.1f')}")
    for note in notes:
        print(f"  note: {note}")
    print(f"\nenv: {json.dumps(env)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
