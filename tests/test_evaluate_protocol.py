"""The evaluation protocol of `affordflow.evaluate`: replications, sampler overrides, step
counts, initial-state ranges, the JSON results file, and bad input as one line + exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import lightning
import numpy as np
import pytest
import torch

from affordflow.envs.closed_loop import evaluate_policy
from affordflow.evaluate import configure_sampler, entry, main, noise_seed, run_replications, summarize
from affordflow.policies import Policy

STEPS = 16  # env steps per test episode: 2 chunks of 8


def _policy(sampler: str, **sampler_kwargs) -> Policy:
    """An untrained tiny policy with a fitted normalizer: its actions depend on its noise."""
    torch.manual_seed(0)
    policy = Policy(
        shapes={"keypoint": [18], "agent_pos": [2]}, action_dim=2,
        network_kwargs={"down_dims": [8, 16], "n_groups": 4, "time_embed_dim": 8},
        sampler=sampler, sampler_kwargs=sampler_kwargs, use_ema=False,
    )
    policy.normalizer.fit({"keypoint": torch.rand(64, 18) * 512, "agent_pos": torch.rand(64, 2) * 512,
                           "action": torch.rand(64, 2) * 512})
    return policy.eval()


@pytest.fixture(scope="module")
def ckpts(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("ckpts")
    made = {}
    for name, sampler, kwargs in [("flow", "flow", {"num_inference_steps": 2}),
                                  ("ddpm", "ddpm", {"num_inference_steps": 4, "num_train_timesteps": 50}),
                                  ("score", "score", {}), ("bc", "regression", {})]:
        policy = _policy(sampler, **kwargs)
        path = folder / f"{name}.ckpt"
        torch.save({"state_dict": policy.state_dict(), "hyper_parameters": dict(policy.hparams),
                    "pytorch-lightning_version": lightning.__version__}, path)
        made[name] = path
    return made


class NoisyTowardBlock:
    """Walks toward the block with noise from the generator it is given (a stand-in whose
    scores change with the sampling noise, so replications can be told apart)."""

    n_obs_steps, n_action_steps = 2, 8

    def predict_action(self, obs, generator=None):
        keypoints = torch.as_tensor(obs["keypoint"][:, -1]).reshape(-1, 9, 2)
        agent = torch.as_tensor(obs["agent_pos"][:, -1])
        # the engine passes one generator per row (each episode's own noise)
        noise = torch.cat([torch.randn(1, 8, 2, generator=g) for g in generator]) * 40.0
        fraction = torch.linspace(1 / 8, 1, 8)[None, :, None]
        return agent[:, None] + fraction * (keypoints.mean(1) - agent)[:, None] + noise


def _error(capsys, argv) -> str:
    assert entry(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def _args(ckpt, *extra) -> list[str]:
    return ["--ckpt", str(ckpt), "--env", "pusht", "--episodes", "2", "--n_envs", "2",
            "--max_episode_steps", str(STEPS), "--device", "cpu", *extra]


# --------------------------------------------------------------------------- replications
def test_replications_share_initial_conditions_and_differ_in_noise():
    policy = NoisyTowardBlock()
    result = run_replications(policy, "pusht", {"init_range": "b"}, episodes=3, replications=3, seed=100000,
                              n_envs=2, max_episode_steps=24)
    runs = result["replications"]
    assert [r["noise_seed"] for r in runs] == [100000, noise_seed(100000, 1), noise_seed(100000, 2)]
    assert all([e["seed"] for e in r["episodes"]] == [100000, 100001, 100002] for r in runs)
    scores = np.array([[e["max_score"] for e in r["episodes"]] for r in runs])
    assert len({tuple(row) for row in scores.round(6)}) == 3  # other noise, other outcomes
    means = scores.mean(axis=1)
    assert result["mean_max_score"] == pytest.approx(means.mean())
    assert result["std_max_score"] == pytest.approx(means.std(ddof=1))
    assert result["max_max_score"] == pytest.approx(means.max())
    # replication 0 is the rollout callback's evaluation (same seeds, same noise stream)
    direct = evaluate_policy(policy, "pusht", {"init_range": "b"}, n_episodes=3, seed=100000, n_envs=2,
                             max_episode_steps=24)
    assert runs[0]["mean_max_score"] == pytest.approx(direct["mean_max_score"])
    again = run_replications(policy, "pusht", {"init_range": "b"}, episodes=3, replications=3, seed=100000,
                             n_envs=2, max_episode_steps=24)
    assert [r["mean_max_score"] for r in again["replications"]] == pytest.approx(list(means))  # repeatable
    one_env = run_replications(policy, "pusht", {"init_range": "b"}, episodes=3, replications=3, seed=100000,
                               n_envs=1, max_episode_steps=24)
    # each episode's noise is its own: the result does not depend on how many envs run side by side
    assert [r["mean_max_score"] for r in one_env["replications"]] == pytest.approx(list(means))


def test_summary_of_one_replication_has_zero_std():
    out = summarize([{"mean_max_score": 0.5, "mean_final_score": 0.25, "success_rate": 0.0}])
    assert out["mean_max_score"] == 0.5 and out["std_max_score"] == 0.0 and out["max_final_score"] == 0.25


def test_cli_replications_and_json(tmp_path, ckpts, capsys):
    out = tmp_path / "res" / "flow.json"
    summary = main(_args(ckpts["flow"], "--replications", "2", "--init_range", "a", "--json", str(out)))
    assert summary["n_replications"] == 2 and len(summary["episodes"]) == 4
    record = json.loads(out.read_text())
    assert record["env_kwargs"] == {"init_range": "a"} and record["n_replications"] == 2
    assert [r["replication"] for r in record["replications"]] == [0, 1]
    assert record["mean_max_score"] == pytest.approx(np.mean([r["mean_max_score"] for r in record["replications"]]))
    assert "std" in capsys.readouterr().out
    # an existing results file is never replaced
    before = out.read_text()
    err = _error(capsys, _args(ckpts["flow"], "--json", str(out)))
    assert "exists" in err and out.read_text() == before


# ------------------------------------------------------------------------------ samplers
def test_ddpm_model_sampled_with_ddim(tmp_path, ckpts, capsys):
    out = tmp_path / "ddim.json"
    main(_args(ckpts["ddpm"], "--sampler", "ddim", "--num_inference_steps", "3", "--timestep_spacing", "leading",
               "--json", str(out)))
    record = json.loads(out.read_text())
    assert record["command"]["timestep_spacing"] == "leading"
    assert record["sampler"] == {"trained": "ddpm", "used": "DDIM", "num_inference_steps": 3, "solver": None,
                                 "timestep_spacing": "leading"}
    assert "with the ddim sampler" in " ".join(capsys.readouterr().out.split())
    policy = Policy.load_from_checkpoint(str(ckpts["ddpm"]))
    configure_sampler(policy, "ddim", {"timestep_spacing": "leading"})
    config = policy.sampler.scheduler.config
    # the trained schedule comes along (50 timesteps, not DDIM's default 100)
    assert type(policy.sampler).__name__ == "DDIM" and config.num_train_timesteps == 50
    assert config.timestep_spacing == "leading" and policy.sampler.num_inference_steps == 4


def test_adaptive_solver_needs_a_fixed_step_solver_for_a_step_count(ckpts, capsys):
    err = _error(capsys, _args(ckpts["score"], "--num_inference_steps", "4"))
    assert "adaptive dopri5" in err and "--solver" in err and "euler" in err
    summary = main(_args(ckpts["score"], "--num_inference_steps", "4", "--solver", "euler", "--threads", "1"))
    assert len(summary["episodes"]) == 2
    assert "fixed-step euler solver at 4 steps" in " ".join(capsys.readouterr().out.split())
    policy = Policy.load_from_checkpoint(str(ckpts["score"]))
    configure_sampler(policy, num_inference_steps=4, solver="rk4")
    assert not policy.sampler.adaptive and policy.sampler.num_inference_steps == 4


@pytest.mark.parametrize(
    "ckpt, extra, message",
    [
        ("flow", ["--num_inference_steps", "0"], "--num_inference_steps must be a positive integer"),
        ("flow", ["--sampler", "ddim"], "flow model, which ddim cannot sample"),
        ("flow", ["--sampler", "ddjm"], "valid sampler names are"),
        ("ddpm", ["--sampler_kwargs", '{"num_train_timesteps": 100}'], "trained with num_train_timesteps=50"),
        ("ddpm", ["--num_inference_steps", "80"], "exceeds num_train_timesteps"),
        ("bc", ["--num_inference_steps", "4"], "one network call"),
        ("flow", ["--solver", "rk45"], "unknown solver"),
        ("flow", ["--timestep_spacing", "leading"], "the flow sampler has no option(s) ['timestep_spacing']"),
        ("flow", ["--init_range", "c"], "not a named range"),
        ("flow", ["--init_range", "{block: 3}"], "not valid JSON"),
        ("flow", ["--env_kwargs", "[1]"], "must be a JSON object"),
        ("flow", ["--replications", "0"], "--replications must be >= 1"),
        ("flow", ["--episodes", "x"], "--episodes"),
        ("flow", ["--overlap"], "add --vector_env async"),
        ("flow", ["--vector_env", "threads"], "invalid choice: 'threads'"),
        ("flow", ["--threads", "0"], "--threads must be >= 1"),
        ("flow", ["--inference_compile", "fast"], "invalid choice: 'fast'"),
        ("flow", ["--inference_compile", "default", "--inference_precision", "int8"], "compiles the fp32 weights"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(ckpts, capsys, ckpt, extra, message):
    assert message in _error(capsys, _args(ckpts[ckpt], *extra))


def test_compiled_sampling_scores_as_eager_and_is_checked_against_the_checkpoint(tmp_path, ckpts, capsys):
    eager = main(_args(ckpts["flow"], "--inference_precision", "fp32"))
    compiled = main(_args(ckpts["flow"], "--inference_compile", "default"))
    # the same noise per episode; compiled kernels round differently (~1e-6) on 16 env steps
    assert compiled["mean_max_score"] == pytest.approx(eager["mean_max_score"], abs=1e-4)
    capsys.readouterr()
    # a checkpoint that samples with its bf16 copy: compiling it is refused after loading, in one line
    policy = _policy("flow", num_inference_steps=2)
    path = tmp_path / "bf16.ckpt"
    torch.save({"state_dict": policy.state_dict(), "hyper_parameters": {**policy.hparams, "inference_precision": "bf16"},
                "pytorch-lightning_version": lightning.__version__}, path)
    assert "inference_precision=fp32" in _error(capsys, _args(path, "--inference_compile", "default"))


def test_range_is_for_pusht_and_missing_ckpt(tmp_path, capsys):
    assert "--ckpt" in _error(capsys, ["--env", "pusht"])  # a missing required option: one line too
    err = _error(capsys, ["--ckpt", str(tmp_path / "none.ckpt"), "--env", "kitchen", "--init_range", "a"])
    assert "pusht option" in err
    assert "does not exist" in _error(capsys, ["--ckpt", str(tmp_path / "none.ckpt"), "--env", "pusht"])
