"""Result files written atomically and durably: a reader never sees a half-written file,
and a run killed mid-write leaves the previous file (or none), never a truncated one.

Every output goes through :func:`atomic_path`: the content is written to a unique temporary
file in the target's folder, flushed to disk (``fsync``), renamed over the target, and the
folder's entry is flushed too; on any error the temporary file is removed.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

#: the mode of a result file before the umask (as ``open`` would create it)
FILE_MODE = 0o666


#: the random characters :func:`tempfile.mkstemp` puts in a name
RANDOM_CHARS = 8
#: the longest file name where the file system does not say (Linux's NAME_MAX) [bytes]
NAME_MAX = 255


def _name_max(folder: Path) -> int:
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return NAME_MAX


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fsync_path(path: Path, directory: bool = False) -> None:
    fd = os.open(path, os.O_RDONLY | (os.O_DIRECTORY if directory else 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path to write ``path``'s content to; on leaving the block it becomes
    ``path`` (atomically, durably), or is removed if the block raised."""
    path = Path(path)
    # The temporary name keeps the target's extension (writers that pick a format from it)
    # and fits the file system's limit on a name: a long target's name is shortened in it.
    suffix = f".tmp{path.suffix}"
    room = _name_max(path.parent) - len(suffix.encode()) - RANDOM_CHARS - 2
    stem = path.name.encode()[:max(room, 0)].decode(errors="ignore")
    fd, name = tempfile.mkstemp(prefix=f".{stem}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    os.chmod(tmp, FILE_MODE & ~_umask())  # mkstemp makes 0600; results are for reading
    try:
        yield tmp
        _fsync_path(tmp)
        tmp.replace(path)
        _fsync_path(path.parent, directory=True)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` through :func:`atomic_path`."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def savefig_atomic(fig, path: Path, **kwargs) -> None:
    """``fig.savefig`` to ``path`` through :func:`atomic_path` (the format from ``path``)."""
    kwargs.setdefault("format", Path(path).suffix.lstrip(".") or "png")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **kwargs)


def read_utf8(path: Path, error: type[Exception], what: str) -> str:
    """The UTF-8 text of ``path``; a file that cannot be read, or is not UTF-8, raises
    ``error`` with one line naming it as ``what`` (e.g. "config file")."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{what} {path} is not UTF-8 text ({exc.reason} at byte "
                    f"{exc.start})") from None
