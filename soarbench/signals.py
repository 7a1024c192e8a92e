"""SIGTERM (a scheduler's stop, ``kill``, a launcher ending its workers) as an exception.

Inside :func:`sigterm_as_exception` the signal raises :class:`Interrupted` in the main thread,
so the run records INTERRUPTED on its way out. Python runs a signal's handler between any two
bytecodes, also inside a finaliser (``__del__``, say pyarrow's ``ParquetWriter`` collected by the
garbage collector); an exception raised there is not propagated, only printed ("Exception ignored
in ...", with a traceback) and dropped, and the run would go on. So the handler also keeps the
exception: :func:`raise_if_interrupted`, called after every step of the learning loops, raises it
again, as does the context when its body ends, and the print of a dropped one is left out
(``sys.unraisablehook``).
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

__all__ = ["Interrupted", "raise_if_interrupted", "sigterm_as_exception"]

_pending: list[Interrupted] = []  # raised by the handler, not seen to leave the context yet
_depth = [0]  # contexts entered and not left (train's around Hydra's, the run's inside it)


class Interrupted(BaseException):
    """SIGTERM (a scheduler's stop) turned into an exception so the run records INTERRUPTED.

    A BaseException, like KeyboardInterrupt: it passes Hydra's and the launchers' ``except
    Exception`` (no traceback report, no next job of a sweep) up to the command line.
    """


def raise_if_interrupted() -> None:
    """Raise the SIGTERM the handler raised where it was dropped (inside a finaliser), if any:
    once in the main thread (from here on it is an ordinary exception, and whoever catches it
    has handled it); a worker thread's run stops too, and leaves it to the main thread."""
    if _pending:
        if threading.current_thread() is threading.main_thread():
            raise _pending.pop(0)
        raise _pending[0]


@contextlib.contextmanager
def sigterm_as_exception() -> Iterator[None]:
    """SIGTERM raises :class:`Interrupted` in the main thread while inside (else nothing).

    One dropped inside a finaliser after the body's last check is raised when the body ends
    (where an undropped one would already have been); what is pending is kept until the
    outermost context is left, so a nested one cannot lose it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        exc = Interrupted(f"signal {signum}")
        _pending.append(exc)
        raise exc

    def unraisable(info: Any) -> None:  # a finaliser's dropped exception
        if not isinstance(info.exc_value, Interrupted):
            old_hook(info)  # others are printed as before

    if _depth[0] == 0:
        _pending.clear()
    _depth[0] += 1
    old_hook = sys.unraisablehook
    old = signal.signal(signal.SIGTERM, handler)
    sys.unraisablehook = unraisable
    try:
        yield
        raise_if_interrupted()
    finally:
        signal.signal(signal.SIGTERM, old)
        sys.unraisablehook = old_hook
        _depth[0] -= 1
        if _depth[0] == 0:
            _pending.clear()
