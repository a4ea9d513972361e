"""Run by tests/test_lerobot.py in lerobot's own environment (it pins an older torch than the course):
never imports dp_lab.

    python lerobot_check.py read  ROOT OUT.npz   open ROOT with lerobot's LeRobotDataset and save what it reads
    python lerobot_check.py write ROOT           write a small dataset with lerobot's own writer (images as PNG)
"""

import json
import sys

import numpy as np


def read(root: str, out: str) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/dp_lab_export", root=root)
    n = len(ds)
    picks = [0, 1, n // 2, n - 1]
    saved = {"len": np.array(n), "num_episodes": np.array(ds.num_episodes), "fps": np.array(ds.fps),
             "picks": np.array(picks)}
    for i in picks:
        item = ds[i]
        for k, v in item.items():
            if k == "task":
                saved[f"{i}/task"] = np.array(v)
            else:
                saved[f"{i}/{k}"] = v.numpy()
    # the way a lerobot policy reads it: the action chunk of T_p = 16 steps from a frame, padded at the end
    chunked = LeRobotDataset("local/dp_lab_export", root=root,
                             delta_timestamps={"action": [t / ds.fps for t in range(16)]})
    item = chunked[picks[2]]
    saved["chunk"], saved["chunk_pad"] = item["action"].numpy(), item["action_is_pad"].numpy()
    saved["stats_action_mean"] = np.asarray(ds.meta.stats["action"]["mean"])
    np.savez(out, **saved)
    print(json.dumps({"frames": n, "episodes": ds.num_episodes, "features": sorted(ds.features)}))


def write(root: str) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {"observation.state": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
                "observation.images.top": {"dtype": "image", "shape": (24, 32, 3),
                                           "names": ["height", "width", "channels"]},
                "action": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]}}
    ds = LeRobotDataset.create("local/written_by_lerobot", fps=10, root=root, features=features, use_videos=False)
    for e, length in enumerate((5, 7, 3)):
        for t in range(length):
            ds.add_frame({"observation.state": np.array([e, t], np.float32),
                          "action": np.array([e + 0.5, t + 0.25], np.float32),
                          "observation.images.top": np.full((24, 32, 3), 10 * e + t, np.uint8),
                          "task": "push the T"})
        ds.save_episode()
    ds.finalize()


if __name__ == "__main__":
    {"read": read, "write": write}[sys.argv[1]](*sys.argv[2:])
