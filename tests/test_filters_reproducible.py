"""The same seed gives the same bits whether the compiled kernels were just compiled or loaded from numba's cache.

A user's first run after an install compiles the kernels; every later run loads them from the disk cache. Both must
give the same estimates to the bit, or a result cannot be reproduced by running it again. Checked here in two fresh
interpreters sharing an empty ``NUMBA_CACHE_DIR``: the first compiles (and writes the cache), the second loads. With
the move kernels' fastmath "reassoc" flag (before this test) the two disagreed in the last bits.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

# FPF (the optimal proposal) and the bootstrap filter, N = 100 and 1000, 300 steps of a person walking straight,
# laser and camera range-bearing measurements with fixed draws; prints a digest of every estimate's bytes
RUN = r"""
import hashlib, math
import numpy as np
from fusetrack.filters import FilterConfig, RangeBearing
from fusetrack.filters.particle import ParticleFilter
from fusetrack.geometry.se2 import Pose2D

digest = hashlib.sha256()
for proposal in ("optimal", "bootstrap"):
    for n in (100, 1000):
        f = ParticleFilter(n, FilterConfig(), np.random.default_rng(5), proposal=proposal)
        f.initialize(np.array([2.0, 0.3, 0.8, 0.2]), np.diag([0.3, 0.3, 0.2, 0.5]) ** 2, 0)
        rng = np.random.default_rng(9)
        for k in range(1, 301):
            t, stamp = k * 0.1, k * 100_000_000
            x, y = 2.0 + 0.8 * t * math.cos(0.2), 0.3 + 0.8 * t * math.sin(0.2)
            z = np.array([math.hypot(x, y) + rng.normal(0, 0.03), math.atan2(y, x) + rng.normal(0, 0.01)])
            f.predict(stamp)
            f.update([RangeBearing("laser", z, np.diag([0.03**2, 0.01**2]), stamp),
                      RangeBearing("camera", z + rng.normal(0, 0.02, 2), np.diag([0.05**2, 0.02**2]), stamp)],
                     Pose2D(0.0, 0.0, 0.0))
            digest.update(f.estimate().mean.tobytes())
print(digest.hexdigest())
"""


@pytest.mark.slow
def test_a_run_compiling_the_kernels_and_one_loading_them_give_the_same_bits(tmp_path: Path) -> None:
    env = os.environ | {"NUMBA_CACHE_DIR": str(tmp_path / "numba"), "PYTHONPATH": str(SRC)}

    def run() -> str:
        done = subprocess.run([sys.executable, "-c", RUN], env=env, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr[-2000:]
        return done.stdout.strip()

    compiled = run()
    assert any((tmp_path / "numba").rglob("*.nbi")), "the first run wrote no numba cache: the check is void"
    assert run() == compiled
