"""Write an output file or folder completely or not at all.

    with atomic_output(path) as tmp:    # tmp sits beside path, with the same suffix
        write_everything_to(tmp)
    # here path exists and is complete; on any exception (Ctrl-C too) tmp is gone and path untouched
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

__all__ = ["atomic_output"]


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    elif p.exists() or p.is_symlink():
        p.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """Yield a fresh temporary path beside ``path``; rename it to ``path`` if the block succeeds.

    Raises FileExistsError if ``path`` exists and ``overwrite`` is False. The temporary path does not
    exist when yielded, so the caller may create a file or a folder there.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} already exists; remove it or pass overwrite=True (--overwrite)")
    path.parent.mkdir(parents=True, exist_ok=True)
    holder = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
    tmp = holder / path.name
    try:
        yield tmp
        if not tmp.exists():
            raise RuntimeError(f"nothing was written to {tmp}")
        if path.exists():
            old = holder / (path.name + ".old")
            os.replace(path, old)
        os.replace(tmp, path)
    finally:
        _remove(holder)
