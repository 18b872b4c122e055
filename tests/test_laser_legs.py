"""Leg extraction (SPEC §1.3): analytic arcs, the simulator's truth, and the leg_tracker bags."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from fusetrack.errors import InputError
from fusetrack.geometry.se2 import Pose2D, wrap_angle
from fusetrack.io import open_reader
from fusetrack.laser.legs import LegConfig, extract_legs, find_segments, segment_points
from fusetrack.laser.motion import MotionDetector
from fusetrack.messages import LaserScan
from fusetrack.sim.config import SimConfig
from fusetrack.sim.laser import cast_rays
from fusetrack.sim.reader import SimulationReader
from fusetrack.sim.truth import simulate_truth

INC = math.radians(0.5)  # LMS-200 step [rad]
A = 0.06  # leg radius [m]


def arcs_scan(centres, radius: float = A, inc: float = INC, walls=None) -> LaserScan:
    """A noise-free scan from the origin of circles (x, y) [m] (and walls (W, 4) [m]), 180° field."""
    walls = np.zeros((0, 4)) if walls is None else walls
    n = int(round(math.pi / inc)) + 1
    angles = -math.pi / 2 + inc * np.arange(n)
    circles = np.array([[x, y, radius] for x, y in centres])
    r = cast_rays((0.0, 0.0), angles, np.asarray(walls, float).reshape(-1, 4), circles)
    r = np.where(r > 8.0, np.inf, r)
    return LaserScan(0, "laser", -math.pi / 2, inc, 0.05, 8.0, r.astype(np.float32))


def arc_cog_offset(d: float, a: float = A) -> float:
    """Closed form: the COG of the visible half circle lies π·a/4 + a²/(3d) short of the axis (docs/noise.md)."""
    return -math.pi * a / 4 - a * a / (3 * d)


# ---------------------------------------------------------------- analytic


def test_paper_thresholds_and_resolution_rule():
    c = LegConfig()
    assert (c.segment_gap_m, c.points_min, c.points_max) == (0.12, 4, 12)
    assert (c.width_min_m, c.width_mid_m, c.width_max_m, c.pair_gap_min_m, c.pair_gap_max_m) == (
        0.03, 0.20, 0.45, 0.15, 0.55)
    assert c.count_window(math.radians(0.5)) == (4, 12)  # the paper's counts exactly at its 0.5°
    assert c.count_window(2 * math.pi / 1024) == (6, 17)  # leg_tracker bags: 0.3516°
    assert c.count_window(math.radians(1.0)) == (2, 6)
    assert c.count_window(math.radians(0.25)) == (8, 24)
    assert LegConfig(count_rule="paper").count_window(math.radians(0.25)) == (4, 12)
    lo, hi = LegConfig(count_rule="range").count_window(math.radians(0.5), np.array([2.0, 1.0, 4.0]))
    assert lo.tolist() == [4, 8, 3] and hi.tolist() == [12, 24, 6]  # r_ref = 2 m; S_min never below 3


def test_segmentation_at_the_12_cm_gap():
    pts = np.array([[0, 0], [0.05, 0], [0.10, 0], [0.229, 0], [0.30, 0], [0.43, 0]], float)
    assert segment_points(pts, 0.12).tolist() == [0, 3, 5]  # breaks at 12.9 and 13 cm, not at 7 cm
    assert segment_points(np.zeros((0, 2)), 0.12).tolist() == []


def test_two_separate_legs_give_a_pair_at_the_cog():
    d = 1.6
    centres = [(d, 0.2), (d, -0.2)]  # 40 cm apart: two segments
    scan = arcs_scan(centres)
    segs = find_segments(scan)
    assert [s.kind for s in segs] == ["leg", "leg"]
    for s in segs:
        assert 4 <= len(s.beams) <= 12
        assert s.width == pytest.approx(np.linalg.norm(s.points[-1] - s.points[0]))
        assert 0.09 < s.width < 2 * A  # the chord between the outermost hits of a 12 cm leg
    (det,) = extract_legs(scan)
    assert det.kind == "pair" and len(det.points) == sum(len(s.beams) for s in segs)
    cog = det.points.mean(axis=0)
    assert det.z[0] == pytest.approx(math.hypot(*cog)) and det.z[1] == pytest.approx(math.atan2(cog[1], cog[0]))
    axis_range = math.hypot(d, 0.2)
    # the pair's COG on the x axis is each arc's COG projected: short by the arc offset times cos(bearing)
    expected = d + arc_cog_offset(axis_range) * d / axis_range
    assert det.z[0] == pytest.approx(expected, abs=0.004) and abs(det.z[1]) < 1e-3
    (corr,) = extract_legs(scan, config=LegConfig(arc_correction=True))
    assert abs(corr.z[0] - d) < 0.005 < abs(det.z[0] - d)  # the correction removes the 5 cm
    np.testing.assert_allclose(det.covariance, np.diag([0.013**2, math.radians(0.27) ** 2]))


def test_legs_side_by_side_are_one_segment_of_both_legs():
    scan = arcs_scan([(2.6, 0.1), (2.6, -0.1)])  # axes 20 cm apart: surfaces 8 cm, under the 12 cm gap
    segs = [s for s in find_segments(scan) if s.kind != "other"]
    assert len(segs) == 1 and segs[0].kind == "both" and 0.2 < segs[0].width < 0.32
    (det,) = extract_legs(scan)
    assert det.kind == "both" and abs(det.z[1]) < 1e-3


def test_width_and_count_windows_drop_non_legs():
    wall = np.array([[2.0, -0.25, 2.0, 0.25]])  # 50 cm flat board at 2 m: too wide
    assert [s.kind for s in find_segments(arcs_scan([], walls=wall))] == ["other"]
    assert [s.kind for s in find_segments(arcs_scan([(2.0, 0.0)], radius=0.012))] == ["other"]  # < 4 points
    near = arcs_scan([(0.6, 0.2), (0.6, -0.2)])  # 0.6 m: ~23 points per leg, over S_max = 12
    assert extract_legs(near) == []
    assert len(extract_legs(near, config=LegConfig(count_rule="range"))) == 1  # the range rule covers 0.6 m


def test_a_moving_leg_pairs_with_the_nearest_standing_leg():
    back = np.array([[3.0, -2.0, 3.0, 2.0]])  # a wall 1.4 m behind splits the legs into two segments
    scan = arcs_scan([(1.6, 0.15), (1.6, -0.15), (1.6, -0.95)], walls=back)
    legs = [s for s in find_segments(scan) if s.kind == "leg"]
    assert len(legs) == 3
    by_y = sorted(legs, key=lambda s: s.centre[1])  # y: -0.95 (80 cm away), -0.15 (30 cm), 0.15
    moving = np.zeros(scan.n_beams, bool)
    moving[by_y[2].beams] = True
    (det,) = extract_legs(scan, moving)
    assert det.kind == "paired-with-static"
    assert sorted(det.beams.tolist()) == sorted(by_y[1].beams.tolist() + by_y[2].beams.tolist())
    assert det.position[1] == pytest.approx(0.0, abs=0.01)
    lone = np.zeros(scan.n_beams, bool)
    lone[by_y[0].beams] = True  # 80 cm from the nearest other leg: beyond G_max, no partner
    assert extract_legs(scan, lone) == []
    with pytest.raises(InputError, match="mask of"):
        extract_legs(scan, moving[:-1])


def _abreast_in_step():
    """Two people walking abreast away from the laser, 0.54 m apart (centres at y = ±0.27 m, x = 2.075 m), in step:
    each has the left leg in swing (moving, 0.125 m ahead) and the right in stance (static), feet 0.2 m apart
    across, so the two moving legs are |AB| = 0.54 m apart (under G_max) and each 0.32 m from its own stance leg."""
    a_swing, a_stance, b_swing, b_stance = (2.2, 0.37), (1.95, 0.17), (2.2, -0.17), (1.95, -0.37)
    scan = arcs_scan([a_swing, a_stance, b_swing, b_stance])
    legs = {}
    for s in find_segments(scan):
        name = min(("a_swing", a_swing), ("a_stance", a_stance), ("b_swing", b_swing), ("b_stance", b_stance),
                   key=lambda kv: math.dist(kv[1], s.centre))[0]
        legs[name] = s
    assert len(legs) == 4 and all(s.kind == "leg" for s in legs.values())
    moving = np.zeros(scan.n_beams, bool)
    moving[legs["a_swing"].beams] = moving[legs["b_swing"].beams] = True
    centres = np.array([[2.075, 0.27], [2.075, -0.27]])  # each person between his two leg axes
    return scan, moving, centres


def test_people_abreast_in_step_the_paper_rule_pairs_their_swinging_legs_in_the_gap():
    """The mechanism behind the fused crossing's pull into the gap (docs/vision_rounds.md § Session 14): the paper's
    rule pairs the two moving legs first, one "person" between the two people, and never looks at the stance legs."""
    scan, moving, centres = _abreast_in_step()
    (det,) = extract_legs(scan, moving)
    assert det.kind == "pair"
    off = np.linalg.norm(centres - det.position, axis=1)
    assert off.min() > 0.15  # on neither person: the midpoint of the swinging legs, 0.27 m aside of each axis
    # the COG of two arcs' near sides: the legs' midpoint (2.2, 0.10) less the arc offset along the beam
    mid = np.array([2.2, 0.10])
    assert np.linalg.norm(det.position - mid) < 0.06


def test_people_abreast_in_step_the_nearest_rule_pairs_each_swinging_leg_with_its_own_stance_leg():
    scan, moving, centres = _abreast_in_step()
    dets = extract_legs(scan, moving, LegConfig(pairing="nearest"))
    assert sorted(d.kind for d in dets) == ["paired-with-static", "paired-with-static"]
    for d in dets:  # each on one person: the COG of his two legs' near sides, ~5 cm short of the axes' midpoint
        assert np.linalg.norm(centres - d.position, axis=1).min() < 0.07
    assert {int(np.argmin(np.linalg.norm(centres - d.position, axis=1))) for d in dets} == {0, 1}


def test_the_nearest_rule_is_the_paper_rule_when_the_moving_legs_are_each_others_nearest():
    """One person with both legs moving (0.3 m apart) beside a standing leg-shaped object 0.45 m from the nearer leg:
    both rules give the one pair of moving legs; a lone moving leg still takes its nearest standing leg; without a
    motion mask (nothing static) the rules are the same."""
    scan = arcs_scan([(1.6, 0.15), (1.6, -0.15), (1.6, -0.60)], walls=np.array([[3.0, -2.0, 3.0, 2.0]]))
    legs = sorted((s for s in find_segments(scan) if s.kind == "leg"), key=lambda s: s.centre[1])
    moving = np.zeros(scan.n_beams, bool)
    moving[legs[1].beams] = moving[legs[2].beams] = True
    for mask in (moving, None):
        paper = extract_legs(scan, mask)
        near = extract_legs(scan, mask, LegConfig(pairing="nearest"))
        assert [(d.kind, d.beams.tolist()) for d in paper] == [(d.kind, d.beams.tolist()) for d in near]
    (det,) = extract_legs(scan, moving, LegConfig(pairing="nearest"))
    assert det.kind == "pair" and det.position[1] == pytest.approx(0.0, abs=0.01)
    lone = np.zeros(scan.n_beams, bool)
    lone[legs[1].beams] = True  # y = -0.15: the leg at +0.15 (0.30 m) is nearer than the object at -0.60 (0.45 m)
    (det,) = extract_legs(scan, lone, LegConfig(pairing="nearest"))
    assert det.kind == "paired-with-static" and det.position[1] == pytest.approx(0.0, abs=0.01)


# ---------------------------------------------------------------- the simulator

DURATION_S = 30.0


def _sim(config: SimConfig | None = None):
    reader = SimulationReader("two-rooms", 0, DURATION_S, config=config, with_camera=False)
    truth = simulate_truth("two-rooms", 0, DURATION_S, config=config)
    scans = [m.data for m in reader.messages(["/scan"])]
    feet, _ = reader.run.scenario.target.feet(truth.times_s)
    det = MotionDetector()
    steps = []  # (scan index k, S2, moving mask, person in the laser frame, fastest leg step [m])
    for k, scan in enumerate(scans):
        out = det.push(scan, Pose2D.from_array(truth.laser_pose[k]))
        if out is None:
            continue
        j = k - 1
        person = Pose2D.from_array(truth.laser_pose[j]).inverse_transform_points(
            truth.people[truth.target_id][j : j + 1, :2]
        )
        step = max(
            np.linalg.norm(feet[j] - feet[j - 1], axis=1).max(), np.linalg.norm(feet[j + 1] - feet[j], axis=1).max()
        )
        steps.append((j, out.scan, out.moving, person[0], step))
    return reader, truth, scans, steps


@pytest.fixture(scope="module")
def sim():
    return _sim()


def _score(steps, config: LegConfig):
    """Errors [r, φ] of the detection nearest the person (within 0.3 m), false detections, hits on fast steps."""
    err, false, fast = [], 0, []
    for _, scan, moving, person, step in steps:
        dets = extract_legs(scan, moving, config)
        d = [np.linalg.norm(x.position - person) for x in dets]
        near = [x for x, e in zip(dets, d, strict=True) if e < 0.3]
        false += len(dets) - len(near)
        if step >= 0.08:
            fast.append(bool(near))
        if near:
            best = min(near, key=lambda x: np.linalg.norm(x.position - person))
            err.append([best.z[0] - math.hypot(*person), wrap_angle(best.z[1] - math.atan2(person[1], person[0])),
                        np.linalg.norm(best.position - person)])
    return np.array(err), false, np.array(fast)


def test_sim_detections_against_the_truth(sim):
    _, _, _, steps = sim
    err, false, fast = _score(steps, LegConfig())
    cerr, cfalse, _ = _score(steps, LegConfig(arc_correction=True))
    print(f"\n{len(err)}/{len(steps)} scans detected ({fast.mean():.1%} of scans with a leg moving >= 8 cm/scan)")
    for name, e in (("paper COG", err), ("arc-corrected", cerr)):
        print(f"{name}: range bias {100 * e[:, 0].mean():.1f} cm, std {100 * e[:, 0].std():.1f} cm; bearing bias "
              f"{math.degrees(e[:, 1].mean()):.2f}°, std {math.degrees(e[:, 1].std()):.2f}°; position error mean "
              f"{100 * e[:, 2].mean():.1f} cm, 95 % {100 * np.percentile(e[:, 2], 95):.1f} cm")
    assert false == 0 and cfalse == 0  # the clutter stands still: never a person
    assert len(fast) > 80 and fast.mean() > 0.9
    assert -0.08 < err[:, 0].mean() < -0.03  # the COG's arc offset (docs/noise.md: -5.4 cm)
    assert err[:, 2].mean() < 0.08 and err[:, 0].std() < 0.03 and abs(math.degrees(err[:, 1].mean())) < 0.5
    assert abs(cerr[:, 0].mean()) < 0.02 and cerr[:, 2].mean() < err[:, 2].mean() - 0.02


@pytest.mark.slow
def test_sim_crossing_people_abreast_no_detection_between_them_with_the_nearest_rule():
    """The realistic crossing's seed 72 (docs/vision_rounds.md § Session 14), laser only, the scans taken at the true
    laser poses: from 20.3 to 28.4 s A and B walk abreast 0.55 m apart and in step. Each detection of 20-29 s against
    the simulator's truth: on A or B (within 0.15 m), between them (0.15 m or more from each, within 0.45 m of
    both), or false (more than 0.5 m from everyone). Measured (30 s run): the paper's rule 19 on A, 13 on B, 32
    between, 0 false; the nearest rule 53, 45, 0, 0."""
    reader = SimulationReader("two-rooms-crossing", 72, DURATION_S, with_camera=False)
    truth = simulate_truth("two-rooms-crossing", 72, DURATION_S, config=reader.config)
    ids = [truth.target_id] + sorted(p for p in truth.people if p != truth.target_id)
    det = MotionDetector()
    counts = {"paper": Counter(), "nearest": Counter()}
    for k, msg in enumerate(reader.messages(["/scan"])):
        out = det.push(msg.data, Pose2D.from_array(truth.laser_pose[k]))
        j = k - 1  # the detector's scan is the one before
        if out is None or not 20.0 <= truth.times_s[j] <= 29.0:
            continue
        laser = Pose2D.from_array(truth.laser_pose[j])
        people = np.array([truth.people[p][j, :2] for p in ids])
        for name, cfg in (("paper", LegConfig()), ("nearest", LegConfig(pairing="nearest"))):
            for d in extract_legs(out.scan, out.moving, cfg):
                far = np.linalg.norm(people - laser.transform_points(d.position[None])[0], axis=1)
                counts[name]["A"] += bool(far[0] < 0.15)
                counts[name]["B"] += bool(far[1] < 0.15)
                counts[name]["between"] += bool(far[:2].min() >= 0.15 and far[:2].max() < 0.45)
                counts[name]["false"] += bool(far.min() > 0.5)
    paper, near = counts["paper"], counts["nearest"]
    print(f"\npaper {dict(paper)}, nearest {dict(near)}")
    assert paper["between"] >= 20  # the mechanism: the two people's swinging legs made one "person" in the gap
    assert near["between"] == 0 and near["false"] == 0 == paper["false"]
    assert near["A"] >= paper["A"] + 20 and near["B"] >= paper["B"] + 20  # each swinging leg with its own stance leg


def test_sim_geometric_detector_on_all_points_finds_the_clutter(sim):
    """Without the motion step the bins, the extinguisher and the table legs look like people (SPEC §1.3)."""
    reader, truth, scans, _ = sim
    clutter = reader.run.scenario.world.clutter_array()
    near_clutter, near_person = Counter(), 0
    for k, scan in enumerate(scans):
        lp = Pose2D.from_array(truth.laser_pose[k])
        person = lp.inverse_transform_points(truth.people[truth.target_id][k:k + 1, :2])[0]
        local = lp.inverse_transform_points(clutter[:, :2])
        for det in extract_legs(scan):
            if np.linalg.norm(det.position - person) < 0.3:
                near_person += 1
                continue
            d = np.linalg.norm(local - det.position, axis=1)
            if d.min() < 0.5:
                near_clutter[f"r={clutter[d.argmin(), 2]:g}"] += 1
    print(f"\ngeometric detector, {len(scans)} scans: {near_person} on the person, clutter {dict(near_clutter)}")
    assert sum(near_clutter.values()) > 100 and len(near_clutter) >= 2
    assert near_person > 0.8 * len(scans)  # and it sees the person standing still too


def test_sim_resolution_rule_at_quarter_degree():
    """At 0.25° the paper's 4-12 points reject every leg at the 1.65 m following range; the scaled rule does not."""
    base = SimConfig()
    cfg = base.model_copy(update={"laser": base.laser.model_copy(update={"resolution_deg": 0.25})})
    _, _, scans, steps = _sim(cfg)
    assert scans[0].n_beams == 721
    _, false, fast = _score(steps, LegConfig())
    _, _, fast_paper = _score(steps, LegConfig(count_rule="paper"))
    assert false == 0 and fast.mean() > 0.9 and fast_paper.mean() < 0.05


# ---------------------------------------------------------------- the leg_tracker bags (0.3516°, 768 beams)


def _still_scans(scans: list[LaserScan]) -> np.ndarray:
    """Scans whose neighbours both differ from them by < 1 cm (median |Δr|): the laser stands still."""
    r = np.array([s.ranges for s in scans], dtype=np.float64)
    ok = np.isfinite(r) & (r > 0.03)
    pair = ok[1:] & ok[:-1]
    med = np.array([np.median(np.abs(r[i + 1][pair[i]] - r[i][pair[i]])) for i in range(len(r) - 1)])
    still = med < 0.01
    out = np.zeros(len(scans), bool)
    out[1:-1] = still[:-1] & still[1:]
    return out


def test_negative_bag_few_detections_with_a_standing_laser(shared_data):
    """negative_2.bag has no people: every detection is false. Its robot stands still only for ~2.4 s at the
    start and ~1.6 s at the end; with pose = identity throughout, the moving stretch shows what motion
    detection does without localisation."""
    counts = Counter()
    with open_reader(shared_data / "leg_tracker" / "negative_2.bag") as bag:
        for topic in ("/left_scan", "/rear_scan", "/right_scan"):
            scans = [m.data for m in bag.messages([topic])]
            still = _still_scans(scans)
            det = MotionDetector()
            for k, scan in enumerate(scans):
                out = det.push(scan, Pose2D())
                if out is None:
                    continue
                part = "still" if still[k - 1] else "moving"
                counts[part + " scans"] += 1
                counts[part + " motion"] += len(extract_legs(out.scan, out.moving))
                if part == "still":
                    counts["still geometric"] += len(extract_legs(out.scan))
    n = counts["still scans"]
    per_scan = counts["still motion"] / n
    print(f"\nnegative_2: {n} still scans: {per_scan:.3f} detections/scan with motion detection, "
          f"{counts['still geometric'] / n:.2f} geometric; moving robot with identity poses: "
          f"{counts['moving motion'] / counts['moving scans']:.2f}/scan over {counts['moving scans']} scans")
    assert n >= 60
    assert per_scan < 0.3
    assert counts["still geometric"] / n > 10 * per_scan  # the motion step is what removes them


def test_positive_bags_geometric_legs_near_the_labels(shared_data):
    """positive_*_extracted.bag: leg candidates (single-leg or both-leg segments) within 0.25 m of the labelled
    leg positions, with the scaled and the range-dependent count rules."""
    recall = {}
    for rule in ("scaled", "range", "paper"):
        cfg = LegConfig(count_rule=rule)
        hit = total = 0
        for i in (1, 2, 3, 4):
            with open_reader(shared_data / "leg_tracker" / f"positive_{i}_extracted.bag") as bag:
                labels = np.zeros((0, 2))
                for m in bag.messages(["/leg_cluster_positions", "/training_scan"]):
                    if m.topic == "/leg_cluster_positions":
                        labels = m.data[:, :2]
                        continue
                    assert m.data.n_beams == 768
                    centres = np.array([s.centre for s in find_segments(m.data, None, cfg) if s.kind != "other"])
                    for leg in labels:
                        total += 1
                        hit += bool(len(centres)) and np.linalg.norm(centres - leg, axis=1).min() < 0.25
        recall[rule] = hit / total
    print(f"\npositive bags, {total} labelled legs: recall within 0.25 m {recall}")
    assert total > 1000
    assert recall["scaled"] > 0.5 and recall["range"] > 0.75 and recall["range"] > recall["scaled"] + 0.1
