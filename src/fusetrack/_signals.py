"""SIGTERM as Ctrl-C: one context manager for every command and long run."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Inside, SIGTERM raises a KeyboardInterrupt("SIGTERM") as Ctrl-C does, so every ``with`` block closes (an
    unzipped temporary bag is removed, outputs are flushed) and a run can keep what it computed. Main thread
    only (elsewhere a no-op); the previous handlers are restored on exit.

    A signal handler raises in whatever Python code runs at that moment. When that is a finaliser (a ``__del__``,
    e.g. llvmlite's ``ObjectRef.__del__`` as numba frees a compiled module, or a weakref callback), CPython prints
    "Exception ignored" and carries on, and the stop is lost: the run went on to the end and exited 0. So inside,
    an interrupt swallowed that way is delivered again: a helper thread re-sends its signal 10 ms later, and it
    raises in the main thread outside the finaliser (sent from the hook itself, it would raise inside the hook,
    where CPython ignores exceptions too)."""
    import os
    import signal
    import sys
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: object) -> None:
        raise KeyboardInterrupt("SIGTERM")

    previous_unraisable_hook = sys.unraisablehook

    def deliver_swallowed_interrupts_again(unraisable: sys.UnraisableHookArgs) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            lost = signal.SIGTERM if unraisable.exc_value.args == ("SIGTERM",) else signal.SIGINT
            threading.Thread(target=_send_later, args=(os.getpid(), lost), daemon=True).start()
            return
        previous_unraisable_hook(unraisable)

    previous = signal.signal(signal.SIGTERM, stop)
    sys.unraisablehook = deliver_swallowed_interrupts_again
    try:
        yield
    finally:
        sys.unraisablehook = previous_unraisable_hook
        signal.signal(signal.SIGTERM, previous)


def _send_later(pid: int, signum: int) -> None:
    """Send ``signum`` to ``pid`` after 10 ms (the unraisable hook that started this thread has returned by then)."""
    import os
    import time

    time.sleep(0.01)
    os.kill(pid, signum)
