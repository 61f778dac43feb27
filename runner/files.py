"""Output files of every command: never an input, never a device or a folder, one writer.

The policy (the README's "Output files"), the same for ``run -o``, ``export -o``, ``replay -o``,
``plot -o``, ``reproduce --out``, ``sweep --out`` and ``build --out``:

- an existing regular output file is replaced, as the command's documented default outputs
  are meant to be re-made by running the command again;
- an output that is also an input of the same command (the scenario, an FMU, the log read,
  the sweep file; compared by inode, so links and other spellings count) is refused;
- a folder given where a file is expected (or a file where a folder is expected) is refused;
- a device or FIFO (``/dev/null``, a named pipe) is written in place, never replaced by a
  regular file; a symlink is followed, and its target replaced, not the link;
- ``-`` means standard output, as in most Unix tools: a command that can write its output
  there (``export`` of a CSV table) does so, every other one refuses it and says what to give
  instead (it never writes a file named ``-``);
- tables and figures are written to a temporary file in the target's folder and renamed over
  the target when complete; a log is written in place (a killed run leaves what it logged where
  the user looks for it) under an exclusive lock, so that a second writer is refused.
"""

from __future__ import annotations

import contextlib
import os
import stat
from collections.abc import Iterable, Iterator
from pathlib import Path

from runner.errors import InputError

StrPath = str | os.PathLike[str]

#: How a user names standard output where an output file is expected.
STDOUT = "-"


def is_stdout(path: StrPath) -> bool:
    """Whether an output argument means standard output (``-``).

    ``./-`` normalizes to ``-`` too (as a :class:`~pathlib.Path` does); a file named ``-``
    can still be given with a folder in its path (``out/-``, an absolute path).
    """
    return os.fspath(path) == STDOUT


def refuse_stdout(path: StrPath | None, option: str, why: str, instead: str) -> None:
    """Refuse ``-`` (standard output) as an output this command cannot write to a stream.

    Parameters
    ----------
    path
        The output as the user gave it (``None``: not given).
    option
        How the user gave it (``-o``, ``--out``), for the message.
    why
        Why this output cannot go to standard output.
    instead
        What to give instead (``give a file name, e.g. -o run.mcap``).

    Raises
    ------
    runner.errors.InputError
        ``path`` is ``-``.
    """
    if path is not None and is_stdout(path):
        raise InputError(f"{option} -: '-' means standard output, but {why}; {instead}")


def _stat(path: Path) -> os.stat_result | None:
    try:
        return path.stat()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise InputError(f"{path}: cannot use as output: {exc.strerror}") from None


def _same(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_output(path: StrPath, inputs: Iterable[StrPath] = (), option: str = "-o") -> Path:
    """Refuse an output file that is an input of the command, or a folder.

    Parameters
    ----------
    path
        The output file.
    inputs
        Every file the same command reads.
    option
        How the user gave it, for messages.
    """
    refuse_stdout(path, option, "this output cannot be written to standard output",
                  "give a file name")
    p = Path(path)
    st = _stat(p)
    if st is None:
        if p.parent.exists() and not p.parent.is_dir():
            raise InputError(f"{option} {p}: {p.parent} is not a folder")
        return p
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"{option} {p}: is a folder; give a file name")
    for inp in inputs:
        if _same(p, Path(inp)):
            raise InputError(f"{option} {p}: is an input of this command ({inp}); "
                             "choose another output file")
    return p


def check_output_dir(path: StrPath, inputs: Iterable[StrPath] = (), option: str = "--out"
                     ) -> Path:
    """Refuse an output folder that exists as something else, or that is an input (or ``-``)."""
    refuse_stdout(path, option, "this command writes a folder of files",
                  "give a folder name")
    p = Path(path)
    st = _stat(p)
    if st is not None and not stat.S_ISDIR(st.st_mode):
        raise InputError(f"{option} {p}: exists and is not a folder; give a folder")
    for inp in inputs:
        if st is not None and _same(p, Path(inp)):
            raise InputError(f"{option} {p}: is an input of this command ({inp})")
    for parent in p.parents:
        pst = _stat(parent)
        if pst is not None:
            if not stat.S_ISDIR(pst.st_mode):
                raise InputError(f"{option} {p}: {parent} is not a folder")
            break
    return p


def replaceable(path: StrPath) -> bool:
    """Whether ``path`` (symlinks followed) is missing or a regular file."""
    st = _stat(Path(path))
    return st is None or stat.S_ISREG(st.st_mode)


@contextlib.contextmanager
def replace_file(path: StrPath, inputs: Iterable[StrPath] = (), option: str = "-o"
                 ) -> Iterator[Path]:
    """Where to write ``path``: a temporary file renamed over it when the block ends cleanly.

    A device or FIFO is written in place (the path itself is yielded); a symlink's target
    is the file replaced. On an exception, the temporary file is removed and ``path`` is left
    as it was.
    """
    p = check_output(path, inputs, option)
    if not replaceable(p):
        yield p
        return
    target = Path(os.path.realpath(p))
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.part")
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"{tmp} was not written")
        os.replace(tmp, target)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def open_locked(path: StrPath, inputs: Iterable[StrPath] = (), option: str = "-o") -> int:
    """Open an output for writing in place under an exclusive lock; the descriptor.

    A regular file is truncated once the lock is held (never before: a second writer must not
    destroy the first one's file). The lock lasts as long as the descriptor (or a copy of it,
    in a child process) is open.

    Raises
    ------
    runner.errors.InputError
        Another process holds the lock, or the path cannot be used.
    """
    import fcntl

    p = check_output(path, inputs, option)
    regular = replaceable(p)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o666)
    except OSError as exc:
        raise InputError(f"{option} {p}: cannot write: {exc.strerror}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise InputError(f"{option} {p}: another process is writing this file; wait for it "
                         "to finish or choose another output") from None
    except OSError:
        pass  # a device or file system without locks: written without one
    if regular:
        os.ftruncate(fd, 0)
    return fd


def check_unlocked(path: StrPath, option: str = "-o") -> None:
    """Refuse, before any work, an output another process is writing (holds its lock)."""
    import fcntl

    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        return  # missing (or unreadable: open_locked reports it)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise InputError(f"{option} {path}: another process is writing this file; wait for it "
                         "to finish or choose another output") from None
    except OSError:
        pass
    finally:
        os.close(fd)
