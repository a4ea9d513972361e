"""Output safety: no dp_lab command destroys or changes a file it did not make. Every writer uses this.

    out = Output("runs/demo.hdf5", kind="demo", overwrite=False, reads=[])   # checked now, before any work
    ready(out)                                      # --dry-run stops here and prints the plan
    ...the work...
    with out.write() as tmp:                        # tmp: a fresh path in a hidden folder beside the output
        write_everything_to(tmp)
    # checked again, then renamed into place atomically: the output is the old one or the new one, whole

The rules, each tested in ``tests/test_safety.py`` (the marks are :mod:`.marks`; temporaries, renames,
locks and the cleanup are :mod:`.files`; HDF5 writes that survive a full disk, :mod:`.hdf5`):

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

Owns: every file a command writes. May import: runtime only, so every part can use it.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Iterator

from .files import EXCHANGE as _EXCHANGE, NOREPLACE as _NOREPLACE, OutputError, clean_stale, lock_dir
from .files import rename as _rename, replace_text, rmtree as _rmtree, signals_held, temp_prefix
from .hdf5 import hdf5_file
from .marks import CHECKPOINT_FORMAT, MARK, STAMP, SUFFIXES, checkpoint_kind, foreign as _foreign, mark_of
from .marks import mp4_args, png_metadata, stamp_dir

__all__ = ["MARK", "STAMP", "SUFFIXES", "CHECKPOINT_FORMAT", "checkpoint_kind", "OutputError", "DryRun", "Output", "as_output", "ready", "mark_of",
           "stamp_dir", "lock_dir", "replace_text", "committed", "png_metadata", "mp4_args", "check_reads",
           "write_json", "save_figure", "clean_stale", "hdf5_file"]

_committed: list[Path] = []   # what this process has put in place, for "interrupted: kept ..." messages
DRY_RUN = False               # set by the CLI's --dry-run: ready() raises DryRun with the plan


class DryRun(Exception):
    """Raised by :func:`ready` under --dry-run: the checks passed; the message is the plan."""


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
        holder = Path(tempfile.mkdtemp(prefix=temp_prefix(self.path.name),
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
            with hdf5_file(tmp, "a") as f:
                f.attrs[MARK] = self.kind
        if mark_of(tmp) != self.kind:
            raise RuntimeError(f"dp_lab bug: {tmp} was written without its {self.kind} mark")
        with lock_dir(self.path.parent):
            if _identity(self.path) != self.seen:
                kept = self._keep(tmp)
                raise OutputError(f"{self.shown} was written by another process while this one worked; it "
                                  f"was left as it is, and this run's result is kept at {kept}")
            with signals_held():   # the rename and its record are one step: a Ctrl-C lands before or after both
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
