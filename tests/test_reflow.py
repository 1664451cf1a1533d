"""Reflow: the student starts as the teacher, learns to reach in one step what the teacher
reaches in several from the same noise, and saves a plain flow Policy checkpoint."""

from __future__ import annotations

import lightning
import pytest
import torch

from affordflow.fit import _model_class
from affordflow.policies import Policy
from affordflow.policies.reflow import ReflowPolicy

OPTIONS = dict(shapes={"keypoint": [6], "agent_pos": [2]}, action_dim=2, horizon=8, n_action_steps=4,
               network_kwargs={"down_dims": [16, 32], "n_groups": 4, "time_embed_dim": 16}, use_ema=False)


def _save(policy: Policy, path) -> str:
    torch.save({"state_dict": policy.state_dict(), "hyper_parameters": dict(policy.hparams),
                "pytorch-lightning_version": lightning.__version__}, path)
    return str(path)


@pytest.fixture()
def teacher(tmp_path):
    torch.manual_seed(0)
    policy = Policy(**OPTIONS)
    policy.normalizer.fit({"keypoint": torch.rand(64, 6) * 512, "agent_pos": torch.rand(64, 2) * 512,
                           "action": torch.rand(64, 2) * 512})
    with torch.no_grad():  # a curved velocity field: several Euler steps differ from one
        for parameter in policy.model.parameters():
            parameter.add_(0.3 * torch.randn_like(parameter))
    return policy, _save(policy, tmp_path / "teacher.ckpt")


def _batch(n=32):
    g = torch.Generator().manual_seed(1)
    return {"obs": {"keypoint": torch.rand(n, 2, 6, generator=g) * 512, "agent_pos": torch.rand(n, 2, 2, generator=g) * 512},
            "action": torch.rand(n, 8, 2, generator=g) * 512}


def _one_step_gap(student, teacher, batch, noise):
    """Mean distance between the student's 1-step chunk and the teacher's 4-step chunk from the same noise."""
    with torch.no_grad():
        cond_t = teacher.model["obs_encoder"](teacher._normalize_obs(batch["obs"]))
        cond_s = student.model["obs_encoder"](student._normalize_obs(batch["obs"]))
        want = teacher.sampler.integrate(teacher.model["network"], noise, cond_t, 4)
        got = student.sampler.integrate(student.model["network"], noise, cond_s, 1)
    return (got - want).norm(dim=-1).mean().item()


def test_student_learns_the_teachers_several_steps_in_one(teacher):
    teacher_policy, path = teacher
    torch.manual_seed(0)
    student = ReflowPolicy(teacher_checkpoint=path, teacher_steps=4, **OPTIONS)
    batch = _batch()
    noise = torch.randn(32, 8, 2, generator=torch.Generator().manual_seed(2))
    for a, b in zip(student.model.parameters(), teacher_policy.model.parameters()):
        assert torch.equal(a, b)  # starts from the teacher
    before = _one_step_gap(student, teacher_policy, batch, noise)
    optimizer = torch.optim.Adam(student.model.parameters(), lr=3e-3)
    for _ in range(150):
        loss = student.compute_loss(batch, student.model)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    after = _one_step_gap(student, teacher_policy, batch, noise)
    assert after < 0.5 * before, (before, after)
    assert all(not p.requires_grad for p in student.teacher().parameters())  # the teacher is not trained


def test_checkpoint_is_a_plain_flow_policy(teacher, tmp_path):
    _, path = teacher
    student = ReflowPolicy(teacher_checkpoint=path, **OPTIONS)
    checkpoint = {"state_dict": student.state_dict(), "hyper_parameters": dict(student.hparams,
                  _class_path="affordflow.policies.reflow.ReflowPolicy"), "pytorch-lightning_version": lightning.__version__}
    student.on_save_checkpoint(checkpoint)
    assert not {"teacher_checkpoint", "teacher_steps", "init_from_teacher"} & set(checkpoint["hyper_parameters"])
    assert checkpoint["hyper_parameters"]["_class_path"] == "affordflow.policies.policy.Policy"
    torch.save(checkpoint, tmp_path / "student.ckpt")
    loaded = Policy.load_from_checkpoint(tmp_path / "student.ckpt")
    assert type(loaded) is Policy and loaded.hparams.sampler == "flow"


def test_bad_teachers_are_refused(teacher, tmp_path):
    _, path = teacher
    with pytest.raises(ValueError, match="sampler must be 'flow'"):
        ReflowPolicy(teacher_checkpoint=path, **dict(OPTIONS, sampler="ddpm"))
    wider = dict(OPTIONS, network_kwargs={"down_dims": [16, 64], "n_groups": 4, "time_embed_dim": 16})
    with pytest.raises(ValueError, match="network differs"):
        ReflowPolicy(teacher_checkpoint=path, **wider)
    ddpm = Policy(**dict(OPTIONS, sampler="ddpm"))
    with pytest.raises(ValueError, match="needs a flow teacher"):
        ReflowPolicy(teacher_checkpoint=_save(ddpm, tmp_path / "ddpm.ckpt"), **OPTIONS)


def test_fit_picks_the_base_class_a_delta_config_narrows(tmp_path):
    base, delta = tmp_path / "base.yaml", tmp_path / "delta.yaml"
    base.write_text("model:\n  class_path: affordflow.policies.Policy\n")
    delta.write_text("model:\n  class_path: affordflow.policies.reflow.ReflowPolicy\n")
    assert _model_class(["--config", str(base), "--config", str(delta)]) is Policy
    assert _model_class(["--config", str(delta)]) is ReflowPolicy
