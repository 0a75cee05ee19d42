"""The learning's files (a dataset, a model): one ``.npz`` of arrays and a JSON header, written
whole or not at all and never over an existing file, read with a clear refusal of anything else."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files import write_atomically


def save_npz(path, what: str, header: dict, arrays: dict, compressed: bool = False) -> Path:
    """Write ``header`` (JSON) and ``arrays`` to ``path`` (``.npz``), atomically; an existing file
    is refused (nothing a user made is overwritten). ``what`` names the file in messages."""
    path = Path(path)
    if path.suffix != ".npz":
        raise InputError(path, "file name", f"a {what} file ends in .npz")
    if path.exists():
        raise InputError(path, "file", f"exists: a {what} file is never overwritten; choose another name")
    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, header=np.array(json.dumps(header, default=repr)), **arrays)
    write_atomically(path, lambda tmp: tmp.write_bytes(buf.getvalue()))
    return path


def read_npz(path, what: str, read):
    """``read(header, npz)`` of the file at ``path``: refused where it does not exist or is not a
    ``what`` file (not an npz, no header, an array missing)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file", "does not exist")
    try:
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):  # a .npy array: not an archive of arrays
            raise ValueError("a single array, not an archive with a header")
        with loaded as z:
            return read(json.loads(str(z["header"])), z)
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile) as e:
        raise InputError(path, "file", f"is not a workbench {what} file ({type(e).__name__}: {e})") from None
