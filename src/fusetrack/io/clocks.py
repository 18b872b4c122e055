"""Header clocks against a log's record time: a topic stamped by another machine's clock.

A recorded log gives every message two times: its header stamp (the sensor driver's clock) and its record time
(the recorder's). On one machine they differ by the transport delay, tens of milliseconds; a sensor on another
machine whose clock is not synchronised runs seconds to minutes off (one of Leigh et al.'s following logs: its
scans 130 s from their record time, ``../shared/data/README.md``). Two topics' header stamps are comparable only
when their offsets from record time agree; otherwise one is moved onto the other's clock by the difference.

The offsets are compared at the same record time (each message of one topic against the latest message of the
other), never as two averages over different stretches of the log: a log recorded from a simulator (header stamps
in simulated time, record times in wall time) has offsets that drift together at the simulator's real-time factor,
and two medians over the first seconds of a 10 Hz and a 50 Hz topic would differ by that drift, not by a clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Two topics' header clocks differ when their offsets from record time are more than this apart [ns]. Transport
#: delays differ by tens of milliseconds (leg_tracker's benchmark bags: scans recorded 62-71 ms after their stamp,
#: odometry 0-28 ms); a clock that is not synchronised by seconds or more.
CLOCK_MISMATCH_NS = 1_000_000_000
#: The two clocks' difference is the median over this many messages of the first topic [-].
CLOCK_SAMPLES = 50


@dataclass
class ClockPairing:
    """Topic A's header clock against topic B's: the median over A's first :data:`CLOCK_SAMPLES` messages (that
    come after a B message) of ``(A.header − A.record) − (B.header − B.record)`` [ns], B's the latest B message
    before it (then fixed: an unsynchronised clock's offset is a constant, the transport's jitter is not)."""

    samples: list[int] = field(default_factory=list)
    median_ns: int | None = None
    _last_b: tuple[int, int] | None = None

    def see_b(self, header_ns: int, record_ns: int) -> None:
        """A message of topic B: its header stamp and record time [ns]."""
        self._last_b = (int(header_ns), int(record_ns))

    def see_a(self, header_ns: int, record_ns: int) -> None:
        """A message of topic A: its header stamp and record time [ns]."""
        if self._last_b is None or len(self.samples) >= CLOCK_SAMPLES:
            return
        b_header, b_record = self._last_b
        self.samples.append((int(header_ns) - int(record_ns)) - (b_header - b_record))
        self.median_ns = int(np.median(self.samples))

    def shift_ns(self) -> int:
        """What to add to A's header stamps to put them on B's clock [ns]: 0 while unknown or while the two agree
        within :data:`CLOCK_MISMATCH_NS`."""
        if self.median_ns is None or abs(self.median_ns) <= CLOCK_MISMATCH_NS:
            return 0
        return -self.median_ns

    def describe(self, source: str, a_topic: str, b_topic: str) -> str:
        """The one line that says A's clock runs off B's, for a warning (call when :meth:`shift_ns` is not 0)."""
        return (f"{source}: the header stamps of {a_topic} run {-self.shift_ns() * 1e-9:+.1f} s from those of "
                f"{b_topic} against the log's record time (clocks of two machines)")
