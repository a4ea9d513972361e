"""Nothing lost under kills, Ctrl-C, races, a read-only mount and a full disk: real processes, real signals.

Each test runs ``python -m dp_lab`` in a subprocess, as a user would, and checks what is on disk after.
All of them are in the full tier (``pytest --full``): signals and races take real seconds.
"""

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest
import torch

from dp_lab import safety
from dp_lab.data.replay_buffer import ReplayBuffer

pytestmark = pytest.mark.full

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "lift_sample"
EXPORT = Path(__file__).resolve().parents[1] / "data" / "checkpoints" / "lift_lowdim.pt"
TINY = ["--set", "unet.down_dims=[16,32]", "unet.diffusion_step_embed_dim=16", "train.batch_size=16",
        "train.val_every=1", "train.sample_every=50", "train.checkpoint_every=5", "train.warmup_steps=2"]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}


def dp_lab(*argv, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "dp_lab", *map(str, argv)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV, **kw)


def finish(p: subprocess.Popen, timeout=180) -> tuple[int, str]:
    _, err = p.communicate(timeout=timeout)
    return p.returncode, err


def one_line(err: str, prefix: str) -> str:
    """The single line of ours on stderr (robosuite's own import notices aside), and no traceback."""
    ours = [ln for ln in err.splitlines() if ln.startswith(("error:", "interrupted:"))]
    assert "Traceback" not in err and len(ours) == 1 and ours[0].startswith(prefix), err
    return ours[0]


def temporaries(d: Path) -> list[str]:
    return sorted(n for n in os.listdir(d) if ".dp_lab-tmp-" in n)


def wait_for(cond, timeout=120.0):
    t0 = time.monotonic()
    while not cond():
        assert time.monotonic() - t0 < timeout, "timed out"
        time.sleep(0.01)


@pytest.fixture
def image(tmp_path):
    shutil.copy(SAMPLE / "image.hdf5", tmp_path / "image.hdf5")
    return tmp_path / "image.hdf5"


def test_sigkill_at_any_point_leaves_the_old_or_the_new_and_the_next_run_cleans_up(tmp_path, image):
    out = tmp_path / "b.zarr"
    assert finish(dp_lab("to-zarr", "--dataset", image, "--out", out, "--obs-keys", "robot0_eef_pos"))[0] == 0
    old, new = {"action", "robot0_eef_pos"}, None
    rng = random.Random(0)
    for trial in range(4):
        p = dp_lab("to-zarr", "--dataset", image, "--out", out, "--overwrite")
        if trial:   # trial 0 dies while starting; the others in the middle of writing, at random points
            wait_for(lambda: temporaries(tmp_path) or p.poll() is not None)
            time.sleep(rng.uniform(0, 0.4))
        p.send_signal(signal.SIGKILL)
        p.wait()
        keys = set(ReplayBuffer.open(out).keys)   # whole: the old buffer or the new one
        assert keys == old or len(keys) > len(old), keys
        new = keys if keys != old else new
    rc, err = finish(dp_lab("to-zarr", "--dataset", image, "--out", out, "--overwrite"))
    assert rc == 0, err
    assert temporaries(tmp_path) == [] and sorted(os.listdir(tmp_path)) == ["b.zarr", "image.hdf5"]
    assert len(ReplayBuffer.open(out).keys) > len(old)


def test_sigkill_while_replacing_a_file_and_ctrl_c_say_what_was_kept(tmp_path):
    out = tmp_path / "e.pt"
    assert finish(dp_lab("export", "--checkpoint", EXPORT, "--out", out, "--fp32"))[0] == 0
    before = out.read_bytes()
    p = dp_lab("export", "--checkpoint", EXPORT, "--out", out, "--overwrite")   # fp16: a different file
    wait_for(lambda: temporaries(tmp_path) or p.poll() is not None)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert safety.mark_of(out) == "export"
    assert out.read_bytes() == before or torch.load(out, weights_only=True)["meta"]["weights"] == "ema, fp16"

    d = tmp_path / "ctrl_c"
    d.mkdir()
    for delay in (1.0, None):   # while importing, and while writing
        p = dp_lab("to-zarr", "--dataset", SAMPLE / "image.hdf5", "--out", d / "c.zarr")
        if delay is None:
            wait_for(lambda: temporaries(d) or p.poll() is not None)
        else:
            time.sleep(delay)
        p.send_signal(signal.SIGINT)
        rc, err = finish(p)
        if rc == 2 and (d / "c.zarr").exists():   # the signal came after the output was in place
            assert one_line(err, "interrupted:") == f"interrupted: kept {d / 'c.zarr'}"
            assert ReplayBuffer.open(d / "c.zarr").n_episodes == 5
        elif rc == 2:
            assert one_line(err, "interrupted:") == "interrupted: nothing written"
        else:   # it had finished before the signal arrived
            assert rc == 0 and ReplayBuffer.open(d / "c.zarr").n_episodes == 5
        assert temporaries(d) == []
        shutil.rmtree(d / "c.zarr", ignore_errors=True)   # the next round starts from nothing again


def test_ctrl_c_and_sigkill_in_training_keep_the_checkpoint_and_never_duplicate_metrics(tmp_path, image):
    zarr_path = tmp_path / "b.zarr"
    assert finish(dp_lab("to-zarr", "--dataset", image, "--out", zarr_path))[0] == 0
    run = tmp_path / "run"
    cmd = ("train", "--dataset", zarr_path, "--out", run, "--steps", "60", *TINY)

    p = dp_lab(*cmd)
    wait_for(lambda: (run / "checkpoint.pt").exists())
    p.send_signal(signal.SIGINT)
    rc, err = finish(p)
    assert rc == 2 and "kept: run the same command to resume" in one_line(err, "interrupted:")

    p = dp_lab(*cmd)   # resumes; killed again, now mid-way between two checkpoints
    wait_for(lambda: torch.load(run / "checkpoint.pt", weights_only=True)["step"] >= 20, timeout=180)
    time.sleep(0.3)
    p.send_signal(signal.SIGKILL)
    p.wait()
    killed_at = torch.load(run / "checkpoint.pt", weights_only=True)["step"]

    rc, err = finish(dp_lab(*cmd))
    assert rc == 0, err
    steps = [int(line.split('"step": ')[1].split(",")[0]) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, 61)), (killed_at, steps)   # one row per step: none lost, none twice
    assert sorted(os.listdir(run)) == [safety.STAMP, "checkpoint.pt", "metrics.jsonl"]


def test_two_runs_racing_for_one_output_never_replace_each_other(tmp_path, image):
    for trial in range(2):
        out = tmp_path / f"race{trial}.zarr"
        a = dp_lab("to-zarr", "--dataset", image, "--out", out)
        b = dp_lab("to-zarr", "--dataset", image, "--out", out)
        (ra, ea), (rb, eb) = finish(a), finish(b)
        assert sorted([ra, rb]) == [0, 2], (ea, eb)
        loser = one_line(ea if ra else eb, "error:")
        assert "already exists" in loser or "kept at" in loser, loser
        if "kept at" in loser:
            assert ReplayBuffer.open(loser.rsplit("kept at ", 1)[1]).n_episodes == 5
        assert ReplayBuffer.open(out).n_episodes == 5
    assert temporaries(tmp_path) == []


def test_a_second_train_on_a_run_in_progress_is_refused(tmp_path, image):
    zarr_path = tmp_path / "b.zarr"
    assert finish(dp_lab("to-zarr", "--dataset", image, "--out", zarr_path))[0] == 0
    cmd = ("train", "--dataset", zarr_path, "--out", tmp_path / "run", "--steps", "400", *TINY)
    first = dp_lab(*cmd)
    wait_for(lambda: (tmp_path / "run" / "metrics.jsonl").exists())
    rc, err = finish(dp_lab(*cmd))
    assert rc == 2 and "being trained by another dp_lab process" in one_line(err, "error:")
    wait_for(lambda: (tmp_path / "run" / "checkpoint.pt").exists())
    rc, err = finish(dp_lab(*cmd, "--no-resume", "--overwrite"))   # nor replaced under it
    assert rc == 2 and "being trained by another dp_lab process" in one_line(err, "error:")
    first.send_signal(signal.SIGINT)
    assert finish(first)[0] == 2
    assert sorted(os.listdir(tmp_path)) == ["b.zarr", "image.hdf5", "run"]


def _unshare(script: str) -> subprocess.CompletedProcess:
    return subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, env=ENV,
                          timeout=120)


@pytest.fixture
def mounts(tmp_path):
    if shutil.which("unshare") is None or _unshare("mount -t tmpfs tmpfs /mnt").returncode != 0:
        pytest.skip("needs unshare and mount (root in a mount namespace)")
    return tmp_path


def test_a_read_only_location_is_refused_before_work_even_for_root(mounts):
    d = mounts / "ro"
    d.mkdir()
    shutil.copy(EXPORT, d / "old.pt")
    before = (d / "old.pt").read_bytes()
    py = f"{sys.executable} -m dp_lab export --checkpoint {EXPORT}"
    r = _unshare(f"mount --bind {d} {d} && mount -o remount,bind,ro {d} && "
                 f"{py} --out {d}/new.pt; echo rc=$?; {py} --out {d}/sub/new.pt; echo rc=$?")
    assert r.stdout.count("rc=2") == 2, r
    for line in [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]:
        assert "read-only file system" in line, r.stderr
    assert len([ln for ln in r.stderr.splitlines() if ln.startswith("error:")]) == 2
    assert sorted(os.listdir(d)) == ["old.pt"] and (d / "old.pt").read_bytes() == before


def test_a_full_disk_is_one_line_and_leaves_no_temporary(mounts):
    d = mounts / "small"
    d.mkdir()
    r = _unshare(f"mount -t tmpfs -o size=1m tmpfs {d} && "
                 f"{sys.executable} -m dp_lab export --checkpoint {EXPORT} --out {d}/e.pt --fp32; echo rc=$?; "
                 f"ls -A {d}")
    assert "rc=2" in r.stdout and r.stdout.strip().endswith("rc=2"), r   # nothing listed after: no leftovers
    line = one_line(r.stderr, "error:")
    assert "No space left on device" in line and "nothing was written" in line


def test_the_training_cache_never_replaces_a_zarr_dp_lab_did_not_write(tmp_path, image):
    theirs = tmp_path / "image.zarr"
    theirs.mkdir()
    (theirs / ".zgroup").write_text('{"zarr_format": 2}')
    (theirs / "notes.txt").write_text("mine")
    rc, err = finish(dp_lab("train", "--dataset", image, "--out", tmp_path / "run", "--steps", "2", *TINY))
    assert rc == 2 and "can't cache" in one_line(err, "error:")
    assert sorted(os.listdir(theirs)) == [".zgroup", "notes.txt"] and not (tmp_path / "run").exists()
    with h5py.File(image) as f:   # the input is untouched too
        assert "dp_lab_kind" not in f.attrs


def test_a_disk_that_fills_during_training_says_which_checkpoint_was_kept(mounts, image):
    d = mounts / "small"
    d.mkdir()
    zarr_path = mounts / "b.zarr"
    assert finish(dp_lab("to-zarr", "--dataset", image, "--out", zarr_path))[0] == 0
    r = _unshare(f"mount -t tmpfs -o size=2500k tmpfs {d} && {sys.executable} -m dp_lab train --dataset {zarr_path} "
                 f"--out {d}/run --steps 20 {' '.join(TINY)}; echo rc=$?; ls -A {d}/run")
    assert "rc=2" in r.stdout, r
    line = one_line(r.stderr, "error:")
    assert "No space left on device" in line and f"kept what was finished before: {d}/run/checkpoint.pt" in line
    assert r.stdout.split("rc=2", 1)[1].split() == [safety.STAMP, "checkpoint.pt", "metrics.jsonl"]


WRITERS = {   # every command that writes a file, with its output in {d} (a full or a read-only folder)
    "merge": "merge --inputs {sample}/demo.hdf5 --out {d}/m.hdf5",
    "convert": "convert --dataset {sample}/demo.hdf5 --out {d}/c.hdf5",
    "states-to-obs": "states-to-obs --dataset {work}/demo.hdf5 --output-name {d}/o.hdf5 --camera-names --n 2 "
                     "--exclude-next-obs --workers 1",
    "to-zarr": "to-zarr --dataset {sample}/image.hdf5 --out {d}/b.zarr",
    "export": "export --checkpoint {export} --out {d}/e.pt --fp32",
    "eval": "eval --checkpoint {export} --episodes 1 --max-steps 5 --video-episodes 1 --json {d}/e.json "
            "--video {d}/e.mp4 --video-size 512",   # 21 KB: more than the 16 KiB disk holds
    "collect": "collect --task Lift --n-demos 1 --max-steps 60 --out {d}/demo.hdf5",
}


@pytest.mark.parametrize("how", ["full", "read-only"])
def test_every_writer_on_a_full_or_read_only_disk_is_one_line_and_leaves_nothing(mounts, how):
    """Issue 34: ENOSPC and EROFS on every writer give one line, clean their temporaries, and never crash
    (merge and states-to-obs onto a full disk died in h5py's clean-up with a segmentation fault, rc 139,
    and left their temporaries, until every HDF5 write went through ``safety.hdf5_file``)."""
    d = mounts / "target"
    d.mkdir()
    work = mounts / "work"
    work.mkdir()
    shutil.copy(SAMPLE / "demo.hdf5", work / "demo.hdf5")
    with h5py.File(work / "demo.hdf5", "a") as f:
        f.attrs[safety.MARK] = "demo"
    assert finish(dp_lab("convert", "--dataset", work / "demo.hdf5"))[0] == 0
    mount = (f"mount -t tmpfs -o size=16k tmpfs {d}" if how == "full" else
             f"mount --bind {d} {d} && mount -o remount,bind,ro {d}")
    runs = "; ".join(f"{sys.executable} -m dp_lab {cmd.format(d=d, sample=SAMPLE, work=work, export=EXPORT)}; "
                     f"echo {name}=$?; ls -A {d}" for name, cmd in WRITERS.items())
    r = _unshare(f"{mount} && {runs}")
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    want = "No space left on device" if how == "full" else "read-only file system"
    for name in WRITERS:
        assert f"{name}=2\n" in r.stdout, (name, r.stdout, r.stderr[-3000:])      # not 1, not 139, not 0
    assert len(errors) == len(WRITERS) and all(want.lower() in ln.lower() for ln in errors), r.stderr[-3000:]
    listed = [ln for ln in r.stdout.splitlines() if ln and "=" not in ln]
    assert listed == [], f"left behind in {d}: {listed}"
