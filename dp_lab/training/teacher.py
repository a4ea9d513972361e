"""Reflow: a flow student that learns a trained teacher's noise-to-chunk map (Liu et al. 2022, Sec. 2.3).

A policy trained on demos pairs each noise with an independent demo chunk. Where the demos of one
observation differ (two modes), the straight paths from the noises to them cross, the learned
velocity averages them, and the paths it integrates bend: few steps land off the data (one Euler
step lands on the mean of the modes).
A deterministic teacher (DDIM at eta 0, or a flow's Euler or Heun) instead gives one chunk for each
noise. A flow trained on those pairs (``TeacherConfig``: ``--set teacher.checkpoint=... model.objective=flow``)
learns paths that cross less, so one or two Euler steps follow them::

    eps ~ N(0, I),  A* = teacher(obs, eps)                       (no gradient; the teacher's own steps)
    t ~ U[0, 1),    L = || (A* - eps) - v_theta(t A* + (1 - t) eps, t, obs) ||^2

The student trains in the one training loop, resumes and keeps nothing half-written, like any run;
its validation loss is still the plain flow loss on the held-out demos. Each step costs the
teacher's sampling too (DDIM-10: ten forward passes of a batch, about three training steps' worth).
By default the student starts from the teacher's network weights (the same backbone and sizes).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["check_teacher_file", "load_teacher", "start_from_teacher", "file_digest", "check_same_teacher"]


def check_teacher_file(cfg) -> Path:
    """``cfg.teacher.checkpoint`` as a Path, refused in one line before any work if it is not a file."""
    path = Path(cfg.teacher.checkpoint)
    if not path.is_file():
        raise FileNotFoundError(f"teacher.checkpoint {path} is not a file: give a trained policy's checkpoint")
    return path


def file_digest(path: Path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def check_same_teacher(ckpt: dict, teacher) -> None:
    """Refuse to resume a student whose teacher file has changed since its checkpoint was written."""
    was = ckpt.get("meta", {}).get("teacher_sha256")
    if teacher is not None and was and was != teacher.sha256:
        raise ValueError(f"teacher.checkpoint {teacher.cfg.name} ({getattr(teacher, 'path', '?')}) is not the file this "
                         "student learnt from (its digest differs): resume with the same teacher, or train a new --out")


def load_teacher(cfg, shapes: dict, device):
    """The frozen teacher policy of ``cfg.teacher``, on ``device``, sampling as it says; None without one.
    Refused in one line when it could not teach this run: other shapes, horizons or observations."""
    tc = cfg.teacher
    if not tc.checkpoint:
        return None
    from ..policy.checkpoint import load_policy

    path = check_teacher_file(cfg)
    teacher = load_policy(path)
    teacher.path = str(path)
    t = teacher.cfg
    if t.obs.keys != cfg.obs.keys:
        raise ValueError(f"teacher {path} sees {list(t.obs.keys)}; this run {list(cfg.obs.keys)}")
    if t.data.action_space != cfg.data.action_space or teacher.shapes != shapes:
        raise ValueError(f"teacher {path} acts in {t.data.action_space} actions on {teacher.shapes}; this run trains "
                         f"{cfg.data.action_space} actions on {shapes}")
    if (t.horizon.horizon, t.horizon.n_obs_steps) != (cfg.horizon.horizon, cfg.horizon.n_obs_steps):
        raise ValueError(f"teacher {path} predicts T_p={t.horizon.horizon} from T_o={t.horizon.n_obs_steps}; this run "
                         f"T_p={cfg.horizon.horizon} from T_o={cfg.horizon.n_obs_steps}")
    if tc.sampler == "ddim" and t.scheduler.eta != 0:
        raise ValueError(f"teacher {path} samples DDIM with eta={t.scheduler.eta}: a coupling needs eta 0")
    teacher.configure_inference(sampler=tc.sampler, num_inference_steps=tc.num_inference_steps)
    teacher.sha256 = file_digest(path)   # kept in the student's checkpoints: a resume refuses another teacher
    teacher.to(device).eval()
    for p in teacher.parameters():
        p.requires_grad_(False)
    return teacher


def start_from_teacher(student, teacher) -> None:
    """Copy the teacher's network and image encoders into a fresh student (its own normalizers stay,
    fitted on its own data); refused in one line when the two networks differ."""
    if teacher.cfg.model.backbone != student.cfg.model.backbone:
        raise ValueError(f"teacher.init_from_teacher: the teacher is a {teacher.cfg.model.backbone}, the student a "
                         f"{student.cfg.model.backbone}; set teacher.init_from_teacher=false or match them")
    try:
        student.diffusion.net.load_state_dict(teacher.diffusion.net.state_dict())
        student.image_encoders.load_state_dict(teacher.image_encoders.state_dict())
    except RuntimeError as exc:
        first = str(exc).splitlines()[0][:200]
        raise ValueError(f"teacher.init_from_teacher: the teacher's network has other sizes than the student's ({first}); "
                         "set teacher.init_from_teacher=false or match them") from None
