"""The learned leg detector: forest inference against scikit-learn, features against closed forms, the
pairing rule on ray-cast legs, the shipped recipe on held-out leg_tracker bags, and malformed input."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pytest

from fusetrack.errors import InputError
from fusetrack.laser.classifier import (
    ALL_FEATURE_NAMES,
    FEATURE_NAMES,
    JUMP_NONE_M,
    NEGATIVE_BAG,
    NEGATIVE_TOPICS,
    POSITIVE_BAGS,
    RADIUS_CAP_M,
    DetectorConfig,
    LegClassifier,
    add_train_detector_parser,
    cluster_features,
    detect_people,
    evaluate,
    find_clusters,
    fit_forest,
    leg_pairs,
    load_negative_bag,
    load_positive_bag,
    training_set,
)
from fusetrack.messages import LaserScan

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "leg_tracker"
F = {name: k for k, name in enumerate(ALL_FEATURE_NAMES)}
INC = math.radians(270.0) / 767  # the leg_tracker scanner: 768 beams over 270° [rad]


def _scan(ranges: np.ndarray, inc: float = INC, angle_min: float = -math.radians(135.0)) -> LaserScan:
    return LaserScan(0, "laser", angle_min, inc, 0.03, 11.0, np.asarray(ranges, np.float32))


def _ray_cast(circles: list[tuple[float, float, float]], n: int = 768) -> np.ndarray:
    """Ranges (n,) [m] of the leg_tracker scanner to the nearest of the circles (x, y, radius) [m]; +Inf where
    a beam hits nothing (REP 117)."""
    a = -math.radians(135.0) + INC * np.arange(n)
    u = np.column_stack([np.cos(a), np.sin(a)])
    best = np.full(n, np.inf)
    for cx, cy, rad in circles:
        b = u @ np.array([cx, cy])
        disc = b * b - (cx * cx + cy * cy - rad * rad)
        t = b - np.sqrt(np.where(disc >= 0, disc, np.nan))
        best = np.where((disc >= 0) & (t > 0) & (t < best), t, best)
    return best


# ----------------------------------------------------------------------------------------- forest
def test_numpy_forest_equals_sklearn_predict_proba() -> None:
    from sklearn.ensemble import RandomForestClassifier

    rng = np.random.default_rng(7)
    x = rng.normal(size=(600, len(FEATURE_NAMES))) * rng.uniform(0.01, 5.0, len(FEATURE_NAMES))
    y = (x[:, 0] + 0.5 * x[:, 5] ** 2 - x[:, 8] + rng.normal(scale=0.5, size=600) > 0.3).astype(int)
    forest = RandomForestClassifier(n_estimators=7, max_depth=6, class_weight="balanced_subsample", random_state=3)
    forest.fit(x, y)
    clf = LegClassifier.from_sklearn(forest, {"feature_names": list(FEATURE_NAMES)})
    test = rng.normal(size=(300, len(FEATURE_NAMES))) * 3.0
    np.testing.assert_allclose(clf.predict_proba(test), forest.predict_proba(test)[:, 1], rtol=0, atol=1e-12)
    # Rows equal to a split threshold go the same way as scikit-learn's (float32 features, <=).
    on_split = np.tile(test[:1], (len(FEATURE_NAMES), 1))
    tree = forest.estimators_[0].tree_
    on_split[np.arange(len(FEATURE_NAMES)), tree.feature[0]] = tree.threshold[0]
    np.testing.assert_allclose(clf.predict_proba(on_split), forest.predict_proba(on_split)[:, 1], atol=1e-12)


def test_save_load_round_trip(tmp_path: Path) -> None:
    from sklearn.ensemble import RandomForestClassifier

    rng = np.random.default_rng(1)
    x = rng.normal(size=(200, len(FEATURE_NAMES)))
    y = (x[:, 1] > 0).astype(int)
    clf = LegClassifier.from_sklearn(RandomForestClassifier(n_estimators=3, random_state=0).fit(x, y),
                                     {"feature_names": list(FEATURE_NAMES), "seed": 0})
    back = LegClassifier.load(clf.save(tmp_path / "m.npz"))
    np.testing.assert_array_equal(back.predict_proba(x), clf.predict_proba(x))
    assert back.metadata["seed"] == 0


def test_shipped_model_is_small_and_documented() -> None:
    clf = LegClassifier.default()
    meta = clf.metadata
    assert meta["seed"] == 0 and meta["feature_names"] == list(FEATURE_NAMES)
    assert meta["command"].startswith("fusetrack train-detector")
    real = {name for name in meta["training_data"] if not name.startswith("sim:")}
    assert real == {*POSITIVE_BAGS, NEGATIVE_BAG}
    assert "--sim-seconds" in meta["command"]
    assert {"sklearn_version", "date", "held_out"} <= meta.keys()
    assert 30 <= clf.n_trees <= 50
    from fusetrack.laser.classifier import DEFAULT_MODEL_PATH

    assert DEFAULT_MODEL_PATH.stat().st_size < 1_000_000


# ----------------------------------------------------------------------------------------- features
def test_features_of_a_circular_arc() -> None:
    a, centre = 0.06, np.array([2.0, 0.3])  # a leg of radius 6 cm, 2 m away [m]
    phi = math.atan2(-centre[1], -centre[0]) + np.linspace(-1.2, 1.2, 15)  # the side facing the laser
    pts = centre + a * np.column_stack([np.cos(phi), np.sin(phi)])
    f = cluster_features(pts, all_features=True)[0]
    assert f[F["n_points"]] == 15
    assert f[F["radius"]] == pytest.approx(a, rel=1e-9)
    assert f[F["circularity"]] < 1e-20
    assert f[F["mean_curvature"]] == pytest.approx(1.0 / a, rel=1e-9)  # any three points: the same circle
    step = 2.4 / 14  # angle between consecutive points about the centre [rad]
    assert f[F["mean_angle_difference"]] == pytest.approx(step, rel=1e-9)
    assert f[F["boundary_length"]] == pytest.approx(14 * 2 * a * math.sin(step / 2), rel=1e-12)
    assert f[F["boundary_regularity"]] < 1e-9
    assert f[F["width"]] == pytest.approx(2 * a * math.sin(1.2), rel=1e-12)
    assert f[F["distance"]] == pytest.approx(np.linalg.norm(pts.mean(axis=0)), rel=1e-12)
    assert f[F["jump_prev"]] == f[F["jump_next"]] == JUMP_NONE_M


def test_features_of_a_line() -> None:
    n, length = 11, 0.5  # [points], [m]
    direction = np.array([math.cos(0.4), math.sin(0.4)])
    pts = np.array([1.0, -0.5]) + np.linspace(0, length, n)[:, None] * direction
    f = cluster_features(pts, all_features=True)[0]
    assert f[F["linearity"]] < 1e-20
    assert f[F["width"]] == pytest.approx(length, rel=1e-12)
    assert f[F["boundary_length"]] == pytest.approx(length, rel=1e-12)
    assert f[F["mean_angle_difference"]] < 1e-7
    assert f[F["mean_curvature"]] < 1e-6
    assert f[F["radius"]] == RADIUS_CAP_M
    h = length / (n - 1)
    assert f[F["std"]] == pytest.approx(h * math.sqrt(n * (n + 1) / 12), rel=1e-12)  # n-1 normalised
    assert f[F["median_deviation"]] == pytest.approx(h * 2 * sum(range(1, 6)) / n, rel=1e-12)


def test_jump_distances_and_cluster_split() -> None:
    pts = np.array([[1.0, 0.0], [1.0, 0.01], [1.0, 0.02], [1.5, 0.1], [1.5, 0.11], [1.5, 0.12]])
    f = cluster_features(pts, np.array([0, 3]), np.array([3, 6]), all_features=True)
    jump = math.hypot(0.5, 0.08)
    assert f[0, F["jump_next"]] == pytest.approx(jump) and f[1, F["jump_prev"]] == pytest.approx(jump)
    assert f[0, F["jump_prev"]] == JUMP_NONE_M


def test_clusters_of_a_ray_cast_scan() -> None:
    ranges = _ray_cast([(2.0, 0.0, 0.06), (2.0, 0.5, 0.06), (-0.5, -1.5, 0.3)])
    ranges[:5] = 0.05  # the robot's own body, nearer than min_range_m
    cl = find_clusters(_scan(ranges))
    assert len(cl) == 3
    np.testing.assert_array_less(np.hypot(*cl.points.T), 11.0)
    assert np.all(np.hypot(*cl.points.T) >= DetectorConfig().min_range_m)


# ----------------------------------------------------------------------------------------- pairing
def _stump(feature: str, split: float, p_left: float, p_right: float) -> LegClassifier:
    """One tree: probability p_left when ``feature <= split``, else p_right."""
    return LegClassifier(np.array([0, 3]), np.array([1, -1, -1]), np.array([2, -1, -1]),
                         np.array([F[feature], -2, -2]), np.array([split, -2.0, -2.0]),
                         np.array([0.0, p_left, p_right]))


def test_pairing_rule_on_ray_cast_legs() -> None:
    leg = _stump("width", 0.3, 0.8, 0.0)  # anything up to 30 cm wide is a leg (p 0.8)
    cfg = DetectorConfig(threshold=0.5, single_threshold=0.7)
    two = _scan(_ray_cast([(2.0, 0.15, 0.06), (2.0, -0.15, 0.06)]))
    (person,) = detect_people(two, leg, config=cfg)
    assert person.kind == "learned-pair" and person.score == pytest.approx(0.8)
    cog = person.points.mean(axis=0)
    assert person.z == pytest.approx([math.hypot(*cog), math.atan2(cog[1], cog[0])])
    assert abs(person.z[1]) < 0.01 and 1.9 < person.z[0] < 2.0  # the near sides of the legs
    # the person's position noise: sigma_person_m in range and across, the bearing's at the detection's range
    s, r = cfg.sigma_person_m, person.z[0]
    np.testing.assert_allclose(person.covariance, np.diag([s**2, math.atan2(s, r) ** 2]))
    points_only = detect_people(two, leg, config=cfg.model_copy(update={"sigma_person_m": None}))[0]
    point_noise = np.diag([cfg.legs.sigma_range_m**2, cfg.legs.sigma_bearing_rad**2])
    np.testing.assert_allclose(points_only.covariance, point_noise)

    far_apart = _scan(_ray_cast([(2.0, 0.5, 0.06), (2.0, -0.5, 0.06)]))  # 1 m apart: two lone legs
    assert [d.kind for d in detect_people(far_apart, leg, config=cfg)] == ["learned-single"] * 2
    assert detect_people(far_apart, leg, config=cfg.model_copy(update={"single_threshold": 0.9})) == []

    together = _scan(_ray_cast([(2.0, 0.07, 0.08), (2.0, -0.07, 0.08)]))  # touching legs: one wide cluster
    (both,) = detect_people(together, leg, config=cfg)
    assert both.kind == "learned-both" and len(find_clusters(together)) == 1


def test_pairing_of_two_people_walking_abreast() -> None:
    """Two people 0.55 m apart, side by side at 2 m, each with legs 0.25 m apart; the inner legs (nearer each other,
    0.3 m) are the more probable. By probability the inner legs make one person between the two and the outer
    legs are left alone; ``pairing="nearest"`` pairs each person's own legs (each the other's nearest leg)."""
    wide_leg = _stump("n_points", 8, 0.8, 0.95)  # the inner legs (10 points each) p 0.95, the outer (6) 0.8
    legs = [(2.0, 0.4, 0.04), (2.0, 0.15, 0.06), (2.0, -0.15, 0.06), (2.0, -0.4, 0.04)]  # A outer, inner; B
    scan = _scan(_ray_cast(legs))
    cfg = DetectorConfig(threshold=0.5, single_threshold=0.7)
    by_probability = detect_people(scan, wide_leg, config=cfg)
    assert [d.kind for d in by_probability] == ["learned-pair", "learned-single", "learned-single"]
    assert abs(by_probability[0].z[1]) < 0.02  # between the two people, on neither
    nearest = detect_people(scan, wide_leg, config=cfg.model_copy(update={"pairing": "nearest"}))
    assert [d.kind for d in nearest] == ["learned-pair"] * 2
    across = sorted(float(d.z[0] * math.sin(d.z[1])) for d in nearest)  # each person's lateral offset [m]
    # each between its own person's legs (|y| 0.15-0.4 m: the COG of the points, the inner leg's 10 and the outer's 6)
    assert across[0] < -0.15 and across[0] > -0.4 and 0.15 < across[1] < 0.4


def test_leg_pairs_by_each_order() -> None:
    """``leg_pairs`` on hand-made centres: within the gap bounds, each leg once, in the order of the rule."""
    centres = np.array([[0.0, 0.0], [0.0, 0.2], [0.0, 0.55], [0.0, 0.75], [0.0, 3.0]])
    prob = np.array([0.6, 0.9, 0.9, 0.6, 0.9])
    cfg = DetectorConfig()  # pairs 0.1-0.6 m apart
    assert leg_pairs(centres, prob, cfg) == [(1, 2)]  # 0.35 m, product 0.81; 0 and 3 are 0.75 m apart
    nearest = cfg.model_copy(update={"pairing": "nearest"})
    assert sorted(leg_pairs(centres, prob, nearest)) == [(0, 1), (2, 3)]
    # the legs alike in probability: ties go nearest first, and both rules agree
    even = np.full(5, 0.9)
    assert sorted(leg_pairs(centres, even, cfg)) == sorted(leg_pairs(centres, even, nearest)) == [(0, 1), (2, 3)]
    assert leg_pairs(np.zeros((0, 2)), np.zeros(0), nearest) == [] == leg_pairs(centres[:1], prob[:1], nearest)


# ----------------------------------------------------------------------------------------- real data
@pytest.fixture(scope="module")
def held_out_fold() -> tuple:
    """The shipped recipe's real-bag part (the simulated runs left out, for time) trained without positive_4
    and /right_scan, and those two held out."""
    if not DATA.is_dir():
        pytest.skip(f"leg_tracker bags not found at {DATA}")
    pos = [load_positive_bag(DATA / b) for b in POSITIVE_BAGS]
    neg = load_negative_bag(DATA / NEGATIVE_BAG, NEGATIVE_TOPICS)
    meta = LegClassifier.default().metadata
    x, y = training_set(pos[:3], [neg["/left_scan"], neg["/rear_scan"]], meta["match_radius_m"], meta["far_radius_m"])
    clf = fit_forest(x, y, seed=meta["seed"], n_trees=meta["n_trees"], max_depth=meta["max_depth"],
                     min_samples_leaf=meta["min_samples_leaf"])
    return clf, pos[3], neg["/right_scan"]


def test_held_out_bags_learned_beats_range_rule(held_out_fold: tuple) -> None:
    clf, pos, neg = held_out_fold
    fig = evaluate(clf, [pos], [neg]).figures(DetectorConfig().threshold)
    # Measured (seed 0, 12 features): learned 0.870 recall, 4.45 false/scan; range rule 0.737, 10.31.
    assert fig["learned_recall"] > fig["range_recall"]
    assert fig["learned_false_per_scan"] <= fig["range_false_per_scan"]
    assert fig["learned_recall"] >= 0.85
    assert fig["learned_false_per_scan"] <= 4.7


# ----------------------------------------------------------------------------------------- bad input
def test_degenerate_scans_give_no_people_or_input_error() -> None:
    clf = LegClassifier.default()
    assert detect_people(_scan(np.zeros(0)), clf) == []
    assert detect_people(_scan(np.full(768, np.nan)), clf) == []
    ten = detect_people(_scan(np.full(10, 1.0), inc=0.01), clf)  # one 10-point cluster, 9 cm wide
    assert all(d.kind.startswith("learned-") for d in ten)
    with pytest.raises(InputError, match="angle_increment"):
        detect_people(_scan(np.ones(20), inc=0.0), clf)
    with pytest.raises(InputError, match="features of shape"):
        clf.predict_proba(np.zeros((3, 5)))
    with pytest.raises(InputError, match="3 or more points"):
        cluster_features(np.zeros((2, 2)))


def test_missing_or_corrupt_model_names_the_file(tmp_path: Path) -> None:
    missing = tmp_path / "none.npz"
    with pytest.raises(InputError, match="none.npz"):
        LegClassifier.load(missing)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip file at all")
    with pytest.raises(InputError, match="garbage.npz"):
        LegClassifier.load(garbage)
    from fusetrack.laser.classifier import DEFAULT_MODEL_PATH

    cut = tmp_path / "cut.npz"
    cut.write_bytes(DEFAULT_MODEL_PATH.read_bytes()[:20_000])
    with pytest.raises(InputError, match="cut.npz"):
        LegClassifier.load(cut)
    partial = tmp_path / "partial.npz"
    np.savez(partial, node_offset=np.array([0, 1]))
    with pytest.raises(InputError, match="partial.npz"):
        LegClassifier.load(partial)
    looping = tmp_path / "looping.npz"
    np.savez(looping, node_offset=np.array([0, 2]), children_left=np.array([1, 0]), children_right=np.array([1, 0]),
             feature=np.array([0, 0]), threshold=np.zeros(2), leaf_probability=np.zeros(2))
    with pytest.raises(InputError, match="looping.npz"):
        LegClassifier.load(looping)


def test_train_detector_missing_data_names_the_path(tmp_path: Path) -> None:
    parser = argparse.ArgumentParser()
    add_train_detector_parser(parser.add_subparsers())
    args = parser.parse_args(["train-detector", "--data", str(tmp_path / "nowhere"), "--out", str(tmp_path / "m.npz")])
    with pytest.raises(InputError, match="nowhere"):
        args.func(args)
    (tmp_path / "partial").mkdir()
    args = parser.parse_args(["train-detector", "--data", str(tmp_path / "partial"), "--out", str(tmp_path / "m.npz")])
    with pytest.raises(InputError, match="positive_1_extracted.bag"):
        args.func(args)


def test_compiled_clusters_equal_the_numpy_reference():
    """The compiled cluster pass gives the numpy path's points, beams, cluster bounds and centres, bit for bit:
    rooms of walls with leg-sized blobs, gaps of no return (NaN, ±Inf, 0 m), returns nearer than the robot's
    body and beyond the search range."""
    rng = np.random.default_rng(5)
    n_clusters = 0
    for _ in range(60):
        r = np.full(1081, 4.0) + np.cumsum(rng.normal(0.0, 0.02, 1081))
        for c in rng.integers(0, 1081, 6):
            r[c : c + rng.integers(3, 12)] = rng.uniform(0.3, 6.0)
        bad = rng.random(1081)
        r[bad < 0.05] = np.nan
        r[(bad > 0.05) & (bad < 0.08)] = np.inf
        r[(bad > 0.08) & (bad < 0.10)] = 0.0
        r[(bad > 0.10) & (bad < 0.11)] = 0.05
        r[(bad > 0.11) & (bad < 0.12)] = 14.0
        scan = _scan(r.astype(np.float32))
        a, b = find_clusters(scan), find_clusters(scan, compiled=False)
        for x, y in ((a.points, b.points), (a.beams, b.beams), (a.starts, b.starts), (a.ends, b.ends),
                     (a.centres, b.centres)):
            assert x.dtype == y.dtype and np.array_equal(x, y)
        n_clusters += len(b)
    assert n_clusters > 300
