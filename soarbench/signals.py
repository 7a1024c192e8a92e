"""SIGTERM (a scheduler's stop, ``kill``, a launcher ending its workers) as an exception, and
neither it nor a Ctrl-C lost inside a finaliser.

Inside :func:`sigterm_as_exception` SIGTERM raises :class:`Interrupted` in the main thread, so
the run records INTERRUPTED on its way out; SIGINT (Ctrl-C) raises KeyboardInterrupt as Python's
own handler does. Python runs a signal's handler between any two bytecodes, also inside a
finaliser (``__del__``, say pyarrow's ``ParquetWriter`` collected by the garbage collector); an
exception raised there is not propagated, only printed ("Exception ignored in ...", with a
traceback) and dropped, and the run would go on. So both handlers also keep the exception:
:func:`raise_if_interrupted`, called after every step of the learning loops, raises it again, as
does the context when its body ends, and the print of a dropped one is left out
(``sys.unraisablehook``). A SIGINT handler other than Python's default (a launcher's, or
SIG_IGN) is left in place.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

__all__ = ["Interrupted", "raise_if_interrupted", "sigterm_as_exception"]

# raised by a handler (Interrupted, KeyboardInterrupt), not yet seen to leave the context
_pending: list[BaseException] = []
_depth = [0]  # contexts entered and not left (train's around Hydra's, the run's inside it)


class Interrupted(BaseException):
    """SIGTERM (a scheduler's stop) turned into an exception so the run records INTERRUPTED.

    A BaseException, like KeyboardInterrupt: it passes Hydra's and the launchers' ``except
    Exception`` (no traceback report, no next job of a sweep) up to the command line.
    """


def raise_if_interrupted() -> None:
    """Raise the SIGTERM or Ctrl-C a handler raised where it was dropped (inside a finaliser):
    once in the main thread (from here on it is an ordinary exception, and whoever catches it
    has handled it); a worker thread's run stops too, and leaves it to the main thread."""
    if _pending:
        if threading.current_thread() is threading.main_thread():
            raise _pending.pop(0)
        raise _pending[0]


def _forget(exc: BaseException | None) -> None:
    """``exc`` and the exceptions it was raised while handling are no longer pending: it has
    left a context (propagated, not dropped), so whoever catches it has handled it."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        _pending[:] = [p for p in _pending if p is not exc]
        exc = exc.__context__


@contextlib.contextmanager
def sigterm_as_exception() -> Iterator[None]:
    """SIGTERM raises :class:`Interrupted` in the main thread while inside (else nothing), and
    SIGINT KeyboardInterrupt (where Python's default handler was in place).

    One dropped inside a finaliser after the body's last check is raised when the body ends
    (where an undropped one would already have been); what is pending is kept until the
    outermost context is left, so a nested one cannot lose it. One that leaves a context (it
    propagated, or was raised again) is no longer pending: whoever catches it has handled it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:  # SIGTERM, and SIGINT as Python's own does
        exc = KeyboardInterrupt() if signum == signal.SIGINT else Interrupted(f"signal {signum}")
        _pending.append(exc)
        raise exc

    def unraisable(info: Any) -> None:  # a finaliser's dropped exception
        if not any(info.exc_value is exc for exc in _pending):
            old_hook(info)  # others are printed as before

    if _depth[0] == 0:
        _pending.clear()
    _depth[0] += 1
    old_hook = sys.unraisablehook
    old = signal.signal(signal.SIGTERM, handler)
    old_int = signal.getsignal(signal.SIGINT)
    if old_int is signal.default_int_handler:
        signal.signal(signal.SIGINT, handler)
    sys.unraisablehook = unraisable
    try:
        yield
        raise_if_interrupted()
    except BaseException as exc:  # it propagated: an outer check must not raise it again
        _forget(exc)
        raise
    finally:
        signal.signal(signal.SIGTERM, old)
        if old_int is signal.default_int_handler:
            signal.signal(signal.SIGINT, old_int)
        sys.unraisablehook = old_hook
        _depth[0] -= 1
        if _depth[0] == 0:
            _pending.clear()
