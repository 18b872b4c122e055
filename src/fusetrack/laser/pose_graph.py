"""2D pose graphs: g2o files, and their least-squares optimum (the back end of loop closure).

A graph holds n poses ``[x, y, theta]`` [m, m, rad] in one world frame and m relative-pose edges, each the
measured pose of node ``second`` in the frame of node ``first`` with its 3 × 3 information matrix (inverse
covariance over ``[x, y, theta]``), as g2o's ``EDGE_SE2`` (Kümmerle et al., "g2o: A General Framework for Graph
Optimization", ICRA 2011). An edge's error is g2o's ``t2v(Z⁻¹ (X_i⁻¹ X_j))``: the measured relative pose Z against
the one the poses give, in Z's frame, its angle wrapped to (−π, π].

:func:`optimise` minimises Σ w_e e_eᵀ Ω_e e_e over every pose but the fixed one (node 0: the graph's frame),
by Levenberg-Marquardt (g2o's: damping λ I, Nielsen's λ update) on the sparse normal equations (analytic
Jacobians, SuperLU).
Edges marked ``robust`` (loop closures, which may be false) are weighted by the Cauchy kernel
w = 1 / (1 + χ²_e / c²), re-evaluated at every iteration (iteratively reweighted least squares), so that one
wrong loop cannot bend the whole graph; the others keep weight 1. Why not ``scipy.optimize.least_squares``: its
sparse trust-region solver (LSMR) needed 7000 function evaluations and 265 s on the Intel log's 890-node graph;
a direct sparse solve converges in tens of iterations and about a second. Why not GTSAM: its ``BetweenFactor``
error is the SE(2) log map, another cost than g2o's on g2o files (docs/scan_matching.md). Checked against g2o
itself on the MIT pose graph of ``../shared/data/pose_graphs`` (tests/test_pose_graph.py): the same χ² at g2o's
optimum to 12 digits, and that optimum a fixed point here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fusetrack.errors import InputError
from fusetrack.geometry.se2 import wrap_angle


@dataclass(frozen=True)
class PoseGraph:
    """Poses (n, 3) ``[x, y, theta]`` [m, m, rad] in the world frame; edges: ``first``, ``second`` (m,) node
    indices, ``measurement`` (m, 3) the pose of ``second`` in ``first``'s frame [m, m, rad], ``information``
    (m, 3, 3) its inverse covariance [1/m², 1/(m rad), 1/rad²], ``robust`` (m,) bool (Cauchy-weighted: loop
    closures). ``ids`` (n,) the nodes' ids as a file names them (0..n−1 when built in memory); ``fixed`` the node
    that holds the graph's frame (a file's ``FIX``; else node 0)."""

    poses: NDArray[np.float64]
    first: NDArray[np.int64]
    second: NDArray[np.int64]
    measurement: NDArray[np.float64]
    information: NDArray[np.float64]
    robust: NDArray[np.bool_]
    ids: NDArray[np.int64]
    fixed: int = 0

    @classmethod
    def build(
        cls,
        poses: NDArray[np.float64],
        edges: list[tuple[int, int, NDArray[np.float64], NDArray[np.float64], bool]],
        what: str = "pose graph",
    ) -> PoseGraph:
        """A graph from poses (n, 3) and edges ``(first, second, measurement (3,), information (3, 3), robust)``;
        raises :class:`InputError` (naming ``what``) for an edge naming a node that is not there or a non-finite
        value."""
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        m = len(edges)
        graph = cls(
            poses=p.copy(),
            first=np.array([e[0] for e in edges], dtype=np.int64).reshape(m),
            second=np.array([e[1] for e in edges], dtype=np.int64).reshape(m),
            measurement=np.array([e[2] for e in edges], dtype=np.float64).reshape(m, 3),
            information=np.array([e[3] for e in edges], dtype=np.float64).reshape(m, 3, 3),
            robust=np.array([e[4] for e in edges], dtype=bool).reshape(m),
            ids=np.arange(len(p), dtype=np.int64),
        )
        graph.check(what)
        return graph

    def check(self, what: str) -> None:
        """Raise :class:`InputError` naming ``what`` if an edge names a missing node, joins a node to itself, or a
        pose, measurement or information matrix is not finite."""
        n = len(self.poses)
        if not np.isfinite(self.poses).all():
            raise InputError(f"{what}: a pose is not finite")
        if len(self.first) and (min(self.first.min(), self.second.min()) < 0
                                or max(self.first.max(), self.second.max()) >= n):
            raise InputError(f"{what}: an edge names a node that is not in the graph ({n} nodes)")
        if np.any(self.first == self.second):
            raise InputError(f"{what}: an edge joins a node to itself")
        if not (np.isfinite(self.measurement).all() and np.isfinite(self.information).all()):
            raise InputError(f"{what}: an edge's measurement or information is not finite")

    def errors(self, poses: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Each edge's error (m, 3) ``t2v(Z⁻¹ (X_i⁻¹ X_j))`` [m, m, rad] at ``poses`` (n, 3) (the graph's own when
        None)."""
        return _errors(self, self.poses if poses is None else poses)[0]

    def chi2(self, poses: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Each edge's e_eᵀ Ω_e e_e (m,) at ``poses`` (the graph's own when None); g2o's and GTSAM's graph error
        is half their sum."""
        e = self.errors(poses)
        return np.einsum("mi,mij,mj->m", e, self.information, e)


#: Refused Levenberg-Marquardt steps in a row before the optimum is taken as reached (g2o's maxTrialsAfterFailure).
_MAX_REFUSED_STEPS = 10


@dataclass(frozen=True)
class OptimisedGraph:
    """:func:`optimise`'s result: ``poses`` (n, 3) [m, m, rad]; ``weights`` (m,) the robust kernel's final edge
    weights (1 for non-robust edges); ``chi2_before`` / ``chi2_after`` the weighted Σ w χ² at the start and the
    end; ``iterations``; ``converged``: the last step changed the cost by less than the tolerance."""

    poses: NDArray[np.float64]
    weights: NDArray[np.float64]
    chi2_before: float
    chi2_after: float
    iterations: int
    converged: bool


def _errors(graph: PoseGraph, poses: NDArray[np.float64]) -> tuple[NDArray[np.float64], tuple]:
    """Edge errors (m, 3) and the terms their Jacobians reuse."""
    pi, pj = poses[graph.first], poses[graph.second]
    z = graph.measurement
    c, s = np.cos(pi[:, 2]), np.sin(pi[:, 2])
    dx, dy = pj[:, 0] - pi[:, 0], pj[:, 1] - pi[:, 1]
    lx, ly = c * dx + s * dy, -s * dx + c * dy  # X_j's position in X_i's frame
    cz, sz = np.cos(z[:, 2]), np.sin(z[:, 2])
    ex = cz * (lx - z[:, 0]) + sz * (ly - z[:, 1])
    ey = -sz * (lx - z[:, 0]) + cz * (ly - z[:, 1])
    et = np.asarray(wrap_angle(pj[:, 2] - pi[:, 2] - z[:, 2]))
    return np.column_stack([ex, ey, et]), (c, s, dx, dy, cz, sz)


def _jacobian_blocks(graph: PoseGraph, poses: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """Errors (m, 3) and their Jacobians (m, 3, 3) with respect to X_i and X_j.

    e_xy = R_zᵀ R_iᵀ (t_j − t_i) − R_zᵀ t_z, e_θ = θ_j − θ_i − θ_z: ∂e_xy/∂t_i = −R_zᵀ R_iᵀ, ∂e_xy/∂t_j = R_zᵀ R_iᵀ,
    ∂e_xy/∂θ_i = R_zᵀ (dR_iᵀ/dθ) (t_j − t_i), ∂e_θ/∂θ_i = −1, ∂e_θ/∂θ_j = 1."""
    e, (c, s, dx, dy, cz, sz) = _errors(graph, poses)
    m = len(e)
    rz_t = np.empty((m, 2, 2))
    rz_t[:, 0, 0], rz_t[:, 0, 1], rz_t[:, 1, 0], rz_t[:, 1, 1] = cz, sz, -sz, cz
    ri_t = np.empty((m, 2, 2))
    ri_t[:, 0, 0], ri_t[:, 0, 1], ri_t[:, 1, 0], ri_t[:, 1, 1] = c, s, -s, c
    d_ri_t = np.empty((m, 2, 2))
    d_ri_t[:, 0, 0], d_ri_t[:, 0, 1], d_ri_t[:, 1, 0], d_ri_t[:, 1, 1] = -s, c, -c, -s
    rot = rz_t @ ri_t
    ji, jj = np.zeros((m, 3, 3)), np.zeros((m, 3, 3))
    ji[:, :2, :2], jj[:, :2, :2] = -rot, rot
    ji[:, :2, 2] = np.einsum("mij,mj->mi", rz_t @ d_ri_t, np.column_stack([dx, dy]))
    ji[:, 2, 2], jj[:, 2, 2] = -1.0, 1.0
    return e, ji, jj


def _normal_equations(graph: PoseGraph, poses: NDArray[np.float64], weights: NDArray[np.float64],
                      fixed: int) -> tuple[object, NDArray[np.float64]]:
    """H = Jᵀ W Ω J (sparse, 3n × 3n with the fixed node's rows and columns left out) and g = Jᵀ W Ω e at
    ``poses``."""
    from scipy.sparse import coo_matrix

    e, ji, jj = _jacobian_blocks(graph, poses)
    omega = graph.information * weights[:, None, None]
    n = len(poses)
    blocks = {(0, 0): (ji, ji), (0, 1): (ji, jj), (1, 0): (jj, ji), (1, 1): (jj, jj)}
    nodes = (graph.first, graph.second)
    rows, cols, vals = [], [], []
    offsets = np.arange(3)
    for (a, b), (ja, jb) in blocks.items():
        h = np.swapaxes(ja, 1, 2) @ omega @ jb  # (m, 3, 3)
        r = nodes[a][:, None, None] * 3 + offsets[None, :, None]
        c = nodes[b][:, None, None] * 3 + offsets[None, None, :]
        rows.append(np.broadcast_to(r, h.shape).ravel())
        cols.append(np.broadcast_to(c, h.shape).ravel())
        vals.append(h.ravel())
    g = np.zeros(3 * n)
    oe = np.einsum("mij,mj->mi", omega, e)
    np.add.at(g, (graph.first[:, None] * 3 + offsets).ravel(), np.einsum("mji,mj->mi", ji, oe).ravel())
    np.add.at(g, (graph.second[:, None] * 3 + offsets).ravel(), np.einsum("mji,mj->mi", jj, oe).ravel())
    h = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(3 * n, 3 * n))
    keep = np.ones(3 * n, dtype=bool)
    keep[3 * fixed : 3 * fixed + 3] = False
    h = h.tocsr()[keep][:, keep]
    return h, g[keep]


def _robust_weights(graph: PoseGraph, poses: NDArray[np.float64], kernel_chi2: float) -> NDArray[np.float64]:
    """Cauchy weights 1 / (1 + χ²/c²) of the robust edges at ``poses``; 1 for the others."""
    w = np.ones(len(graph.first))
    if graph.robust.any():
        chi2 = graph.chi2(poses)
        w[graph.robust] = 1.0 / (1.0 + chi2[graph.robust] / kernel_chi2)
    return w


def _weighted_cost(graph: PoseGraph, poses: NDArray[np.float64], kernel_chi2: float) -> float:
    """The robust cost: χ² for plain edges, c² log(1 + χ²/c²) for robust ones (whose IRLS weights are Cauchy)."""
    chi2 = graph.chi2(poses)
    robust = graph.robust
    return float(chi2[~robust].sum() + (kernel_chi2 * np.log1p(chi2[robust] / kernel_chi2)).sum())


def optimise(
    graph: PoseGraph,
    *,
    fixed: int | None = None,
    kernel_chi2: float = 9.0,
    max_iterations: int = 100,
    tolerance: float = 1e-9,
) -> OptimisedGraph:
    """The poses minimising the graph's robust cost, node ``fixed`` (the graph's own when None) held where it is
    (module docstring).

    ``kernel_chi2``: the Cauchy kernel's c² in χ² units (9: a loop closure 3σ off keeps half its weight);
    ``tolerance``: stop when an accepted step lowers the cost by less than this fraction. Raises
    :class:`InputError` for a bad graph or ``fixed`` node."""
    from scipy.sparse import identity
    from scipy.sparse.linalg import splu

    graph.check("pose graph")
    n = len(graph.poses)
    fixed = graph.fixed if fixed is None else fixed
    if not 0 <= fixed < n:
        raise InputError(f"pose graph: fixed node {fixed} is not one of its {n} nodes")
    poses = graph.poses.copy()
    keep = np.ones(3 * n, dtype=bool)
    keep[3 * fixed : 3 * fixed + 3] = False
    cost = _weighted_cost(graph, poses, kernel_chi2)
    before = cost
    # g2o's Levenberg-Marquardt: λ from 1e-5 × the largest diagonal of H, damping λ I, and Nielsen's update
    # (Madsen, Nielsen, Tingleff, "Methods for non-linear least squares problems", 2004, §3.2): after a step with
    # gain ratio ρ, λ × max(1/3, 1 − (2ρ − 1)³); after a refused one, λ × ν, ν doubling. λ × 10 / ÷ 10 and λ diag H
    # stalled on the MIT graph (chi² 771 and 2047 where g2o reaches 526)
    lam, nu, iterations, converged = None, 2.0, 0, False
    if len(graph.first) == 0 or n == 1:
        return OptimisedGraph(poses, np.ones(len(graph.first)), before, before, 0, True)
    eye = identity(3 * n - 3, format="csr")
    while iterations < max_iterations:
        iterations += 1
        weights = _robust_weights(graph, poses, kernel_chi2)
        h, g = _normal_equations(graph, poses, weights, fixed)
        if lam is None:
            lam = 1e-5 * float(h.diagonal().max())
        accepted = False
        for _ in range(_MAX_REFUSED_STEPS):
            try:
                step = -splu((h + lam * eye).tocsc()).solve(g)
            except RuntimeError:  # singular: a node without edges; more damping makes it solvable
                lam, nu = lam * nu, nu * 2.0
                continue
            trial = poses.copy()
            trial.reshape(-1)[keep] += step
            trial[:, 2] = wrap_angle(trial[:, 2])
            trial_cost = _weighted_cost(graph, trial, kernel_chi2)
            predicted = float(step @ (lam * step - g))  # the linear model's fall of Σ w eᵀΩe
            if np.isfinite(trial_cost) and trial_cost < cost and predicted > 0.0:
                rho = (cost - trial_cost) / predicted
                lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu = 2.0
                accepted = True
                break
            lam, nu = lam * nu, nu * 2.0
        if not accepted:
            converged = True  # no step lowers the cost: a minimum to the solver's precision
            break
        change = cost - trial_cost
        poses, cost = trial, trial_cost
        if change <= tolerance * max(cost, 1e-12):
            converged = True
            break
    return OptimisedGraph(poses, _robust_weights(graph, poses, kernel_chi2), before, cost, iterations, converged)


# ---------------------------------------------------------------------------------------------------- g2o files
def read_g2o(path: str | Path) -> PoseGraph:
    """A 2D pose graph from a g2o file: ``VERTEX_SE2 id x y theta`` and ``EDGE_SE2 i j dx dy dtheta I11 I12 I13
    I22 I23 I33`` (the information's upper triangle, row by row), and ``FIX id`` (the vertex that holds the frame;
    the first vertex without one). Other records (landmarks, 3D) raise, naming the line: this reader is for SE(2)
    pose graphs. A malformed line, an edge naming an unknown vertex or
    a duplicate vertex id raises :class:`InputError` with the file and line."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{path}: cannot read the pose graph ({err})") from None
    ids: dict[int, int] = {}
    poses: list[tuple[float, float, float]] = []
    edges: list[tuple[int, int, NDArray[np.float64], NDArray[np.float64], bool]] = []
    pending: list[tuple[int, int, int, list[float]]] = []
    fixed: list[tuple[int, int]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        tokens = line.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        tag = tokens[0]
        try:
            if tag == "VERTEX_SE2":
                if len(tokens) != 5:
                    raise ValueError(f"expected 4 values, got {len(tokens) - 1}")
                vid = int(tokens[1])
                if vid in ids:
                    raise ValueError(f"vertex {vid} defined twice")
                ids[vid] = len(poses)
                poses.append((float(tokens[2]), float(tokens[3]), float(tokens[4])))
            elif tag == "FIX":
                if len(tokens) < 2:
                    raise ValueError("FIX names no vertex")
                fixed += [(number, int(v)) for v in tokens[1:]]
            elif tag == "EDGE_SE2":
                if len(tokens) != 12:
                    raise ValueError(f"expected 11 values, got {len(tokens) - 1}")
                pending.append((number, int(tokens[1]), int(tokens[2]), [float(v) for v in tokens[3:]]))
            else:
                raise ValueError(f"record {tag!r} is not a 2D pose-graph record (VERTEX_SE2, EDGE_SE2)")
        except ValueError as err:
            raise InputError(f"{path}:{number}: {err}") from None
    for number, a, b, v in pending:
        if a not in ids or b not in ids:
            raise InputError(f"{path}:{number}: edge {a} -> {b} names a vertex that is not defined")
        i11, i12, i13, i22, i23, i33 = v[3:]
        info = np.array([[i11, i12, i13], [i12, i22, i23], [i13, i23, i33]])
        edges.append((ids[a], ids[b], np.array(v[:3]), info, False))
    if not poses:
        raise InputError(f"{path}: no VERTEX_SE2 records: not a 2D pose graph")
    for number, vid in fixed:
        if vid not in ids:
            raise InputError(f"{path}:{number}: FIX {vid} names a vertex that is not defined")
    graph = dataclasses.replace(PoseGraph.build(np.array(poses), edges, str(path)),
                                ids=np.array(list(ids), dtype=np.int64), fixed=ids[fixed[0][1]] if fixed else 0)
    graph.check(str(path))
    return graph


def write_g2o(graph: PoseGraph, path: str | Path, poses: NDArray[np.float64] | None = None) -> Path:
    """Write ``graph`` (with ``poses`` (n, 3) instead of its own, when given) as a g2o file that
    :func:`read_g2o` and g2o / GTSAM read; returns the path."""
    path = Path(path)
    p = graph.poses if poses is None else np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    lines = [f"VERTEX_SE2 {vid} {x!r} {y!r} {t!r}" for vid, (x, y, t) in zip(graph.ids, p.tolist(), strict=True)]
    lines.append(f"FIX {graph.ids[graph.fixed]}")
    for a, b, z, info in zip(graph.first, graph.second, graph.measurement.tolist(), graph.information, strict=True):
        upper = info[np.triu_indices(3)].tolist()  # I11 I12 I13 I22 I23 I33
        lines.append(f"EDGE_SE2 {graph.ids[a]} {graph.ids[b]} " + " ".join(repr(v) for v in (*z, *upper)))
    path.write_text("\n".join(lines) + "\n")
    return path
