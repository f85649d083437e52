"""Ctrl-C and SIGTERM that reach through IPOPT.

CasADi polls for signals while IPOPT runs, so Python runs the signal's handler there. But
the KeyboardInterrupt that the handler raises ends only that one IPOPT solve: CasADi turns
it into the solve's status (``NonIpopt_Exception_Thrown``) and returns, and the program
would go on as after a failed solve (a ``bench-solver`` or a run with the IPOPT backend,
which spend most of their time in IPOPT, could not be stopped but by SIGKILL). The
handler here also notes the signal, and :func:`check`, which the IPOPT backend calls after
each solve, raises the KeyboardInterrupt again where Python sees it.

The command line installs :func:`handler` for SIGINT and SIGTERM (``platoonlc.cli``); a
program that calls the package may do the same with :func:`installed`.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

_pending = threading.Event()


def handler(signum, frame) -> None:
    """A signal handler: note the interrupt, and raise KeyboardInterrupt as Ctrl-C does."""
    _pending.set()
    raise KeyboardInterrupt


def check() -> None:
    """Raise KeyboardInterrupt if :func:`handler` has run since :func:`installed` began
    (a signal that a solver took for its own)."""
    if _pending.is_set():
        raise KeyboardInterrupt


@contextmanager
def installed(signums: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[None]:
    """:func:`handler` for these signals while the block runs (in the main thread only,
    where Python lets a program set handlers; elsewhere the block runs as it is), the
    previous handlers after it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _pending.clear()
    previous = {s: signal.signal(s, handler) for s in signums}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        _pending.clear()
