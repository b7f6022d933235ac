"""Atomic file writes: a temporary file in the same folder, then a rename (a reader never sees a
half-written file; a killed write leaves only a temporary file behind)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write a file atomically (temporary file in the same folder, then rename)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def remove_stale_temporaries(folder: Path) -> int:
    """Delete the temporary files that :func:`atomic_write_bytes` leaves in ``folder`` when its
    process is killed mid-write (``.NAME.XXXX.tmp``; the file NAME itself was never replaced, so
    nothing finished is lost).  Returns how many were removed.  Call it only when no other process
    writes into ``folder``."""
    n = 0
    for tmp in Path(folder).glob(".*.tmp"):
        if tmp.is_file():
            tmp.unlink()
            n += 1
    return n


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())
