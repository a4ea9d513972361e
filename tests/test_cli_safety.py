"""Nothing lost, through the command line: every command against a tree of decoys, bad values, bad files.

The decoy test runs every command with every output pointed at every decoy (files and folders that
dp_lab did not make, a link, a path through ``..``), at every input of that command and at dp_lab's
own files of another kind, with and without ``--overwrite``. Each run must be refused with one line
and exit code 2, and afterwards no byte of the tree may have changed. A ``--dry-run`` of the same
commands with fresh outputs passes, so the refusals are the outputs' doing, not a typo in the test.
"""

import hashlib
import os
import re
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from dp_lab import safety
from dp_lab.__main__ import main

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "lift_sample"
TINY = ["--set", "unet.down_dims=[16,32]", "unet.diffusion_step_embed_dim=16", "train.batch_size=16",
        "train.val_every=3", "train.sample_every=3", "train.checkpoint_every=3", "train.warmup_steps=2"]


def run(capsys, *argv) -> tuple[int, str]:
    rc = main([str(a) for a in argv])
    return rc, capsys.readouterr().err


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    """inputs/ (dp_lab's files, one of each kind) and decoys/ (nobody's files dp_lab must not touch)."""
    root = tmp_path_factory.mktemp("tree")
    i, d = root / "inputs", root / "decoys"
    i.mkdir()
    d.mkdir()
    for name, kind in (("demo.hdf5", "demo"), ("image.hdf5", "observations")):
        shutil.copy(SAMPLE / name, i / name)
        with h5py.File(i / name, "a") as f:
            f.attrs[safety.MARK] = kind
    assert main(["to-zarr", "--dataset", str(i / "image.hdf5"), "--out", str(i / "lift.zarr")]) == 0
    assert main(["train", "--dataset", str(i / "lift.zarr"), "--out", str(i / "run"), "--steps", "3", *TINY]) == 0
    assert main(["export", "--checkpoint", str(i / "run" / "checkpoint.pt"), "--out", str(i / "export.pt")]) == 0

    (d / "notes.txt").write_text("my notes")
    shutil.copy(SAMPLE / "demo.hdf5", d / "robosuite.hdf5")     # a valid demo file that dp_lab did not make
    (d / "other.zarr").mkdir()
    (d / "other.zarr" / ".zgroup").write_text('{"zarr_format": 2}')
    torch.save({"weights": torch.ones(3)}, d / "theirs.pt")
    (d / "theirs.json").write_text('{"result": 1}')
    (d / "theirs.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(64)))
    (d / "theirs.mp4").write_bytes(b"\0\0\0\x18ftypmp42" + bytes(100))
    (d / "folder").mkdir()
    (d / "folder" / "a.txt").write_text("a")
    os.symlink(d / "notes.txt", d / "link.hdf5")
    os.symlink(d / "folder", d / "link_dir")
    return root


def snapshot(root: Path) -> dict:
    out = {}
    for p in sorted(root.rglob("*")):
        key = str(p.relative_to(root))
        if p.is_symlink():
            out[key] = "link:" + os.readlink(p)
        elif p.is_file():
            out[key] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[key] = "dir"
    return out


def commands(i: Path, fresh: Path) -> dict:
    """name -> (output kind, inputs, argv builder for an output target)."""
    ck, ex = i / "run" / "checkpoint.pt", i / "export.pt"
    return {
        "collect": ("demo", [], lambda t: ["collect", "--n-demos", "1", "--out", t]),
        "convert": ("demo", [i / "demo.hdf5"], lambda t: ["convert", "--dataset", i / "demo.hdf5", "--out", t]),
        "states-to-obs": ("observations", [i / "demo.hdf5"],
                          lambda t: ["states-to-obs", "--dataset", i / "demo.hdf5", "--output-name", t]),
        "to-zarr": ("replay_buffer", [i / "image.hdf5"], lambda t: ["to-zarr", "--dataset", i / "image.hdf5", "--out", t]),
        "train": ("train_run", [i / "lift.zarr"],
                  lambda t: ["train", "--dataset", i / "lift.zarr", "--steps", "2", "--out", t, *TINY]),
        "train-fresh": ("train_run", [i / "lift.zarr"],
                        lambda t: ["train", "--dataset", i / "lift.zarr", "--steps", "2", "--no-resume", "--out", t,
                                   *TINY]),
        "export": ("export", [ck], lambda t: ["export", "--checkpoint", ck, "--out", t]),
        "eval-video": ("video", [ex], lambda t: ["eval", "--checkpoint", ex, "--episodes", "1", "--video", t,
                                                 "--json", fresh / "e.json"]),
        "eval-json": ("eval", [ex], lambda t: ["eval", "--checkpoint", ex, "--episodes", "1", "--json", t]),
        "study-json": ("study", [ex], lambda t: ["study", "steps", "--checkpoint", ex, "--episodes", "1", "--values",
                                                 "1", "--json", t, "--plot", fresh / "p.png"]),
        "study-plot": ("plot", [ex], lambda t: ["study", "steps", "--checkpoint", ex, "--episodes", "1", "--values",
                                                "1", "--json", fresh / "s.json", "--plot", t]),
        "quickstart": ("quickstart", [], lambda t: ["quickstart", "--out", t]),
    }


def targets(root: Path, kind: str, reads: list[Path]) -> list[Path]:
    i, d = root / "inputs", root / "decoys"
    ours = {i / "demo.hdf5": "demo", i / "image.hdf5": "observations", i / "lift.zarr": "replay_buffer",
            i / "run": "train_run", i / "run" / "checkpoint.pt": "checkpoint", i / "export.pt": "export", i: None}
    decoys = sorted(d.iterdir()) + [d / "folder" / ".." / "notes.txt", d]
    # dp_lab's own files are targets too, except one of this command's kind that it does not read:
    # replacing that is what --overwrite is for
    return decoys + [p for p, k in ours.items() if k != kind or p in reads]


def test_no_command_changes_a_byte_of_what_it_did_not_make(tree, capsys, tmp_path):
    fresh = tmp_path / "fresh"
    before = snapshot(tree)
    tried = 0
    for name, (kind, reads, argv) in commands(tree / "inputs", fresh).items():
        for target in targets(tree, kind, reads):
            for flags in ([], ["--overwrite"]):
                rc, err = run(capsys, *argv(target), *flags)
                assert rc == 2, (name, target, flags, err)
                lines = err.strip().splitlines()
                assert len(lines) == 1 and lines[0].startswith("error: "), (name, target, err)
                tried += 1
    # convert in place is refused for every file that dp_lab did not record
    for target in sorted((tree / "decoys").iterdir()):
        rc, err = run(capsys, "convert", "--dataset", target)
        assert rc == 2 and err.startswith("error: ") and len(err.strip().splitlines()) == 1, (target, err)
    assert snapshot(tree) == before
    assert not fresh.exists()
    assert tried > 300


def test_the_same_commands_pass_their_checks_with_fresh_outputs(tree, capsys, tmp_path):
    fresh = tmp_path / "fresh"
    for name, (kind, reads, argv) in commands(tree / "inputs", fresh).items():
        ending = safety.SUFFIXES.get(kind, ("",))[0]   # a folder kind has none
        rc, err = run(capsys, *argv(tmp_path / f"new_{name}{ending}"), "--dry-run")
        assert rc == 0, (name, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_an_output_of_the_wrong_kind_of_path_is_refused_before_work(tree, capsys, tmp_path):
    ex = tree / "inputs" / "export.pt"
    (tmp_path / "empty").mkdir()
    for argv, match in (
            (["export", "--checkpoint", ex, "--out", tmp_path / "model.ckpt"], "written as .pt"),
            (["export", "--checkpoint", ex, "--out", tmp_path / "empty"], "written as .pt"),
            (["export", "--checkpoint", ex, "--out", tmp_path / "empty.pt"], None),
            (["eval", "--checkpoint", ex, "--episodes", "1", "--json", tmp_path / "r.txt"], "written as .json"),
            (["collect", "--n-demos", "1", "--out", tmp_path / "demo.dat"], "written as .hdf5"),
            (["eval", "--checkpoint", tmp_path, "--episodes", "1"], "is a folder, not a checkpoint file"),
            (["eval", "--checkpoint", tree / "inputs" / "image.hdf5", "--episodes", "1"], "not a torch checkpoint"),
            (["eval", "--checkpoint", ex, "--episodes", "1", "--video-episodes", "0", "--video", tmp_path / "v.mp4"],
             "needs video_episodes > 0")):
        if match is None:   # a folder named like a file
            (tmp_path / "empty.pt").mkdir()
            match = "is a folder, but this output (export) is a file"
        rc, err = run(capsys, *argv)
        said = [ln for ln in err.strip().splitlines() if not ln.startswith("dp_lab: no display")]   # a notice, once
        assert rc == 2 and match in err and len(said) == 1, (argv, err)
    assert sorted(os.listdir(tmp_path)) == ["empty", "empty.pt"]


def test_export_onto_the_training_checkpoint_is_refused_and_the_run_still_resumes(tree, capsys, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(tree / "inputs" / "run", run_dir)
    ck = run_dir / "checkpoint.pt"
    for flags in ([], ["--overwrite"]):
        rc, err = run(capsys, "export", "--checkpoint", ck, "--out", ck, *flags)
        assert rc == 2 and "is an input" in err
        rc, err = run(capsys, "export", "--checkpoint", tree / "inputs" / "run" / "checkpoint.pt", "--out", ck, *flags)
        assert rc == 2 and ("already exists" in err or "it is dp_lab's checkpoint" in err), err
        rc, err = run(capsys, "export", "--checkpoint", ck, "--out", run_dir, *flags)
        assert rc == 2 and "holds the input" in err
    rc, err = run(capsys, "train", "--dataset", tree / "inputs" / "lift.zarr", "--out", run_dir, "--resume",
                  "--steps", "4", *TINY)
    assert rc == 0, err
    assert torch.load(ck, weights_only=True)["step"] == 4


def test_to_zarr_into_the_folder_that_holds_its_input_is_refused(tree, capsys):
    rc, err = run(capsys, "to-zarr", "--dataset", tree / "inputs" / "image.hdf5", "--out", tree / "inputs",
                  "--overwrite")
    assert rc == 2 and "holds the input" in err
    assert (tree / "inputs" / "image.hdf5").exists()


@pytest.mark.parametrize("setting, match", [
    ("train.num_steps=2.5", "TrainConfig.num_steps: must be a whole number"),
    ("train.lr=true", "TrainConfig.lr: must be a number"),
    ("train.batch_size=true", "TrainConfig.batch_size: must be a whole number"),
    ("obs.lowdim_keys=object", "ObsConfig.lowdim_keys: must be a list"),
    ("data.val_ratio=-0.1", "DataConfig.val_ratio"),
    ("train.weight_decay=-1", "TrainConfig.weight_decay"),
    ("train.batch_size=100000000", "over the cap"),
    ("unet.down_dims=[32,100000]", "over the cap"),
    ("data.image_cache_mib=1e12", "DataConfig.image_cache_mib: must be a whole number"),
])
def test_bad_config_values_are_refused_in_one_line_before_work(tree, capsys, tmp_path, setting, match):
    rc, err = run(capsys, "train", "--dataset", tree / "inputs" / "lift.zarr", "--out", tmp_path / "run",
                  "--set", setting)
    assert rc == 2 and match in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "run").exists()


def test_a_checkpoint_config_is_type_checked_when_read(tree, tmp_path):
    from dp_lab.policy.checkpoint import load_policy
    ckpt = torch.load(tree / "inputs" / "export.pt", weights_only=True)
    ckpt["config"]["train"]["num_steps"] = 2.5
    torch.save(ckpt, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="TrainConfig.num_steps: must be a whole number"):
        load_policy(tmp_path / "bad.pt")


@pytest.mark.parametrize("argv, match", [
    (["collect", "--n-demos", "0"], r"--n-demos: 0 is not in \[1, 100000\]"),
    (["collect", "--n-demos", "2.5"], "--n-demos: '2.5' is not a whole number"),
    (["collect", "--seed", "-1"], "--seed: -1 is not in"),
    (["collect", "--action-noise", "nan"], "--action-noise: nan is not in"),
    (["eval", "--checkpoint", "x.pt", "--episodes", "0"], "--episodes: 0 is not in"),
    (["states-to-obs", "--dataset", "x", "--n", "0"], "--n: 0 is not in"),
    (["convert", "--dataset", "x", "--val-ratio", "1"], r"--val-ratio: 1.0 is not in \[0, 1\)"),
    (["train", "--dataset", "x", "--out", "y", "--resume", "--no-resume"], "contradict"),
])
def test_bad_counts_and_indices_are_one_line(capsys, argv, match):
    with pytest.raises(SystemExit) as exit_:
        rc = main(argv)
        raise SystemExit(rc)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and re.search(match, err) and len(err.strip().splitlines()) == 1, err


def test_bad_files_are_one_line_not_a_traceback(tree, capsys, tmp_path):
    trunc = tmp_path / "trunc.hdf5"
    trunc.write_bytes((tree / "inputs" / "image.hdf5").read_bytes()[:100_000])
    rc, err = run(capsys, "to-zarr", "--dataset", trunc, "--out", tmp_path / "a.zarr")
    assert rc == 2 and "truncated or corrupt" in err and len(err.strip().splitlines()) == 1, err

    import argparse
    torch.save({"format": "dp_lab.checkpoint/1", "config": argparse.Namespace(x=1)}, tmp_path / "pickle.pt")
    (tmp_path / "half.pt").write_bytes((tree / "inputs" / "export.pt").read_bytes()[:5000])
    for bad, match in (("pickle.pt", "is not a dp_lab checkpoint"), ("half.pt", "truncated")):
        rc, err = run(capsys, "eval", "--checkpoint", tmp_path / bad, "--episodes", "1")
        assert rc == 2 and match in err and "weights_only" not in err, err
        assert len(err.strip().splitlines()) == 1
    rc, err = run(capsys, "train", "--dataset", tree / "inputs" / "lift.zarr", "--out", tmp_path / "r",
                  "--config", "no_such_preset")
    assert rc == 2 and "unknown preset" in err
    assert not (tmp_path / "a.zarr").exists() and not (tmp_path / "r").exists()


def test_debug_shows_the_traceback(tree, tmp_path, capsys):
    with pytest.raises(safety.OutputError):
        main(["export", "--checkpoint", str(tree / "inputs" / "export.pt"), "--out",
              str(tree / "inputs" / "export.pt"), "--debug"])


def test_non_finite_and_absurd_values_are_caught_naming_the_demo_and_key(tree, tmp_path, capsys):
    for value, what in ((np.nan, "nan"), (np.inf, "inf"), (3e9, "3000000000")):
        bad = tmp_path / f"bad_{what}.hdf5"
        shutil.copy(tree / "inputs" / "image.hdf5", bad)
        with h5py.File(bad, "a") as f:
            f["data/demo_3/actions"][5, 2] = value
        rc, err = run(capsys, "to-zarr", "--dataset", bad, "--out", tmp_path / f"{what}.zarr")
        assert rc == 2 and "data/demo_3: actions has" in err and "step 5" in err, err
        assert not (tmp_path / f"{what}.zarr").exists()

    from dp_lab.data.replay_buffer import ReplayBuffer
    src = ReplayBuffer.open(tree / "inputs" / "lift.zarr")
    eps = [src.get_episode(e) for e in range(src.n_episodes)]
    eps[2]["object"] = eps[2]["object"].copy()
    eps[2]["object"][4, 0] = np.inf
    ReplayBuffer.write(tmp_path / "inf.zarr", eps, attrs={"demos": src.attrs["demos"]})
    rc, err = run(capsys, "train", "--dataset", tmp_path / "inf.zarr", "--out", tmp_path / "r", "--steps", "2", *TINY)
    assert rc == 2 and "episode 2 (demo_3): object has inf at step 4" in err, err


def metrics_steps(run_dir: Path) -> list[int]:
    import json
    return [json.loads(line)["step"] for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_training_runs_are_never_mixed_or_lost(tree, capsys, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(tree / "inputs" / "run", run_dir)   # a finished 3-step run
    ck = run_dir / "checkpoint.pt"
    base = ["train", "--dataset", tree / "inputs" / "lift.zarr", "--out", run_dir, *TINY]
    before = snapshot(run_dir)

    rc, err = run(capsys, *base, "--steps", "3", "--no-resume")
    assert rc == 2 and "already holds a run (step 3 of 3)" in err and "--overwrite" in err and "drop --no-resume" in err
    rc, err = run(capsys, *base, "--steps", "3", "--set", "train.lr=0.002")   # --set twice: the last one counts
    assert rc == 2 and "train.lr was 0.001, now 0.002" in err, err
    rc, err = run(capsys, *base, "--steps", "6")
    assert rc == 2 and "pass --resume" in err
    rc, err = run(capsys, "train", "--dataset", tree / "inputs" / "lift.zarr", "--out", tmp_path / "none", "--resume")
    assert rc == 2 and "holds no checkpoint to resume" in err and not (tmp_path / "none").exists()
    assert snapshot(run_dir) == before

    rc, err = run(capsys, *base, "--steps", "6", "--resume")   # extending a finished run, on purpose
    assert rc == 0, err
    assert torch.load(ck, weights_only=True)["step"] == 6 and metrics_steps(run_dir) == [3, 6]

    with open(run_dir / "metrics.jsonl", "a") as f:   # a killed run's rows past its checkpoint, and a torn line
        f.write('{"step": 9, "loss": 1.0}\n{"step": 12, "lo')
    rc, err = run(capsys, *base, "--steps", "9", "--resume")
    assert rc == 0, err
    assert metrics_steps(run_dir) == [3, 6, 9]

    rc, err = run(capsys, *base, "--steps", "3", "--no-resume", "--overwrite")   # afresh, in its place
    assert rc == 0, err
    assert torch.load(ck, weights_only=True)["step"] == 3 and metrics_steps(run_dir) == [3]
    assert sorted(os.listdir(tmp_path)) == ["run"]


def test_a_refused_checkpoint_is_one_line_and_train_never_resumes_an_export(tree, capsys, tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    shutil.copy(tree / "inputs" / "export.pt", run_dir / "checkpoint.pt")
    rc, err = run(capsys, "train", "--dataset", tree / "inputs" / "lift.zarr", "--out", run_dir, *TINY)
    assert rc == 2 and "an exported copy" in err and len(err.strip().splitlines()) == 1
    (run_dir / "checkpoint.pt").write_bytes(b"garbage")
    rc, err = run(capsys, "train", "--dataset", tree / "inputs" / "lift.zarr", "--out", run_dir, *TINY)
    assert rc == 2 and "not a dp_lab training checkpoint" in err
    assert sorted(os.listdir(run_dir)) == ["checkpoint.pt"] and (run_dir / "checkpoint.pt").read_bytes() == b"garbage"


def test_a_file_added_deep_inside_a_dp_lab_folder_keeps_it_from_being_replaced(tree, capsys, tmp_path):
    out = tmp_path / "b.zarr"
    assert run(capsys, "to-zarr", "--dataset", tree / "inputs" / "image.hdf5", "--out", out)[0] == 0
    (out / "data" / "NOTES.txt").write_text("precious")
    rc, err = run(capsys, "to-zarr", "--dataset", tree / "inputs" / "image.hdf5", "--out", out, "--overwrite")
    assert rc == 2 and "data/ changed since dp_lab wrote it" in err
    assert (out / "data" / "NOTES.txt").read_text() == "precious"
    legacy = tmp_path / "image.zarr"            # a training cache of dp_lab <= 0.1 (no tree in its stamp)
    shutil.copytree(out, legacy)
    (legacy / safety.STAMP).unlink()
    (legacy / "dp_lab_source.json").write_text('{"file": "image.hdf5", "bytes": 1, "mtime_ns": 1}')
    assert safety.mark_of(legacy) == "training_cache"
    with pytest.raises(safety.OutputError, match="holds 'data/NOTES.txt'"):
        safety.Output(legacy, "training_cache", overwrite=True)


def test_train_never_writes_through_a_link_in_its_run_folder(tree, capsys, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(tree / "inputs" / "run", run_dir)
    (tmp_path / "mylog.jsonl").write_text('{"step": 0, "note": "mine"}\n')
    (run_dir / "metrics.jsonl").unlink()
    os.symlink(tmp_path / "mylog.jsonl", run_dir / "metrics.jsonl")
    rc, err = run(capsys, "train", "--dataset", tree / "inputs" / "lift.zarr", "--out", run_dir, "--resume",
                  "--steps", "4", *TINY)
    assert rc == 2 and "metrics.jsonl is a link" in err
    assert (tmp_path / "mylog.jsonl").read_text() == '{"step": 0, "note": "mine"}\n'


@pytest.mark.parametrize("key, value, match", [
    ("config", 5, "'config' is a int"), ("shapes", [1, 2], "'shapes' is a list"), ("ema", [1], "'ema' is a list"),
    ("meta", "x", "'ema' or 'meta'"), ("model", None, "'model' is a NoneType"),
])
def test_hand_edited_checkpoints_are_refused_in_one_line_by_eval_and_export(tree, capsys, tmp_path, key, value,
                                                                           match):
    ckpt = torch.load(tree / "inputs" / "export.pt", weights_only=True)
    ckpt[key] = value
    torch.save(ckpt, tmp_path / "edited.pt")
    for argv in (["eval", "--checkpoint", tmp_path / "edited.pt", "--episodes", "1"],
                 ["export", "--checkpoint", tmp_path / "edited.pt", "--out", tmp_path / "copy.pt"]):
        rc, err = run(capsys, *argv)
        assert rc == 2 and match in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "copy.pt").exists()


def test_a_train_that_fails_before_its_first_checkpoint_leaves_no_folder(tree, capsys, tmp_path):
    trunc = tmp_path / "trunc.hdf5"
    trunc.write_bytes((tree / "inputs" / "image.hdf5").read_bytes()[:50_000])
    for argv in (["--dataset", trunc], ["--dataset", tree / "inputs" / "lift.zarr", "--set", 'obs.lowdim_keys=["nope"]'],
                 ["--dataset", tree / "inputs" / "lift.zarr", "--set", "train.batch_size=65536"],
                 ["--dataset", tree / "inputs" / "lift.zarr", "--set", "data.task=Stack"]):
        rc, err = run(capsys, "train", "--out", tmp_path / "run", "--steps", "2", *argv)
        assert rc == 2 and len(err.strip().splitlines()) == 1, err
        assert not (tmp_path / "run").exists(), argv
    assert "was recorded with 'Lift'" in err


def test_resuming_on_another_dataset_needs_resume(tree, capsys, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(tree / "inputs" / "run", run_dir)
    other = tmp_path / "other.zarr"
    shutil.copytree(tree / "inputs" / "lift.zarr", other)
    rc, err = run(capsys, "train", "--dataset", other, "--out", run_dir, "--steps", "3", *TINY)
    assert rc == 2 and "was trained on" in err and "pass --resume" in err
    rc, err = run(capsys, "train", "--dataset", other, "--out", run_dir, "--steps", "4", "--resume", *TINY)
    assert rc == 0, err


def test_a_run_is_not_resumed_on_changed_data_without_resume(tree, capsys, tmp_path):
    from dp_lab.data.replay_buffer import ReplayBuffer
    data = tmp_path / "x.zarr"
    shutil.copytree(tree / "inputs" / "lift.zarr", data)
    base = ["train", "--dataset", data, "--out", tmp_path / "run", *TINY]
    assert run(capsys, *base, "--steps", "3")[0] == 0
    src = ReplayBuffer.open(tree / "inputs" / "lift.zarr")
    ReplayBuffer.write(data, [src.get_episode(i) for i in range(4)], overwrite=True)   # one demo fewer
    rc, err = run(capsys, *base, "--steps", "3")
    assert rc == 2 and "trained on other data" in err and "pass --resume" in err, err
    rc, err = run(capsys, *base, "--steps", "4", "--resume")
    assert rc == 0, err


def test_output_dir_keeps_fast_runs_apart_and_drive_is_for_colab(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("DP_LAB_FAST", "1")
    assert dp_lab_output_dir("03_lift") == Path("outputs/03_lift_fast") and Path("outputs/03_lift_fast").is_dir()
    monkeypatch.setenv("DP_LAB_FAST", "0")
    assert dp_lab_output_dir("03_lift") == Path("outputs/03_lift")
    with pytest.raises(RuntimeError, match="for Colab"):
        dp_lab_output_dir("03_lift", drive=True)


def dp_lab_output_dir(*a, **kw):
    import dp_lab
    return dp_lab.output_dir(*a, **kw)


def test_a_failed_collection_is_one_line_and_writes_nothing(capsys, tmp_path):
    rc, err = run(capsys, "collect", "--n-demos", "1", "--max-steps", "1", "--out", tmp_path / "demo.hdf5")
    line = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert rc == 2 and len(line) == 1 and "only 0 of 1 Lift demos succeeded" in line[0], err
    assert "nothing was written" in line[0] and os.listdir(tmp_path) == []


def test_dry_run_runs_the_checks_that_need_no_work(tree, capsys, tmp_path):
    """Issue 34: --dry-run passed train.precision=fp16 on a CPU and an unknown --robot, which failed only
    after start-up; both are refused in one line now, before the plan is printed."""
    import torch

    if not torch.cuda.is_available():
        rc, err = run(capsys, "--dry-run", "train", "--dataset", tree / "inputs" / "lift.zarr", "--out",
                      tmp_path / "run", "--set", "train.precision=fp16")
        assert rc == 2 and "fp16' needs a CUDA GPU" in err and len(err.strip().splitlines()) == 1, err
    rc, err = run(capsys, "--dry-run", "collect", "--robot", "NoSuchArm", "--out", tmp_path / "d.hdf5")
    assert rc == 2 and "unknown robot 'NoSuchArm'" in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.iterdir())
