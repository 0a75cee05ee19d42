"""Files the user keeps (results, tables, report pages) are written whole or not at all."""

from __future__ import annotations

import os
from pathlib import Path


def write_atomically(path: str | Path, write) -> None:
    """``write(temporary_path)``, then the temporary file (beside ``path``) renamed onto ``path``:
    a full disk or an interrupt leaves the previous file as it was, or none, never a truncated
    one; a failed write removes the temporary file."""
    path = Path(path)
    if path.exists() and not path.is_file():  # a folder, a device (/dev/full), a pipe: never replaced by a file
        raise OSError(21, "is not a regular file", str(path))
    import tempfile

    try:  # a name of its own: two writers of the same file never share a temporary file
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent if str(path.parent) else ".")
        os.close(fd)
    except OSError as e:
        raise OSError(e.errno, e.strerror or str(e), str(path)) from None
    tmp = Path(name)
    try:
        write(tmp)
        # mkstemp makes the file private (0600): give it the mode a plain open() would have
        os.chmod(tmp, path.stat().st_mode & 0o777 if path.exists() else 0o666 & ~_umask())
        os.replace(tmp, path)
    except OSError as e:  # name the file the user asked for, not the temporary one
        raise OSError(e.errno, e.strerror or str(e), str(path)) from None
    finally:
        if tmp.exists():
            tmp.unlink()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomically(path: str | Path, text: str) -> None:
    write_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
