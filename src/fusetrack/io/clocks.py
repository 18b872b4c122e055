"""Header clocks against a log's record time: a topic stamped by another machine's clock.

A recorded log gives every message two times: its header stamp (the sensor driver's clock) and its record time
(the recorder's). On one machine they differ by the transport delay, tens of milliseconds; a sensor on another
machine whose clock is not synchronised runs seconds to minutes off (one of Leigh et al.'s following logs: its
scans 130 s from their record time, ``../shared/data/README.md``). Two topics' header stamps are comparable only
when their offsets from record time agree; otherwise one is moved onto the other's clock by the difference.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Two topics' header clocks differ when their offsets from record time are more than this apart [ns]. Transport
#: delays differ by tens of milliseconds (leg_tracker's benchmark bags: scans recorded 62-71 ms after their stamp,
#: odometry 0-28 ms); a clock that is not synchronised by seconds or more.
CLOCK_MISMATCH_NS = 1_000_000_000
#: A topic's offset from record time is the median over its first this many messages [-].
CLOCK_SAMPLES = 50


@dataclass
class ClockOffset:
    """One topic's header clock against record time: the median of ``header − record`` [ns] over its first
    :data:`CLOCK_SAMPLES` messages (then fixed: an unsynchronised clock's offset is a constant, the transport's
    jitter is not)."""

    samples: list[int] = field(default_factory=list)
    median_ns: int | None = None

    def add(self, header_ns: int, record_ns: int) -> None:
        if len(self.samples) < CLOCK_SAMPLES:
            self.samples.append(int(header_ns) - int(record_ns))
            self.median_ns = int(np.median(self.samples))

    def shift_to(self, other: ClockOffset) -> int:
        """What to add to this topic's header stamps to put them on ``other``'s clock [ns]: 0 while either is
        unknown or the two agree within :data:`CLOCK_MISMATCH_NS`."""
        if self.median_ns is None or other.median_ns is None:
            return 0
        shift = other.median_ns - self.median_ns
        return shift if abs(shift) > CLOCK_MISMATCH_NS else 0
