"""Writing output files so that a failure never leaves a half-written one behind."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

from smartweldd.errors import ConfigError, OutputError


def _new_file_mode() -> int:
    # what open() would give a new file: 0666 less the umask (mkstemp's 0600 would hide the file from the HMI
    # user and the operator's tools); os.umask can only be read by setting it, so set it straight back
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def write_text_atomic(path: Path, text: str, *, encoding: str = "utf-8") -> None:
    """Write ``text`` to a temporary file beside ``path``, then rename it over ``path`` (atomic on POSIX).

    The new file keeps the permission bits of the file it replaces (a new file gets 0666 less the umask). It is
    fsynced before the rename and the folder after it, so a power cut leaves the old file or the new one,
    never an empty one.
    """
    try:
        mode = path.stat().st_mode & 0o7777
    except FileNotFoundError:
        mode = _new_file_mode()
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding=encoding, newline="\n") as f:
            f.write(text)
            f.flush()
            os.fchmod(f.fileno(), mode)
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def _fsync_dir(folder: Path) -> None:
    try:
        dfd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return  # not every file system lets a folder be opened; the data itself is synced
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)


def check_writable_dir(path: Path, *, key: str) -> None:
    """Make sure ``path`` is a folder this process can create files in, creating it if missing.

    Called at start-up so a wrong ``data_dir`` stops the daemon with exit 2 naming the key, instead of the
    first recording failing minutes later. Raises ConfigError.
    """
    if path.exists() and not path.is_dir():
        raise ConfigError("names a file, not a folder", path=str(path), key=key)
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test.", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(f"folder is not writable: {exc.strerror}", path=str(path), key=key) from exc


def write_stdout(text: str) -> None:
    """Write ``text`` to stdout and flush it; a closed pipe or a full disk raises OutputError (exit 1)."""
    try:
        sys.stdout.write(text)
        sys.stdout.flush()
    except OSError as exc:  # BrokenPipeError included
        raise OutputError(f"cannot write to stdout: {exc.strerror or exc}") from exc


def flush_stdout() -> None:
    """Flush what the commands printed (small outputs sit in the buffer until here). Raises OutputError."""
    write_stdout("")


def detach_stdout() -> None:
    """After stdout failed: point it at /dev/null so the interpreter's own flush at exit does not print a
    second error or a traceback (Python docs, "Note on SIGPIPE")."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass  # stdout has no file descriptor (a test's capture): nothing will flush it at exit
