"""Windows over the replay buffer: padding, counts, T_o-only obs reads, splits, and the torch Dataset."""

import numpy as np
import pytest
import torch

from dp_lab.data import ReplayBuffer, SequenceDataset, SequenceSampler, make_indices, split_episodes

LENGTHS = (5, 7, 3, 9)
T_P, T_O, T_A = 4, 2, 2


@pytest.fixture(scope="module")
def buf(tmp_path_factory):
    """Each step's values encode (episode, step), so a wrong row is easy to spot."""
    def episodes():
        for e, T in enumerate(LENGTHS):
            step = np.arange(T)
            yield {"action": np.stack([np.full(T, e), step] + [step * 0.5] * 5, 1).astype(np.float32),
                   "state": np.stack([np.full(T, e), step], 1).astype(np.float64),
                   "image": (np.full((T, 6, 5, 3), 10 * e, np.int64) + step[:, None, None, None]).astype(np.uint8)}
    return ReplayBuffer.write(tmp_path_factory.mktemp("rb") / "b.zarr", episodes())


def expected_window(buf, episode, offset, n, key):
    """Brute force: window step j of the window at ``offset`` is episode row clip(offset + j, 0, T - 1)."""
    sl = buf.episode_slice(episode)
    rows = np.clip(offset + np.arange(n), 0, sl.stop - sl.start - 1)
    return buf[key][sl][rows]


def test_every_window_matches_brute_force(buf):
    sampler = SequenceSampler(buf, T_P, T_O, T_A, cache_lowdim=False)
    assert sampler.obs_keys == ("image", "state")   # every key but "action" by default
    i = 0
    for e, T in enumerate(LENGTHS):
        pad_before, pad_after = T_O - 1, T_A - 1
        offsets = range(-pad_before, T - T_P + pad_after + 1)
        assert len(offsets) == T + pad_before + pad_after - T_P + 1
        for offset in offsets:
            window = sampler.sample(i)
            np.testing.assert_array_equal(window["action"], expected_window(buf, e, offset, T_P, "action"))
            for key in ("image", "state"):
                assert window[key].shape[0] == T_O
                np.testing.assert_array_equal(window[key], expected_window(buf, e, offset, T_O, key))
            i += 1
    assert len(sampler) == i == sum(T + (T_O - 1) + (T_A - 1) - T_P + 1 for T in LENGTHS)


def test_edges_repeat_the_first_and_last_frame(buf):
    sampler = SequenceSampler(buf, horizon=6, n_obs_steps=3, n_action_steps=4)   # pad_before 2, pad_after 3
    first, last = sampler.sample(0), sampler.sample(5 + 2 + 3 - 6)               # episode 0 (T = 5)
    np.testing.assert_array_equal(first["state"][:, 1], [0, 0, 0])                # 2 pads, then frame 0
    np.testing.assert_array_equal(first["action"][:, 1], [0, 0, 0, 1, 2, 3])
    np.testing.assert_array_equal(last["action"][:, 1], [2, 3, 4, 4, 4, 4])       # last frame repeated 3 times
    assert (first["image"] == first["image"][0]).all() and first["image"].dtype == np.uint8


def test_windows_never_cross_episodes(buf):
    ends = buf.episode_ends
    idx = make_indices(ends, np.ones(len(ends), bool), horizon=8, pad_before=7, pad_after=7)
    episode_of = lambda row: np.searchsorted(ends, row, side="right")
    assert (episode_of(idx[:, 0]) == episode_of(idx[:, 1] - 1)).all()
    assert (idx[:, 1] > idx[:, 0]).all() and (idx[:, 3] - idx[:, 2] == idx[:, 1] - idx[:, 0]).all()
    assert len(idx) == sum(T + 7 + 7 - 8 + 1 for T in LENGTHS)


def test_make_indices_masks_and_validates():
    ends = np.array([5, 12, 15])
    idx = make_indices(ends, np.array([False, True, False]), horizon=4)
    assert len(idx) == 7 - 4 + 1 and idx[0].tolist() == [5, 9, 0, 4] and idx[-1].tolist() == [8, 12, 0, 4]
    assert make_indices(ends, np.zeros(3, bool), horizon=4).shape == (0, 4)
    with pytest.raises(ValueError, match="pad_before=4"):
        make_indices(ends, np.ones(3, bool), horizon=4, pad_before=4)
    with pytest.raises(ValueError, match="one mask entry per episode"):
        make_indices(ends, np.ones(2, bool), horizon=4)


class CountingBuffer:
    """Wraps a ReplayBuffer and records how many rows each key is sliced for."""

    def __init__(self, buf):
        self.buf, self.rows = buf, {}

    def __getattr__(self, name):
        return getattr(self.buf, name)

    def __contains__(self, key):
        return key in self.buf

    def __getitem__(self, key):
        outer = self

        class Arr:
            dtype, shape = self.buf[key].dtype, self.buf[key].shape

            def __getitem__(self, sl):
                out = outer.buf[key][sl]
                outer.rows.setdefault(key, []).append(len(out))
                return out
        return Arr()


def test_obs_keys_read_only_t_o_frames(buf):
    counting = CountingBuffer(buf)
    sampler = SequenceSampler(counting, horizon=7, n_obs_steps=2, n_action_steps=4, cache_lowdim=False)
    for i in range(len(sampler)):
        sampler.sample(i)
    assert max(counting.rows["image"]) <= 2 and max(counting.rows["state"]) <= 2
    assert max(counting.rows["action"]) == 7


def test_images_handed_in_memory_are_not_read_from_zarr(buf):
    counting = CountingBuffer(buf)
    lazy = SequenceSampler(buf, T_P, T_O, T_A)
    ram = SequenceSampler(counting, T_P, T_O, T_A, in_memory={"image": buf["image"][:]})
    for i in range(len(lazy)):
        a, b = lazy.sample(i), ram.sample(i)
        assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    assert not counting.rows.get("image")
    with pytest.raises(ValueError, match=r"in_memory\['image'\] has shape \(3, 6, 5, 3\)"):
        SequenceSampler(buf, T_P, T_O, T_A, in_memory={"image": buf["image"][:3]})


def test_episode_ids_and_key_selection(buf):
    sampler = SequenceSampler(buf, T_P, T_O, T_A, episode_ids=[3, 1], keys=["action"], obs_keys=["state"])
    assert sampler.keys == ("action", "state") and np.array_equal(sampler.episode_ids, [1, 3])
    episodes = {int(sampler.sample(i)["action"][0, 0]) for i in range(len(sampler))}
    assert episodes == {1, 3} and len(sampler) == (7 + 2 - 4 + 1) + (9 + 2 - 4 + 1)


def test_bad_arguments_are_explained(buf):
    with pytest.raises(KeyError, match=r"unknown obs key 'wrist'; the buffer .* has \['action', 'image', 'state'\]"):
        SequenceSampler(buf, T_P, T_O, T_A, obs_keys=["wrist"])
    with pytest.raises(KeyError, match="unknown key 'act'"):
        SequenceSampler(buf, T_P, T_O, T_A, keys=["act"])
    with pytest.raises(ValueError, match="T_a=4"):
        SequenceSampler(buf, 4, 2, 4)
    with pytest.raises(ValueError, match="episode_ids"):
        SequenceSampler(buf, T_P, T_O, T_A, episode_ids=[0, 0])
    with pytest.raises(ValueError, match="no window"):
        SequenceSampler(buf, 30, 2, 8, episode_ids=[2])
    with pytest.warns(UserWarning, match="2 of 4 episodes"):
        SequenceSampler(buf, 8, 2, 2)                  # T = 5 and T = 3 are shorter than 8 - 1 - 1
    with pytest.raises(IndexError):
        SequenceSampler(buf, T_P, T_O, T_A).sample(10_000)


@pytest.mark.parametrize("n", [1, 2, 3, 10, 57])
def test_split_is_disjoint_covering_and_deterministic(n):
    train, val = split_episodes(n, val_ratio=0.1, seed=3)
    assert np.array_equal(np.sort(np.concatenate([train, val])), np.arange(n))
    assert len(val) == (0 if n == 1 else max(1, round(0.1 * n))) and len(train) >= 1
    again = split_episodes(n, val_ratio=0.1, seed=3)
    assert np.array_equal(train, again[0]) and np.array_equal(val, again[1])
    assert len(split_episodes(n, val_ratio=0.0)[1]) == 0
    with pytest.raises(ValueError, match="val_ratio"):
        split_episodes(n, val_ratio=1.0)


def test_dataset_types_and_dataloader_with_workers(buf):
    sampler = SequenceSampler(buf, T_P, T_O, T_A)
    ds = SequenceDataset(sampler)
    item = ds[0]
    assert set(item) == {"obs", "action"} and set(item["obs"]) == {"image", "state"}
    assert item["obs"]["image"].dtype == torch.uint8 and item["obs"]["image"].shape == (T_O, 6, 5, 3)
    assert item["obs"]["state"].dtype == torch.float32                              # float64 in the buffer
    assert item["action"].dtype == torch.float32 and item["action"].shape == (T_P, 7)

    loader = torch.utils.data.DataLoader(ds, batch_size=8, num_workers=2, shuffle=False)
    batches = list(loader)
    assert sum(len(b["action"]) for b in batches) == len(ds)
    assert batches[0]["obs"]["image"].shape == (8, T_O, 6, 5, 3)
    assert batches[0]["obs"]["state"].shape == (8, T_O, 2) and batches[0]["action"].shape == (8, T_P, 7)
    torch.testing.assert_close(batches[1]["action"][0], ds[8]["action"])
    with pytest.raises(ValueError, match="also an obs key"):
        SequenceDataset(SequenceSampler(buf, T_P, T_O, T_A, obs_keys=["action", "state"]))
