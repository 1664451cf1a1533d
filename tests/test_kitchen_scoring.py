"""Franka Kitchen scored as Diffusion Policy and the paper: any of the 7 tasks, in any
order; p1..p4 = fraction of episodes with at least k tasks completed."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from affordflow.envs.kitchen import (ALL_TASKS, TASK_GOALS, TASK_QPOS_INDICES, TASKS, KitchenEnv,
                                     completion_rates, goal_vector, kitchen_n_success)


def _complete(env, tasks):
    qpos = env.data.qpos.copy()
    for task in tasks:
        qpos[TASK_QPOS_INDICES[task]] = TASK_GOALS[task]
    env._env.robot_env.set_state(qpos, env.data.qvel.copy())
    return env.step(np.zeros(9))


def test_any_of_the_seven_tasks_counts(kitchen):
    assert kitchen.tasks == ALL_TASKS and len(ALL_TASKS) == 7 and kitchen.n_success == 4
    obs, info = kitchen.reset(seed=0)
    np.testing.assert_allclose(obs["state"][30:], goal_vector(TASKS))  # the demonstrations' goal
    # two tasks outside the 4 demonstrated ones
    _, reward, terminated, _, info = _complete(kitchen, ["hinge cabinet", "bottom burner"])
    assert reward == 2.0 and info["n_completed"] == 2 and info["score"] == 0.5 and not terminated
    # then two more, in another order than the demonstrations': 4 of 7 is a success
    _, reward, terminated, _, info = _complete(kitchen, ["top burner", "light switch"])
    assert info["n_completed"] == 4 and info["score"] == 1.0 and info["success"] and terminated
    assert sorted(info["tasks_completed"]) == sorted(["hinge cabinet", "bottom burner", "top burner", "light switch"])


def test_score_caps_at_n_success_and_counts_beyond(kitchen):
    kitchen.reset(seed=0)
    _, _, _, _, info = _complete(kitchen, ["hinge cabinet", "bottom burner", "top burner", "light switch",
                                           "slide cabinet"])
    assert info["n_completed"] == 5 and info["score"] == 1.0 and info["success"]


def test_completion_rates():
    scores = [0.0, 0.25, 0.5, 1.0, 1.0]
    rates = completion_rates(scores)
    assert rates == pytest.approx({"p1": 0.8, "p2": 0.6, "p3": 0.4, "p4": 0.4})
    # the mean max score is the mean of p1..p4
    assert np.mean(scores) == pytest.approx(np.mean(list(rates.values())))
    assert completion_rates([0.5, 1.0], n_success=2) == {"p1": 1.0, "p2": 0.5}
    with pytest.raises(ValueError, match="at least one episode"):
        completion_rates([])


def test_options_and_bad_input():
    env = KitchenEnv(tasks=["microwave", "kettle"], render_size=64)
    try:
        assert env.n_success == 2  # the default 4 is capped at the number of tasks
        assert kitchen_n_success({"tasks": ["microwave", "kettle"]}) == 2 and kitchen_n_success({}) == 4
    finally:
        env.close()
    with pytest.raises(ValueError, match="n_success must be an integer in 1..7"):
        KitchenEnv(n_success=8)
    with pytest.raises(ValueError, match="without repeats"):
        KitchenEnv(tasks=["microwave", "microwave"])
    with pytest.raises(ValueError, match="goal_tasks must be"):
        KitchenEnv(goal_tasks=["dishwasher"])


def test_evaluate_reports_completion_rates(monkeypatch):
    """run_replications adds p1..p4 for kitchen, from the engine's per-episode scores."""
    import affordflow.envs.closed_loop as closed_loop
    from affordflow.evaluate import run_replications

    def fake_engine(policy, env, env_kwargs, n_episodes, **kwargs):
        scores = [0.0, 0.5, 1.0, 0.25][:n_episodes]
        episodes = [{"episode": i, "seed": i, "max_score": s, "final_score": s, "success": s == 1.0, "steps": 1}
                    for i, s in enumerate(scores)]
        return {"mean_max_score": float(np.mean(scores)), "mean_final_score": float(np.mean(scores)),
                "success_rate": 0.25, "n_episodes": float(n_episodes), "episodes": episodes, "videos": []}

    monkeypatch.setattr(closed_loop, "evaluate_policy", fake_engine)

    class Stub:
        n_obs_steps, n_action_steps = 2, 8

    result = run_replications(Stub(), "kitchen", {}, episodes=4, replications=2, seed=0, n_envs=1,
                              max_episode_steps=10)
    assert result["p1"] == pytest.approx(0.75) and result["p2"] == pytest.approx(0.5)
    assert result["p4"] == pytest.approx(0.25) and result["replications"][1]["p3"] == pytest.approx(0.25)


def test_rollout_callback_logs_completion_rates(tmp_path):
    from types import SimpleNamespace

    import torch

    from affordflow.callbacks.rollout import RolloutCallback

    class StandStill(torch.nn.Module):
        n_obs_steps, n_action_steps = 2, 4

        def predict_action(self, obs):
            return torch.zeros(len(obs["state"]), 4, 9)

    callback = RolloutCallback("kitchen", {"render_size": 64}, n_episodes=1, max_episode_steps=8, n_videos=0)
    trainer = SimpleNamespace(global_step=0, loggers=[], default_root_dir=tmp_path)
    metrics = callback.run_rollouts(trainer, StandStill(), epoch=0)
    assert metrics["rollout/crashed"] == 0.0
    assert {k: metrics[f"rollout/p{k}"] for k in range(1, 5)} == {1: 0.0, 2: 0.0, 3: 0.0, 4: 0.0}


class ReplayActions:
    """A stand-in policy that plays recorded actions chunk by chunk (whatever it observes)."""

    n_obs_steps, n_action_steps = 2, 8

    def __init__(self, actions: np.ndarray):
        self.actions, self.next = actions, 0

    def predict_action(self, obs, generator=None):
        chunk = self.actions[self.next:self.next + self.n_action_steps]
        chunk = np.concatenate([chunk, np.zeros((self.n_action_steps - len(chunk), chunk.shape[1]))])
        self.next += self.n_action_steps
        return torch.as_tensor(chunk[None], dtype=torch.float32)


def test_evaluate_reports_p1_to_p4_end_to_end(kitchen):
    """The evaluation protocol on the real kitchen env: a policy that completes the 4 tasks
    (the expert's recorded actions, replayed from the same seed) scores p1..p4 = 1, in the
    replication's metrics and in the summary."""
    from affordflow.envs import demos
    from affordflow.evaluate import run_replications

    seed = 1  # the scripted expert completes all 4 tasks from this seed (tests/test_experts.py)
    actions = demos.record_episode("kitchen", kitchen, seed)["actions"]
    result = run_replications(ReplayActions(actions), "kitchen", {"render_size": 64}, episodes=1,
                              replications=1, seed=seed, n_envs=1, max_episode_steps=len(actions) + 8)
    assert [result[k] for k in ("p1", "p2", "p3", "p4")] == [1.0, 1.0, 1.0, 1.0]
    assert result["replications"][0]["p4"] == 1.0 and result["mean_max_score"] == 1.0
