"""The whole pipeline from raw simulated sensors (SPEC §0): laser and vision front ends into the fused tracker.

Scored against the simulator's truth in the laser front end's world frame (fusetrack.experiments.fused_tracking).
Short runs (20-30 s) to keep the suite fast.
"""

from __future__ import annotations

import numpy as np
import pytest

from fusetrack.experiments.fused_tracking import shoe_reference, track_from_raw_sensors
from fusetrack.experiments.laser_tracking import track_from_raw_laser
from fusetrack.sim.config import SimConfig
from fusetrack.sim.scenario import PALETTE
from fusetrack.vision.colour import bhattacharyya

#: The plain camera look (the paper's conditions): the figures below are its. The simulator's default is the realistic
#: look, on which the camera finds the target's shoes far less often (docs/manual.md's fused table).
PLAIN = SimConfig.model_validate({"camera": {"look": "plain"}})


def test_fpf_from_raw_sensors_keeps_the_person() -> None:
    r = track_from_raw_sensors("two-rooms", seed=0, duration_s=20.0, filter_name="FPF", sim_config=PLAIN)
    assert r.coverage >= 0.98
    assert r.mean_m < 0.10
    assert r.max_m < 0.30
    assert r.steps_on_other == 0
    assert len(r.target_ids) == 1
    # both front ends delivered: laser ~55-60 % of scans, camera nearly every frame, nothing false
    assert r.laser_detection_rate > 0.4
    assert r.camera_detection_rate > 0.8
    assert r.laser_false_per_scan < 0.05 and r.camera_false_per_frame < 0.05
    assert r.n_camera_frames > 1.3 * r.n_steps  # 15 Hz camera against 10 Hz laser
    assert np.all(np.diff(r.stamps_ns) > 0)


def test_fpf_with_colour_does_not_follow_the_other_person_where_the_laser_does() -> None:
    # crossing seed 5: the laser-only tracker takes person B for the target beside A (t ≈ 18-28 s); the fused run on
    # the simulator's default look (the realistic one: A's tan suede boots, B's grey trainers, D_B 0.91)
    laser = track_from_raw_laser("two-rooms-crossing", seed=5, duration_s=30.0, filter_name="LPF")
    assert laser.steps_on_other > 10
    fused = track_from_raw_sensors("two-rooms-crossing", seed=5, duration_s=30.0, filter_name="FPF")
    assert fused.steps_on_other == 0
    assert fused.coverage >= 0.95
    assert fused.max_m < 0.35


def test_given_reference_matches_the_target_shoes_not_the_others() -> None:
    cfg = PLAIN
    red, blue = shoe_reference(PALETTE[0][0], cfg), shoe_reference(PALETTE[1][0], cfg)
    assert red.shape == (8, 8) and np.isclose(red.sum(), 1.0)
    assert bhattacharyya(red, blue) > 0.9


@pytest.mark.parametrize("name", ["NOPE"])
def test_unknown_filter_is_refused(name: str) -> None:
    with pytest.raises(Exception, match="NOPE"):
        track_from_raw_sensors("two-rooms", 0, 1.0, name)
