"""A training run's folder: what ``train`` may do with ``--out``, decided before any work.

A run folder holds ``checkpoint.pt`` and ``metrics.jsonl``, its learning curve's ``snapshots/`` if it
keeps them (:mod:`dp_lab.training.snapshots`), and a ``.dp_lab.json`` stamp, nothing else of dp_lab's. By default
``train`` resumes the checkpoint there, if its config is the one asked for (otherwise it refuses, naming
each field that differs). ``--resume`` requires a checkpoint and may extend it to more steps;
``--no-resume`` refuses a folder that holds one, unless ``--overwrite``, when the new run trains aside
and replaces the old one only when it ends. A resumed run first drops the
rows a killed run logged past its checkpoint, and its snapshots, so ``metrics.jsonl`` and the curve hold
each step once.
"""

from __future__ import annotations

import json
from pathlib import Path

from .. import safety

__all__ = ["RUN_FILES", "RUN_ENTRIES", "prepare_run", "truncate_metrics", "discard_unstarted"]

RUN_FILES = ("checkpoint.pt", "metrics.jsonl")   # the files train writes into its --out folder
RUN_ENTRIES = (*RUN_FILES, "snapshots")          # and the folder of its snapshots (dp_lab.training.snapshots.FOLDER)


def prepare_run(out_dir, cfg, reads=(), resume="auto", overwrite: bool = False, rank: int = 0, dataset=None):
    """Decide, before any work, what ``train`` does with ``out_dir``; refuse in one line what it must not do.

    Returns ``(checkpoint or None, Output or None)``: the checkpoint to resume from, and, when a run is
    started afresh over an existing one (``resume="never"`` with ``overwrite``), the Output the new run is
    trained into and then swapped in for the old one (a kill before the end leaves the old run whole).
    ``resume``: ``"auto"`` (True) resumes a checkpoint if there is one; ``"never"`` (False) refuses one
    unless ``overwrite``; ``"must"`` needs one and may extend it to a new ``train.num_steps``.
    Rank 0 (the process that writes) also refuses a folder another process is training in. A run is
    resumed on another ``dataset`` than its own only with ``"must"``.
    """
    from ..policy.checkpoint import CheckpointError, load_checkpoint

    mode = {True: "auto", False: "never"}.get(resume, resume)
    if mode not in ("auto", "never", "must"):
        raise ValueError(f"resume must be True, False, 'auto', 'never' or 'must', got {resume!r}")
    out = Path(out_dir)
    if out.is_symlink():
        raise safety.OutputError(f"{out} is a symbolic link; give the real folder as --out")
    safety.check_reads(out, reads)
    if out.exists() and not out.is_dir():
        raise safety.OutputError(f"{out} is a file; --out names a folder for checkpoint.pt and metrics.jsonl")
    for name in (*RUN_FILES, safety.STAMP):
        if (out / name).is_symlink() or (out / name).is_dir():
            raise safety.OutputError(f"{out / name} is a {'link' if (out / name).is_symlink() else 'folder'}; "
                                     "train writes only plain files of its own there: choose a new --out")
    snaps = out / RUN_ENTRIES[2]
    if snaps.is_symlink() or (snaps.exists() and safety.mark_of(snaps) != "snapshots"):
        raise safety.OutputError(f"{snaps} is not a snapshots folder dp_lab made; train keeps its snapshots "
                                 "there: move it away, or choose a new --out")
    ckpt_path = out / "checkpoint.pt"
    if ckpt_path.exists() or ckpt_path.is_symlink():
        kind = safety.mark_of(ckpt_path)
        if kind != "checkpoint":
            what = "an exported copy (EMA weights only), which can't resume" if kind == "export" else \
                "not a dp_lab training checkpoint"
            raise CheckpointError(f"{ckpt_path} is {what}, so it was left alone; train into a new --out")
        if rank == 0:   # a run still training there: refused now, not at the end
            with safety.lock_dir(out, wait=False, what="trained"):
                pass
        ckpt = load_checkpoint(ckpt_path)
        if mode == "never":
            if not overwrite:
                raise safety.OutputError(
                    f"{out} already holds a run (step {ckpt['step']} of {ckpt['config']['train']['num_steps']}): "
                    "drop --no-resume to resume it, pass --overwrite to start afresh in its place, or choose a "
                    "new --out")
            return None, safety.Output(out, "train_run", overwrite=True, reads=reads)
        _check_resumable(ckpt, ckpt_path, cfg, extend=mode == "must")
        was = ckpt.get("meta", {}).get("dataset")
        if dataset is not None and was and mode != "must" and Path(was).resolve() != Path(dataset).resolve():
            raise safety.OutputError(f"{ckpt_path} was trained on {was}, not {dataset}: pass --resume to go on "
                                     "training it on this dataset, or train into a new --out")
        return ckpt, None
    if mode == "must":
        raise safety.OutputError(f"--resume: {out} holds no checkpoint to resume; drop --resume to start a run")
    if out.is_dir() and any(out.iterdir()) and safety.mark_of(out) != "train_run":
        first = sorted(out.iterdir())[0].name
        raise safety.OutputError(f"{out} is a folder dp_lab did not make (it holds {first!r}); train writes only "
                                 "into a new, empty or dp_lab run folder: choose a new --out")
    return None, None


def _check_resumable(ckpt: dict, path, cfg, extend: bool) -> None:
    """Refuse to resume a checkpoint of another config, naming every field that differs."""
    from ..config import Config

    old, new = ckpt["config"], cfg.to_dict()
    defaults = Config().to_dict()   # a field newer than the checkpoint counts as its default, which keeps
    diff = []                       # the old behaviour (e.g. data.max_episodes = 0: every episode)
    for part, fields_ in new.items():
        if not isinstance(fields_, dict):
            continue
        for f, v in fields_.items():
            was = (old.get(part) if isinstance(old.get(part), dict) else {}).get(f, defaults[part][f])
            if (part, f) == ("train", "precision"):   # what the run used counts ("auto" keeps it on resume);
                # a run from before train.precision has no meta["precision"] and trained in fp32
                used = ckpt.get("meta", {}).get("precision") or ("fp32" if was == "auto" else was)
                if v in ("auto", used):
                    continue
                was = used
            if (part, f) in (("train", "snapshot_every"), ("train", "snapshot_spacing")):
                continue   # which snapshots are kept changes no weight: a resumed run may keep others
            if was != v and (part, f) != ("train", "num_steps"):   # num_steps: below
                diff.append(f"{part}.{f} was {was!r}, now {v!r}")
    if diff:
        raise ValueError(f"{path} was trained with another config: {'; '.join(diff)}. Resume with the same "
                         "config, or train into a new --out")
    if old["train"]["num_steps"] != new["train"]["num_steps"]:
        if not extend:
            raise ValueError(f"{path} was trained for train.num_steps={old['train']['num_steps']}, now "
                             f"{new['train']['num_steps']}: pass --resume (resume='must') to extend the run")
        if new["train"]["num_steps"] < int(ckpt["step"]):
            raise ValueError(f"{path} is at step {ckpt['step']} already; train.num_steps="
                             f"{new['train']['num_steps']} would end before it")


def truncate_metrics(path: Path, step: int) -> None:
    """Keep only the rows of ``path`` up to ``step`` (a killed run's later rows, and a torn last line, go)."""

    if not path.exists():
        return
    lines = path.read_text().splitlines()
    keep = []
    for line in lines:
        try:
            if json.loads(line)["step"] <= step:
                keep.append(line)
        except (ValueError, KeyError, TypeError):
            pass
    if keep != lines:
        safety.replace_text(path, "".join(x + "\n" for x in keep))


def discard_unstarted(run_dir: Path) -> None:
    """Remove a run folder this call created, if it ended before its first checkpoint: its stamp, its
    metrics and the snapshots it took (a run with no checkpoint can't resume, so a later one would
    train them again). Anything else in it keeps it, with the stamp that lets a later run start there."""
    from .snapshots import FOLDER, drop_snapshots_after

    if not run_dir.is_dir() or (run_dir / RUN_FILES[0]).exists():
        return
    snaps = run_dir / FOLDER
    if snaps.is_dir() and not snaps.is_symlink() and safety.mark_of(snaps) == FOLDER:
        drop_snapshots_after(run_dir, 0)
        if [p.name for p in snaps.iterdir()] == [safety.STAMP]:
            (snaps / safety.STAMP).unlink()
            snaps.rmdir()
    if any(p.name not in (RUN_FILES[1], safety.STAMP) for p in run_dir.iterdir()):
        return
    for name in (RUN_FILES[1], safety.STAMP):
        if (run_dir / name).is_file() and not (run_dir / name).is_symlink():
            (run_dir / name).unlink()
    try:
        run_dir.rmdir()
    except OSError:
        pass
