"""A pair of shoes is one person's (``ShoeConfig.pair_one_person_m``, off by default; docs/vision_rounds.md § Session
14): two regions each standing under another of the people the laser sees are not a pair. Hand-placed floor points
in base_link, projected into the simulator's camera and read back by the front end's own floor model."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from fusetrack.geometry.se2 import Pose2D
from fusetrack.messages import CameraInfo
from fusetrack.sim.config import SimConfig
from fusetrack.sim.mount import camera_mount
from fusetrack.vision.colour import reference_from_regions
from fusetrack.vision.frontend import VisionConfig, VisionFrontEnd
from fusetrack.vision.projection import project_points

K = np.array([[525.0, 0, 320], [0, 525.0, 240], [0, 0, 1]])
INFO = CameraInfo(
    0, "camera_optical", 640, 480, K, np.zeros(5), "plumb_bob", np.eye(3), np.hstack([K, np.zeros((3, 1))])
)
PEOPLE = np.array([[2.0, 0.3], [2.0, -0.3]])  # two people side by side 0.6 m apart, 2 m ahead [m, base_link]


def _front_end(limit: float | None) -> VisionFrontEnd:
    patch = np.full((32, 32, 3), (30, 30, 200), np.uint8)
    ref = reference_from_regions([patch], value=True)
    return VisionFrontEnd(INFO, camera_mount(SimConfig()), Pose2D(0.15, 0.0, 0.0), ref,
                          VisionConfig.model_validate({"shoes": {"pair_one_person_m": limit}}))


def _region(fe: VisionFrontEnd, floor_xy: tuple[float, float]) -> SimpleNamespace:
    """A 4 x 10 px region whose bottom-centre pixel sees the floor point ``floor_xy`` [m, base_link]."""
    p = np.array([[floor_xy[0], floor_xy[1], 0.0]])
    u, v = project_points(fe.base_T_camera.inverse().transform_points(p), K, np.zeros(5))[0]
    region = SimpleNamespace(bbox=(int(round(u)) - 2, int(round(v + 0.5)) - 10, 4, 10))
    back = fe.floor_points_base(np.array([[region.bbox[0] + 2.0, region.bbox[1] + 9.5]]))[0, :2]
    assert np.linalg.norm(back - floor_xy) < 0.03  # the pixel's rounding: ~1 cm at 2 m
    return region


def test_a_shoe_under_each_of_two_people_is_not_a_pair() -> None:
    fe = _front_end(0.35)
    inner_a, inner_b = _region(fe, (2.05, 0.20)), _region(fe, (2.05, -0.20))  # 0.4 m apart: within max_feet_apart_m
    own_a, own_a2 = _region(fe, (2.10, 0.38)), _region(fe, (1.90, 0.22))
    assert fe._pair(inner_a, inner_b)  # no laser people given: the size of a step alone
    fe._people_base = PEOPLE
    assert not fe._pair(inner_a, inner_b)  # each 0.10 m from another person
    assert fe._pair(own_a, own_a2)  # both under the first person
    assert fe._pair(own_a, inner_a)
    far = _region(fe, (2.45, -0.20))  # 0.46 m from the second person: under nobody the laser sees
    assert fe._pair(inner_a, far)
    fe._people_base = PEOPLE[:1]  # one person seen: nothing to tell apart
    assert fe._pair(inner_a, inner_b)


def test_off_by_default() -> None:
    fe = _front_end(None)
    assert VisionConfig().shoes.pair_one_person_m is None
    fe._people_base = PEOPLE
    assert fe._pair(_region(fe, (2.05, 0.20)), _region(fe, (2.05, -0.20)))
