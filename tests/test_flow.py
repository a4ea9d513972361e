"""Flow matching, the second objective (dp_lab.core.flow, ConditionalDiffusion(objective="flow")): the loss
as written out, the integrators on a 1-D Gaussian whose velocity field is known exactly, a trained
network that samples that Gaussian, the config, resume, old checkpoints, and the evaluation's steps."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from dp_lab import ConditionalDiffusion, UnetConfig
from dp_lab.config import Config, FlowConfig, ModelConfig, TrainConfig, get_preset, replace, with_overrides
from dp_lab.core.flow import flow_path, flow_target, integrate
from dp_lab.policy.checkpoint import load_checkpoint, load_policy
from dp_lab.training.loop import train

ROOT = Path(__file__).resolve().parents[1]
SMALL = UnetConfig(down_dims=(16, 32), diffusion_step_embed_dim=16)


def tiny(steps=6, objective="flow"):
    cfg = replace(get_preset("lift_lowdim"), unet=SMALL, model=ModelConfig(objective=objective),
                  train=TrainConfig(batch_size=16, num_steps=steps, warmup_steps=2, val_every=3, sample_every=3,
                                    checkpoint_every=3))
    return cfg


def test_the_loss_is_the_formula_written_out():
    torch.manual_seed(0)
    model = ConditionalDiffusion(2, 3, 8, unet=SMALL, objective="flow", flow=FlowConfig(time_scale=50.0))
    action, cond, noise = torch.randn(5, 8, 2), torch.randn(5, 3), torch.randn(5, 8, 2)
    t = torch.tensor([0.0, 0.1, 0.5, 0.9, 0.99])
    x_t = t[:, None, None] * action + (1 - t[:, None, None]) * noise   # the straight path, noise at t = 0
    want = ((model.net(x_t, 50.0 * (1 - t), cond) - (action - noise)) ** 2).mean()   # the step counts down, as DDPM's
    got = model.compute_loss(action, cond, noise=noise, timesteps=t)
    torch.testing.assert_close(got, want)
    assert torch.equal(flow_path(action, noise, t), x_t) and torch.equal(flow_target(action, noise), action - noise)
    # the epsilon objective of the same network is another loss
    eps = ConditionalDiffusion(2, 3, 8, unet=SMALL)
    eps.load_state_dict(model.state_dict())
    assert not torch.isclose(eps.compute_loss(action, cond, noise=noise, timesteps=torch.tensor([0, 10, 50, 90, 99])),
                             got)


MU, S = 0.7, 0.3   # data N(MU, S^2), noise N(0, 1)


def exact_velocity(x, t):
    """E[A - eps | A_t = x] on the straight path: A_t ~ N(t MU, (1 - t)^2 + t^2 S^2), affine in x."""
    t = t.reshape(-1, *([1] * (x.ndim - 1)))
    var = (1 - t) ** 2 + t ** 2 * S ** 2
    return MU + (t * S ** 2 - (1 - t)) / var * (x - t * MU)


@pytest.mark.parametrize("method, steps, tol", [("euler", 400, 0.01), ("heun", 20, 0.01)])
def test_the_integrators_carry_noise_to_the_gaussian(method, steps, tol):
    z = torch.randn(20_000, 1, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    x, path = integrate(exact_velocity, z, steps, method, return_path=True)
    assert path.shape == (steps + 1, 20_000, 1) and torch.equal(path[0], z) and torch.equal(path[-1], x)
    # the exact field transports N(0, 1) onto N(MU, S^2): the map is z -> MU + S z, so check it sample for sample
    torch.testing.assert_close(x, MU + S * z, atol=tol, rtol=0)


def test_one_euler_step_of_the_exact_field_collapses_every_noise_onto_the_mean():
    z = torch.randn(1000, 1, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    one = integrate(exact_velocity, z, 1)
    torch.testing.assert_close(one, torch.full_like(z, MU))   # v(z, 0) = MU - z: one step lands on E[A]
    # Euler's error shrinks as the steps grow (first order); Heun's faster (second order)
    err = {(m, n): (integrate(exact_velocity, z, n, m) - (MU + S * z)).abs().max().item()
           for m in ("euler", "heun") for n in (2, 4, 8)}
    assert err["euler", 2] > err["euler", 4] > err["euler", 8] > err["heun", 8]
    assert err["heun", 4] < err["euler", 8] / 4
    with pytest.raises(ValueError, match="unknown flow integrator 'rk4'"):
        integrate(exact_velocity, z, 2, "rk4")
    with pytest.raises(ValueError, match="steps must be a whole number >= 1"):
        integrate(exact_velocity, z, 0)


@pytest.mark.full
def test_a_trained_flow_network_samples_the_gaussian():
    torch.manual_seed(0)
    model = ConditionalDiffusion(1, 1, 4, unet=SMALL, objective="flow", flow=FlowConfig(clip_sample=False))
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)
    cond = torch.zeros(256, 1)
    for _ in range(300):
        action = MU + S * torch.randn(256, 4, 1, generator=gen)
        loss = model.compute_loss(action, cond, generator=gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    x = model.sample(torch.zeros(4000, 1), sampler="heun", num_inference_steps=10,   # Euler-10 of the exact field: 0.247
                     generator=torch.Generator().manual_seed(1))
    assert abs(x.mean().item() - MU) < 0.05 and abs(x.std().item() - S) < 0.05, (x.mean(), x.std())
    one = model.sample(torch.zeros(4000, 1), num_inference_steps=1, generator=torch.Generator().manual_seed(1))
    assert one.std().item() < x.std().item() / 2   # one step leans to the mean, as the exact field does


def test_the_config_and_the_samplers_of_each_objective():
    assert Config().model.objective == "epsilon" and Config().flow == FlowConfig()
    cfg = with_overrides(get_preset("lift_lowdim"), ["model.objective=flow", "flow.integrator=heun",
                                                      "flow.num_inference_steps=4"])
    assert (cfg.model.objective, cfg.flow.integrator, cfg.flow.num_inference_steps) == ("flow", "heun", 4)
    assert Config.from_dict(cfg.to_dict()) == cfg
    for bad, match in [(lambda: ModelConfig(objective="score"), "ModelConfig.objective"),
                       (lambda: FlowConfig(integrator="rk4"), "FlowConfig.integrator"),
                       (lambda: FlowConfig(time_scale=0.0), "FlowConfig.time_scale"),
                       (lambda: FlowConfig(num_inference_steps=0), "FlowConfig.num_inference_steps")]:
        with pytest.raises(ValueError, match=match):
            bad()
    flow = ConditionalDiffusion(2, 3, 8, unet=SMALL, objective="flow")
    eps = ConditionalDiffusion(2, 3, 8, unet=SMALL)
    assert flow.inference_settings() == ("euler", 10) and eps.inference_settings() == ("ddim", 10)
    with pytest.raises(ValueError, match="'ddim' does not sample the flow objective"):
        flow.inference_settings("ddim")
    with pytest.raises(ValueError, match="'euler' does not sample the epsilon objective"):
        eps.inference_settings("euler")
    with pytest.raises(ValueError, match=r"num_inference_steps must be in \[1, 100\]"):
        eps.inference_settings(None, 101)
    calls = []
    flow.net.register_forward_hook(lambda *_: calls.append(1))
    for sampler, steps, want in [("euler", 1, 1), ("euler", 4, 4), ("heun", 3, 6)]:
        calls.clear()
        flow.sample(torch.zeros(2, 3), sampler=sampler, num_inference_steps=steps)
        assert len(calls) == want, (sampler, steps)


@pytest.mark.full
def test_a_flow_run_resumes_exactly_and_records_its_objective(sample_zarr, tmp_path):
    train(tiny(), sample_zarr, tmp_path / "full", progress=False)
    train(tiny(), sample_zarr, tmp_path / "part", progress=False, stop_at=3)
    train(tiny(), sample_zarr, tmp_path / "part", progress=False)
    a, b = (load_checkpoint(tmp_path / d / "checkpoint.pt") for d in ("full", "part"))
    for k in a["model"]:
        torch.testing.assert_close(a["model"][k], b["model"][k], atol=1e-5, rtol=1e-5, msg=k)
    assert a["config"]["model"]["objective"] == "flow" and load_policy(tmp_path / "full" / "checkpoint.pt").diffusion.objective == "flow"
    # the same seed with the epsilon objective trains other weights
    train(tiny(objective="epsilon"), sample_zarr, tmp_path / "eps", progress=False)
    c = load_checkpoint(tmp_path / "eps" / "checkpoint.pt")["model"]
    assert not all(torch.equal(a["model"][k], c[k]) for k in c)
    # the command line evaluates it at any number of steps, and refuses a sampler of the other objective
    ckpt = str(tmp_path / "full" / "checkpoint.pt")
    out = subprocess.run([sys.executable, "-m", "dp_lab", "eval", "--checkpoint", ckpt, "--episodes", "1",
                          "--max-steps", "8", "--inference-steps", "2", "--json", str(tmp_path / "e.json")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    rec = json.loads((tmp_path / "e.json").read_text())
    assert (rec["objective"], rec["sampler"], rec["num_inference_steps"]) == ("flow", "euler", 2)
    for extra, msg in [(["--sampler", "ddim"], "does not sample the flow objective"),
                       (["--timestep-spacing", "trailing"], "timestep_spacing is DDPM's and DDIM's")]:
        bad = subprocess.run([sys.executable, "-m", "dp_lab", "eval", "--checkpoint", ckpt, "--episodes", "1", *extra],
                             capture_output=True, text=True)
        assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and msg in bad.stderr, bad.stderr


def test_a_checkpoint_from_before_the_objective_reads_as_epsilon():
    ckpt = load_checkpoint(ROOT / "data" / "checkpoints" / "lift_lowdim.pt")
    assert "objective" not in ckpt["config"].get("model", {}) and "flow" not in ckpt["config"]
    policy = load_policy(ROOT / "data" / "checkpoints" / "lift_lowdim.pt")
    assert policy.cfg.model.objective == "epsilon" and policy.inference_settings() == ("ddim", 10)
    assert policy.diffusion.spacing() == "leading"   # the reference's, as the policy was trained and evaluated


# -- reflow: a flow student on a teacher's couplings (dp_lab.training.teacher) ------------------------------
@pytest.fixture(scope="module")
def teacher(sample_zarr, tmp_path_factory):
    out = tmp_path_factory.mktemp("teacher") / "run"
    train(tiny(objective="epsilon"), sample_zarr, out, progress=False)
    return out / "checkpoint.pt"


def student(teacher_path, steps=6, **sets):
    return with_overrides(tiny(steps), [f"teacher.checkpoint={teacher_path}", *(f"{k}={v}" for k, v in sets.items())])


def test_the_students_loss_is_the_flow_loss_on_the_teachers_chunk_from_the_same_noise(sample_zarr, teacher):
    from dp_lab.data.replay_buffer import ReplayBuffer
    from dp_lab.policy.diffusion_policy import DiffusionPolicy
    from dp_lab.training.teacher import load_teacher

    cfg = student(teacher)
    teach = load_teacher(cfg, load_policy(teacher).shapes, torch.device("cpu"))
    assert teach.inference_settings() == ("ddim", 10) and not teach.training
    pupil = DiffusionPolicy(cfg, teach.shapes)
    pupil.load_state_dict(teach.state_dict())   # the same normalizers; the network as the teacher's
    buf = ReplayBuffer.open(sample_zarr)
    obs = {k: torch.as_tensor(buf[k][:8]).float().reshape(4, 2, -1) for k in pupil.obs_keys}
    batch = {"obs": obs, "action": torch.zeros(4, 16, 7)}   # the demo's actions are not read
    got = pupil.compute_loss(batch, torch.Generator().manual_seed(3), teacher=teach)
    gen = torch.Generator().manual_seed(3)
    noise = torch.randn(4, 16, 7, generator=gen)
    chunk = pupil.normalizers["action"].normalize(teach.predict_action(obs, noise=noise)["action_pred"])
    t = torch.rand(4, generator=gen)
    x_t = t[:, None, None] * chunk + (1 - t[:, None, None]) * noise
    want = F.mse_loss(pupil.diffusion.net(x_t, 100 * (1 - t), pupil.encode_obs(obs)), chunk - noise)
    torch.testing.assert_close(got, want)
    # the teacher's chunk is a function of its noise: the same noise, the same chunk
    again = teach.predict_action(obs, noise=noise)["action_pred"]
    assert torch.equal(again, teach.predict_action(obs, noise=noise)["action_pred"])


@pytest.mark.full
def test_a_student_starts_from_its_teacher_and_resumes_exactly(sample_zarr, teacher, tmp_path):
    from dp_lab.policy.diffusion_policy import DiffusionPolicy
    from dp_lab.training.teacher import start_from_teacher

    teach = load_policy(teacher)
    pupil = DiffusionPolicy(student(teacher), teach.shapes)
    start_from_teacher(pupil, teach)
    assert all(torch.equal(a, b) for a, b in zip(pupil.diffusion.net.state_dict().values(),
                                                teach.diffusion.net.state_dict().values()))
    train(student(teacher), sample_zarr, tmp_path / "full", progress=False)
    train(student(teacher), sample_zarr, tmp_path / "part", progress=False, stop_at=3)
    train(student(teacher), sample_zarr, tmp_path / "part", progress=False)
    a, b = (load_checkpoint(tmp_path / d / "checkpoint.pt") for d in ("full", "part"))
    for k in a["model"]:
        torch.testing.assert_close(a["model"][k], b["model"][k], atol=1e-5, rtol=1e-5, msg=k)
    assert a["config"]["teacher"]["checkpoint"] == str(teacher) and a["config"]["model"]["objective"] == "flow"
    # the student learns the teacher's chunks, not the demos: another run without the teacher differs
    train(tiny(), sample_zarr, tmp_path / "plain", progress=False)
    c = load_checkpoint(tmp_path / "plain" / "checkpoint.pt")["model"]
    assert not all(torch.equal(a["model"][k], c[k]) for k in c)


def test_a_teacher_that_cannot_teach_the_run_is_refused_before_training(sample_zarr, teacher, tmp_path):
    with pytest.raises(ValueError, match="Config.teacher: a student learns its teacher's couplings as a flow"):
        with_overrides(tiny(objective="epsilon"), [f"teacher.checkpoint={teacher}"])
    with pytest.raises(ValueError, match="TeacherConfig.sampler: 'ddpm' is not a deterministic sampler"):
        with_overrides(tiny(), ["teacher.sampler=ddpm"])
    cases = [(student(tmp_path / "none.pt"), FileNotFoundError, "is not a file"),
             (with_overrides(student(teacher), ['obs.lowdim_keys=["object"]']), ValueError, "teacher .* sees"),
             (with_overrides(student(teacher), ["horizon.horizon=32"]), ValueError, "predicts T_p=16"),
             (student(teacher, **{"teacher.sampler": "euler"}), ValueError, "'euler' does not sample the epsilon"),
             (with_overrides(student(teacher), ["unet.down_dims=[32,64]"]), ValueError, "other sizes than the student's")]
    for cfg, exc, match in cases:
        with pytest.raises(exc, match=match):
            train(cfg, sample_zarr, tmp_path / "run", progress=False)
        assert not (tmp_path / "run").exists()
    from dp_lab import safety
    with pytest.raises(safety.OutputError, match="holds the input"):   # a student trained into its teacher's run
        train(student(teacher), sample_zarr, teacher.parent, progress=False, resume=False, overwrite=True)
    assert load_checkpoint(teacher)["step"] == 6   # the teacher is read, never written


def test_straightness_is_length_over_chord():
    from dp_lab.core.flow import straightness
    line = torch.linspace(0, 1, 5)[:, None, None] * torch.tensor([[3.0, 4.0]])   # (5, 1, 2): a straight line
    corner = torch.tensor([[[0.0, 0.0]], [[1.0, 0.0]], [[1.0, 1.0]]])            # two sides of a square
    torch.testing.assert_close(straightness(line), torch.ones(1, dtype=torch.float64))
    torch.testing.assert_close(straightness(corner), torch.tensor([2 / 2 ** 0.5], dtype=torch.float64))
    z = torch.randn(2000, 1, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    _, path = integrate(exact_velocity, z, 50, return_path=True)
    assert straightness(path).mean() > 1.0   # the exact field of independent pairs bends: a noise above MU first heads down
    with pytest.raises(ValueError, match="a path needs"):
        straightness(line[:1])


# -- the samplers side by side (dp_lab.studies.fewer_steps, study steps --samplers) -------------------------
@pytest.mark.full
def test_every_checkpoint_plays_each_sampler_of_its_objective_and_is_timed_in_one_run(sample_zarr, teacher, tmp_path,
                                                                                      monkeypatch):
    from dp_lab.studies import fewer_steps

    train(tiny(), sample_zarr, tmp_path / "flow", progress=False)
    flow = tmp_path / "flow" / "checkpoint.pt"
    assert fewer_steps.parse_sampler("heun:3") == {"sampler": "heun", "num_inference_steps": 3}
    assert fewer_steps.network_calls({"sampler": "heun", "num_inference_steps": 3}) == 6
    assert fewer_steps.parse_sampler("ddim:1:trailing") == {"sampler": "ddim", "num_inference_steps": 1,
                                                           "timestep_spacing": "trailing"}
    for bad in ("ddim", "ddim:0", "rk4:2", "ddim:x", "euler:100001", "ddim:1:middle"):
        with pytest.raises(ValueError, match="is not SAMPLER:STEPS"):
            fewer_steps.parse_sampler(bad)
    kw = dict(episodes=1, workers=1, work=tmp_path / "work", max_steps=8, calls=1, repeats=3, progress=False)
    samplers = ["ddim:2", "ddim:1:trailing", "euler:1", "heun:2"]
    out = fewer_steps.steps_study([teacher, flow], samplers, **kw)
    got = [(Path(r["checkpoint"]).parent.name, r["kind"], r["sampler"], r["num_inference_steps"], r["timestep_spacing"],
            r["network_calls"]) for r in out["rows"]]
    assert got == [("run", "epsilon", "ddim", 2, "leading", 2), ("run", "epsilon", "ddim", 1, "trailing", 1),
                   ("flow", "flow", "euler", 1, None, 1), ("flow", "flow", "heun", 2, None, 4)]
    assert out["seed"] == 1_000_000 and all(r["episodes"] == 1 and r["latency_ms"] > 0 for r in out["rows"])
    assert all(lo <= r["latency_ms"] <= hi for r in out["rows"] for lo, hi in [r["latency_ms_range"]])
    # run again, the evaluations are read back, not played
    monkeypatch.setattr("dp_lab.sim.evaluate.evaluate_checkpoint", lambda *a, **k: pytest.fail("played again"))
    again = fewer_steps.steps_study([teacher, flow], samplers, **kw)
    assert [r["successes"] for r in again["rows"]] == [r["successes"] for r in out["rows"]]
    with pytest.raises(ValueError, match="is a flow policy and none of --samplers ddim:2 samples it"):
        fewer_steps.steps_study([flow], ["ddim:2"], **kw)
    with pytest.raises(ValueError, match=r"num_inference_steps must be in \[1, 100\]"):
        fewer_steps.steps_study([teacher], ["ddim:101"], **kw)


@pytest.mark.full
def test_the_steps_command_compares_several_checkpoints_and_refuses_bad_input_in_one_line(teacher, tmp_path):
    def study(*args):
        return subprocess.run([sys.executable, "-m", "dp_lab", "study", *map(str, args)], capture_output=True,
                              text=True)
    base = ["--episodes", "1", "--max-steps", "4", "--workers", "1", "--work", tmp_path / "w"]
    r = study("steps", "--checkpoint", teacher, "--samplers", "ddim:1", "ddpm:2", *base, "--json", tmp_path / "s.json",
              "--plot", tmp_path / "s.png")
    assert r.returncode == 0, r.stderr[-2000:]
    rec = json.loads((tmp_path / "s.json").read_text())
    assert rec["study"] == "steps" and [row["sampler"] for row in rec["rows"]] == ["ddim", "ddpm"]
    assert (tmp_path / "s.png").stat().st_size > 0
    for args, msg in [(["steps", "--checkpoint", teacher, "--samplers", "ddim"], "is not SAMPLER:STEPS"),
                      (["horizon", "--checkpoint", teacher, teacher], "takes one --checkpoint"),
                      (["horizon", "--checkpoint", teacher, "--samplers", "ddim:1"], "--samplers is for study steps")]:
        r = study(*args, *base, "--json", tmp_path / "x.json", "--plot", tmp_path / "x.png")
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and msg in r.stderr, (args, r.stderr)
        assert not (tmp_path / "x.json").exists()


# -- the toy with fewer steps (dp_lab.studies.toy_steps, study toy-steps) -----------------------------------
@pytest.mark.full
def test_the_toy_study_samples_every_model_with_its_samplers_from_the_same_starts():
    from dp_lab.studies import toy_steps

    study = toy_steps.toy_steps_study(starts=30, demos=100, train_steps=20)
    rows = {(x["model"], x["sampler"], x["steps"]): x for x in study["rows"]}
    assert set(rows) == {("epsilon", "ddpm", 100), ("epsilon", "ddim", 10), ("epsilon", "ddim", 1),
                         *((m, "euler", n) for m in ("flow", "reflow") for n in (10, 2, 1))}
    for x in rows.values():
        assert abs(x["left"] + x["right"] + x["hit"] - 1) < 1e-9 and x["straightness"] >= 1 - 1e-9
        assert x["train_steps"] == 20
    for one in (("epsilon", "ddim", 1), ("flow", "euler", 1), ("reflow", "euler", 1)):
        assert rows[one]["straightness"] == pytest.approx(1)   # one step is a straight line
    assert toy_steps.plot_toy_steps(study).axes


@pytest.mark.full
def test_the_toy_study_command_shows_ddpm_s_detours_and_ddim_1_s_noise(tmp_path):
    env = {**__import__("os").environ, "DP_LAB_FAST": "1"}
    r = subprocess.run([sys.executable, "-m", "dp_lab", "study", "toy-steps", "--json", str(tmp_path / "t.json"),
                        "--plot", str(tmp_path / "t.png")], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = {(x["model"], x["sampler"], x["steps"]): x for x in json.loads((tmp_path / "t.json").read_text())["rows"]}
    assert rows["epsilon", "ddpm", 100]["straightness"] > 2 * rows["epsilon", "ddim", 10]["straightness"]
    assert rows["epsilon", "ddim", 1]["hit"] > rows["epsilon", "ddim", 10]["hit"]   # one DDIM step (at k = 0): noise
    assert (tmp_path / "t.png").stat().st_size > 5_000


def test_ddim_1_returns_the_noise_with_the_references_spacing_and_an_estimate_with_trailing():
    torch.manual_seed(0)
    model = ConditionalDiffusion(2, 3, 8, unet=SMALL)
    cond, noise = torch.randn(4, 3), torch.randn(4, 8, 2)
    lead = model.sample(cond, sampler="ddim", num_inference_steps=1, noise=noise)
    # at k = 0 the network reads its input as almost clean: A^0 = (A - sqrt(1 - abar_0) eps) / sqrt(abar_0)
    abar0 = model.noise_scheduler.alphas_cumprod[0]
    want = ((noise - (1 - abar0).sqrt() * model.net(noise, torch.zeros(4), cond)) / abar0.sqrt()).clamp(-1, 1)
    torch.testing.assert_close(lead, want)
    assert (lead - noise.clamp(-1, 1)).abs().max() < 0.1   # nearly the noise itself, clipped
    trail = model.sample(cond, sampler="ddim", num_inference_steps=1, noise=noise, timestep_spacing="trailing")
    abar = model.noise_scheduler.alphas_cumprod[99]
    want = ((noise - (1 - abar).sqrt() * model.net(noise, torch.full((4,), 99), cond)) / abar.sqrt()).clamp(-1, 1)
    torch.testing.assert_close(trail, want)
    flow = ConditionalDiffusion(2, 3, 8, unet=SMALL, objective="flow")
    with pytest.raises(ValueError, match="timestep_spacing is DDPM's and DDIM's"):
        flow.spacing("trailing")
    with pytest.raises(ValueError, match="timestep_spacing 'middle' is not one of"):
        model.spacing("middle")
