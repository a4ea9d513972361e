"""Output safety: no dp_lab command destroys or changes a file it did not make. Every writer uses this.

    out = Output("runs/demo.hdf5", kind="demo", overwrite=False, reads=[])   # checked now, before any work
    ready(out)                                      # --dry-run stops here and prints the plan
    ...the work...
    with out.write() as tmp:                        # tmp: a fresh path in a hidden folder beside the output
        write_everything_to(tmp)
    # checked again, then renamed into place atomically: the output is the old one or the new one, whole

The rules, each tested in ``tests/test_safety.py``:

1. **Never replace what dp_lab did not make.** An existing output is replaced only with ``overwrite``
   and only if it carries dp_lab's mark of the same *kind*. The mark lives in the content, never in
   the name: an HDF5 root attribute ``dp_lab_kind``, a ``dp_lab_kind`` key in a JSON object or a
   checkpoint, a PNG text chunk, an MP4 comment, and for a folder a ``.dp_lab.json`` stamp that also
   lists the entries dp_lab put there (a folder holding anything else is never replaced).
2. **Never an input.** Not the same file (through links, ``..`` or a hard link), not a folder that
   holds an input, nothing inside an input folder. An output that is itself a symbolic link is refused.
3. **Checked before the work and again at the commit.** The commit holds a lock on the folder and
   renames only if the output is still what was checked. If another process wrote it meanwhile, this
   run's result is kept beside it under a ``.dp_lab-kept-`` name that the error prints.
4. **Temporaries are ours by name.** They sit in ``.<name>.dp_lab-tmp-<pid>-<start>-<random>/``
   beside the output. The next write to that folder removes those whose process is gone (SIGKILL),
   and puts back an output that a kill caught half-way through being replaced.
"""

from __future__ import annotations

import contextlib
import ctypes
import datetime
import errno
import fcntl
import json
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Callable, Iterator

__all__ = ["MARK", "STAMP", "OutputError", "DryRun", "Output", "as_output", "ready", "mark_of", "stamp_dir",
           "lock_dir", "replace_text", "committed", "png_metadata", "mp4_args", "check_reads", "write_json",
           "save_figure", "clean_stale"]

MARK = "dp_lab_kind"          # the mark's key in every format
STAMP = ".dp_lab.json"        # a folder's mark: {"dp_lab_kind": kind, "entries": [names dp_lab put there]}
_TMP = re.compile(r"^\.(?P<name>.+)\.dp_lab-tmp-(?P<pid>\d+)-(?P<start>\d+)-[^/]+$")
# What each file kind is written as; the other kinds are folders (replay_buffer, training_cache,
# train_run, quickstart).
SUFFIXES = {"demo": (".hdf5", ".h5"), "observations": (".hdf5", ".h5"), "checkpoint": (".pt",), "export": (".pt",),
            "eval": (".json",), "study": (".json",), "summary": (".json",), "plot": (".png",), "video": (".mp4",)}
_RUN_ENTRIES = {"checkpoint.pt", "metrics.jsonl", STAMP}
_ZARR_ENTRIES = {".zgroup", ".zattrs", "zarr.json", "data", "meta", "dp_lab_source.json", STAMP}
_ZARR_NAME = re.compile(r"^(\d+(\.\d+)*|\.zarray|\.zattrs|\.zgroup|zarr\.json|c)$")
_committed: list[Path] = []   # what this process has put in place, for "interrupted: kept ..." messages
DRY_RUN = False               # set by the CLI's --dry-run: ready() raises DryRun with the plan


class OutputError(ValueError):
    """An output that dp_lab refuses to write, with the reason and what to do, in one line."""


class DryRun(Exception):
    """Raised by :func:`ready` under --dry-run: the checks passed; the message is the plan."""


# -- marks -------------------------------------------------------------------------------------

def mark_of(path: str | os.PathLike) -> str | None:
    """The kind dp_lab marked ``path`` with, or None (absent, a link, unmarked, unreadable)."""
    p = Path(path)
    try:
        if p.is_symlink() or not p.exists():
            return None
        if p.is_dir():
            return _dir_mark(p)[0]
        suffix = p.suffix.lower()
        if suffix in (".hdf5", ".h5"):
            import h5py
            if not h5py.is_hdf5(p):
                return None
            with h5py.File(p, "r") as f:
                kind = f.attrs.get(MARK)
            return kind.decode() if isinstance(kind, bytes) else (str(kind) if kind is not None else None)
        if suffix == ".json":
            d = json.loads(p.read_text())
            return d.get(MARK) if isinstance(d, dict) else None
        if suffix == ".png":
            return _png_text(p).get(MARK)
        if suffix == ".mp4":
            return _mp4_mark(p)
        if suffix == ".pt":
            from .checkpoint import checkpoint_kind
            return checkpoint_kind(p)
    except Exception:  # noqa: BLE001 - unreadable means unmarked: it is left alone
        return None
    return None


def _dir_mark(p: Path) -> tuple[str | None, set[str] | None, dict | None]:
    """(kind, entries dp_lab put there, {subfolder: [files, bytes]} when written) of a folder.

    Folders of dp_lab <= 0.1 count too: a training cache (a zarr holding its source stamp file) and a
    training run (a dp_lab checkpoint and its metrics, nothing else).
    """
    stamp = p / STAMP
    if stamp.is_file() and not stamp.is_symlink():
        d = json.loads(stamp.read_text() or "{}")
        if isinstance(d, dict) and isinstance(d.get(MARK), str):
            return d[MARK], set(d.get("entries", [])) | {STAMP}, d.get("tree")
    old = p / "dp_lab_source.json"
    if old.is_file() and (p / ".zgroup").is_file() and (p / "meta").is_dir():
        if set(json.loads(old.read_text())) == {"file", "bytes", "mtime_ns"}:
            return "training_cache", _ZARR_ENTRIES, None
    names = set(os.listdir(p))
    if "checkpoint.pt" in names and names <= _RUN_ENTRIES and mark_of(p / "checkpoint.pt") == "checkpoint":
        return "train_run", _RUN_ENTRIES, None
    return None, None, None


def _tree(d: Path) -> dict:
    """{subfolder: [files, bytes]} of folder ``d``: what tells a folder dp_lab wrote from one changed since."""
    out = {}
    for sub in sorted(e for e in d.iterdir() if e.is_dir() and not e.is_symlink()):
        sizes = [f.stat().st_size for f in sub.rglob("*") if f.is_file() or f.is_symlink()]
        out[sub.name] = [len(sizes), sum(sizes)]
    return out


def _foreign(p: Path, kind: str) -> str | None:
    """Something in dp_lab's folder ``p`` that dp_lab did not put there, or None."""
    _, entries, tree = _dir_mark(p)
    extra = sorted(n for n in set(os.listdir(p)) - (entries or set()) if not _TMP.match(n))
    if extra:
        return repr(extra[0])
    if tree is not None:
        now = _tree(p)
        changed = [k for k in sorted(set(tree) | set(now)) if now.get(k) != tree.get(k)]
        return f"{changed[0]}/ changed since dp_lab wrote it (files added, removed or resized)" if changed else None
    if kind in ("replay_buffer", "training_cache"):   # an older cache, without a tree: zarr's names only
        for f in sorted(p.rglob("*")):
            rel = f.relative_to(p).parts
            if f.is_file() and rel[0] in ("data", "meta"):
                if not all(_ZARR_NAME.match(x) for x in (rel[1:] if len(rel) == 2 else rel[2:])):
                    return repr("/".join(rel))
    return None


def stamp_dir(d: str | os.PathLike, kind: str, entries: list[str] | None = None, tree: bool = False) -> None:
    """Mark folder ``d`` as dp_lab's ``kind``; ``entries`` are the names dp_lab put (or will put) in it.

    ``tree`` also records each subfolder's file count and size (for a folder written once, like a zarr).
    """
    d = Path(d)
    names = sorted(set(entries if entries is not None else os.listdir(d)) - {STAMP})
    stamp = {MARK: kind, "entries": names}
    if tree:
        stamp["tree"] = _tree(d)
    replace_text(d / STAMP, json.dumps(stamp))


def png_metadata(kind: str) -> dict:
    """``savefig(..., metadata=png_metadata(kind))`` marks a PNG."""
    return {MARK: kind, "Software": "dp_lab"}


def mp4_args(kind: str) -> list[str]:
    """ffmpeg arguments that mark an MP4 (a comment in its metadata)."""
    return ["-metadata", f"comment={MARK}={kind}"]


def _png_text(p: Path) -> dict:
    data = p.read_bytes()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        return {}
    out, i = {}, 8
    while i + 8 <= len(data):
        n, typ = int.from_bytes(data[i:i + 4], "big"), data[i + 4:i + 8]
        if typ == b"tEXt":
            key, _, value = data[i + 8:i + 8 + n].partition(b"\0")
            out[key.decode("latin-1")] = value.decode("latin-1")
        if typ == b"IEND":
            break
        i += 12 + n
    return out


def _mp4_mark(p: Path) -> str | None:
    size = p.stat().st_size
    with open(p, "rb") as f:   # ffmpeg writes the metadata in the moov box, at the end
        head = f.read(1 << 16)
        f.seek(max(0, size - (1 << 16)))
        tail = f.read()
    m = re.search(rb"dp_lab_kind=([a-z_]+)", head + tail)
    return m.group(1).decode() if m and head[4:8] == b"ftyp" else None


# -- checks ------------------------------------------------------------------------------------

def _identity(p: Path) -> tuple | None:
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        return None
    return st.st_dev, st.st_ino, st.st_mtime_ns, st.st_size


def _same(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_reads(path: Path, reads) -> None:
    """Raise OutputError if writing ``path`` could touch one of the inputs ``reads``."""
    real = path.resolve()
    for r in reads:
        if r is None:
            continue
        r = Path(r)
        rr = r.resolve()
        if rr == real or _same(path, r):
            raise OutputError(f"{path} is an input of this command ({r}); it is never overwritten: choose "
                              "another output path")
        if real in rr.parents:
            raise OutputError(f"{path} holds the input {r}; writing there could destroy it: choose another "
                              "output path")
        if rr in real.parents:
            raise OutputError(f"{path} lies inside the input {r}; outputs never go into an input: choose "
                              "another output path")


def _writable_from(p: Path) -> None:
    anc = p.parent
    while not anc.exists():
        anc = anc.parent
    if not anc.is_dir():
        raise OutputError(f"can't write {p}: {anc} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        why = "is on a read-only file system" if _read_only(anc) else "is not writable"
        raise OutputError(f"can't write {p}: {anc} {why}; choose an output somewhere writable")


def _read_only(d: Path) -> bool:
    try:
        return bool(os.statvfs(d).f_flag & os.ST_RDONLY)
    except OSError:
        return False


# -- the output -------------------------------------------------------------------------------

class Output:
    """One output path of one command, checked when made (see the module docstring)."""

    def __init__(self, path: str | os.PathLike, kind: str, overwrite: bool = False, reads=(), log=None):
        self.path = Path(os.path.abspath(path))
        self.shown = Path(path)
        self.kind, self.overwrite, self.reads = kind, overwrite, [Path(r) for r in reads if r is not None]
        self.log = log or (lambda msg: print(msg, file=sys.stderr))
        self.seen = self.check()

    def __repr__(self) -> str:
        return f"Output({str(self.shown)!r}, kind={self.kind!r})"

    def check(self) -> tuple | None:
        """Check the rules; return the path's identity now (None if absent) for the commit to compare."""
        p, shown = self.path, self.shown
        if p.is_symlink():
            raise OutputError(f"{shown} is a symbolic link; dp_lab never writes through or over a link: give "
                              "the real path")
        check_reads(p, self.reads)
        suffixes = SUFFIXES.get(self.kind)
        if suffixes and p.suffix.lower() not in suffixes:
            raise OutputError(f"{shown}: a {self.kind} file is written as {' or '.join(suffixes)}; give a path "
                              f"ending in {suffixes[0]}")
        if suffixes and p.is_dir():
            raise OutputError(f"{shown} is a folder, but this output ({self.kind}) is a file: give a file path")
        if p.exists() and not (p.is_dir() and not any(p.iterdir())):
            if not self.overwrite:
                raise OutputError(f"{shown} already exists; pass --overwrite (overwrite=True) to replace it, "
                                  "which dp_lab does only for its own outputs, or choose another path")
            kind = mark_of(p)
            if kind != self.kind:
                what = f"it is dp_lab's {kind}" if kind else "it has no dp_lab mark"
                raise OutputError(f"{shown} was not made by dp_lab as a {self.kind} ({what}), so it is left "
                                  "alone: move it yourself or choose another path")
            foreign = _foreign(p, kind) if p.is_dir() else None
            if foreign:
                raise OutputError(f"{shown} holds {foreign}, which dp_lab did not put there, so the folder is "
                                  "left alone: move that out or choose another path")
        _writable_from(p)
        return _identity(p)

    @contextlib.contextmanager
    def write(self) -> Iterator[Path]:
        """Yield a fresh path (not yet created) in a temporary folder beside the output; commit on success.

        Anything else the work needs (scratch files) may go in ``tmp.parent``; it is removed with it.
        """
        parent = self.path.parent
        parent.mkdir(parents=True, exist_ok=True)
        clean_stale(parent, self.log)
        holder = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.dp_lab-tmp-{os.getpid()}-{_START}-",
                                       dir=parent))
        tmp = holder / self.path.name
        try:
            yield tmp
            self._commit(tmp)
        except OSError as exc:   # a full or read-only disk: say which output, not which temporary
            if exc.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES):
                raise
            raise OSError(exc.errno, exc.strerror, str(self.shown)) from None
        finally:
            _rmtree(holder)

    def _commit(self, tmp: Path) -> None:
        if not tmp.exists():
            raise RuntimeError(f"nothing was written to {tmp}")
        if tmp.is_dir():
            if not (tmp / STAMP).exists():
                stamp_dir(tmp, self.kind, tree=True)
        elif tmp.suffix.lower() in (".hdf5", ".h5"):
            import h5py
            with h5py.File(tmp, "a") as f:
                f.attrs[MARK] = self.kind
        if mark_of(tmp) != self.kind:
            raise RuntimeError(f"dp_lab bug: {tmp} was written without its {self.kind} mark")
        with lock_dir(self.path.parent):
            if _identity(self.path) != self.seen:
                kept = self._keep(tmp)
                raise OutputError(f"{self.shown} was written by another process while this one worked; it "
                                  f"was left as it is, and this run's result is kept at {kept}")
            if self.seen is None or (self.path.is_dir() and not any(self.path.iterdir())):
                if self.seen is not None:
                    self.path.rmdir()                 # an empty folder: nothing of anyone's is lost
                _rename(tmp, self.path, _NOREPLACE)
            elif tmp.is_dir():
                try:
                    with lock_dir(self.path, wait=False, what="used"):   # e.g. a run still training in it
                        self._swap_dirs(tmp)
                except OutputError as exc:
                    raise OutputError(f"{exc}; this run's result is kept at {self._keep(tmp)}") from None
            else:
                os.replace(tmp, self.path)
        _committed.append(self.path)

    def _swap_dirs(self, tmp: Path) -> None:
        try:
            _rename(tmp, self.path, _EXCHANGE)   # atomic swap; the old folder is now at tmp
        except OSError:   # no renameat2 here: two renames, undone on an error or by clean_stale
            aside = tmp.parent / (self.path.name + ".old")
            os.rename(self.path, aside)
            try:
                os.rename(tmp, self.path)
            except BaseException:
                os.rename(aside, self.path)
                raise

    def _keep(self, tmp: Path) -> Path:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        suffix = "".join(self.path.suffixes[-1:])
        stem = self.path.name[: len(self.path.name) - len(suffix)] if suffix else self.path.name
        kept = self.path.with_name(f"{stem}.dp_lab-kept-{stamp}-{os.getpid()}{suffix}")
        os.rename(tmp, kept)
        _committed.append(kept)
        return kept


def as_output(target: "Output | str | os.PathLike", kind: str | tuple[str, ...], overwrite: bool = False,
              reads=()) -> Output:
    """``target`` if it is an Output already checked by the caller (of ``kind``, or one of the kinds in a
    tuple), else a new one of ``kind`` (the tuple's first) for that path."""
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if isinstance(target, Output):
        if target.kind not in kinds:
            raise ValueError(f"{target} is not a {' or '.join(kinds)} output")
        return target
    return Output(target, kinds[0], overwrite=overwrite, reads=reads)


def ready(*outputs: Output | None) -> None:
    """Call once every output is checked and before the work: refuses two outputs at one path, and
    under --dry-run raises :class:`DryRun` with what would be written."""
    outs = [o for o in outputs if o is not None]
    paths = [o.path for o in outs]
    for i, p in enumerate(paths):
        if p in paths[:i] or any(q in p.parents or p in q.parents for q in paths[:i]):
            raise OutputError(f"two outputs of this command overlap at {outs[i].shown}; give each its own path")
    if DRY_RUN:
        lines = [f"would {'replace' if o.seen else 'write'} {o.shown} ({o.kind})" for o in outs]
        raise DryRun("dry run, nothing written; checks passed:\n" + "\n".join(lines or ["(no outputs)"]))


def write_json(target: "Output", obj: dict) -> Path:
    """Write ``obj`` as JSON (with its mark) to a checked output, atomically."""
    with target.write() as tmp:
        tmp.write_text(json.dumps({MARK: target.kind, **obj}, indent=2))
    return target.shown


def save_figure(target: "Output", fig, **savefig_kw) -> Path:
    """Save a matplotlib figure as a marked PNG to a checked output, atomically."""
    if target.path.suffix.lower() != ".png":
        raise ValueError(f"{target.shown}: figures are written as .png")
    with target.write() as tmp:
        fig.savefig(tmp, metadata=png_metadata(target.kind), **savefig_kw)
    return target.shown


def committed() -> list[Path]:
    """Paths this process has put in place so far, oldest first."""
    return list(_committed)


# -- locks, renames, cleanup ------------------------------------------------------------------

_held: set[str] = set()   # folders this process holds locked (a nested lock_dir is then a no-op)


@contextlib.contextmanager
def lock_dir(d: Path, wait: bool = True, what: str = "written") -> Iterator[None]:
    """An exclusive lock on folder ``d`` among dp_lab processes (released when the process dies).

    ``wait=False`` fails at once with an OutputError if another process holds it.
    """
    key = os.path.realpath(d)
    if key in _held:
        yield
        return
    fd = os.open(d, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            raise OutputError(f"{d} is being {what} by another dp_lab process right now; wait for it to "
                              "finish or choose another path") from None
        _held.add(key)
        try:
            yield
        finally:
            _held.discard(key)
    finally:
        os.close(fd)


def replace_text(path: Path, text: str) -> None:
    """Write a small text file of dp_lab's own atomically (a temp beside it, then a rename)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.dp_lab-tmp-{os.getpid()}-{_START}-", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)   # as open() would have made it, not mkstemp's 0600
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


_NOREPLACE, _EXCHANGE = 1, 2   # renameat2 flags
_libc = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None


def _rename(src: Path, dst: Path, flag: int) -> None:
    """renameat2 with RENAME_NOREPLACE or RENAME_EXCHANGE; without it, a plain rename under our lock."""
    fn = getattr(_libc, "renameat2", None)
    if fn is not None:
        if fn(-100, os.fsencode(src), -100, os.fsencode(dst), flag) == 0:
            return
        err = ctypes.get_errno()
        if err not in (errno.ENOSYS, errno.EINVAL) or flag == _EXCHANGE:
            raise OSError(err, os.strerror(err), str(dst))
    if flag == _EXCHANGE:
        raise OSError(errno.ENOSYS, "no atomic exchange here", str(dst))
    if os.path.lexists(dst):
        raise FileExistsError(errno.EEXIST, "exists", str(dst))
    os.rename(src, dst)


def _start_time(pid: int) -> int:
    """The process's start time in clock ticks since boot (tells a live pid from a reused one)."""
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19])
    except (OSError, IndexError, ValueError):
        return 0


_START = _start_time(os.getpid())
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def _alive(pid: int, start: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return not start or _start_time(pid) in (start, 0)


def clean_stale(d: Path, log: Callable[[str], None] = print) -> list[Path]:
    """Remove dp_lab temporaries in ``d`` whose process is gone; put back an output a kill left aside."""
    removed = []
    for entry in sorted(d.iterdir()) if d.is_dir() else []:
        m = _TMP.match(entry.name)
        if not m or entry.is_symlink() or _alive(int(m["pid"]), int(m["start"])):
            continue
        target, old = d / m["name"], entry / (m["name"] + ".old")
        if old.exists() and not os.path.lexists(target):
            os.rename(old, target)
            log(f"put back {target}: a killed run (pid {m['pid']}) had moved it aside to replace it")
        _rmtree(entry)
        log(f"removed {entry}, left by a dp_lab run that was killed (pid {m['pid']})")
        removed.append(entry)
    return removed


def _rmtree(p: Path) -> None:
    for _ in range(5):   # zarr's I/O thread may still be finishing a write after an error
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
        if not os.path.lexists(p):
            return
        import time
        time.sleep(0.1)
