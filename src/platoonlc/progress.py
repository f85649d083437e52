"""Progress bars with an ETA (tqdm) for long work: drawn on a terminal only.

A bar goes to standard error and only when that is a terminal: in a log file or a pipe the
bars would be a mess of carriage returns, so there they are off, and ``platoonlc --quiet``
turns them off everywhere.
"""

from __future__ import annotations

import os
import sys

from tqdm import tqdm

_quiet = False


def set_quiet(quiet: bool) -> None:
    """Turn every bar of this process off (``--quiet``) or back on."""
    global _quiet
    _quiet = bool(quiet)


def shown() -> bool:
    """Whether bars are drawn: not --quiet, and standard error is a terminal."""
    return not _quiet and sys.stderr.isatty()


#: The size of a terminal that reports none (a pseudo-terminal of 0 x 0, as ``script -qc``
#: makes; tqdm would draw nothing there) [characters, lines].
FALLBACK_SIZE = (80, 24)


def _size() -> dict:
    """``ncols`` and ``nrows`` for tqdm where standard error is a terminal that reports a
    size of 0, else nothing (tqdm measures the terminal itself)."""
    try:
        size = os.get_terminal_size(sys.stderr.fileno())
    except (OSError, ValueError, AttributeError):
        return {}
    out = {}
    if size.columns == 0:
        out["ncols"] = FALLBACK_SIZE[0]
    if size.lines == 0:
        out["nrows"] = FALLBACK_SIZE[1]
    return out


def bar(iterable=None, *, show: bool = True, **kwargs) -> tqdm:
    """A tqdm bar on standard error, disabled unless ``show`` and :func:`shown`."""
    on = show and shown()
    if on:
        kwargs = {**_size(), **kwargs}
    return tqdm(iterable, disable=not on, file=sys.stderr, **kwargs)
