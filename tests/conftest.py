"""Shared fixtures: the real data beside the clone (``../shared/data``), skipped cleanly when absent."""

from __future__ import annotations

from pathlib import Path

import pytest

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
