"""dp_lab.safety on its own: marks, the refusals, the commit check, and the cleanup after a kill."""

import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from dp_lab import safety
from dp_lab.safety import Output, OutputError, mark_of


def write_file(out: Output, text: str) -> None:
    with out.write() as tmp:
        tmp.write_text(json.dumps({safety.MARK: out.kind, "text": text}))


def test_marks_are_read_from_the_content_of_every_format(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    from dp_lab.policy.checkpoint import save_checkpoint
    from dp_lab.sim.video import write_mp4

    with h5py.File(tmp_path / "a.hdf5", "w") as f:
        f.attrs[safety.MARK] = "demo"
    with h5py.File(tmp_path / "plain.hdf5", "w") as f:
        f.create_group("data")
    safety.write_json(Output(tmp_path / "a.json", "eval"), {"x": 1})
    fig = plt.figure()
    safety.save_figure(Output(tmp_path / "a.png", "plot"), fig)
    fig.savefig(tmp_path / "plain.png")
    plt.close(fig)
    write_mp4(tmp_path / "a.mp4", [np.zeros((16, 16, 3), np.uint8)] * 3)
    save_checkpoint(tmp_path / "a.pt", {"config": {}, "shapes": {}, "model": {"w": torch.zeros(1)}, "ema": {}})
    torch.save({"format": "someone else's"}, tmp_path / "plain.pt")
    (tmp_path / "d").mkdir()
    safety.stamp_dir(tmp_path / "d", "train_run")
    (tmp_path / "plain.json").write_text("{}")
    (tmp_path / "notes.txt").write_text("mine")
    os.symlink(tmp_path / "a.hdf5", tmp_path / "link.hdf5")

    assert [mark_of(tmp_path / n) for n in ("a.hdf5", "a.json", "a.png", "a.mp4", "a.pt", "d")] == \
        ["demo", "eval", "plot", "video", "checkpoint", "train_run"]
    for n in ("plain.hdf5", "plain.png", "plain.pt", "plain.json", "notes.txt", "link.hdf5", "missing.hdf5"):
        assert mark_of(tmp_path / n) is None, n


def test_an_existing_output_needs_overwrite_a_mark_and_the_same_kind(tmp_path):
    p = tmp_path / "r.json"
    write_file(Output(p, "eval"), "first")
    with pytest.raises(OutputError, match="already exists; pass --overwrite"):
        Output(p, "eval")
    with pytest.raises(OutputError, match="not made by dp_lab as a study .it is dp_lab's eval"):
        Output(p, "study", overwrite=True)
    write_file(Output(p, "eval", overwrite=True), "second")
    assert json.loads(p.read_text())["text"] == "second"
    (tmp_path / "theirs.json").write_text('{"precious": 1}')
    with pytest.raises(OutputError, match="has no dp_lab mark"):
        Output(tmp_path / "theirs.json", "eval", overwrite=True)
    assert (tmp_path / "theirs.json").read_text() == '{"precious": 1}'


def test_inputs_are_never_outputs_through_links_dots_hard_links_or_folders(tmp_path):
    src = tmp_path / "in" / "data.hdf5"
    src.parent.mkdir()
    src.write_bytes(b"input")
    os.symlink(src, tmp_path / "alias.hdf5")
    os.link(src, tmp_path / "hard.hdf5")
    (tmp_path / "in" / "sub").mkdir()
    cases = {tmp_path / "in" / "sub" / ".." / "data.hdf5": "is an input", tmp_path / "alias.hdf5": "symbolic link",
             tmp_path / "hard.hdf5": "is an input", tmp_path / "in": "holds the input",
             tmp_path / "in" / "data.hdf5" / "x": "lies inside the input", tmp_path: "holds the input"}
    for target, match in cases.items():
        with pytest.raises(OutputError, match=match):
            Output(target, "demo", overwrite=True, reads=[src])
    assert src.read_bytes() == b"input"


def test_a_folder_holding_anything_dp_lab_did_not_put_there_is_never_replaced(tmp_path):
    d = tmp_path / "b"
    with Output(d, "replay_buffer").write() as tmp:
        tmp.mkdir()
        (tmp / "data").mkdir()
    assert mark_of(d) == "replay_buffer"
    (d / "my_notes.txt").write_text("keep me")
    with pytest.raises(OutputError, match="holds 'my_notes.txt'"):
        Output(d, "replay_buffer", overwrite=True)
    (d / "my_notes.txt").unlink()
    with Output(d, "replay_buffer", overwrite=True).write() as tmp:   # the atomic swap of two folders
        tmp.mkdir()
        (tmp / "new").mkdir()
    assert sorted(os.listdir(d)) == [safety.STAMP, "new"] and os.listdir(tmp_path) == ["b"]


def test_two_writers_racing_for_one_output_never_replace_each_other(tmp_path):
    p = tmp_path / "r.json"
    first, second = Output(p, "eval"), Output(p, "eval")   # both checked while p was absent
    write_file(first, "first")
    with pytest.raises(OutputError, match="written by another process.*kept at") as err:
        write_file(second, "second")
    kept = err.value.args[0].rsplit("kept at ", 1)[1]
    assert json.loads(p.read_text())["text"] == "first"
    assert json.loads(open(kept).read())["text"] == "second" and ".dp_lab-kept-" in kept
    assert sorted(os.listdir(tmp_path)) == sorted(["r.json", os.path.basename(kept)])


def test_an_error_in_the_work_leaves_the_old_output_and_no_temporary(tmp_path):
    p = tmp_path / "r.json"
    write_file(Output(p, "eval"), "old")
    with pytest.raises(RuntimeError, match="crashed"):
        with Output(p, "eval", overwrite=True).write() as tmp:
            tmp.write_text("half")
            raise RuntimeError("crashed")
    assert json.loads(p.read_text())["text"] == "old" and os.listdir(tmp_path) == ["r.json"]


def test_two_outputs_of_one_command_may_not_overlap_and_dry_run_stops_before_work(tmp_path, monkeypatch):
    a, b = Output(tmp_path / "x.json", "eval"), Output(tmp_path / "x.json", "study")
    with pytest.raises(OutputError, match="overlap"):
        safety.ready(a, b)
    monkeypatch.setattr(safety, "DRY_RUN", True)
    with pytest.raises(safety.DryRun, match=r"would write .*x.json \(eval\)"):
        safety.ready(a)
    assert os.listdir(tmp_path) == []


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_temporaries_of_killed_runs_are_removed_and_a_half_replaced_output_put_back(tmp_path):
    dead = _dead_pid()
    stale = tmp_path / f".a.zarr.dp_lab-tmp-{dead}-1-abc"
    (stale / "a.zarr").mkdir(parents=True)                 # a new buffer, half written when killed
    stale_b = tmp_path / f".b.zarr.dp_lab-tmp-{dead}-1-def"
    (stale_b / "b.zarr.old").mkdir(parents=True)           # b.zarr, moved aside by a kill mid-replace
    (stale_b / "b.zarr.old" / "chunk").write_text("old data")
    live = tmp_path / f".c.json.dp_lab-tmp-{os.getpid()}-{safety.files._START}-xyz"
    live.mkdir()                                           # a run still writing: left alone
    messages = []
    removed = safety.clean_stale(tmp_path, messages.append)
    assert sorted(p.name for p in removed) == sorted([stale.name, stale_b.name])
    assert sorted(os.listdir(tmp_path)) == sorted(["b.zarr", live.name])
    assert (tmp_path / "b.zarr" / "chunk").read_text() == "old data"
    assert any("put back" in m for m in messages) and any("killed" in m for m in messages)


def test_a_ctrl_c_that_lands_during_the_commit_is_reported_with_the_commit(tmp_path, monkeypatch):
    """Issue 34: a SIGINT just after an in-place commit printed 'interrupted: nothing written' (7 of 24
    timed interrupts) while the file had been replaced. The signal now waits for the commit's record."""
    import signal

    out = tmp_path / "study.json"
    real = safety._rename

    def rename_then_interrupted(src, dst, flags):
        real(src, dst, flags)
        os.kill(os.getpid(), signal.SIGINT)       # lands right after the rename, before it is recorded
        for _ in range(1000):                     # give Python every chance to raise it here
            pass

    monkeypatch.setattr(safety, "_rename", rename_then_interrupted)
    before = len(safety.committed())
    target = safety.Output(out, "study")
    with pytest.raises(KeyboardInterrupt):
        safety.write_json(target, {"x": 1})
    assert out.exists() and safety.committed()[before:] == [out]   # what the CLI's message reads


FILL_THEN_FAIL = """
import resource, signal, sys, numpy as np
from dp_lab.safety import hdf5_file
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)                  # a write past the limit fails with EFBIG
resource.setrlimit(resource.RLIMIT_FSIZE, (65536, 65536))     # like a disk that fills at 64 KiB
n = 0
try:
    with hdf5_file(sys.argv[1], "w") as f:
        for i in range(50):
            f.room()
            f.create_dataset(f"d{i}", data=np.random.rand(1000, 4))
            n += 1
except OSError as exc:
    print(exc.errno, n, exc)
"""


def test_hdf5_writes_on_a_failing_disk_end_in_one_oserror_never_a_crash(tmp_path):
    """Issue 34: HDF5 can't recover from a failed write, and h5py's clean-up then segfaults (h5py #914;
    merge into a 16 KiB tmpfs exited 139). ``hdf5_file`` never lets HDF5 see the failure."""
    r = subprocess.run([sys.executable, "-c", FILL_THEN_FAIL, str(tmp_path / "f.h5")], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0 and "Error" not in r.stderr, r          # no segfault, no h5py clean-up error
    errno_, n, msg = r.stdout.split(" ", 2)
    assert errno_ == "27" and 0 < int(n) < 3 and str(tmp_path / "f.h5") in msg   # stopped at the first failure


def test_hdf5_file_writes_and_appends_like_h5py(tmp_path):
    p, a, b = tmp_path / "f.h5", np.arange(12.0).reshape(3, 4), np.arange(5, dtype=np.uint8)
    with safety.hdf5_file(p, "w") as f:
        f.create_dataset("a", data=a, compression="gzip")
        f.attrs["x"] = "y"
    with safety.hdf5_file(p, "a") as f:
        f.create_dataset("g/b", data=b)
        assert f.filename == str(p)   # errors that name the file name it
    with h5py.File(p) as f:
        assert np.array_equal(f["a"][()], a) and np.array_equal(f["g/b"][()], b) and f.attrs["x"] == "y"
    with pytest.raises(ValueError, match="mode must be"):
        with safety.hdf5_file(p, "r"):
            pass
