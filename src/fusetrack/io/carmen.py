"""CARMEN log files (``.clf``, ``.log``, gzipped or not) as a :class:`~fusetrack.io.base.Reader`.

Records read (CARMEN's own ``readlog.c`` layouts; ``ipc_ts host logger_ts`` end every line):

* ``FLASER n r1..rn  x y theta  odom_x odom_y odom_theta  ipc_ts host logger_ts``. A FLASER
  carries no angles; CARMEN assumes the first beam at −90° and an increment from the beam count
  (181 or 180 beams: 1°; 361 or 360: 0.5°; 401 or 400: 0.25°; else 180°/(n−1)), ranges [m].
  The first pose is the laser's, the second the robot's odometry.
* ``ROBOTLASER1 type start fov res max_range accuracy remission_mode n r1..rn m e1..em
  laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv forward_safety side_safety
  turn_axis ipc_ts host logger_ts`` — its own angles [rad] and max range [m].
* ``RAWLASER1 type start fov res max_range accuracy remission_mode n r1..rn m e1..em ipc_ts
  host logger_ts`` — a scan without poses.
* ``ODOM x y theta tv rv accel ipc_ts host logger_ts``.

Topics yielded:

============================ ===================================== =============================
topic                        payload                               from
============================ ===================================== =============================
``/scan``                    LaserScan, frame ``laser``            FLASER, ROBOTLASER1
``/scan_raw``                LaserScan, frame ``laser``            RAWLASER1
``/odom``                    Odometry ``odom`` → ``base_link``     ODOM (tv, rv as velocities)
``/carmen/laser_pose``       RobotTruth, frame ``map``             first pose of FLASER / ROBOTLASER1
``/carmen/robot_pose``       Odometry ``odom`` → ``base_link``     second pose (velocities NaN for FLASER)
============================ ===================================== =============================

``/carmen/laser_pose`` is the pose the log gives, **not ground truth**: in a raw log it is the
odometry-based laser pose, in GMapping's corrected logs (``*-corrected.log``) it is GMapping's
corrected estimate (a reference some centimetres off, see ``../shared/data/README.md``), and there
both FLASER poses hold that estimate. It is the laser's pose, not base_link's.

Ranges follow REP 117: a reading ``>= max_range`` (CARMEN's "no return": 81.91 m in the MIT
logs, 81.83 m in the Intel log; FLASER's max range is CARMEN's own guess, 80 m) becomes ``+Inf``,
a reading ``<= 0`` ``NaN``; a range field reading ``nan`` or ``inf`` (C's ``printf`` of a driver's non-finite
value) is taken the same way, NaN and ``-inf`` as NaN, ``inf`` as +Inf (a remission field's is kept as it reads:
intensities carry no geometry); a non-finite value anywhere else (a pose, a stamp, the scan's geometry) is a
malformed line. ``range_min`` is 0. CARMEN gives no covariance: Odometry's is zeros.

Time: ``Message.stamp_ns`` is the logger time stamp, the payload's ``stamp_ns`` the IPC time
stamp (the sensor's), both seconds → ns. Messages come in log-time order: records within 1 s of
the newest seen are reordered (logs interleave ODOM and FLASER slightly out of order); a record
more than 1 s older than one already read raises InputError.

Records handled with a warning (``warnings.warn``, once per kind and pass) and counted in
:attr:`CarmenReader.skipped`:

* ``pose_echo`` — an ODOM line right after a scan that repeats the scan's laser pose with an
  earlier stamp: GMapping's corrected logs echo every FLASER's corrected pose so, stamped 0 or
  with garbage (``1.08499e-42``).
  Dropped; the pose is on ``/carmen/laser_pose``.
* ``duplicate`` — an exact repeat of a line within the reorder window (same stamp). Dropped.
* ``untimed`` — both stamps below 1 ms once time has started. Dropped.
* ``shared_scan_stamp`` — a scan with the same log time as the scan before. Kept: the corrected
  CSAIL log prints its stamps with 6 digits (10 s steps), so its times are nearly useless.

* ``cut_short`` — the file's last line, when it has fewer fields than its record type and counts need
  (a logger stopped mid-line). Dropped; every line before it is whole. A line cut short with more lines
  after it is an error (``<file>:<line>: line cut short: …``). The length is checked before the stamps
  are read from the line's end, so a cut line is never read with a range as its time stamp.

Comments (``#``), empty lines and other record types (PARAM, SYNC, NEFF, RAWLASER2…) are skipped
silently and counted (``comment``, ``empty``, ``record PARAM``…). A malformed line raises
``InputError("<file>:<line>: <problem>")``; so does time going back more than 1 s
(``<file>:<line>: time goes back …``): such a log cannot be put in order while streaming, and dropping
everything after a clock jump would lose the rest of the log silently.
"""

from __future__ import annotations

import gzip
import heapq
import math
import warnings
import zlib
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from fusetrack.errors import InputError, input_error
from fusetrack.geometry.se2 import Pose2D
from fusetrack.io.base import Reader, TopicInfo
from fusetrack.io.rosbag import KIND_LASER_SCAN, KIND_ODOMETRY, KIND_ROBOT_TRUTH
from fusetrack.messages import LaserScan, Message, Odometry, RobotTruth

SCAN_TOPIC = "/scan"
RAW_SCAN_TOPIC = "/scan_raw"
ODOM_TOPIC = "/odom"
LASER_POSE_TOPIC = "/carmen/laser_pose"
ROBOT_POSE_TOPIC = "/carmen/robot_pose"
_MSGTYPES = {
    SCAN_TOPIC: "sensor_msgs/msg/LaserScan",
    RAW_SCAN_TOPIC: "sensor_msgs/msg/LaserScan",
    ODOM_TOPIC: "nav_msgs/msg/Odometry",
    LASER_POSE_TOPIC: "geometry_msgs/msg/PoseStamped",
    ROBOT_POSE_TOPIC: "nav_msgs/msg/Odometry",
}

FLASER_MAX_RANGE = 80.0  # [m] CARMEN's readlog.c guess for FLASER (SICK LMS); its "no return" codes lie above
FLASER_START_ANGLE = -0.5 * math.pi  # [rad] first FLASER beam
REORDER_WINDOW_NS = 1_000_000_000  # [ns] records this much older than the newest are still put in order
UNTIMED_S = 1e-3  # [s] stamps below this once time has started are unset (0, or denormal garbage in intel)
_NS_PER_S = 1_000_000_000

_FLASER_FOV = {  # beam count → field of view [rad], CARMEN carmen_laser_guess_fov
    181: math.pi,
    180: math.pi / 180.0 * 179.0,
    361: math.pi,
    360: math.pi / 180.0 * 179.5,
    401: math.pi / 180.0 * 100.0,
    400: math.pi / 100.0 * 99.75,
}
_FLASER_RES = {
    181: math.pi / 180,
    180: math.pi / 180,
    361: math.pi / 360,
    360: math.pi / 360,
    401: math.pi / 720,
    400: math.pi / 720,
}  # beam count → increment [rad]


def flaser_angles(n_beams: int) -> tuple[float, float]:
    """CARMEN's assumed ``(start_angle, increment)`` [rad] of an ``n_beams`` FLASER."""
    if n_beams in _FLASER_RES:
        return FLASER_START_ANGLE, _FLASER_RES[n_beams]
    return FLASER_START_ANGLE, (_FLASER_FOV.get(n_beams, math.pi) / (n_beams - 1) if n_beams > 1 else 0.0)


@dataclass(order=True)
class _Record:
    log_ns: int
    seq: int
    messages: list[Message] = field(compare=False)
    line: str = field(compare=False, default="")
    lineno: int = field(compare=False, default=0)


class _LineError(Exception):
    """A problem in one line; the reader adds file name and line number."""


class _CutShort(_LineError):
    """A record line with fewer fields than its own counts call for (a log that ends mid-line)."""


class CarmenReader(Reader):
    """Stream a CARMEN log (plain or gzip) as messages; see the module docstring for the mapping.

    ``max_range`` [m] overrides FLASER's assumed maximum range; ``laser_frame``, ``odom_frame``,
    ``base_frame`` and ``pose_frame`` name the frames. ``skipped`` counts the lines not yielded,
    by reason, for the last completed pass (``topics()`` makes one).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        max_range: float = FLASER_MAX_RANGE,
        laser_frame: str = "laser",
        odom_frame: str = "odom",
        base_frame: str = "base_link",
        pose_frame: str = "map",
        source: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.source = source if source is not None else str(self.path)
        if not self.path.is_file():
            raise input_error(self.source, "no such file")
        self.max_range = float(max_range)
        self.laser_frame, self.odom_frame, self.base_frame, self.pose_frame = (
            laser_frame,
            odom_frame,
            base_frame,
            pose_frame,
        )
        self.skipped: Counter[str] = Counter()
        self._topics: dict[str, TopicInfo] | None = None

    # -- Reader interface --

    def topics(self) -> dict[str, TopicInfo]:
        """Topics with their message counts; the first call reads the whole file once."""
        if self._topics is None:
            counts: Counter[str] = Counter()
            for msg in self._stream(warn=False):
                counts[msg.topic] += 1
            self._topics = {t: TopicInfo(t, _MSGTYPES[t], counts[t]) for t in sorted(counts)}
        return self._topics

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[Message]:
        """Yield messages in non-decreasing log time; only ``topics`` when given (each must occur)."""
        if topics is None:
            return self._stream(warn=True)
        wanted = {topics} if isinstance(topics, str) else set(topics)
        have = self.topics()
        if missing := sorted(wanted - set(have)):
            raise input_error(self.source, f"no topic {', '.join(missing)} (has: {', '.join(have) or 'none'})")
        return (m for m in self._stream(warn=True) if m.topic in wanted)

    # -- reading --

    def _open(self) -> IO[str]:
        with self.path.open("rb") as f:
            gz = f.read(2) == b"\x1f\x8b"
        if gz:
            return gzip.open(self.path, "rt", encoding="latin-1", newline=None)
        return self.path.open("r", encoding="latin-1", newline=None)

    def _lines(self) -> Iterator[tuple[int, str]]:
        try:
            with self._open() as f:
                yield from enumerate(f, start=1)
        except (EOFError, gzip.BadGzipFile, zlib.error) as err:
            raise input_error(self.source, f"damaged or truncated gzip stream ({err})") from err

    def _stream(self, warn: bool) -> Iterator[Message]:
        skipped: Counter[str] = Counter()
        warned: set[str] = set()

        def note(reason: str, text: str) -> None:
            skipped[reason] += 1
            if warn and reason not in warned:
                warned.add(reason)
                warnings.warn(f"{self.source}: {text} (counted in CarmenReader.skipped[{reason!r}])", stacklevel=3)

        heap: list[_Record] = []
        recent: dict[str, int] = {}  # line text → log_ns, for lines still inside the reorder window
        newest = -(2**63)
        started = False
        last_scan_ns: int | None = None
        seq = 0
        pose_tokens: tuple[list[str], float] | None = None  # laser pose and log time of the line before, if a scan
        cut_short: tuple[int, str] | None = None  # (line number, problem) of a record line cut short
        for lineno, line in self._lines():
            text = line.strip()
            if not text:
                skipped["empty"] += 1
                continue
            if cut_short is not None:  # a line cut short with more after it: not a log that simply ended there
                raise InputError(f"{self.source}:{cut_short[0]}: {cut_short[1]}") from None
            if text.startswith("#"):
                skipped["comment"] += 1
                continue
            tokens = text.split()
            parse = self._PARSERS.get(tokens[0])
            if parse is None:
                skipped[f"record {tokens[0]}"] += 1
                continue
            try:
                _check_length(tokens)
            except _CutShort as err:
                cut_short = (lineno, f"line cut short: {err}")
                continue
            except _LineError as err:
                raise InputError(f"{self.source}:{lineno}: {err}") from None
            echo_of, pose_tokens = pose_tokens, _laser_pose_tokens(tokens)
            if tokens[0] == "ODOM" and echo_of is not None and _is_echo(tokens, *echo_of):
                note("pose_echo", f"line {lineno}: dropping ODOM lines that repeat the laser pose of the scan before")
                continue
            try:
                ipc_s, log_s = _stamps(tokens)
                ipc_ns, log_ns = _to_ns(ipc_s), _to_ns(log_s)
                if started and abs(ipc_s) < UNTIMED_S and abs(log_s) < UNTIMED_S:
                    note("untimed", f"line {lineno}: dropping records whose stamps are both ~0 once time has started")
                    continue
                if log_ns < newest - REORDER_WINDOW_NS:
                    raise _LineError(
                        f"time goes back {(newest - log_ns) / _NS_PER_S:.3f} s (to {log_s} s); "
                        f"more than the {REORDER_WINDOW_NS / _NS_PER_S:g} s the reader reorders"
                    )
                if text in recent:  # the stamps are part of the text, so this is the same record again
                    note("duplicate", f"line {lineno}: dropping exact repeats of earlier lines")
                    continue
                messages = parse(self, tokens, ipc_ns, log_ns)
            except _LineError as err:
                raise InputError(f"{self.source}:{lineno}: {err}") from None
            started = started or log_s >= UNTIMED_S or ipc_s >= UNTIMED_S
            recent[text] = log_ns
            newest = max(newest, log_ns)
            heapq.heappush(heap, _Record(log_ns, seq, messages, text, lineno))
            seq += 1
            while heap and heap[0].log_ns < newest - REORDER_WINDOW_NS:
                rec = heapq.heappop(heap)
                if recent.get(rec.line) == rec.log_ns:
                    del recent[rec.line]
                last_scan_ns = self._check_scan_stamp(rec, last_scan_ns, note)
                yield from rec.messages
        if seq == 0 and cut_short is not None:  # its only record was cut short: say that, not "no records"
            raise InputError(f"{self.source}:{cut_short[0]}: {cut_short[1]}, and the log has no other record")
        if cut_short is not None:  # the last line: a logger stopped mid-line; what came before is whole
            note("cut_short", f"line {cut_short[0]}: dropping the last line, {cut_short[1]}")
        while heap:
            rec = heapq.heappop(heap)
            last_scan_ns = self._check_scan_stamp(rec, last_scan_ns, note)
            yield from rec.messages
        self.skipped = skipped
        if seq == 0:  # an empty or foreign file is an error, not a silent empty run
            lines = sum(skipped.values())
            raise input_error(
                self.source, f"no CARMEN laser or odometry records ({', '.join(self._PARSERS)}) in {lines} lines"
            )

    @staticmethod
    def _check_scan_stamp(rec: _Record, last_scan_ns: int | None, note: Any) -> int | None:
        if rec.messages and rec.messages[0].topic == SCAN_TOPIC:
            if last_scan_ns == rec.log_ns:
                note("shared_scan_stamp", f"line {rec.lineno}: scans share time stamps; the log's are too coarse")
            return rec.log_ns
        return last_scan_ns

    # -- record parsers: tokens → messages --

    def _scan(
        self,
        topic: str,
        ipc_ns: int,
        log_ns: int,
        start: float,
        inc: float,
        max_range: float,
        ranges: np.ndarray,
        remissions: np.ndarray,
    ) -> Message:
        r = ranges.astype(np.float32)
        r[ranges >= max_range] = np.inf  # REP 117: no return within range_max
        r[(ranges <= 0.0) | np.isnan(ranges)] = np.nan  # not a distance at all (−inf too; a ``nan`` field stays NaN)
        intensities = remissions.astype(np.float32) if remissions.size == ranges.size else np.zeros(0, np.float32)
        scan = LaserScan(ipc_ns, self.laser_frame, start, inc, 0.0, max_range, r, intensities)
        return Message(topic, log_ns, scan, KIND_LASER_SCAN)

    def _poses(
        self, ipc_ns: int, log_ns: int, laser: np.ndarray, robot: np.ndarray, tv: float, rv: float
    ) -> list[Message]:
        truth = RobotTruth(ipc_ns, self.pose_frame, Pose2D(*laser))
        odom = Odometry(ipc_ns, self.odom_frame, self.base_frame, Pose2D(*robot), tv, rv)
        return [
            Message(LASER_POSE_TOPIC, log_ns, truth, KIND_ROBOT_TRUTH),
            Message(ROBOT_POSE_TOPIC, log_ns, odom, KIND_ODOMETRY),
        ]

    def _parse_flaser(self, tok: list[str], ipc_ns: int, log_ns: int) -> list[Message]:
        n = _count(tok, 1, "beam count")
        _expect(tok, n + 11, f"FLASER with {n} beams")
        ranges = _floats(tok[2 : n + 2], ranges=True)
        poses = _floats(tok[n + 2 : n + 8])
        start, inc = flaser_angles(n)
        scan = self._scan(SCAN_TOPIC, ipc_ns, log_ns, start, inc, self.max_range, ranges, np.zeros(0))
        return [scan, *self._poses(ipc_ns, log_ns, poses[0:3], poses[3:6], math.nan, math.nan)]

    def _laser_config(self, tok: list[str], name: str, tail: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Config (6,), ranges (n,), remissions (m,) of a RAWLASER/ROBOTLASER line; ``tail`` fields follow."""
        if len(tok) < 10:
            raise _LineError(f"{name} has {len(tok)} fields, too few")
        n = _count(tok, 8, "beam count")
        m = _count(tok, 9 + n, "remission count") if len(tok) > 9 + n else -1
        if m < 0:
            raise _LineError(f"{name} ends before its remission count")
        _expect(tok, n + m + 10 + tail + 3, f"{name} with {n} beams and {m} remissions")
        config = _floats(tok[2:8])  # start, fov, res, max_range, accuracy, remission_mode
        return config, _floats(tok[9 : 9 + n], ranges=True), _floats(tok[10 + n : 10 + n + m], ranges=True)

    def _parse_robotlaser(self, tok: list[str], ipc_ns: int, log_ns: int) -> list[Message]:
        config, ranges, rem = self._laser_config(tok, "ROBOTLASER1", 11)
        n, m = ranges.size, rem.size
        tail = _floats(tok[10 + n + m : 10 + n + m + 11])  # 2 poses, tv, rv, 2 safety distances, turn axis
        scan = self._scan(SCAN_TOPIC, ipc_ns, log_ns, config[0], config[2], config[3], ranges, rem)
        return [scan, *self._poses(ipc_ns, log_ns, tail[0:3], tail[3:6], tail[6], tail[7])]

    def _parse_rawlaser(self, tok: list[str], ipc_ns: int, log_ns: int) -> list[Message]:
        config, ranges, rem = self._laser_config(tok, "RAWLASER1", 0)
        return [self._scan(RAW_SCAN_TOPIC, ipc_ns, log_ns, config[0], config[2], config[3], ranges, rem)]

    def _parse_odom(self, tok: list[str], ipc_ns: int, log_ns: int) -> list[Message]:
        _expect(tok, 10, "ODOM")
        x, y, theta, tv, rv, _accel = _floats(tok[1:7])
        odom = Odometry(ipc_ns, self.odom_frame, self.base_frame, Pose2D(x, y, theta), tv, rv)
        return [Message(ODOM_TOPIC, log_ns, odom, KIND_ODOMETRY)]

    _PARSERS = {
        "FLASER": _parse_flaser,
        "ROBOTLASER1": _parse_robotlaser,
        "RAWLASER1": _parse_rawlaser,
        "ODOM": _parse_odom,
    }


# -- token helpers --------------------------------------------------------------------------------


def _laser_pose_tokens(tok: list[str]) -> tuple[list[str], float] | None:
    """The laser pose fields (as text) and the log time [s] of a FLASER or ROBOTLASER1 line, else None."""
    try:
        if tok[0] == "FLASER":
            n = int(tok[1])
            return tok[n + 2 : n + 5], float(tok[-1])
        if tok[0] == "ROBOTLASER1":
            n = int(tok[8])
            m = int(tok[9 + n])
            return tok[10 + n + m : 13 + n + m], float(tok[-1])
    except (IndexError, ValueError):
        pass  # malformed or old layout; the record's parser reports what is wrong
    return None


def _is_echo(odom: list[str], scan_pose: list[str], scan_log_s: float) -> bool:
    """GMapping's echo of a scan's pose: the same pose text, stamped earlier than the scan (0 or garbage).

    A stationary robot's real ODOM after a scan can repeat the pose too (laser offset 0), but it is
    stamped at or after the scan.
    """
    if odom[1:4] != scan_pose:
        return False
    try:
        return float(odom[-1]) < scan_log_s
    except ValueError:
        return False


def _check_length(tok: list[str]) -> None:
    """Raise :class:`_CutShort` when a record line has fewer fields than its type and counts need, before
    anything else reads it: the time stamps are read from the line's end, so a line cut short would
    otherwise give a range as its stamp. Other layout errors are left to the record's parser."""
    kind = tok[0]
    if kind == "ODOM":
        need, what = 10, "ODOM"
    elif kind == "FLASER":
        if len(tok) < 2:
            raise _CutShort("FLASER ends before its beam count")
        n = _count(tok, 1, "beam count")
        need, what = n + 11, f"FLASER with {n} beams"
    else:  # RAWLASER1, ROBOTLASER1: beam count at 8, remission count after the ranges
        if len(tok) < 9:
            raise _CutShort(f"{kind} ends before its beam count ({len(tok)} fields)")
        n = _count(tok, 8, "beam count")
        if len(tok) < 10 + n:
            raise _CutShort(f"{kind} with {n} beams ends after {len(tok)} fields, before its remission count")
        m = _count(tok, 9 + n, "remission count")
        need, what = n + m + 13 + (11 if kind == "ROBOTLASER1" else 0), f"{kind} with {n} beams and {m} remissions"
    if len(tok) < need - 1:  # the old layout (no logger time stamp) has one field fewer
        raise _CutShort(f"{what} needs {need} fields, the line has {len(tok)}")


def _count(tok: list[str], i: int, what: str) -> int:
    try:
        n = int(tok[i])
    except (IndexError, ValueError):
        raise _LineError(f"{tok[0]}: {what} {tok[i] if i < len(tok) else '(missing)'!r} is not an integer") from None
    if n < 0:
        raise _LineError(f"{tok[0]}: negative {what} {n}")
    return n


def _expect(tok: list[str], length: int, what: str) -> None:
    """``length`` fields in the layout with a logger stamp, one fewer in the old one without."""
    need = length if _has_logger_stamp(tok) else length - 1
    layout = "" if _has_logger_stamp(tok) else " (old layout, no logger time stamp)"
    if len(tok) != need:
        raise _LineError(f"{what} needs {need} fields{layout}, the line has {len(tok)}")


def _floats(tok: list[str], ranges: bool = False) -> np.ndarray:
    """The fields as float64; ``ranges``: a block of ranges or remissions, where ``nan`` and ``inf`` are readings
    (``_scan`` maps them as REP 117 does: NaN and −inf to NaN, +inf to +Inf), elsewhere non-finite is an error."""
    try:
        values = np.array(tok, dtype=np.float64)
    except ValueError:
        bad = next((t for t in tok if not _is_float(t)), tok[0] if tok else "")
        raise _LineError(f"not a number: {bad!r}") from None
    if not ranges and not np.all(np.isfinite(values)):
        raise _LineError("non-finite value in a numeric field")
    return values


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _has_logger_stamp(tok: list[str]) -> bool:
    """New layout ``... ipc_ts host logger_ts`` (last field a number) or old ``... ipc_ts host``."""
    return _is_float(tok[-1])


def _stamps(tok: list[str]) -> tuple[float, float]:
    """(ipc, logger) time stamps [s] from the line's end; the old layout's log time is its IPC time."""
    if len(tok) < 4:
        raise _LineError(f"{tok[0]} has {len(tok)} fields, too few")
    ipc_field = tok[-3] if _has_logger_stamp(tok) else tok[-2]
    try:
        ipc = float(ipc_field)
    except ValueError:
        raise _LineError(f"{tok[0]}: no time stamps at the end of the line ({' '.join(tok[-3:])!r})") from None
    return ipc, float(tok[-1]) if _has_logger_stamp(tok) else ipc


def _to_ns(seconds: float) -> int:
    if not math.isfinite(seconds) or seconds < 0:
        raise _LineError(f"time stamp {seconds} s is not a non-negative number")
    return int(round(seconds * _NS_PER_S))
