"""Progress bars with an ETA (tqdm) for long work: drawn on a terminal only.

A bar goes to standard error and only when that is a terminal: in a log file or a pipe the
bars would be a mess of carriage returns, so there they are off, and ``platoonlc --quiet``
turns them off everywhere.
"""

from __future__ import annotations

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


def bar(iterable=None, *, show: bool = True, **kwargs) -> tqdm:
    """A tqdm bar on standard error, disabled unless ``show`` and :func:`shown`."""
    return tqdm(iterable, disable=not (show and shown()), file=sys.stderr, **kwargs)
