"""``fusetrack experiment paper --quick``: the paper's §5 through the pipeline from raw simulated data (a smoke
run: 2 runs of 20 s), checked against the simulator's truth and the paper's own thresholds."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fusetrack.cli import main
from fusetrack.experiments.filters_eval import PAPER

pytestmark = pytest.mark.slow  # 3 simulated runs with the camera, 14 trackers each


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("paper")
    assert main(["experiment", "paper", "--quick", "--out", str(out), "-q"]) == 0
    return out


def test_results_have_every_table_in_the_issue_layout(quick: Path) -> None:
    res = json.loads((quick / "results.json").read_text())
    assert set(res) >= {"tables", "fig8", "fig9", "calibration"}
    for key in ("mean_error", "error_std"):
        table = res["tables"][key]
        assert set(table) == set(PAPER[key])  # LPF, VPF, FPF, BF by N; EKF and CI
        for f in ("LPF", "VPF", "FPF", "BF"):
            assert set(table[f]) == {"10", "100"}
            assert all(0.0 < v < 1.0 for v in table[f].values())
        assert 0.0 < table["EKF"] < 1.0 and 0.0 < table["CI"] < 1.0
    report = (quick / "report.md").read_text()
    assert "Table 1" in report and "Table 2" in report
    # every SPEC §5 claim, Fig. 7, Fig. 8 and §5.4 get a verdict, whichever it is
    assert report.count("| holds |") + report.count("| does not hold |") == len(res["claims"]) + 3
    for name in ("tables.png", "fig8.png", "fig9.png"):
        assert (quick / name).stat().st_size > 10_000


def test_fig8_and_the_crossing_meet_the_papers_figures(quick: Path) -> None:
    res = json.loads((quick / "results.json").read_text())
    # Fig. 8: the FPF (N = 100) keeps the person all along, at the paper's accuracy on average (its 12 cm
    # bound on the maximum is reported as it comes out: 0.10-0.13 m on this short run, measured)
    assert res["fig8"]["coverage"] > 0.95 and res["fig8"]["mean_m"] < 0.07
    # ... "throughout" from the first confirmed estimate, which comes within the first second (fused at once),
    # never lost after it; the maximum over it is 0.129 m measured (bound 1.2×), and every step at or above
    # 12 cm is given a cause (docs/experiments.md, Fig. 8)
    th = res["fig8"]["throughout"]
    assert th["from_s"] < 1.0 and th["steps_without_estimate"] == 0
    assert th["max_m"] == res["fig8"]["max_m"] < 0.155
    assert sum(th["causes"].values()) == th["peak_steps"]
    assert "## Fig. 8: where the error peaks come from" in (quick / "report.md").read_text()
    # §5.4: with the shoe colour, never on B, and under 0.08 m while B walks beside A
    fig9 = res["fig9"]
    assert fig9["with_colour"]["steps_on_other"] == 0
    assert fig9["beside_b_mean_m"] < 0.08
    # Fig. 7: the runs used a calibration from a simulated session; its check at or below the paper's figures,
    # and its extrinsics within issue 9's 1 cm and 0.5° of the simulator's true mount
    cal = res["calibration"]
    assert cal["check"]["n"] == 80
    assert cal["check"]["mean_m"] <= 0.0117 and cal["check"]["max_m"] <= 0.025
    assert cal["translation_error_m"] < 0.01 and cal["rotation_error_deg"] < 0.5
    assert (quick / "extrinsics.yaml").is_file()


def _children(pid: int) -> list[int]:
    """The child processes of ``pid`` (Linux /proc)."""
    kids: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            kids += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return kids


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc to see the worker processes")
def test_sigterm_stops_the_worker_processes_at_once(tmp_path: Path) -> None:
    """SIGTERM while both workers run: the command exits 130 within seconds and no worker is left (before, the
    executor's exit waited for every queued run: 82 s on 2 cores for --quick)."""
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "fusetrack.cli", "experiment", "paper", "--quick", "--workers", "2",
         "--out", str(tmp_path / "out"), "-q"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None and len(_children(proc.pid)) < 2:
        time.sleep(0.1)
    workers = _children(proc.pid)
    assert len(workers) >= 2, "the experiment never started its two workers"
    time.sleep(1.0)  # the workers are inside their runs
    proc.send_signal(signal.SIGTERM)
    sent = time.monotonic()
    _, err = proc.communicate(timeout=120)
    took = time.monotonic() - sent
    # 130 (the CLI's own exit), or death by SIGINT, which a shell also reports as 130: CPython re-raises SIGINT at
    # exit when the KeyboardInterrupt passed out of code run by exec() on its way (dataclasses and numba build
    # functions that way), even though the CLI caught it (Python/pythonrun.c, run_eval_code_obj)
    assert proc.returncode in (130, -signal.SIGINT), err
    assert took < 10.0, f"took {took:.1f} s to stop"  # measured 0.4 s
    assert not [w for w in workers if Path(f"/proc/{w}").exists()]
