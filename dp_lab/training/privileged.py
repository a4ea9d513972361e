"""Privileged pretraining: the image encoders learn the simulator's state first, then the policy trains on them.

An end-to-end image policy learns what to see only through the denoising loss: a weak, noisy signal
for a CNN, and on a laptop's budget the encoders are what starves (a camera step costs several
low-dim steps). But a simulator labels every rendered frame for free with the true state behind it,
the object's pose, the end effector, the gripper: the very numbers the low-dim policy acts on. So
teach the encoders those first (a regression, a much stronger signal), then train the policy on them::

    stage 1, a pretraining run (privileged.targets = keys of that state; the loop is the one loop):
        images --encoders--> features --linear head--> state;   L = || state_hat - state ||^2 (normalised)
    stage 2, the policy (privileged.encoders = stage 1's checkpoint):
        its image encoders start from stage 1's EMA weights; privileged.freeze keeps them fixed
        (each step then skips the encoders' backward pass) or, unset, they are fine-tuned with the rest

At evaluation the policy sees only the cameras and proprioception, as before: the state was a teacher
during training, never an input (the "privileged" of learning by cheating, Chen et al. 2019). With
the course's commands, on a Lift image buffer::

    python -m dp_lab train --dataset image.zarr --config lift_image --out runs/encoders \\
        --set 'privileged.targets=["object","robot0_eef_pos","robot0_gripper_qpos"]' train.num_steps=500
    python -m dp_lab train --dataset image.zarr --config lift_image --out runs/policy \\
        --set privileged.encoders=runs/encoders/checkpoint.pt privileged.freeze=true

Both stages resume and keep nothing half-written like any run. A stage-2 run keeps the digest of its
encoders' file, and a resume refuses another file. A pretraining run is not a policy: ``eval`` and
``predict_action`` refuse it in one line.
"""

from __future__ import annotations

from pathlib import Path

from .teacher import file_digest

__all__ = ["check_encoders_file", "start_from_encoders"]


def check_encoders_file(cfg) -> Path:
    """``cfg.privileged.encoders`` as a Path, refused in one line before any work if it is not a file."""
    path = Path(cfg.privileged.encoders)
    if not path.is_file():
        raise FileNotFoundError(f"privileged.encoders {path} is not a file: give a pretraining run's checkpoint "
                                "(train --set privileged.targets=[...]) or an image policy's")
    return path


def start_from_encoders(policy, cfg, ckpt: dict | None) -> str | None:
    """Give a policy run its pretrained image encoders; returns the digest of their file (None without one).

    A fresh run (``ckpt`` None) copies the file's EMA encoder weights in; a resumed one already holds
    them and is refused if the file has changed since. ``privileged.freeze`` then fixes them."""
    if not cfg.privileged.encoders:
        return None
    from ..policy.checkpoint import load_policy

    path = check_encoders_file(cfg)
    digest = file_digest(path)
    if ckpt is not None:
        was = ckpt.get("meta", {}).get("encoders_sha256")
        if was and was != digest:
            raise ValueError(f"privileged.encoders {path} is not the file this run started from (its digest differs): "
                             "resume with the same file, or train a new --out")
    else:
        source = load_policy(path)   # its EMA weights
        mine, theirs = tuple(policy.image_encoders), tuple(source.image_encoders)
        if mine != theirs:
            raise ValueError(f"privileged.encoders {path} has encoders for {list(theirs)}; this run's cameras are "
                             f"{list(mine)}")
        try:
            policy.image_encoders.load_state_dict(source.image_encoders.state_dict())
        except RuntimeError as exc:
            first = str(exc).splitlines()[0][:200]
            raise ValueError(f"privileged.encoders {path}: its encoders have other sizes than this run's ({first}); "
                             "use the same obs.image_channels, num_keypoints and image_feature_dim") from None
    if cfg.privileged.freeze:
        policy.image_encoders.requires_grad_(False)
    return digest
