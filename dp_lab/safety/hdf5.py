"""HDF5 writes that end in one clean OSError on a full or failing disk, never in a crash.

HDF5 cannot recover from a write that fails: once one has (ENOSPC, EDQUOT, EIO), closing the file
fails again, and h5py's clean-up of the objects still open can then die in a segmentation fault
(h5py issue 914, "bug-in-external-lib"; measured here: ``merge`` and ``states-to-obs`` into a 16 KiB
tmpfs exited 139 and left their temporaries). So dp_lab never lets HDF5 see a failed write:

    with hdf5_file(tmp, "w") as f:   # an h5py.File over a guarded Python file (h5py's fileobj driver)
        for demo in demos:
            f.room()                 # raises the disk's OSError as soon as one write has failed
            write(f, demo)
    # leaving the block raises that OSError too, after HDF5 has closed cleanly

The guard writes through to the real file until the first failure. From then on it drops every
write and reports it done, so HDF5 finishes and closes normally; the stored error is raised once the
file is closed, and the caller's ``Output.write`` removes the temporary as it does for any error.
What HDF5 reads back of a dropped write reads as zeros; an HDF5 error from that is replaced by the
disk's error, the real cause.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Iterator

__all__ = ["hdf5_file"]


class _Guard:
    """A file for h5py's fileobj driver that never hands HDF5 a failed write (see the module docstring)."""

    def __init__(self, path: Path, mode: str):
        flags = os.O_RDWR | (os.O_CREAT | os.O_TRUNC if mode == "w" else 0)
        self.fd = os.open(path, flags | getattr(os, "O_CLOEXEC", 0), 0o644)
        self.path, self.pos, self.error = path, 0, None

    def __repr__(self) -> str:   # h5py names a file-object file by this: ``f.filename``, its messages
        return str(self.path)

    # the methods h5py's fileobj driver calls: seek, tell, read(into), write, truncate, flush
    def seek(self, pos: int, whence: int = 0) -> int:
        self.pos = os.lseek(self.fd, pos, whence)
        return self.pos

    def tell(self) -> int:
        return self.pos

    def readinto(self, buf) -> int:
        view = memoryview(buf).cast("B")
        n = os.preadv(self.fd, [view], self.pos)
        self.pos += n
        return n

    def read(self, size: int = -1) -> bytes:
        data = os.pread(self.fd, size if size >= 0 else os.fstat(self.fd).st_size, self.pos)
        self.pos += len(data)
        return data

    def write(self, buf) -> int:
        view = memoryview(buf).cast("B")
        if self.error is None:
            done = 0
            try:
                while done < len(view):   # the driver ignores short writes, so none may be left short
                    done += os.pwrite(self.fd, view[done:], self.pos + done)
            except OSError as exc:
                self.error = exc
        self.pos += len(view)
        return len(view)

    def truncate(self, size: int | None = None) -> int:
        size = self.pos if size is None else size
        if self.error is None:
            try:
                os.ftruncate(self.fd, size)
            except OSError as exc:
                self.error = exc
        return size

    def flush(self) -> None:
        pass   # every write went straight to the file; durability is the commit's rename

    def room(self) -> None:
        """Raise the disk's error if a write has failed."""
        if self.error is not None:
            exc = self.error
            raise OSError(exc.errno, exc.strerror, str(self.path)) from None


@contextlib.contextmanager
def hdf5_file(path: str | os.PathLike, mode: str = "w") -> Iterator["object"]:
    """An ``h5py.File`` at ``path`` (mode "w": new or truncated; "a": an existing file changed) whose
    writes can't crash on a full disk; ``f.room()`` raises as soon as one has failed."""
    import h5py

    if mode not in ("w", "a"):
        raise ValueError(f"hdf5_file writes; mode must be 'w' or 'a', got {mode!r}")
    path = Path(path)
    guard = _Guard(path, mode)
    try:
        try:
            with h5py.File(guard, "w" if mode == "w" else "r+") as f:
                f.room = guard.room
                yield f
        except Exception:
            guard.room()   # the disk's error, where HDF5's is only a consequence of it
            raise
    finally:
        os.close(guard.fd)
    guard.room()
