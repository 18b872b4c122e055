"""One configuration of every stage (as kiss-icp's ``KISSConfig``): ``fusetrack config dump`` and ``--config``.

:class:`FusetrackConfig` holds each stage's settings, the paper's thresholds as defaults:

=============== ============================================= ==========================
section         class                                         paper
=============== ============================================= ==========================
scan_matching   :class:`fusetrack.laser.config.ScanMatchConfig` SPEC §1.2 (PMICP)
map             :class:`fusetrack.laser.config.MapConfig`       SPEC §1.2 (map, fail-safe)
loop_closure    :class:`fusetrack.laser.config.LoopClosureConfig` — (``fusetrack map``'s pose graph)
motion          :class:`fusetrack.laser.motion.MotionConfig`    SPEC §1.1
legs            :class:`fusetrack.laser.legs.LegConfig`         SPEC §1.3
detector        :class:`fusetrack.laser.classifier.DetectorConfig` — (learned detector)
tracker         :class:`fusetrack.tracking.tracker.TrackerConfig` SPEC §4 (association, life cycle)
filter          :class:`fusetrack.filters.config.FilterConfig`  SPEC §4 (Eq. 10-20)
vision          :class:`fusetrack.vision.frontend.VisionConfig` SPEC §2
=============== ============================================= ==========================

:func:`dump_config` writes it as YAML with each setting's comment from its source (unit in brackets) and the
section's SPEC §; :func:`load_config` reads such a file back (a partial file overrides only what it names) and
rejects a bad value with one line naming the key and the allowed range. A ``run:`` section (the command's
options, which ``config.yaml`` beside each run's outputs records) is read back as nothing: options come from
the command line.
"""

from __future__ import annotations

import ast
import inspect
import sys
import textwrap
from functools import cache
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from fusetrack.errors import InputError
from fusetrack.filters.config import FilterConfig
from fusetrack.laser.classifier import DetectorConfig
from fusetrack.laser.config import LoopClosureConfig, MapConfig, ScanMatchConfig
from fusetrack.laser.legs import LegConfig
from fusetrack.laser.motion import MotionConfig
from fusetrack.tracking.tracker import TrackerConfig
from fusetrack.vision.frontend import VisionConfig

#: Each section's place in the paper (SPEC.md, the corrected restatement).
SECTION_SPEC = {
    "scan_matching": "SPEC §1.2: PMICP scan matching (the paper's [23])",
    "map": "SPEC §1.2: localisation and the static map; the fail-safe limits are fusetrack's (docs/tracking_real.md)",
    "loop_closure": "not in the paper: fusetrack map's keyframe pose graph, closed on revisits (docs/scan_matching.md)",
    "motion": "SPEC §1.1: 3-scan free-space motion detection",
    "legs": "SPEC §1.3: leg extraction, the paper's thresholds",
    "detector": "not in the paper: the learned leg classifier (--detector learned, docs/detector.md)",
    "tracker": "SPEC §4: nearest-neighbour association and the track life cycle (real-log settings)",
    "filter": "SPEC §4: the person filters (Eq. 10-20), process and measurement noise",
    "vision": "SPEC §2: shoe detection, 10 x 10 px cells, contact points, ground projection",
}


class FusetrackConfig(BaseModel):
    """Every stage's settings (module doc)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    scan_matching: ScanMatchConfig = ScanMatchConfig()
    map: MapConfig = MapConfig()
    loop_closure: LoopClosureConfig = LoopClosureConfig()
    motion: MotionConfig = MotionConfig()
    legs: LegConfig = LegConfig()
    detector: DetectorConfig = DetectorConfig()
    tracker: TrackerConfig = TrackerConfig()
    filter: FilterConfig = FilterConfig()
    vision: VisionConfig = VisionConfig()


def default_config(detector: str = "learned") -> FusetrackConfig:
    """The configuration ``fusetrack track`` uses by default: the tracker's real-log settings for ``detector``."""
    from fusetrack.track_log import real_tracker_config

    return FusetrackConfig(tracker=real_tracker_config(detector))


@cache
def _field_comments(cls: type) -> dict[str, str]:
    """Each field's comment in the class source: the ``#`` lines right above it and the one after it."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    lines = source.splitlines()
    tree = ast.parse(source)
    out: dict[str, str] = {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    for node in body:
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        above = []
        k = node.lineno - 2
        while k >= 0 and lines[k].strip().startswith("#"):
            above.insert(0, lines[k].strip().lstrip("#:").strip())
            k -= 1
        end = lines[(node.end_lineno or node.lineno) - 1]
        after = end.split("#", 1)[1].strip() if "#" in end.split("=", 1)[-1] else ""
        text = " ".join(x for x in above + [after] if x)
        out[node.target.id] = text
    return out


def _yaml_value(value: Any) -> str:
    return yaml.safe_dump(value, default_flow_style=True, width=10_000).strip().removesuffix("...").strip()


def dump_config(config: FusetrackConfig | None = None, run: dict | None = None) -> str:
    """``config`` (default: :func:`default_config`) as commented YAML (module doc); ``run`` an optional ``run:``
    section first."""
    config = config or default_config()
    parts = ["# fusetrack configuration: every stage's settings (fusetrack config dump).",
             "# Give it back with --config FILE; a partial file changes only what it names. Units in brackets."]
    if run:
        parts += ["", "# the command's options (recorded, not read back by --config)", "run:"]
        parts += [f"  {k}: {_yaml_value(v)}" for k, v in run.items()]
    for name in FusetrackConfig.model_fields:
        section = getattr(config, name)
        parts += ["", f"# --- {SECTION_SPEC[name]}", f"{name}:"]
        comments = _field_comments(type(section))
        dumped = section.model_dump(mode="json")
        for key, value in dumped.items():
            comment = comments.get(key, "")
            for line in textwrap.wrap(comment, 112):
                parts.append(f"  # {line}")
            parts.append(f"  {key}: {_yaml_value(value)}")
    return "\n".join(parts) + "\n"


def write_config(path: Path, config: FusetrackConfig, run: dict | None = None) -> None:
    """Write :func:`dump_config` of ``config`` (with ``run``) to ``path``."""
    Path(path).write_text(dump_config(config, run))


def load_config(source: str | Path, base: FusetrackConfig | None = None) -> FusetrackConfig:
    """Read a configuration YAML (``"-"``: standard input) over ``base`` (default: :func:`default_config`).

    Raises :class:`InputError` with one line naming the file, the key and the problem (an unknown section or
    key, a value out of its range).
    """
    from fusetrack.io.yaml_file import read_yaml

    name = "<stdin>" if str(source) == "-" else str(source)
    doc = read_yaml(name, sys.stdin.read() if str(source) == "-" else None)
    if doc is None:
        doc = {}
    if not isinstance(doc, dict):
        raise InputError(f"{name}: expected sections (scan_matching, map, ...), got a {type(doc).__name__}")
    doc.pop("run", None)
    base = base or default_config()
    update: dict[str, BaseModel] = {}
    for section, value in doc.items():
        if section not in FusetrackConfig.model_fields:
            known = ", ".join(FusetrackConfig.model_fields)
            raise InputError(f"{name}: unknown section {section!r} (sections: {known})")
        if value is None:
            continue
        if not isinstance(value, dict):
            raise InputError(f"{name}: section {section!r} must be a mapping of settings")
        model = type(getattr(base, section))
        try:
            update[section] = model.model_validate(getattr(base, section).model_dump() | value)
        except ValidationError as exc:
            raise InputError(f"{name}: {_one_error(exc, section, model)}") from None
    return base.model_copy(update=update)


def _one_error(exc: ValidationError, section: str, model: type[BaseModel]) -> str:
    """The first error of ``exc`` as ``section.key: problem (allowed: range); got value``."""
    err = exc.errors()[0]
    key = ".".join(str(p) for p in (section, *err.get("loc", ())))
    ctx = err.get("ctx") or {}
    bounds = {"gt": ">", "ge": ">=", "lt": "<", "le": "<="}
    allowed = ", ".join(f"{bounds[k]} {v}" for k, v in ctx.items() if k in bounds)
    msg = err.get("msg", "invalid")
    if err.get("type") == "extra_forbidden":
        return f"{key}: unknown setting (settings of {section}: {', '.join(model.model_fields)})"
    got = err.get("input")
    return f"{key}: {msg}" + (f" (allowed: {allowed})" if allowed else "") + f"; got {got!r}"
