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
    tmp = path.with_name(f".{path.name}.partial")
    try:
        write(tmp)
        os.replace(tmp, path)
    except OSError as e:  # name the file the user asked for, not the temporary one
        raise OSError(e.errno, e.strerror or str(e), str(path)) from None
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text_atomically(path: str | Path, text: str) -> None:
    write_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
