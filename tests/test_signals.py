"""sigterm_as_interrupt: a stop that arrives while a finaliser runs is not lost (CI saw `evaluate benchmark` run
to the end and exit 0 after a SIGTERM that landed in llvmlite's ObjectRef.__del__)."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

# The signal is sent from inside a __del__, so its handler raises there, where CPython ignores any exception
# ("Exception ignored in ...") and goes on; the loop after the ``del`` shows whether the stop came back.
_SCRIPT = """
import os, signal, sys, time
from fusetrack._signals import sigterm_as_interrupt

# Python's own Ctrl-C handler, as in a terminal: a child of a non-interactive shell's background job starts with
# SIGINT ignored, and then Python installs none
signal.signal(signal.SIGINT, signal.default_int_handler)

class Finalised:
    def __del__(self):
        os.kill(os.getpid(), signal.{signal_name})
        for _ in range(10_000):
            pass

try:
    with sigterm_as_interrupt():
        finalised = Finalised()
        del finalised
        started = time.monotonic()
        while time.monotonic() - started < 5.0:  # the stop comes back within 10 ms
            pass
        print("ran to the end")
except KeyboardInterrupt as stop:
    print("stopped", *stop.args)
"""


@pytest.mark.parametrize(("signal_name", "expected"), [("SIGTERM", "stopped SIGTERM"), ("SIGINT", "stopped")])
def test_an_interrupt_swallowed_by_a_finaliser_is_delivered_again(signal_name: str, expected: str) -> None:
    run = subprocess.run([sys.executable, "-c", _SCRIPT.format(signal_name=signal_name)],
                         capture_output=True, text=True, timeout=60)
    assert run.stdout.strip() == expected, (run.stdout, run.stderr)


def test_the_previous_handlers_come_back_on_exit() -> None:
    from fusetrack._signals import sigterm_as_interrupt

    handler_before, hook_before = signal.getsignal(signal.SIGTERM), sys.unraisablehook
    with sigterm_as_interrupt():
        assert signal.getsignal(signal.SIGTERM) is not handler_before
        assert sys.unraisablehook is not hook_before
    assert signal.getsignal(signal.SIGTERM) is handler_before and sys.unraisablehook is hook_before
