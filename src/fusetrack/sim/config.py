"""The simulator's one typed configuration: world, people, robot, laser, camera and rates.

Every default carries its unit and where it comes from (datasheet, the paper §, or a physical
argument). ``load_sim_config(path)`` reads a YAML file that overrides any subset of the fields;
``config.model_dump()`` is written beside every simulated run (``config.yaml``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from fusetrack.errors import ConfigError


class _Section(BaseModel):
    # Unknown keys are mistakes (a typo would silently keep the default): forbid them.
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class WorldConfig(_Section):
    """Two rooms side by side, joined by a doorway in the shared wall (the paper's two connected labs, §5)."""

    room_width_m: float = Field(6.0, gt=2.0)  # extent of each room along world x [m]
    room_depth_m: float = Field(5.0, gt=2.0)  # extent of each room along world y [m]
    door_width_m: float = Field(1.0, gt=0.6)  # doorway in the shared wall [m]; 1 m is a double-leaf lab door
    door_center_y_m: float = 2.5  # y of the doorway's centre [m]
    wall_height_m: float = Field(2.5, gt=0.5)  # [m]
    clutter: bool = True  # add the leg-like static objects (bin, extinguisher, table and chair legs)


class WalkerSpec(_Section):
    """An extra person added to any scenario: a waypoint path, a speed, a start time, colours."""

    waypoints: list[tuple[float, float]] = Field(min_length=2)  # centre path in the world [m]
    closed: bool = False  # walk the path as a loop
    speed_mps: float | None = Field(None, gt=0.0)  # None: the people section's speed [m/s]
    start_s: float = Field(0.0, ge=0.0)  # stands still until then [s]
    shoe_color: tuple[int, int, int] | None = None  # BGR; None: from the palette by person id
    trouser_color: tuple[int, int, int] | None = None  # BGR


class PeopleConfig(_Section):
    """Walkers: a centre path, two legs alternating stance and swing, shoes on the feet."""

    speed_mps: float = Field(0.25, gt=0.0, le=2.0)  # walking speed along the path [m/s] (paper §5: ~0.25 m/s)
    # Distance one foot advances per swing [m] (a "stride" in gait-lab terms; the distance between the two
    # feet's successive placements, the gait lab's "step", is half of it). Slow walking at 0.25 m/s has
    # a cadence near 60-80 steps/min; 0.40 m gives 0.625 strides/s = 75 steps/min.
    stride_length_m: float = Field(0.40, gt=0.05, le=1.6)
    swing_fraction: float = Field(0.40, gt=0.05, lt=0.5)  # part of a stride a foot swings (rest: stance) [-]
    foot_separation_m: float = Field(0.20, ge=0.0, le=0.6)  # lateral distance between the feet [m]
    leg_radius_m: float = Field(0.06, gt=0.0, le=0.2)  # trouser leg at laser height: 12 cm wide [m]
    leg_bottom_m: float = Field(0.10, ge=0.0)  # trouser hem above the floor [m] (so the shoe shows below)
    leg_top_m: float = Field(0.80, gt=0.0)  # hip height, top of the leg cylinder [m]
    shoe_length_m: float = Field(0.27, gt=0.0)  # [m] (EU 42)
    shoe_width_m: float = Field(0.10, gt=0.0)  # [m]
    shoe_height_m: float = Field(0.08, gt=0.0)  # [m]
    shoe_forward_m: float = Field(0.07, ge=0.0)  # shoe centre ahead of the leg axis (the heel is under the leg) [m]
    path_jitter_m: float = Field(0.10, ge=0.0, le=0.5)  # per-seed random shift of a path's inner waypoints [m]
    corner_smoothing: int = Field(3, ge=0, le=8)  # Chaikin corner-cutting passes on a waypoint path [-]
    corner_cut_m: float = Field(0.6, ge=0.0)  # a path's corners are rounded within this distance [m]
    extra_walkers: list[WalkerSpec] = Field(default_factory=list)  # more people, ids after the scenario's
    # Pedestrian tracks of the eth-* scenarios; a relative path is tried from the cwd, then from the repository.
    eth_ucy_dir: str = "../shared/data/eth_ucy"
    # A pedestrian file of that format (``frame ped_id x y``) for eth-hotel instead of biwi_hotel.txt
    # (``fusetrack experiment paper --paths FILE``).
    eth_ucy_file: str | None = None


class RobotConfig(_Section):
    """A Pioneer 3-DX-like differential drive and the person-following controller."""

    max_speed_mps: float = Field(1.2, gt=0.0)  # P3-DX datasheet max translational speed [m/s]
    max_turn_rate_dps: float = Field(300.0, gt=0.0)  # P3-DX datasheet max rotational speed [deg/s]
    # Gentler than the firmware maxima so the scans and images are not blurred by jerks.
    max_accel_mps2: float = Field(0.5, gt=0.0)  # [m/s^2]
    max_angular_accel_dps2: float = Field(100.0, gt=0.0)  # [deg/s^2]
    follow_speed_limit_mps: float = Field(0.6, gt=0.0)  # the follower never hurries beyond this [m/s]
    follow_turn_limit_dps: float = Field(60.0, gt=0.0)  # nor turns faster than this [deg/s]
    # base_link to the person's centre [m]. 1.8 m puts the legs ~1.65 m from the laser, inside the
    # 1.15-3.4 m window where a 12 cm leg gives 4-12 beams at 0.5° (SPEC §1.3).
    following_distance_m: float = Field(1.8, gt=0.3)
    gain_distance: float = Field(0.8, ge=0.0)  # speed per metre of distance error [1/s]
    lookahead_m: float = Field(0.6, gt=0.05)  # pure-pursuit look-ahead on the person's past path [m]
    shortcut_radius_m: float = Field(1.5, ge=0.0)  # cut across to the trail within this distance [m]
    clearance_m: float = Field(0.3, gt=0.0)  # the P3-DX's half diagonal, plus a margin [m]
    keep_in_view_deg: float = Field(25.0, gt=0.0, le=90.0)  # turn towards the person beyond this bearing [deg]
    gain_heading: float = Field(2.0, gt=0.0)  # turn rate per radian of heading error [1/s]
    wheel_base_m: float = Field(0.33, gt=0.05)  # P3-DX wheel track [m]
    # Odometry errors (wheel encoders): random per increment, plus per-run systematic scale errors.
    odom_wheel_noise: float = Field(0.002, ge=0.0)  # std of a wheel increment per sqrt(metre) [sqrt(m)]
    odom_scale_error: float = Field(0.001, ge=0.0)  # std of each wheel's systematic scale error [-]
    odom_wheel_base_error: float = Field(0.01, ge=0.0)  # std of the relative error of the assumed track [-]
    start_offset_m: float = Field(0.0)  # extra distance behind the following distance at t=0 [m]


class LaserConfig(_Section):
    """SICK LMS-200 in its 8 m, mm-resolution mode (datasheet: 180°, 0.5°, 75 Hz mirror, ±15 mm, 5 mm 1σ)."""

    fov_deg: float = Field(180.0, gt=0.0, le=360.0)  # scanning angle [deg]
    resolution_deg: float = Field(0.5, gt=0.0)  # angular step [deg] (0.25/0.5/1 selectable on the LMS-200)
    rate_hz: float = Field(10.0, gt=0.0)  # published scan rate [Hz] (the mirror turns at 75 Hz; 10 Hz as logged)
    range_max_m: float = Field(8.0, gt=0.0)  # mm mode measures to 8.191 m; 80 m nominal needs cm mode [m]
    range_min_m: float = Field(0.05, ge=0.0)  # [m]
    noise_std_m: float = Field(0.005, ge=0.0)  # statistical error, 1 sigma, mm mode [m] (datasheet)
    systematic_error_m: float = Field(0.015, ge=0.0)  # per-beam bias bound, drawn once per run [m] (datasheet ±15 mm)
    quantum_m: float = Field(0.001, ge=0.0)  # range resolution in mm mode [m]; 0 disables rounding
    mount_x_m: float = 0.15  # laser origin ahead of base_link [m]
    mount_y_m: float = 0.0  # [m]
    mount_yaw_deg: float = 0.0  # [deg]
    height_m: float = Field(0.30, gt=0.0)  # scan plane above the floor: leg height [m]

    @property
    def n_beams(self) -> int:
        return int(round(self.fov_deg / self.resolution_deg)) + 1

    @property
    def angle_min(self) -> float:
        """First beam [rad] (−fov/2)."""
        return -math.radians(self.fov_deg) / 2.0

    @property
    def angle_increment(self) -> float:
        """[rad]."""
        return math.radians(self.resolution_deg)


class RealisticLookConfig(_Section):
    """Settings of the realistic look (``camera.look = "realistic"``; docs/camera.md, fusetrack.sim.appearance)."""

    # The target's shoe class: None draws it from the palette; "dark", "light", "coloured" or
    # "close to the trousers" draws from that class only (fusetrack evaluate vision runs each).
    target_class: Literal["dark", "light", "coloured", "close to the trousers"] | None = None
    jpeg_quality: int = Field(75, ge=10, le=100)  # webcam MJPEG / ROS image_transport's default is 80-95 [-]
    exposure_s: float = Field(0.02, ge=0.0)  # shutter time: motion blur of the swinging foot [s]
    vignetting: float = Field(0.35, ge=0.0, lt=1.0)  # brightness lost at the image corners (cos⁴-like) [-]
    auto_exposure: float = Field(0.6, ge=0.0, le=1.0)  # how far the gain corrects the frame's mean brightness [-]
    shadow_strength: float = Field(0.45, ge=0.0, le=1.0)  # floor darkening right under a shoe [-]
    floor: Literal["random", "tiles", "wood", "carpet"] = "random"  # floor kind (random: drawn by seed)
    floor_clutter: bool = True  # a bag, a cable and a mat in shoe-like colours on the floor


class CameraConfig(_Section):
    """A VGA colour camera looking ahead and down at the floor (stands in for the paper's Canon VC-C50i)."""

    width: int = Field(640, gt=0)  # [px]
    height: int = Field(480, gt=0)  # [px]
    fx: float = Field(525.0, gt=0.0)  # [px] (~62° horizontal field of view)
    fy: float = Field(525.0, gt=0.0)  # [px]
    cx: float = 320.0  # [px]
    cy: float = 240.0  # [px]
    distortion_model: str = "plumb_bob"
    k1: float = -0.05  # radial [-]
    k2: float = 0.01  # radial [-]
    p1: float = 0.0  # tangential [-]
    p2: float = 0.0  # tangential [-]
    k3: float = 0.0  # radial [-]
    height_m: float = Field(0.90, gt=0.0)  # optical centre above the floor (above the laser) [m]
    tilt_deg: float = Field(30.0, ge=-89.0, le=89.0)  # optical axis below the horizontal [deg]
    forward_m: float = 0.10  # optical centre ahead of base_link [m]
    lateral_m: float = 0.0  # optical centre left of base_link [m]
    rate_hz: float = Field(15.0, gt=0.0)  # own frame rate, not synchronised with the laser [Hz]
    time_offset_s: float = Field(0.023, ge=0.0)  # first frame after the start: off the laser's clock [s]
    noise_sigma: float = Field(3.0, ge=0.0)  # image noise std [grey levels of 255]
    lighting_variation: float = Field(0.15, ge=0.0, lt=1.0)  # amplitude of the light level's slow drift [-]
    jpeg_quality: int = Field(90, ge=10, le=100)  # [-] of the plain look (the realistic look has its own)
    # "realistic" (the default, issue 10): the appearance model of fusetrack.sim.appearance (real shoe and trouser
    # palettes, floors, floor clutter, contact shadows, motion blur, auto-exposure, vignetting, JPEG 75); "plain":
    # saturated flat-coloured shoes on the speckled floor (the look before issue 10), which fusetrack experiment
    # paper and fusetrack demo pin (the paper's conditions: fusetrack.experiments.paper.PAPER_LOOK).
    look: Literal["realistic", "plain"] = "realistic"
    realistic: RealisticLookConfig = Field(default_factory=lambda: RealisticLookConfig())

    def distortion(self) -> list[float]:
        """``[k1, k2, p1, p2, k3]`` (plumb_bob, OpenCV order)."""
        return [self.k1, self.k2, self.p1, self.p2, self.k3]


class RatesConfig(_Section):
    """Time: the physics step, the odometry rate and the first stamp (sensor rates are in their sections)."""

    physics_hz: float = Field(100.0, gt=0.0)  # robot dynamics and odometry integration [Hz]
    odom_hz: float = Field(20.0, gt=0.0)  # /odom and /tf publishing [Hz] (ARIA's default cycle is 10-20 Hz)
    # ROS time of the first message [s]; not 0, which tf takes to mean "the latest".
    start_time_s: float = Field(1_700_000_000.0, ge=0.0)


class SimConfig(_Section):
    """All simulator settings."""

    world: WorldConfig = Field(default_factory=WorldConfig)
    people: PeopleConfig = Field(default_factory=PeopleConfig)
    robot: RobotConfig = Field(default_factory=RobotConfig)
    laser: LaserConfig = Field(default_factory=LaserConfig)
    camera: CameraConfig = Field(default_factory=CameraConfig)
    rates: RatesConfig = Field(default_factory=RatesConfig)


def _loc(err: dict[str, Any]) -> str:
    return ".".join(str(p) for p in err.get("loc", ())) or "<root>"


def sim_config_from_dict(data: Any, source: object = "<config>") -> SimConfig:
    """Build a :class:`SimConfig` from nested dicts; raises :class:`ConfigError` naming ``source`` and the key."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping of sections, got {type(data).__name__}")
    try:
        return SimConfig.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        kind = "unknown key" if err.get("type") == "extra_forbidden" else err.get("msg", "invalid value")
        raise ConfigError(f"{source}: {_loc(err)}: {kind}") from None


def load_sim_config(path: str | Path | None) -> SimConfig:
    """Read a YAML file of overrides (any subset of the sections); ``None`` gives the defaults."""
    if path is None:
        return SimConfig()
    import yaml

    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror or exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{p}: invalid YAML{where}") from None
    return sim_config_from_dict(data, source=p)


def dump_sim_config(config: SimConfig, path: str | Path) -> None:
    """Write ``config.model_dump()`` as YAML (loadable again with :func:`load_sim_config`)."""
    import yaml

    Path(path).write_text(yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False), encoding="utf-8")
