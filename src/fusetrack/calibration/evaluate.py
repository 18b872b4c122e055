"""``fusetrack evaluate calibration``: the laser–camera calibration on a simulated session, against the truth.

The simulator's ``calibration`` scenario (8 board placements, ``fusetrack.sim.calibration_board``) is calibrated by
:func:`fusetrack.calibration.session.calibrate_log` exactly as a recorded log (the simulation is read through the
same :class:`~fusetrack.io.base.Reader` interface a bag is), with the simulated camera's own intrinsics (the
intrinsics are ``fusetrack calibrate camera``'s job). The truth is the simulator's mount:
``laser_mount⁻¹ · camera_mount``. Reported: the translation error [m] and rotation error [deg] of ᴸ_C T, the error
in units of the reported standard deviations, and the paper's §5.1 check (8 placements × 5 scans: 80
laser-vs-vision distances in the floor plane) beside the paper's figures.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from fusetrack.sim.config import load_sim_config

#: The paper's Fig. 7 [m].
PAPER_CHECK = {"max_m": 0.025, "min_m": 0.0004, "mean_m": 0.0117}


def rotation_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle [deg] of the rotation between two rotation matrices (3, 3)."""
    c = (float(np.trace(a.T @ b)) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def evaluate_calibration(
    seed: int = 0, duration_s: float = 40.0, config_path: str | Path | None = None, per_placement: int = 5,
    *, config: Any = None,
) -> dict[str, Any]:
    """Simulate a calibration session of ``duration_s`` [s] with ``seed``, calibrate it, compare with the truth.
    ``config``: a :class:`fusetrack.sim.config.SimConfig` used instead of ``config_path``'s."""
    from fusetrack.calibration.session import calibrate_log
    from fusetrack.sim.calibration_board import BOARD
    from fusetrack.sim.mount import camera_mount, laser_mount
    from fusetrack.sim.reader import SimulationReader

    cfg = config if config is not None else load_sim_config(config_path)
    t0 = time.perf_counter()
    reader = SimulationReader("calibration", seed=seed, duration_s=duration_s, config=cfg)
    cam = reader.camera()
    result, session = calibrate_log(reader, cam.K, cam.D, BOARD, per_placement=per_placement, seed=seed)
    truth = laser_mount(cfg).inverse() @ camera_mount(cfg)
    est = result.laser_T_camera
    dt = est.translation - truth.translation
    rot_err = est.rotation @ truth.rotation.T
    import cv2

    rvec = cv2.Rodrigues(rot_err)[0].reshape(3)
    err = np.r_[dt, rvec]
    cov = result.covariance
    try:
        mahal = float(err @ np.linalg.solve(cov, err))
    except np.linalg.LinAlgError:
        mahal = float("nan")
    c = result.check
    return {
        "seed": int(seed),
        "duration_s": float(duration_s),
        "placements_found": len(session.placements) + len(session.rejected),
        "placements_used": len(result.used),
        "rejected": [{"placement": r.name, "reason": r.reason} for r in result.rejected],
        "translation_error_m": float(np.linalg.norm(dt)),
        "rotation_error_deg": rotation_error_deg(est.rotation, truth.rotation),
        "translation_error_xyz_m": dt.tolist(),
        "sigma_translation_m": np.sqrt(np.diag(cov)[:3]).tolist(),
        "sigma_rotation_deg": np.degrees(np.sqrt(np.diag(cov)[3:])).tolist(),
        "error_mahalanobis_sq": mahal,
        "check": {"max_m": c.max_m, "min_m": c.min_m, "mean_m": c.mean_m, "n": c.n},
        "paper_check": PAPER_CHECK,
        "truth": {"translation": truth.translation.tolist(), "rotation_xyzw": truth.quaternion().tolist()},
        "estimate": {"translation": est.translation.tolist(), "rotation_xyzw": est.quaternion().tolist()},
        "camera_height_m": result.camera_height_m,
        "camera_tilt_deg": result.camera_tilt_deg,
        "elapsed_s": time.perf_counter() - t0,
    }


def format_calibration(r: dict[str, Any]) -> str:
    """The result as a few lines of text."""
    c, p = r["check"], r["paper_check"]
    lines = [
        f"calibration session, seed {r['seed']}, {r['duration_s']:g} s: {r['placements_used']} of "
        f"{r['placements_found']} placements used",
        *(f"  rejected {x['placement']}: {x['reason']}" for x in r["rejected"]),
        f"laser_T_camera error: translation {100 * r['translation_error_m']:.2f} cm "
        f"(xyz {' '.join(f'{100 * v:+.2f}' for v in r['translation_error_xyz_m'])} cm), rotation "
        f"{r['rotation_error_deg']:.3f} deg",
        f"check (§5.1, {c['n']} distances) [cm]: max {100 * c['max_m']:.2f} (paper {100 * p['max_m']:.2f}), "
        f"min {100 * c['min_m']:.3f} (paper {100 * p['min_m']:.2f}), mean {100 * c['mean_m']:.2f} "
        f"(paper {100 * p['mean_m']:.2f})",
        f"({r['elapsed_s']:.1f} s)",
    ]
    return "\n".join(lines)
