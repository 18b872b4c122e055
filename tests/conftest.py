"""Shared fixtures: the real data beside the clone (``../shared/data``), skipped cleanly when absent."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest

if TYPE_CHECKING:
    from fusetrack.geometry.se2 import Pose2D
    from fusetrack.types import Detection
    from fusetrack.vision.frontend import VisionFrontEnd
    from fusetrack.vision.shoes import ShoeConfig

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO_ROOT.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` next to the clone; the test is skipped when it is not there."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data not found at {SHARED_DATA} (a user's clone has no ../shared)")
    return SHARED_DATA


#: Real excerpts vendored with the project (tests/data/real/PROVENANCE.md): present in every clone.
REAL_EXCERPTS = Path(__file__).resolve().parent / "data" / "real"


@pytest.fixture(scope="session")
def real_excerpts() -> Path:
    """``tests/data/real``: small cuts of the real logs in ../shared/data, shipped with the project (never skips)."""
    return REAL_EXCERPTS


#: The paper's §5.4 case as the demo runs it (person B walks in beside the target A; with this seed the laser
#: alone, with the paper's detector, pairs A's leg with B's): simulated once per session with the camera.
CROSSING = ("two-rooms-crossing", 5, 25.0)


@pytest.fixture(scope="session")
def crossing_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``fusetrack simulate`` of :data:`CROSSING` (laser, camera, odometry, tf, truth) as a ROS 2 bag."""
    from fusetrack.experiments.paper import paper_sim_config
    from fusetrack.sim.run import simulate

    out = tmp_path_factory.mktemp("crossing")
    # the demo's conditions, the plain camera look (the paper's; the simulator's default is the realistic one): the
    # tests compare it with the paper experiment's in-memory run and its given shoe model
    simulate(*CROSSING, out / "sim", config=paper_sim_config())
    return out / "sim" / "bag"


class RealisticCameraRun:
    """A simulated run with the realistic camera look and one appearance class for the target, set up as the
    vision tests on the simulator need it: its reader, the target's given reference, front ends on its camera,
    and, per frame, the true laser pose and the target's true floor position (world frame W [m])."""

    def __init__(self, scenario: str, seed: int, duration_s: float, target_class: str) -> None:
        from fusetrack.evaluation.simulated import given_reference
        from fusetrack.sim.config import SimConfig
        from fusetrack.sim.mount import camera_mount, laser_mount_pose2d
        from fusetrack.sim.reader import SimulationReader

        cfg = SimConfig.model_validate({"camera": {"look": "realistic", "realistic": {"target_class": target_class}}})
        self.reader = SimulationReader(scenario, seed, duration_s, cfg)
        self.run = self.reader.run
        self.target_id = self.run.scenario.target_id
        self.reference = given_reference(self.reader, self.target_id)
        self.laser_in_base = laser_mount_pose2d(cfg)
        self.info, self.mount = self.reader.camera().camera_info(0), camera_mount(cfg)
        self._target = next(w for w in self.run.scenario.walkers if w.person_id == self.target_id)

    def front_end(self, shoes: ShoeConfig | None = None) -> VisionFrontEnd:
        """A vision front end on this run's camera with the target's reference, ``shoes`` its detector's settings."""
        from fusetrack.vision.frontend import VisionConfig, VisionFrontEnd

        config = VisionConfig() if shoes is None else VisionConfig(shoes=shoes)
        return VisionFrontEnd(self.info, self.mount, self.laser_in_base, self.reference, config)

    def frames(self, step: int, seed: int = 0) -> Iterator[tuple[float, np.ndarray, Pose2D, np.ndarray]]:
        """Every ``step``-th camera frame, rendered as in the bag with ``default_rng(seed)``: (t [s], the BGR image
        (H, W, 3) uint8, the true laser pose in W, the target's true position (2,) in W [m])."""
        from fusetrack.geometry.se2 import Pose2D

        rng = np.random.default_rng(seed)
        for t in self.reader.camera_times[::step]:
            t = float(t)
            laser_pose = Pose2D.from_array(self.run.motion.pose_at(t)[0]).compose(self.laser_in_base)
            yield t, self.reader.image_at(t, rng), laser_pose, self._target.position(np.array([t]))[0]

    @staticmethod
    def world_xy(detection: Detection, laser_pose: Pose2D) -> np.ndarray:
        """(2,) a camera detection's (range, bearing) in the laser frame put into W with ``laser_pose`` [m]."""
        import math

        r, phi = detection.measurement.z
        return laser_pose.transform_points(np.array([[r * math.cos(phi), r * math.sin(phi)]]))[0]

    def close(self) -> None:
        self.reader.close()


@pytest.fixture
def realistic_camera_run() -> Iterator[object]:
    """``realistic_camera_run(scenario, seed, duration_s, target_class)``: a :class:`RealisticCameraRun`, closed
    after the test."""
    made: list[RealisticCameraRun] = []

    def make(scenario: str, seed: int, duration_s: float, target_class: str) -> RealisticCameraRun:
        made.append(RealisticCameraRun(scenario, seed, duration_s, target_class))
        return made[-1]

    yield make
    for run in made:
        run.close()


@pytest.fixture(scope="session")
def sim_camera():
    """(CameraInfo, base_T_camera, K, D) of the simulator's camera: its intrinsics (checked) and its mount."""
    from fusetrack.messages import CameraInfo
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.mount import camera_mount
    from fusetrack.vision.projection import camera_matrix, check_intrinsics

    cfg = SimConfig()
    c = cfg.camera
    k, d = check_intrinsics(camera_matrix(c.fx, c.fy, c.cx, c.cy), c.distortion())
    return CameraInfo(0, "camera_optical", c.width, c.height, k, d), camera_mount(cfg), k, d
