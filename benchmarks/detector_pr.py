"""Cross-bag precision-recall of the learned leg detector against the geometric "range" rule.

Run ``python benchmarks/detector_pr.py`` (``--json`` for one JSON object, ``--out`` for the figure path).
:func:`fusetrack.laser.classifier.cross_validate` (seed 0, 40 trees) holds out one leg_tracker positive bag
and one negative_2 topic per fold, trains on the rest and scores the held-out clusters; the threshold sweep
(:func:`precision_recall_curve`) is printed as a table and drawn to ``out/detector_pr.png``: recall against
false leg candidates per people-free scan, and precision against recall, with the range rule's single
operating point and the detector's default threshold marked. Also timed: :func:`detect_people` with the
shipped model on every negative_2 scan (median and p99 ms per scan, after a warm-up).
Needs ``../shared/data/leg_tracker`` beside the clone.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from fusetrack.laser.classifier import (
    NEGATIVE_BAG,
    NEGATIVE_TOPICS,
    DetectorConfig,
    LegClassifier,
    cross_validate,
    detect_people,
    load_negative_bag,
    precision_recall_curve,
)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "leg_tracker"


def time_shipped(data: Path) -> dict[str, float]:
    """ms per scan of ``detect_people`` with the shipped model on the negative_2 scans."""
    scans = [s for b in load_negative_bag(data / NEGATIVE_BAG, NEGATIVE_TOPICS, keep_scans=True).values()
             for s in b.scans]
    clf = LegClassifier.default()
    detect_people(scans[0], clf)
    ms = []
    for s in scans:
        t0 = time.perf_counter()
        detect_people(s, clf)
        ms.append((time.perf_counter() - t0) * 1e3)
    return {"median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)), "scans": len(ms)}


def plot(pr: dict[str, np.ndarray], pooled: dict, threshold: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = int(np.argmin(np.abs(pr["threshold"] - threshold)))
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4.2))
    a.plot(pr["false_per_scan"], pr["recall"], "o-", ms=3, label="learned (threshold sweep)")
    a.plot(pooled["range_false_per_scan"], pooled["range_recall"], "s", color="C3", label="range rule")
    a.plot(pr["false_per_scan"][k], pr["recall"][k], "*", ms=12, color="C2", label=f"default threshold {threshold}")
    a.set_xlabel("false leg candidates per people-free scan")
    a.set_ylabel("recall of labelled legs")
    a.grid(alpha=0.3)
    a.legend()
    b.plot(pr["recall"], pr["precision"], "o-", ms=3)
    b.set_xlabel("recall")
    b.set_ylabel("precision")
    b.grid(alpha=0.3)
    fig.suptitle("leg_tracker bags, cross-bag held out (4 folds)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/detector_pr.png", help="figure path (default: out/detector_pr.png)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    if not DATA.is_dir():
        raise SystemExit(f"detector_pr: {DATA} not found")
    thr = DetectorConfig().threshold
    cv = cross_validate(DATA, seed=0, n_trees=40, threshold=thr)
    pooled = cv.pooled.figures(thr)
    pr = precision_recall_curve(cv.pooled)
    timing = time_shipped(DATA)
    plot(pr, pooled, thr, Path(args.out))
    if args.json:
        print(json.dumps({"folds": cv.folds, "pooled": pooled, "pr": {k: v.tolist() for k, v in pr.items()},
                          "timing": timing}, indent=2))
        return
    for f in cv.folds:
        print(f"{f['test_positive']:<26} {f['test_negative']:<26} learned {f['learned_recall']:.3f} / "
              f"{f['learned_false_per_scan']:.2f}   range rule {f['range_recall']:.3f} / "
              f"{f['range_false_per_scan']:.2f}")
    print(f"pooled (threshold {thr}): learned recall {pooled['learned_recall']:.3f}, "
          f"{pooled['learned_false_per_scan']:.2f} false/scan; range rule {pooled['range_recall']:.3f}, "
          f"{pooled['range_false_per_scan']:.2f} false/scan")
    print("| threshold | recall | false / scan | precision |\n|---|---|---|---|")
    for t, r, fa, p in zip(pr["threshold"], pr["recall"], pr["false_per_scan"], pr["precision"], strict=True):
        print(f"| {t:.2f} | {r:.3f} | {fa:.2f} | {p:.3f} |")
    print(f"detect_people, shipped model: median {timing['median_ms']:.2f} ms, p99 {timing['p99_ms']:.2f} ms "
          f"per scan over {timing['scans']} scans")
    print(f"figure: {args.out}")


if __name__ == "__main__":
    main()
