"""The paper's filter comparison (§5.3, Tables 1-2) on synthetic measurements of the simulated scenario.

Protocol (``fusetrack evaluate filters``):

* scenario ``"two-rooms"``: one person walks through the two connected rooms at ~0.25 m/s, the robot
  drives behind (:func:`fusetrack.sim.truth.simulate_truth`); run ``i`` uses seed ``S + i`` for the
  scenario and for the synthetic detections (:mod:`fusetrack.experiments.synthetic`).
* detections are associated to the target **by truth**: the tables evaluate estimation, not association
  (clutter and other people's detections are dropped; a step may have a laser, a camera, both or none).
* every filter sees the same measurements: FPF, LPF, VPF, BF at N = 5, 10, 50, 100, 200 particles and EKF,
  CI; each has its own Generator derived from ``(S + i, filter, N)``, so adding a filter changes no other
  filter's numbers. All start from the same initial estimate: the truth state at the first step plus a draw
  from the initial covariance ``INIT_STD`` (the same draw for all filters of a run).
* colour: FPF, VPF and BF also get the step's colour evidence (Eq. 17; :data:`COLOUR_FILTERS`); LPF, EKF and
  CI do not. The synthetic colour evidence is centred on the camera's detection (its noisy Z_C, see
  :mod:`fusetrack.experiments.synthetic`), so it tells who is there but adds no position information of its
  own; a truth-centred mode exists only as the named diagnostic ``colour_centre="truth-diagnostic"``.
* truth: ``truth="walker"`` (default) the simulated person of the scenario; ``truth="model"`` a path drawn
  from the filters' own motion model (Eq. 10 with the configured q, :func:`model_truth`, the laser on a
  1.8 m leash), where the PCRLB is the exact bound of the model the filters assume.
* start: ``start="known"`` (default) the truth plus a draw of ``INIT_STD``; ``start="tracker"`` as the
  tracker births a track (speed 0 ± 0.5 m/s, heading away from the laser ± 1.5 rad).
* errors: the Euclidean distance between the estimated and the true position [m] at every step after a
  warm-up of ``WARMUP_S`` seconds (the initial transient is the same for every filter and not what the tables
  compare). Reported: ``rmse`` (root mean square over all steps of all runs), ``mean_error`` (mean Euclidean
  error over all steps of all runs = the mean of the per-run means, runs being equally long) and
  ``error_std`` (standard deviation of the Euclidean error over all those steps — the paper's "variance"
  column is in metres, so a standard deviation; we pool the steps of all runs); ``speed_rmse`` [m/s] and
  ``heading_rmse_deg`` [deg] in the same layout, scored only at steps where the true speed exceeds
  ``MIN_SCORED_SPEED`` (0.1 m/s; the heading of a standing person is undefined); and ``pcrlb_rmse``: the
  posterior Cramér-Rao bound on the position RMSE (:mod:`fusetrack.filters.pcrlb`) on the same truth, prior
  and scored steps, with each run's actual detections of the target (which sensors reported at each step,
  each detection's covariance; ``detection_rate`` gives the fractions). Its Q is the filters' configured
  Σ_P in both truth modes: exact for ``truth="model"``; for the walker, whose centre path is smoother than
  that Q, it is the bound of the filters' model, not of the walker, and filters may come out below it.
* noise: ``noise="white"`` (default) draws white, unbiased errors with the spreads measured on the simulator
  (:mod:`fusetrack.experiments.noise_model`) — the model the filters and the bound assume, so the table
  measures the filters. ``noise="measured"`` adds the measured biases and step-to-step correlations of an
  uncorrected detector (:data:`fusetrack.experiments.synthetic.MEASURED_ERRORS`) — or, ``corrected=True``
  (the default), the residual biases of the front ends with their corrections (the laser's arc offset, the camera's
  contact points moved to the leg axes from the shoe geometry at the walking direction:
  :data:`~fusetrack.experiments.synthetic.CORRECTED_ERRORS`); the bound is for white, unbiased noise.
* recovery: ``recovery=False`` turns the particle filters' re-initialisation off (to measure it).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fusetrack.experiments.synthetic import SyntheticConfig, SyntheticRun, synthesize_detections, with_measured_errors
from fusetrack.filters.base import CAMERA, LASER, FilterWarning

PARTICLE_FILTERS = ("FPF", "LPF", "VPF", "BF")
GAUSSIAN_FILTERS = ("EKF", "CI")
PARTICLES = (5, 10, 50, 100, 200)
WARMUP_S = 2.0  # errors of the first seconds are not scored [s]
#: Initial estimate's standard deviations for [x, y, v, φ] [m, m, m/s, rad]: a detection-sized position
#: error, speed and heading roughly known (the person was seen walking before the run starts).
INIT_STD = (0.10, 0.10, 0.20, 0.30)
SCENARIO = "two-rooms"
NOISE_MODELS = ("white", "measured")  # see the module docstring
#: Filters given the colour evidence (Eq. 17): those that use the camera and weight particles. LPF is
#: laser-only; the EKF and CI have no colour term.
COLOUR_FILTERS = ("FPF", "VPF", "BF")

#: SPEC §5, the paper's Tables 1-2 (mean error and its spread, metres). EKF and CI only at N = 50's column.
PAPER: dict[str, dict[str, Any]] = {
    "mean_error": {
        "LPF": {"5": 0.077, "10": 0.067, "50": 0.056, "100": 0.055, "200": 0.053},
        "VPF": {"5": 0.088, "10": 0.077, "50": 0.072, "100": 0.070, "200": 0.071},
        "FPF": {"5": 0.060, "10": 0.056, "50": 0.050, "100": 0.049, "200": 0.046},
        "BF": {"5": 0.208, "10": 0.156, "50": 0.089, "100": 0.086, "200": 0.088},
        "EKF": 0.051,
        "CI": 0.063,
    },
    "error_std": {
        "LPF": {"5": 0.071, "10": 0.040, "50": 0.033, "100": 0.032, "200": 0.032},
        "VPF": {"5": 0.061, "10": 0.051, "50": 0.043, "100": 0.046, "200": 0.042},
        "FPF": {"5": 0.039, "10": 0.037, "50": 0.029, "100": 0.030, "200": 0.028},
        "BF": {"5": 0.125, "10": 0.091, "50": 0.052, "100": 0.049, "200": 0.050},
        "EKF": 0.028,
        "CI": 0.038,
    },
}

TRUTH_MODELS = ("walker", "model")  # see the module docstring
STARTS = ("known", "tracker")  # see :func:`_initial`
MIN_SCORED_SPEED = 0.1  # [m/s] speed and heading are scored only where the person walks faster than this
#: A tracker-like start (``start="tracker"``, as :class:`fusetrack.tracking.tracker.Tracker` births a track):
#: speed 0 ± 0.5 m/s, heading away from the laser ± 1.5 rad, the position std of the detection (5 cm).
TRACKER_START_STD = (0.05, 0.05, 0.5, 1.5)

_FILTER_INDEX = {name: k for k, name in enumerate(PARTICLE_FILTERS + GAUSSIAN_FILTERS)}


def _truth_states(people_track: NDArray[np.float64]) -> NDArray[np.float64]:
    """(T, 4) ``[x, y, vx, vy]`` → (T, 4) filter state ``[x, y, v, φ]`` (heading of the velocity)."""
    out = np.empty_like(people_track)
    out[:, :2] = people_track[:, :2]
    out[:, 2] = np.hypot(people_track[:, 2], people_track[:, 3])
    out[:, 3] = np.arctan2(people_track[:, 3], people_track[:, 2])
    return out


def _initial(
    state: NDArray[np.float64], laser_pose: NDArray[np.float64], start: str, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The initial estimate (4,), (4, 4) of every filter of a run from the true first state (4,).

    ``"known"``: the truth plus a draw from N(0, diag(INIT_STD²)) (the person was seen walking before the
    run); ``"tracker"``: a birth as the tracker makes it — the position from the truth plus a draw of the
    detection's 5 cm, speed 0, heading pointing away from the laser — with TRACKER_START_STD.
    """
    if start == "known":
        return state + rng.standard_normal(4) * np.asarray(INIT_STD), np.diag(np.square(INIT_STD))
    xy = state[:2] + rng.standard_normal(2) * TRACKER_START_STD[0]
    heading = math.atan2(xy[1] - laser_pose[1], xy[0] - laser_pose[0])
    return np.array([xy[0], xy[1], 0.0, heading]), np.diag(np.square(TRACKER_START_STD))


def _run_filter(
    name: str,
    n: int,
    meas: SyntheticRun,
    truth: NDArray[np.float64],
    init_mean: NDArray[np.float64],
    init_cov: NDArray[np.float64],
    filter_config: Any,
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """Run one filter over a run against ``truth`` (T, 4) ``[x, y, v ≥ 0, φ]``; returns (3, T): per step the
    Euclidean position error [m], the speed error v̂ − v [m/s] and the heading error wrap(φ̂ − φ) [rad]
    (step 0: the start)."""
    from fusetrack.filters import make_filter

    f = make_filter(name, n, filter_config, rng)
    steps = meas.steps
    f.initialize(init_mean, init_cov, steps[0].stamp_ns)
    err = np.empty((3, len(steps)))
    est = np.asarray(init_mean, dtype=np.float64)
    for t in range(len(steps)):
        if t:
            s = steps[t]
            f.predict(s.stamp_ns)
            ms = s.measurements_of(meas.target_id)
            colour = s.colour if name in COLOUR_FILTERS else None
            if ms or colour is not None:
                f.update(ms, s.laser_pose, colour)
            est = f.estimate().mean
        err[0, t] = math.hypot(est[0] - truth[t, 0], est[1] - truth[t, 1])
        err[1, t] = est[2] - truth[t, 2]
        err[2, t] = math.remainder(est[3] - truth[t, 3], 2.0 * math.pi)
    return err


def _summary(errors: list[NDArray[np.float64]]) -> tuple[float, float, float]:
    e = np.concatenate(errors)
    if not np.all(np.isfinite(e)):
        return float("nan"), float("nan"), float("nan")
    return float(np.sqrt(np.mean(e * e))), float(np.mean(e)), float(np.std(e))


def _rms(errors: list[NDArray[np.float64]]) -> float:
    e = np.concatenate(errors)
    return float(np.sqrt(np.mean(e * e))) if e.size and np.all(np.isfinite(e)) else float("nan")


def model_truth(seed: int, duration_s: float, filter_config: Any, dt_s: float = 0.1) -> Any:
    """A person's path drawn from the filters' own motion model (Eq. 10, Σ_P(dt) = diag(q²)·dt with the
    configured q), for ``--truth model``: the PCRLB is then the exact bound of the filters' model.

    Starts at the origin walking at 0.25 m/s in a random heading; the speed is kept ≥ 0 by the fold
    (v, φ) ≡ (−v, φ + π). The laser follows on a 1.8 m leash (it stays 1.8 m from the person, facing them;
    the following distance of ``two-rooms``), so the person is always in both fields of view. Returns a
    :class:`TruthLike` (stamps_ns (T,), laser_pose (T, 3), people {0: (T, 4) [x, y, vx, vy]}, target_id 0).
    """
    from types import SimpleNamespace

    from fusetrack.filters import models

    rng = np.random.default_rng([seed, 4])
    steps = int(round(duration_s / dt_s)) + 1
    q = filter_config.process_variances(dt_s)
    x = np.array([0.0, 0.0, 0.25, rng.uniform(-math.pi, math.pi)])
    X = np.empty((steps, 4))
    poses = np.empty((steps, 3))
    laser = x[:2] - 1.8 * np.array([math.cos(x[3]), math.sin(x[3])])
    for t in range(steps):
        if t:
            x = models.sample_motion(x, dt_s, q, rng)[0]
            if x[2] < 0.0:
                x[2], x[3] = -x[2], math.remainder(x[3] + math.pi, 2.0 * math.pi)
        X[t] = x
        d = x[:2] - laser
        dist = float(np.hypot(*d))
        if dist > 1e-9:
            laser = x[:2] - 1.8 * d / dist
        poses[t] = [laser[0], laser[1], math.atan2(x[1] - laser[1], x[0] - laser[0])]
    people = np.column_stack([X[:, :2], X[:, 2] * np.cos(X[:, 3]), X[:, 2] * np.sin(X[:, 3])])
    stamps = (np.arange(steps) * round(dt_s * 1e9)).astype(np.int64)
    return SimpleNamespace(stamps_ns=stamps, laser_pose=poses, people={0: people}, target_id=0)


def evaluate_filters(
    seed: int = 0,
    runs: int = 10,
    duration_s: float = 60.0,
    *,
    particles: Sequence[int] = PARTICLES,
    particle_filters: Sequence[str] = PARTICLE_FILTERS,
    gaussian_filters: Sequence[str] = GAUSSIAN_FILTERS,
    scenario: str = SCENARIO,
    synthetic_config: SyntheticConfig | None = None,
    filter_config: Any = None,
    noise: str = "white",
    truth: str = "walker",
    start: str = "known",
    recovery: bool = True,
    corrected: bool = True,
) -> dict[str, Any]:
    """Tables 1-2 of the paper on ``runs`` simulated runs from ``seed``; see the module docstring.

    Returns ``{"rmse": {"FPF": {"5": m, …}, …, "EKF": m, "CI": m}, "mean_error": …, "error_std": …,
    "pcrlb_rmse": m, "runs", "seed", "duration_s", "warmup_s", "paper": {...}, "timing_s": {...}}``
    (metres; particle filters keyed by N as a string).
    """
    from fusetrack.errors import ConfigError
    from fusetrack.filters.config import FilterConfig
    from fusetrack.filters.pcrlb import pcrlb_position_bounds
    from fusetrack.sim.truth import simulate_truth

    if noise not in NOISE_MODELS:
        raise ConfigError(f"noise {noise!r}: unknown; choose one of {', '.join(NOISE_MODELS)}")
    if truth not in TRUTH_MODELS:
        raise ConfigError(f"truth {truth!r}: unknown; choose one of {', '.join(TRUTH_MODELS)}")
    if start not in STARTS:
        raise ConfigError(f"start {start!r}: unknown; choose one of {', '.join(STARTS)}")
    if noise == "measured":
        synthetic_config = with_measured_errors(synthetic_config, corrected=corrected)
    if runs < 1:
        raise ConfigError(f"runs: must be >= 1, got {runs}")
    if not duration_s > WARMUP_S:
        raise ConfigError(f"duration_s: must exceed the {WARMUP_S} s warm-up, got {duration_s}")
    fcfg = filter_config if filter_config is not None else FilterConfig()
    if not recovery:
        fcfg = fcfg.model_copy(update={"recovery": False})
    keys = [(f, n) for f in particle_filters for n in particles] + [(f, None) for f in gaussian_filters]
    errors: dict[tuple[str, int | None], list[NDArray[np.float64]]] = {k: [] for k in keys}
    speed_errors: dict[tuple[str, int | None], list[NDArray[np.float64]]] = {k: [] for k in keys}
    heading_errors: dict[tuple[str, int | None], list[NDArray[np.float64]]] = {k: [] for k in keys}
    timing = {k: 0.0 for k in keys}
    n_warnings = {k: 0 for k in keys}
    pcrlb_sq: list[float] = []
    steps_scored = steps_walking = n_laser = n_camera = 0
    t_sim = 0.0
    for i in range(runs):
        run_seed = seed + i
        t0 = time.perf_counter()
        if truth == "model":
            run_truth = model_truth(run_seed, duration_s, fcfg)
        else:
            run_truth = simulate_truth(scenario=scenario, seed=run_seed, duration_s=duration_s)
        meas = synthesize_detections(run_truth, synthetic_config, np.random.default_rng([run_seed, 1]))
        t_sim += time.perf_counter() - t0
        stamps = np.asarray(run_truth.stamps_ns, dtype=np.int64)
        states = _truth_states(np.asarray(run_truth.people[run_truth.target_id], dtype=np.float64))
        dt = float(np.median(np.diff(stamps))) * 1e-9
        first = int(np.searchsorted((stamps - stamps[0]) * 1e-9, WARMUP_S - 1e-9))
        walking = states[first:, 2] > MIN_SCORED_SPEED
        init_rng = np.random.default_rng([run_seed, 2])
        init_mean, init_cov = _initial(states[0], np.asarray(run_truth.laser_pose[0], dtype=np.float64), start,
                                       init_rng)
        for name, n in keys:
            rng = np.random.default_rng([run_seed, 3, _FILTER_INDEX.get(name, 99), n or 0])
            t0 = time.perf_counter()
            with warnings.catch_warnings(record=True) as caught:
                # a filter coasting through a gap warns every time; count them instead of flooding stderr
                warnings.simplefilter("always", FilterWarning)
                e = _run_filter(name, n or 0, meas, states, init_mean, init_cov, fcfg, rng)
            n_warnings[(name, n)] += sum(issubclass(w.category, FilterWarning) for w in caught)
            timing[(name, n)] += time.perf_counter() - t0
            errors[(name, n)].append(e[0, first:])
            speed_errors[(name, n)].append(e[1, first:][walking])
            heading_errors[(name, n)].append(e[2, first:][walking])
        steps_scored += len(stamps) - first
        steps_walking += int(walking.sum())
        # the bound for steps 1…T−1 from the same prior as the filters (the filters' step 0 is the prior
        # itself), with the target's detections as they were made: which sensors, each one's covariance
        covs = [[m.covariance for m in s.measurements_of(meas.target_id)] for s in meas.steps[1:]]
        bounds = pcrlb_position_bounds(states[1:], np.asarray(run_truth.laser_pose, dtype=np.float64)[1:], dt,
                                       fcfg, (LASER, CAMERA), initial_covariance=init_cov, detections=covs)
        pcrlb_sq.extend(bounds[first - 1:].tolist())
        n_laser += sum(any(m.sensor == LASER for m in s.measurements_of(meas.target_id)) for s in meas.steps[first:])
        n_camera += sum(any(m.sensor == CAMERA for m in s.measurements_of(meas.target_id))
                        for s in meas.steps[first:])

    result: dict[str, Any] = {"rmse": {}, "mean_error": {}, "error_std": {}, "speed_rmse": {}, "heading_rmse_deg": {}}
    for (name, n), errs in errors.items():
        rmse, mean, std = _summary(errs)
        speed = _rms(speed_errors[(name, n)])
        heading = math.degrees(_rms(heading_errors[(name, n)]))
        for key, val in (("rmse", rmse), ("mean_error", mean), ("error_std", std), ("speed_rmse", speed),
                         ("heading_rmse_deg", heading)):
            if n is None:
                result[key][name] = val
            else:
                result[key].setdefault(name, {})[str(n)] = val
    result["pcrlb_rmse"] = float(math.sqrt(np.mean(pcrlb_sq)))
    result.update(
        runs=runs,
        seed=seed,
        duration_s=duration_s,
        scenario=scenario,
        noise=noise,
        truth=truth,
        start=start,
        recovery=recovery,
        corrected=corrected if noise == "measured" else None,
        measured_biases=({"laser_bias_r_m": synthetic_config.laser_bias_r_m,
                          "camera_bias_r_m": synthetic_config.camera_bias_r_m} if noise == "measured" else None),
        warmup_s=WARMUP_S,
        steps_scored=steps_scored,
        steps_walking=steps_walking,
        detection_rate={"laser": n_laser / steps_scored, "camera": n_camera / steps_scored},
        paper=PAPER,
        filter_warnings={name if n is None else f"{name}@{n}": v for (name, n), v in n_warnings.items() if v},
        timing_s={
            "simulation": round(t_sim, 3),
            **{name if n is None else f"{name}@{n}": round(v, 3) for (name, n), v in timing.items()},
        },
    )
    return result


def _fmt(v: Any) -> str:
    return "   —  " if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:6.3f}"


def format_table(result: dict[str, Any]) -> str:
    """The result as text tables: ours beside the paper's (mean error, spread) and the RMSE with the PCRLB."""
    cols = [str(n) for n in PARTICLES]
    names = [n for n in ("LPF", "VPF", "FPF", "BF", "EKF", "CI") if n in result["rmse"]]
    lines = [
        f"Filter comparison (paper §5.3, Tables 1-2): scenario {result.get('scenario', SCENARIO)}, "
        f"{result['runs']} runs × {result['duration_s']:g} s from seed {result['seed']}, "
        f"first {result.get('warmup_s', WARMUP_S):g} s not scored; errors in metres; each cell: ours / paper.",
    ]
    for key, title in (("mean_error", "mean Euclidean error"), ("error_std", "standard deviation of the error")):
        lines += ["", f"{title} (ours / paper)", "filter " + "".join(f"{'N=' + c:>17}" for c in cols)]
        for name in names:
            ours, paper = result[key][name], PAPER[key].get(name)
            if isinstance(ours, dict):
                cells = [f"{_fmt(ours.get(c))} / {_fmt(paper.get(c) if paper else None)}" for c in cols]
            else:
                cells = [" " * 15] * len(cols)
                cells[cols.index("50")] = f"{_fmt(ours)} / {_fmt(paper)}"
            lines.append(f"{name:<7}" + "".join(f"{c:>17}" for c in cells))
    lines += ["", "position RMSE (ours)", "filter " + "".join(f"{'N=' + c:>9}" for c in cols)]
    for name in names:
        ours = result["rmse"][name]
        if isinstance(ours, dict):
            lines.append(f"{name:<7}" + "".join(f"{_fmt(ours.get(c)):>9}" for c in cols))
        else:
            lines.append(f"{name:<7}{_fmt(ours):>9}  (Gaussian: no particles)")
    lines.append(f"PCRLB  {_fmt(result['pcrlb_rmse']):>9}  (bound on the position RMSE, the run's detections)")
    for key, title in (("speed_rmse", "speed RMSE [m/s]"), ("heading_rmse_deg", "heading RMSE [deg]")):
        if key not in result:
            continue
        lines += ["", f"{title}, where the person walks (> {MIN_SCORED_SPEED} m/s)",
                  "filter " + "".join(f"{'N=' + c:>9}" for c in cols)]
        for name in names:
            ours = result[key][name]
            if isinstance(ours, dict):
                lines.append(f"{name:<7}" + "".join(f"{_fmt(ours.get(c)):>9}" for c in cols))
            else:
                lines.append(f"{name:<7}{_fmt(ours):>9}")
    if result.get("noise") == "measured":
        lines += fusion_check_lines(result)
    timing = result.get("timing_s")
    if timing:
        total = sum(timing.values())
        slowest = max(timing, key=timing.get)
        lines += ["", f"time: {total:.1f} s in total; slowest {slowest} {timing[slowest]:.1f} s"]
    return "\n".join(lines)


def fusion_check_lines(result: dict[str, Any]) -> list[str]:
    """Issue 7's target on ``--noise measured``: the FPF's mean error ≤ the LPF's and ≤ CI's at every N ≥ 10, as
    text lines (per N the relative differences and PASS / FAIL), and when it fails, why (measured, see
    docs/filters.md, "Fusion on the measured errors")."""
    mean = result["mean_error"]
    if not all(k in mean for k in ("FPF", "LPF", "CI")):
        return []
    lines = ["", "fusion on the measured errors: FPF mean error <= LPF's and <= CI's at every N >= 10"]
    failed: list[tuple[str, float]] = []  # (N, the FPF's deficit to the better of LPF and CI, relative)
    for c in sorted(mean["FPF"], key=int):
        if int(c) < 10 or c not in mean["LPF"]:
            continue
        fpf, lpf, ci = mean["FPF"][c], mean["LPF"][c], mean["CI"]
        ok = fpf <= lpf and fpf <= ci
        if not ok:
            failed.append((c, fpf / min(lpf, ci) - 1.0))
        lines.append(f"  N={c:<4} FPF {fpf:.5f}  LPF {lpf:.5f} ({100 * (fpf / lpf - 1):+.1f} %)  "
                     f"CI {ci:.5f} ({100 * (fpf / ci - 1):+.1f} %)  {'PASS' if ok else 'FAIL'}")
    biases = result.get("measured_biases") or {}
    if failed and biases:
        lines.append(
            f"  why (measured; docs/filters.md): the camera's range bias {100 * biases['camera_bias_r_m']:+.1f} cm "
            f"against the laser's {100 * biases['laser_bias_r_m']:+.1f} cm, on the same side: with the camera's "
            "bias set to 0 the FPF leads the LPF by 4-5 %."
            + (" With the corrections the front end moves each contact point to the leg axis from the shoe geometry "
               "at the walking direction; what is left is where the simulated box shoes' corners stick out past "
               "the rounded footprint (-2.5 cm walking towards the camera, -1.5 cm away)."
               if result.get("corrected") else ""))
        largest = max(mean["FPF"], key=int)
        for c, deficit in failed:
            excess = mean["FPF"][c] / mean["FPF"][largest] - 1.0
            if int(c) < int(largest) and excess > deficit:
                lines.append(
                    f"  at N={c} the FPF is {100 * excess:+.1f} % above its own N={largest} figure, more than its "
                    f"{100 * deficit:.1f} % deficit: {c} particles' Monte-Carlo error, which CI and the EKF "
                    "(Gaussian, no particles) do not have.")
    return lines
