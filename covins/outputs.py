"""Writing result folders so that nothing half-written is ever left behind.

Every command writes its files into a fresh temporary folder beside the
destination, and only when all of them are complete moves them into place:
the destination folder is renamed into place as a whole when it did not
exist, otherwise each file is replaced atomically (``os.replace``). An error
or an interruption before that point leaves the destination as it was.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import uuid
from collections.abc import Iterator
from pathlib import Path

__all__ = ["atomic_directory", "swap_directory"]


@contextlib.contextmanager
def atomic_directory(destination: str | Path) -> Iterator[Path]:
    """Yield a temporary folder; on success, move its contents to ``destination``.

    Examples
    --------
    >>> with atomic_directory("out") as tmp:          # doctest: +SKIP
    ...     (tmp / "summary.json").write_text("{}")
    """
    destination = Path(destination)
    destination.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{destination.name}.tmp-", dir=destination.parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(staging, 0o777 & ~umask)       # mkdtemp makes it 0700; a result folder is not private
    try:
        yield staging
        if not destination.exists():
            os.replace(staging, destination)
            return
        if not destination.is_dir():
            raise NotADirectoryError(f"{destination} exists and is not a folder")
        for item in sorted(staging.rglob("*")):
            target = destination / item.relative_to(staging)
            if item.is_dir():
                target.mkdir(exist_ok=True)
            else:
                os.replace(item, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def swap_directory(new: str | Path, folder: str | Path) -> None:
    """Put the finished folder ``new`` where ``folder`` is, as a whole.

    An existing ``folder`` is first renamed aside to ``.<name>.old-<pid>-<id>``
    (the pid lets a later run tell a crashed swap from one in progress), then
    ``new`` is renamed into place and the old one removed; if the second
    rename fails the old folder is put back. A reader sees the old folder or
    the new one, never a mixture.
    """
    new, folder = Path(new), Path(folder)
    if not folder.exists():
        os.rename(new, folder)
        return
    old = folder.parent / f".{folder.name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    os.rename(folder, old)
    try:
        os.rename(new, folder)
    except BaseException:
        os.rename(old, folder)
        raise
    shutil.rmtree(old, ignore_errors=True)
