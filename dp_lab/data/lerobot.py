"""A way out to lerobot and back: demos as a LeRobotDataset (format v3.0), and a LeRobotDataset as a
replay buffer.

:func:`write_lerobot` takes a replay buffer (``to-zarr``'s folder) or a demo hdf5 with observations
and writes the layout lerobot 0.4 reads with ``LeRobotDataset(repo_id, root=...)``::

    <out>/meta/info.json                       codebase_version "v3.0", fps, features {name: dtype, shape, names}
    <out>/meta/stats.json                      per feature: min, max, mean, std, count, q01 q10 q50 q90 q99
    <out>/meta/tasks.parquet                   the task's text (the index) and its task_index
    <out>/meta/episodes/chunk-000/file-000.parquet   a row per episode: length, tasks, its rows in the data
    <out>/data/chunk-000/file-NNN.parquet      a row per step: each feature, timestamp, frame_index,
                                               episode_index, index (the global step), task_index

Names follow lerobot's: ``action`` stays, a camera ``<name>_image`` becomes ``observation.images.<name>``
and any other key ``observation.<key>`` (``rename`` overrides any of them). Camera frames go into the
data files as PNG (lerobot's ``image`` features, which Hugging Face ``datasets`` decodes), not as mp4
video, so neither direction needs a video codec. Numbers are float32, as lerobot's are. A data file
holds whole episodes, a new one begun past ``file_mb`` MiB. The per-episode ``stats/...`` columns that
lerobot's own writer adds are left out: its reader drops them, and only its dataset-merging tool uses
them. Image statistics are per channel on [0, 1] over at most 1,000 frames spread through the data.

:func:`read_lerobot` goes the other way for any LeRobotDataset of format v2.1 or v3.0 on disk (such as
a downloaded ``lerobot/pusht``): every parquet file under ``data/``, episode by episode, into a replay
buffer that ``train`` reads. Features stored as mp4 video are not decoded (that needs a codec lerobot
brings and the course does not): they are left out, and asking for one by ``keys`` is an error.

Over 300 lines: the format's two directions, which share its names and layout, so they stay together.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path
from typing import Iterable, Iterator, Mapping, Sequence

import numpy as np

from .. import safety
from .hdf5 import DatasetError, iter_demos, open_hdf5
from .replay_buffer import ReplayBuffer, is_image

__all__ = ["write_lerobot", "read_lerobot", "lerobot_name"]

VERSION = "v3.0"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
IMAGE_STATS_FRAMES = 1000
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"   # info.json's data_path, and where files go
META = {"timestamp": "float32", "frame_index": "int64", "episode_index": "int64", "index": "int64",
        "task_index": "int64"}   # the columns every LeRobotDataset step has, beside its features


def _parquet():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ImportError("the LeRobotDataset format is parquet, which needs pyarrow: pip install pyarrow "
                          "(or pip install 'dp-lab[lerobot]')") from None
    return pa, pq


def lerobot_name(key: str, rename: Mapping[str, str] | None = None) -> str:
    """lerobot's name for a dp_lab key: action, observation.images.<camera>, observation.<key>."""
    if rename and key in rename:
        return rename[key]
    if key.startswith("action"):   # action, and action_abs where states-to-obs wrote absolute goals
        return key
    return f"observation.images.{key[:-len('_image')]}" if key.endswith("_image") else f"observation.{key}"


# -- writing ------------------------------------------------------------------------------------------


def _source(path: Path):
    """(its episodes, one at a time; its env_args) of a replay buffer or a demo hdf5."""
    if path.suffix in (".hdf5", ".h5"):
        with open_hdf5(path) as f:
            env_args = f["data"].attrs.get("env_args", "{}")
            first = next(iter(f["data"].values()), None)
            if first is None or "obs" not in first:
                raise DatasetError(f"{path} has no demos with observations; run states-to-obs on it first")
        return (ep for _, ep in iter_demos(path, None)), json.loads(env_args or "{}")
    buf = ReplayBuffer.open(path)
    return (buf.get_episode(i) for i in range(buf.n_episodes)), json.loads(buf.attrs.get("env_args") or "{}")


def _png(frame: np.ndarray) -> bytes:
    from PIL import Image
    out = io.BytesIO()
    Image.fromarray(frame).save(out, format="PNG", compress_level=6)
    return out.getvalue()


def _stats(values: np.ndarray, image: bool) -> dict:
    """lerobot's statistics of one feature: per channel (shape (C, 1, 1)) for images on [0, 1]."""
    if image:
        x = values.reshape(-1, values.shape[-1]).astype(np.float64) / 255.0
        shape = lambda v: np.asarray(v).reshape(-1, 1, 1).tolist()   # noqa: E731
    else:
        x = values.reshape(len(values), -1).astype(np.float64)
        shape = lambda v: np.asarray(v).tolist()                      # noqa: E731
    q = np.quantile(x, QUANTILES, axis=0)
    out = {"min": shape(x.min(0)), "max": shape(x.max(0)), "mean": shape(x.mean(0)), "std": shape(x.std(0)),
           "count": [int(len(values))]}
    out.update({f"q{round(p * 100):02d}": shape(v) for p, v in zip(QUANTILES, q)})
    return out


def _features(first: Mapping[str, np.ndarray], names: Mapping[str, str]) -> dict:
    feats = {}
    for key, arr in first.items():
        step = arr.shape[1:]
        if is_image(arr.dtype, arr.shape):
            feats[names[key]] = {"dtype": "image", "shape": list(step), "names": ["height", "width", "channels"]}
        else:
            dims = int(np.prod(step)) if step else 1
            feats[names[key]] = {"dtype": "float32", "shape": [dims], "names": None}
    for k, dtype in META.items():
        feats[k] = {"dtype": dtype, "shape": [1], "names": None}
    return feats


def _hf_metadata(feats: dict) -> bytes:
    """The schema note Hugging Face ``datasets`` reads a parquet file's features from (images as Image)."""
    hf = {}
    for name, ft in feats.items():
        if ft["dtype"] == "image":
            hf[name] = {"_type": "Image"}
        elif ft["shape"] == [1]:
            hf[name] = {"dtype": ft["dtype"], "_type": "Value"}
        else:
            hf[name] = {"feature": {"dtype": ft["dtype"], "_type": "Value"}, "length": ft["shape"][0], "_type": "List"}
    return json.dumps({"info": {"features": hf}}).encode()


def _table(pa, rows: list[dict], feats: dict):
    cols = {}
    for name, ft in feats.items():
        vals = [r[name] for r in rows]
        if ft["dtype"] == "image":
            cols[name] = pa.array([{"bytes": b, "path": None} for v in vals for b in v],
                                  pa.struct([("bytes", pa.binary()), ("path", pa.string())]))
        elif ft["shape"] == [1]:
            cols[name] = pa.array(np.concatenate(vals).reshape(-1), pa.float32() if ft["dtype"] == "float32" else pa.int64())
        else:
            flat = pa.array(np.concatenate(vals).reshape(-1), pa.float32())
            cols[name] = pa.FixedSizeListArray.from_arrays(flat, ft["shape"][0])
    table = pa.table(cols)
    return table.replace_schema_metadata({b"huggingface": _hf_metadata(feats)})


def write_lerobot(source: str | os.PathLike, out: str | os.PathLike, task: str | None = None, fps: int | None = None,
                  rename: Mapping[str, str] | None = None, file_mb: float = 100.0, overwrite: bool = False) -> Path:
    """Write the demos of ``source`` (a replay buffer or a demo hdf5 with obs) as a LeRobotDataset v3.0.

    ``task``: the episodes' task text (default: the recorded env's name); ``fps``: the control rate
    (default: the recorded one, else 20 Hz, robosuite's). Returns the dataset's folder.
    """
    pa, pq = _parquet()
    source = Path(source)
    if not source.exists():
        raise FileNotFoundError(f"{source} does not exist: give a replay buffer (.zarr) or a demo hdf5")
    target = safety.as_output(out, "lerobot_dataset", overwrite=overwrite, reads=[source])
    episodes, env_args = _source(source)
    task = task or env_args.get("env_name") or "dp_lab demos"
    fps = int(fps or env_args.get("control_freq") or env_args.get("env_kwargs", {}).get("control_freq") or 20)
    safety.ready(target)
    with target.write() as tmp:
        _write_into(tmp, episodes, task, fps, rename, file_mb, env_args, pa, pq)
    return target.path


def _write_into(tmp: Path, episodes: Iterable[dict], task: str, fps: int, rename, file_mb: float, env_args: dict,
                pa, pq) -> None:
    feats, names, ep_rows, pending, pending_bytes, file_index, total = None, None, [], [], 0, 0, 0
    stats_parts: dict[str, list[np.ndarray]] = {}
    seen: dict[str, list[np.ndarray]] = {}   # each camera's frames for its statistics (8 an episode)

    def flush():
        nonlocal pending, pending_bytes, file_index
        if pending:
            path = tmp / DATA_PATH.format(chunk_index=file_index // 1000, file_index=file_index % 1000)
            path.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(_table(pa, pending, feats), path)
            pending, pending_bytes, file_index = [], 0, file_index + 1

    for e, ep in enumerate(episodes):
        if feats is None:
            names = {k: lerobot_name(k, rename) for k in ep}
            clash = sorted({v for v in names.values() if list(names.values()).count(v) > 1 or v in META})
            if clash:
                raise DatasetError(f"--rename gives {clash} to two keys, or a name lerobot keeps for itself")
            feats = _features(ep, names)
        n = len(ep["action"])
        row = {}   # {lerobot name: this episode's column}: an array, or a list of PNGs for a camera
        for key, arr in ep.items():
            if is_image(arr.dtype, arr.shape):
                row[names[key]] = [_png(f) for f in arr]
                seen.setdefault(names[key], []).append(arr[:: max(1, n // 8)])
            else:
                row[names[key]] = np.asarray(arr, np.float32).reshape(n, -1)
        frame = np.arange(n)
        row.update(timestamp=(frame / fps).astype(np.float32), frame_index=frame, episode_index=np.full(n, e),
                   index=total + frame, task_index=np.zeros(n, np.int64))
        for k, v in row.items():
            if feats[k]["dtype"] != "image":
                stats_parts.setdefault(k, []).append(v.reshape(n, -1))
        ep_rows.append({"episode_index": e, "tasks": [task], "length": n, "data/chunk_index": file_index // 1000,
                        "data/file_index": file_index % 1000, "dataset_from_index": total,
                        "dataset_to_index": total + n, "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
        pending.append(row)
        pending_bytes += sum(sum(map(len, v)) if isinstance(v, list) else v.nbytes for v in row.values())
        total += n
        if pending_bytes >= file_mb * 2**20:
            flush()
    if feats is None:
        raise DatasetError("the source holds no episodes")
    flush()
    stats = {k: _stats(np.concatenate(v), image=False) for k, v in stats_parts.items()}
    for name, parts in seen.items():
        frames = np.concatenate(parts)
        stats[name] = _stats(frames[:: max(1, len(frames) // IMAGE_STATS_FRAMES)], image=True)
    (tmp / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(ep_rows), tmp / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    pq.write_table(pa.table({"task_index": pa.array([0], pa.int64()), "__index_level_0__": pa.array([task])})
                   .replace_schema_metadata({b"pandas": json.dumps({
                       "index_columns": ["__index_level_0__"], "column_indexes": [],
                       "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                                    "numpy_type": "int64", "metadata": None},
                                   {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode",
                                    "numpy_type": "object", "metadata": None}]}).encode()}),
                   tmp / "meta" / "tasks.parquet")
    info = {"codebase_version": VERSION, "robot_type": None, "total_episodes": len(ep_rows), "total_frames": total,
            "total_tasks": 1, "chunks_size": 1000, "data_files_size_in_mb": int(file_mb), "video_files_size_in_mb": 200,
            "fps": fps, "splits": {"train": f"0:{len(ep_rows)}"},
            "data_path": DATA_PATH, "video_path": None,
            "features": feats, "dp_lab": {"keys": names, "env_args": env_args}}
    (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=2))
    (tmp / "meta" / "stats.json").write_text(json.dumps(stats))


# -- reading ------------------------------------------------------------------------------------------


def _dp_lab_key(name: str, kept: Mapping[str, str]) -> str:
    if name in kept:
        return kept[name]
    if name.startswith("observation.images."):
        return name[len("observation.images."):] + "_image"
    if name == "observation.image":
        return "image"
    return name[len("observation."):] if name.startswith("observation.") else name


def _read_episodes(root: Path, keys: Sequence[str], feats: dict, pq) -> Iterator[dict[str, np.ndarray]]:
    from PIL import Image
    files = sorted((root / "data").rglob("*.parquet"))
    if not files:
        raise DatasetError(f"{root}/data holds no parquet files: not a LeRobotDataset")
    rest: dict[str, list] = {}
    for path in files:
        table = pq.read_table(path, columns=list(keys) + ["episode_index"])
        ids = table.column("episode_index").to_numpy()
        cols = {}
        for k in keys:
            col = table.column(k)
            if feats[k]["dtype"] in ("image",):
                cols[k] = np.stack([np.asarray(Image.open(io.BytesIO(v["bytes"])).convert("RGB"))
                                    for v in col.to_pylist()])
            else:
                cols[k] = np.asarray(col.to_pylist(), dtype=np.float32).reshape(len(ids), -1)
        bounds = np.flatnonzero(np.diff(ids)) + 1
        for part in np.split(np.arange(len(ids)), bounds):
            e = int(ids[part[0]])
            chunk = {k: v[part] for k, v in cols.items()}
            if rest and rest["_id"] != e:
                yield {k: np.concatenate(v) for k, v in rest.items() if k != "_id"}
                rest = {}
            if not rest:
                rest = {"_id": e, **{k: [] for k in chunk}}
            for k, v in chunk.items():
                rest[k].append(v)
    if rest:
        yield {k: np.concatenate(v) for k, v in rest.items() if k != "_id"}


def read_lerobot(root: str | os.PathLike, out: str | os.PathLike, keys: Sequence[str] | None = None,
                 rename: Mapping[str, str] | None = None, env_name: str | None = None,
                 overwrite: bool = False) -> ReplayBuffer:
    """Read the LeRobotDataset at ``root`` (v2.1 or v3.0) into a replay buffer at ``out``.

    ``keys``: lerobot features to keep (default: action and every observation that is not video);
    ``rename``: {lerobot name: dp_lab key}, e.g. {"observation.state": "agent_pos"} for lerobot/pusht
    (a dataset dp_lab wrote names its own keys back); ``env_name``: the task recorded (default: the
    one dp_lab wrote, if it did).
    """
    _, pq = _parquet()
    root = Path(root)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise DatasetError(f"{root} has no meta/info.json: not a LeRobotDataset folder")
    info = json.loads(info_path.read_text())
    if info.get("codebase_version") not in ("v2.0", "v2.1", "v3.0"):
        raise DatasetError(f"{root} is LeRobotDataset {info.get('codebase_version')}; dp_lab reads v2.0-v3.0")
    feats = info["features"]
    videos = sorted(k for k, f in feats.items() if f["dtype"] == "video")
    wanted = list(keys) if keys is not None else [k for k in feats if k not in META and k not in videos
                                                  and (k == "action" or k.startswith("observation."))]
    bad = [k for k in wanted if k not in feats]
    if bad or "action" not in wanted:
        raise DatasetError(f"{root} has no feature {bad or ['action']}; it has {sorted(feats)}")
    asked_videos = [k for k in wanted if k in videos]
    if asked_videos:
        raise DatasetError(f"{asked_videos} are stored as mp4 video, which dp_lab does not decode; leave them out")
    written = {v: k for k, v in info.get("dp_lab", {}).get("keys", {}).items()}
    kept = {**written, **(rename or {})}
    names = {k: _dp_lab_key(k, kept) for k in wanted}
    env_args = dict(info.get("dp_lab", {}).get("env_args") or {})
    if env_name:
        env_args["env_name"] = env_name
    env_args.setdefault("control_freq", info.get("fps"))
    target = safety.as_output(out, ("replay_buffer", "training_cache"), overwrite=overwrite, reads=[root])
    safety.ready(target)
    episodes = ({names[k]: v for k, v in ep.items()} for ep in _read_episodes(root, wanted, feats, pq))
    return ReplayBuffer.write(target, episodes, attrs={"env_args": json.dumps(env_args), "source": str(root.resolve()),
                                                       "lerobot_features": json.dumps(names), "val_episodes": []})
