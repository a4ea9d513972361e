"""Seeded resets: episode ``seed`` is the same episode everywhere (:func:`reset_seeded`).

Apart from :mod:`.envs` (which names it too) so that the experts' episode runner
(:func:`dp_lab.sim.tasks.pick.run_episode`) reads it without importing the module that makes envs,
which itself reads the task table.
"""

from __future__ import annotations

import numpy as np

from .render import apply_render_settings

__all__ = ["reset_seeded"]


def _reseed(generator: np.random.Generator, seed_seq: np.random.SeedSequence) -> None:
    """Reseed ``generator`` in place, so every object holding a reference to it sees the new stream."""
    generator.bit_generator.state = type(generator.bit_generator)(seed_seq).state


def _placement_generators(sampler):
    """Every generator a (possibly composite) placement sampler draws from."""
    if sampler is None:
        return
    if getattr(sampler, "rng", None) is not None:
        yield sampler.rng
    for child in getattr(sampler, "samplers", {}).values():
        yield from _placement_generators(child)


def reset_seeded(env, seed: int) -> dict:
    """Reset ``env`` to episode ``seed``: same seed, same cube placement and robot init noise.

    robosuite 1.5.2 draws both from ``env.rng`` (made once at build; ``np.random.seed`` does not reach
    it), and the placement sampler keeps its own reference to that generator. We reseed ``env.rng``
    in place (which the default sampler shares), and any other generator a custom sampler holds with
    a stream derived from the same seed. Fast render settings are re-applied afterwards.

    Returns:
        the observation dict from ``env.reset()``.
    """
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"reset_seeded: seed must be an int >= 0, got {seed!r}.")
    others = []
    for gen in _placement_generators(getattr(env, "placement_initializer", None)):
        if gen is not env.rng and all(gen is not g for g in others):
            others.append(gen)
    main_seq, *other_seqs = np.random.SeedSequence(int(seed)).spawn(1 + len(others))
    _reseed(env.rng, main_seq)
    for gen, sub in zip(others, other_seqs):
        _reseed(gen, sub)
    obs = env.reset()
    if getattr(env, "_dp_lab_fast_render", False) and apply_render_settings(env) and env.hard_reset:
        obs = env._get_observations(force_update=True)  # the hard reset rendered with a fresh context
    return obs
