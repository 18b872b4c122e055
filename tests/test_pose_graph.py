"""Pose graphs (fusetrack.laser.pose_graph) against g2o and closed forms, and loop closure (fusetrack.laser.
loop_closure, ``fusetrack map``) against GMapping's poses of the Intel lab."""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from fusetrack.errors import InputError
from fusetrack.geometry.se2 import Pose2D
from fusetrack.laser.mapping import in_first_frame
from fusetrack.laser.pose_graph import PoseGraph, optimise, read_g2o, write_g2o

#: g2o 2.3.0's own optimum of L. Carlone's MIT graph (tests/data/reference/PROVENANCE.md).
G2O_OPTIMUM = Path(__file__).resolve().parent / "data" / "reference" / "MITb_g2o_optimum.g2o"
#: g2o's χ² at those poses, as g2o printed it.
G2O_CHI2 = 526.3310382878645


def _ring(n: int = 40, radius: float = 5.0) -> np.ndarray:
    """n poses (n, 3) on a circle, each heading along it."""
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return np.column_stack([radius * np.cos(a), radius * np.sin(a), np.mod(a + math.pi / 2 + math.pi, 2 * math.pi)
                            - math.pi])


def _edge(truth: np.ndarray, i: int, j: int, info: np.ndarray, robust: bool = False):  # noqa: ANN202
    return (i, j, Pose2D(*truth[i]).between(Pose2D(*truth[j])).as_array(), info, robust)


def test_g2o_optimum_of_the_mit_graph_is_ours():
    """g2o's optimum of the MIT graph: our χ² there is g2o's to 12 digits (the same edge error t2v(Z⁻¹ X_i⁻¹ X_j)
    and information), and our optimiser, started there, stays (a stationary point of the same cost)."""
    graph = read_g2o(G2O_OPTIMUM)
    assert len(graph.poses) == 808 and len(graph.first) == 827 and graph.fixed == 0
    assert graph.chi2().sum() == pytest.approx(G2O_CHI2, rel=1e-12)
    result = optimise(graph)
    assert result.chi2_after <= G2O_CHI2 * (1 + 1e-12)
    assert np.abs(result.poses - graph.poses).max() < 1e-6


def test_the_mit_graph_from_its_initial_poses(shared_data):
    """From the file's own (odometry) poses the MIT graph has local minima: g2o's Levenberg-Marquardt reaches χ²
    526.3 in 500 iterations, GTSAM's 770 (its own error chart). Ours must at least reach one of them."""
    graph = read_g2o(shared_data / "pose_graphs" / "input_MITb_g2o.g2o")
    assert graph.chi2().sum() == pytest.approx(4414181662.524597, rel=1e-9)  # g2o's initial χ²
    result = optimise(graph)
    assert result.converged and result.chi2_after < 1000.0


def test_noise_free_graph_is_solved_exactly():
    """Exact relative poses around a ring plus two loop edges, from poses perturbed by up to 0.5 m and 0.3 rad:
    the optimum is the truth (node 0 held) and χ² is 0."""
    truth = _ring()
    info = np.diag([100.0, 100.0, 400.0])
    edges = [_edge(truth, k, (k + 1) % len(truth), info) for k in range(len(truth))] + [
        _edge(truth, 0, 20, info), _edge(truth, 10, 30, info)]
    rng = np.random.default_rng(7)
    start = truth + np.column_stack([rng.uniform(-0.5, 0.5, (len(truth), 2)), rng.uniform(-0.3, 0.3, len(truth))])
    start[0] = truth[0]
    result = optimise(PoseGraph.build(start, edges))
    assert result.converged and result.chi2_after < 1e-12
    d = result.poses - truth
    d[:, 2] = np.mod(d[:, 2] + math.pi, 2 * math.pi) - math.pi
    assert np.abs(d).max() < 1e-7


def test_a_false_loop_is_down_weighted_not_obeyed():
    """A ring with its true edges and one false loop edge claiming nodes 0 and 20 (10 m apart) coincide. Marked
    robust (Cauchy), it ends with a weight of 1.3e-4 and the poses stay within 0.11 m of the truth (a Cauchy
    kernel's pull falls as 1/e, it does not vanish; the ring's edges are σ 0.1 m); as a plain edge it drags them
    11.9 m off (measured)."""
    truth = _ring()
    info = np.diag([100.0, 100.0, 400.0])
    edges = [_edge(truth, k, (k + 1) % len(truth), info) for k in range(len(truth))]
    false = (0, 20, np.zeros(3), np.diag([400.0, 400.0, 3300.0]))
    robust = optimise(PoseGraph.build(truth, [*edges, (*false, True)]))
    plain = optimise(PoseGraph.build(truth, [*edges, (*false, False)]))
    assert robust.weights[-1] < 2e-4
    assert np.hypot(*(robust.poses[:, :2] - truth[:, :2]).T).max() < 0.15
    assert np.hypot(*(plain.poses[:, :2] - truth[:, :2]).T).max() > 5.0


def test_g2o_round_trip(tmp_path):
    """write_g2o writes what read_g2o reads back to the bit (ids, poses, edges, information, FIX)."""
    graph = read_g2o(G2O_OPTIMUM)
    moved = dataclasses.replace(graph, fixed=3)
    again = read_g2o(write_g2o(moved, tmp_path / "g.g2o"))
    assert again.fixed == 3
    for name in ("poses", "first", "second", "measurement", "information", "ids"):
        assert np.array_equal(getattr(again, name), getattr(graph, name)), name


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0\n", ":2: expected 4 values, got 3"),
        ("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 7 1 0 0 1 0 0 1 0 1\n", ":2: edge 0 -> 7 names a vertex that is not defined"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 0 1 0 0\n", ":2: vertex 0 defined twice"),
        ("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\n", ":1: record 'VERTEX_SE3:QUAT' is not a 2D pose-graph record"),
        ("VERTEX_SE2 0 0 0 zero\n", ":1: could not convert string to float"),
        ("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 0 1 0 0 1 0 0 1 0 1\n", "an edge joins a node to itself"),
        ("VERTEX_SE2 0 0 0 nan\n", "a pose is not finite"),
        ("# nothing\n", "no VERTEX_SE2 records"),
        ("VERTEX_SE2 0 0 0 0\nFIX 4\n", ":2: FIX 4 names a vertex that is not defined"),
    ],
)
def test_bad_g2o_files_are_named(tmp_path, text, message):
    path = tmp_path / "bad.g2o"
    path.write_text(text)
    with pytest.raises(InputError, match=None) as err:
        read_g2o(path)
    assert str(path) in str(err.value) and message in str(err.value)


def _gmapping_poses(log: Path) -> np.ndarray:
    from fusetrack.io import open_reader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the corrected log's pose echoes, counted by the reader's own tests
        with open_reader(log) as reader:
            return np.array([m.data.pose.as_array() for m in reader.messages(["/carmen/laser_pose"])])


def _aligned_ate(estimate: np.ndarray, reference: np.ndarray) -> float:
    """RMS position error [m] after the rigid 2D alignment that minimises it (Umeyama, no scale)."""
    e, r = estimate[:, :2] - estimate[:, :2].mean(0), reference[:, :2] - reference[:, :2].mean(0)
    u, _, vt = np.linalg.svd(e.T @ r)
    d = np.diag([1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    rotation = vt.T @ d @ u.T
    return float(np.sqrt(np.mean(np.sum((e @ rotation.T - r) ** 2, axis=1))))


@pytest.mark.slow
def test_loop_closure_of_the_intel_lab_against_gmapping(shared_data, tmp_path):
    """``fusetrack map`` on the Intel lab's corrected log (910 scans, 499 m of loops), scored against GMapping's
    poses (themselves ~5-7 cm off, Kümmerle et al.): the keyframe chain alone drifts to 1.78 m ATE (walls
    doubled); with its loops closed, 0.20 m measured. The chain is the same up to the first loop."""
    from fusetrack.map_log import map_log

    log = shared_data / "carmen" / "intel-corrected.log.gz"
    reference = in_first_frame(_gmapping_poses(log))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        closed = map_log(log, tmp_path / "closed")
    from fusetrack.config import default_config

    plain_config = default_config("paper")
    plain_config = plain_config.model_copy(
        update={"loop_closure": plain_config.loop_closure.model_copy(update={"enabled": False})})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        map_log(log, tmp_path / "chain", config=plain_config)
    assert closed["loop_closure"]["loops"] >= 30 and closed["loop_closure"]["converged"]

    def trajectory(folder: str) -> np.ndarray:
        rows = np.loadtxt(tmp_path / folder / "trajectory.tum", comments="#")
        return in_first_frame(np.column_stack([rows[:, 1], rows[:, 2], 2.0 * np.arctan2(rows[:, 6], rows[:, 7])]))

    chain, loops = trajectory("chain"), trajectory("closed")
    assert len(chain) == len(loops) == len(reference)
    assert _aligned_ate(chain, reference) > 1.0  # the drift that loop closure is for
    assert _aligned_ate(loops, reference) < 0.3


@pytest.mark.slow
def test_loop_closure_on_the_simulator_against_its_truth():
    """Four minutes of the simulated two-rooms run (seed 0, 45 m of path through the two rooms, again and again):
    the keyframes' loops closed, every scan's pose against the simulator's true laser pose. Measured: ATE 2.17 cm
    for the chain, 0.80 cm closed, with 53 loops and none down-weighted (no false loop in a world with walls and
    clutter only)."""
    from fusetrack.config import default_config
    from fusetrack.laser.frontend import run_laser_frontend
    from fusetrack.laser.loop_closure import KeyframeLog, close_loops
    from fusetrack.laser.mapping import ate_rmse
    from fusetrack.sim.reader import SimulationReader
    from fusetrack.sim.truth import simulate_truth

    duration = 240.0
    reader = SimulationReader("two-rooms", seed=0, duration_s=duration, with_camera=False)
    root = default_config("paper")
    log, stamps = KeyframeLog(), []
    for step in run_laser_frontend(reader, "/scan", "/odom", scan_config=root.scan_matching, map_config=root.map,
                                   motion_config=root.motion, leg_config=root.legs, detector="paper"):
        loc = step.localisation
        log.add(step.scan, loc.pose, loc.used, loc.keyframe, ~step.moving_mask if step.motion_known else None)
        stamps.append(step.stamp_ns)
    result = close_loops(log, root.loop_closure, root.scan_matching)
    truth = simulate_truth("two-rooms", 0, duration, 1.0 / reader.config.laser.rate_hz)
    true_poses = in_first_frame(truth.laser_pose[np.searchsorted(truth.stamps_ns, stamps)])
    chain = ate_rmse(in_first_frame(np.array(log.scan_poses)), true_poses)
    closed = ate_rmse(in_first_frame(result.scan_poses), true_poses)
    assert result.loops >= 20 and result.loops_down_weighted == 0 and result.converged
    assert closed < 0.6 * chain
    assert closed < 0.012
