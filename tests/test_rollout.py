"""Closed-loop evaluation: metrics, evaluate_policy, RolloutCallback, the evaluate CLI."""

from __future__ import annotations

import contextlib
import csv
import sys
from pathlib import Path

import cv2
import imageio.v2 as imageio
import lightning.pytorch as pl
import numpy as np
import pytest
import torch
from lightning.pytorch.loggers import CSVLogger, WandbLogger
from torch import nn
from torch.utils.data import DataLoader, TensorDataset

from affordflow.callbacks.rollout import PolicyError, RolloutCallback
from affordflow.envs.closed_loop import evaluate_policy
from affordflow.callbacks.video import write_mp4
from affordflow.envs.multistep import MultiStepWrapper
from affordflow.envs.pusht import PushTEnv
from affordflow.metrics import coverage
from affordflow.metrics.rollout import BestRolloutScore, RolloutScore

MAX_STEPS = 24  # env steps per test episode: 3 action chunks of 8


class TowardBlockPolicy(pl.LightningModule):
    """Stand-in for the policy contract: walks the agent toward the block's keypoint centre.

    One parameter (the step gain) trained with lr 0, so training runs but the behaviour
    stays fixed and the rollout numbers can be compared between calls.
    """

    n_obs_steps = 2
    n_action_steps = 8

    def __init__(self):
        super().__init__()
        self.gain = nn.Parameter(torch.tensor(1.0))
        self.frozen = nn.Dropout(0.5).eval()  # a part kept in eval mode while training
        self.calls: list[tuple[bool, bool]] = []  # (training, grad enabled) at each predict_action
        self.train_modes: list[bool] = []

    def predict_action(self, obs):
        self.calls.append((self.training, torch.is_grad_enabled()))
        keypoints = torch.as_tensor(obs["keypoint"][:, -1]).reshape(-1, 9, 2)
        agent = torch.as_tensor(obs["agent_pos"][:, -1])
        fraction = torch.linspace(1 / 8, 1, self.n_action_steps)[None, :, None]
        return agent[:, None] + self.gain * fraction * (keypoints.mean(1) - agent)[:, None]

    def training_step(self, batch, batch_idx):
        self.train_modes.append(self.training and not self.frozen.training)
        return (self.gain * batch[0]).mean() ** 2

    def validation_step(self, batch, batch_idx):
        pass

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.0)


def _loader():
    return DataLoader(TensorDataset(torch.ones(4, 1)), batch_size=2)


class RecordingWandbLogger(WandbLogger):
    """WandbLogger (disabled mode: no network) that remembers the videos it was given."""

    def __init__(self, save_dir: Path):
        super().__init__(save_dir=str(save_dir), mode="disabled")
        self.videos: list[tuple[str, list[str]]] = []

    def log_video(self, key, videos, step=None, **kwargs):
        self.videos.append((key, list(videos)))
        super().log_video(key, videos, step=step, **kwargs)


def _trainer(tmp_path: Path, callback: RolloutCallback, max_epochs: int, wandb: bool = False, **kwargs) -> pl.Trainer:
    loggers = [CSVLogger(tmp_path, name="run")] + ([RecordingWandbLogger(tmp_path)] if wandb else [])
    return pl.Trainer(
        max_epochs=max_epochs,
        callbacks=[callback],
        logger=loggers,
        default_root_dir=tmp_path,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        accelerator="cpu",
        **kwargs,
    )


def _csv_rows(trainer: pl.Trainer) -> list[dict[str, str]]:
    with open(Path(trainer.logger.log_dir) / "metrics.csv") as f:
        return [row for row in csv.DictReader(f) if row.get("rollout/mean_max_score")]


# ---------------------------------------------------------------------------------- metrics
def test_coverage_metrics():
    scores = [[0.1, 0.7, 0.4], [0.2, 0.96], [0.5]]
    np.testing.assert_allclose(coverage.max_coverage(scores), [0.7, 0.96, 0.5])
    np.testing.assert_allclose(coverage.final_coverage(scores), [0.4, 0.96, 0.5])
    np.testing.assert_array_equal(coverage.success(scores), [False, True, False])
    metrics = coverage.episode_metrics(scores)
    assert metrics["mean_max_score"] == pytest.approx((0.7 + 0.96 + 0.5) / 3)
    assert metrics["mean_final_score"] == pytest.approx((0.4 + 0.96 + 0.5) / 3)
    assert metrics["success_rate"] == pytest.approx(1 / 3) and metrics["n_episodes"] == 3
    with pytest.raises(ValueError, match="differ in length"):
        coverage.aggregate([0.5], [0.5, 0.4], [True])
    with pytest.raises(ValueError, match="at least one score"):
        coverage.max_coverage([[0.5], []])


def test_rollout_score_metrics():
    score = RolloutScore()
    score.update([0.7, 0.96], [0.4, 0.96], [False, True])
    score.update_episodes([{"max_score": 0.5, "final_score": 0.5, "success": False}])
    out = {k: float(v) for k, v in score.compute().items()}
    want = coverage.aggregate([0.7, 0.96, 0.5], [0.4, 0.96, 0.5], [False, True, False])
    assert out == pytest.approx(want)
    score.reset()
    with pytest.raises(ValueError, match="no episode"):
        score.compute()
    with pytest.raises(ValueError, match="differ in length"):
        score.update([0.5], [0.5, 0.4], [True])
    best = BestRolloutScore()
    assert float(best.compute()) == float("-inf")
    for value in (0.3, 0.8, 0.5):
        best.update(value)
    assert float(best.compute()) == pytest.approx(0.8)


# ---------------------------------------------------------------------- evaluate_policy
def _sequential_rollout(policy, seed: int) -> dict:
    env = MultiStepWrapper(PushTEnv(), policy.n_obs_steps, policy.n_action_steps, MAX_STEPS)
    obs, info = env.reset(seed=seed)
    scores = [info["score"]]
    done = False
    while not done:
        batch = {key: value[None] for key, value in obs.items()}
        obs, _, terminated, truncated, info = env.step(policy.predict_action(batch)[0].detach().numpy())
        scores.append(info["score"])
        done = terminated or truncated
    return {"max_score": info["max_score"], "final_score": info["score"], "steps": info["steps"], "scores": scores}


def test_evaluate_policy_matches_one_env_at_a_time():
    policy = TowardBlockPolicy()
    result = evaluate_policy(policy, "pusht", n_episodes=3, seed=7, n_envs=2, max_episode_steps=MAX_STEPS, n_videos=1)
    expected = [_sequential_rollout(policy, 7 + i) for i in range(3)]
    assert [e["seed"] for e in result["episodes"]] == [7, 8, 9]
    for got, want in zip(result["episodes"], expected):
        assert got["max_score"] == pytest.approx(want["max_score"])
        assert got["final_score"] == pytest.approx(want["final_score"])
        assert got["steps"] == want["steps"] == MAX_STEPS
        assert want["max_score"] == pytest.approx(max(want["scores"][1:]))  # the reset state does not count
    assert result["mean_max_score"] == pytest.approx(np.mean([e["max_score"] for e in expected]))
    assert len(result["videos"]) == 1 and len(result["videos"][0]) == MAX_STEPS + 1
    assert result["videos"][0][0].shape == (256, 256, 3)


def test_evaluate_policy_rejects_bad_actions_and_names():
    class WrongShape(TowardBlockPolicy):
        def predict_action(self, obs):
            return super().predict_action(obs)[:, 0]  # (B, Da): the time axis is missing

    with pytest.raises(ValueError, match="n_action_steps, action_dim"):
        evaluate_policy(WrongShape(), "pusht", n_episodes=1, max_episode_steps=MAX_STEPS)
    with pytest.raises(KeyError, match="valid env names are"):
        evaluate_policy(TowardBlockPolicy(), "pushT", n_episodes=1)


# --------------------------------------------------------------------------- the callback
def test_callback_logs_metrics_and_writes_videos(tmp_path):
    callback = RolloutCallback(
        "pusht", every_n_epochs=1, n_episodes=2, n_envs=2, seed=100000, max_episode_steps=MAX_STEPS, n_videos=1
    )
    policy = TowardBlockPolicy()
    trainer = _trainer(tmp_path, callback, max_epochs=2, wandb=True, num_sanity_val_steps=1)
    trainer.fit(policy, _loader(), _loader())

    rows = _csv_rows(trainer)
    assert [int(row["epoch"]) for row in rows] == [0, 1]  # once per epoch; not again at fit end
    # rollouts ran in eval mode without gradients; each module's mode came back afterwards
    assert policy.calls and all(not training and not grad for training, grad in policy.calls)
    assert all(policy.train_modes) and len(policy.train_modes) == 4

    direct = evaluate_policy(policy, "pusht", n_episodes=2, seed=100000, max_episode_steps=MAX_STEPS)
    assert direct["mean_max_score"] > 0.1  # these seeds start with the block partly on the goal
    for row in rows:
        assert float(row["rollout/mean_max_score"]) == pytest.approx(direct["mean_max_score"], abs=1e-6)
        assert float(row["rollout/mean_final_score"]) == pytest.approx(direct["mean_final_score"], abs=1e-6)
        assert float(row["rollout/success_rate"]) == direct["success_rate"]
        assert float(row["rollout/n_episodes"]) == 2 and float(row["rollout/crashed"]) == 0
    assert trainer.callback_metrics["rollout/n_episodes"] == 2

    videos = sorted(p.name for p in (Path(trainer.logger.log_dir) / "videos").iterdir())
    assert videos == ["epoch=0000_ep=0.mp4", "epoch=0001_ep=0.mp4"]
    video = Path(trainer.logger.log_dir) / "videos" / videos[0]
    assert video.stat().st_size > 1000
    (wandb_logger,) = [lg for lg in trainer.loggers if isinstance(lg, RecordingWandbLogger)]
    assert [(key, [Path(v).name for v in paths]) for key, paths in wandb_logger.videos] == [
        ("rollout/video", ["epoch=0000_ep=0.mp4"]),
        ("rollout/video", ["epoch=0001_ep=0.mp4"]),
    ]
    reader = imageio.get_reader(str(video))
    frames = [frame for frame in reader]  # not list(reader): its len() is inf
    reader.close()
    assert len(frames) == MAX_STEPS + 1 and frames[0].shape == (256, 256, 3)


def test_callback_skips_sanity_check_and_runs_at_fit_end(tmp_path):
    callback = RolloutCallback("pusht", every_n_epochs=10, n_episodes=1, max_episode_steps=8, n_videos=1)
    policy = TowardBlockPolicy()
    trainer = _trainer(tmp_path, callback, max_epochs=1, num_sanity_val_steps=2)
    trainer.fit(policy, _loader(), _loader())
    # no rollout in sanity checking nor at the epoch (every 10); one at the end of training
    assert len(policy.calls) == 1  # 8 steps = one chunk of one episode
    rows = _csv_rows(trainer)
    assert len(rows) == 1 and float(rows[0]["rollout/n_episodes"]) == 1
    assert callback.last_metrics["rollout/crashed"] == 0.0
    # labelled with the last epoch that ran (epoch 0), as the checkpoints are
    videos = [p.name for p in (Path(trainer.logger.log_dir) / "videos").iterdir()]
    assert videos == ["epoch=0000_ep=0.mp4"]


def test_env_crash_is_a_failed_rollout_and_training_goes_on(tmp_path, monkeypatch, capsys):
    def crash(self, action):
        raise RuntimeError("simulated physics crash")

    monkeypatch.setattr(PushTEnv, "step", crash)
    callback = RolloutCallback("pusht", every_n_epochs=1, n_episodes=2, max_episode_steps=MAX_STEPS)
    policy = TowardBlockPolicy()
    trainer = _trainer(tmp_path, callback, max_epochs=2)
    trainer.fit(policy, _loader())

    assert trainer.current_epoch == 2 and len(policy.train_modes) == 4  # both epochs trained
    rows = _csv_rows(trainer)
    assert len(rows) == 2
    for row in rows:  # every episode failed in the simulator: failed episodes, not a crashed evaluation
        assert float(row["rollout/n_errors"]) == 2 and float(row["rollout/crashed"]) == 0
        assert float(row["rollout/success_rate"]) == 0 and float(row["rollout/mean_max_score"]) == 0
        assert float(row["rollout/best_mean_max_score"]) == 0
    captured = capsys.readouterr()
    assert "simulated physics crash" in captured.out and "failed in the simulator" in captured.out
    assert policy.training


def test_env_that_cannot_be_built_is_a_crashed_rollout_and_training_goes_on(tmp_path, monkeypatch, capsys):
    def broken(self, *args, **kwargs):
        raise RuntimeError("simulated missing simulator library")

    callback = RolloutCallback("pusht", every_n_epochs=1, n_episodes=2, max_episode_steps=MAX_STEPS)
    callback._action_dim = 2  # known, so only the evaluation's env build fails
    monkeypatch.setattr(PushTEnv, "__init__", broken)
    policy = TowardBlockPolicy()
    trainer = _trainer(tmp_path, callback, max_epochs=1)
    trainer.fit(policy, _loader())
    assert trainer.current_epoch == 1
    (row,) = _csv_rows(trainer)
    assert float(row["rollout/crashed"]) == 1 and float(row["rollout/success_rate"]) == 0
    captured = capsys.readouterr()
    assert "simulated missing simulator library" in captured.err and "CRASHED" in captured.out


class AlternatingPolicy(TowardBlockPolicy):
    """Walks toward the block in epoch 0 and stands still after it: two different scores."""

    def on_train_epoch_start(self):
        self.gain.data.fill_(1.0 if self.current_epoch == 0 else 0.0)


def test_callback_logs_the_best_score_so_far(tmp_path):
    callback = RolloutCallback("pusht", every_n_epochs=1, n_episodes=2, n_envs=2, max_episode_steps=MAX_STEPS, n_videos=0)
    trainer = _trainer(tmp_path, callback, max_epochs=3)
    trainer.fit(AlternatingPolicy(), _loader())
    rows = _csv_rows(trainer)
    current = [float(row["rollout/mean_max_score"]) for row in rows]
    best = [float(row["rollout/best_mean_max_score"]) for row in rows]
    assert len(rows) == 3 and current[0] != pytest.approx(current[1])
    assert best == pytest.approx(list(np.maximum.accumulate(current)))
    # the best survives a checkpoint round trip (a resumed run goes on from it)
    restored = RolloutCallback("pusht")
    restored.load_state_dict(callback.state_dict())
    assert float(restored.best.compute()) == pytest.approx(max(current))


class MissingKeyPolicy(TowardBlockPolicy):
    def predict_action(self, obs):
        return super().predict_action({"agent_pos": obs["agent_pos"], "keypoint": obs["image"]})


class WrongActionDimPolicy(TowardBlockPolicy):
    def predict_action(self, obs):
        actions = super().predict_action(obs)
        return torch.cat([actions, actions[..., :1]], dim=-1)  # (B, Ta, 3) for a 2-D action


@pytest.mark.parametrize("policy_class, message", [(MissingKeyPolicy, "KeyError: 'image'"),
                                                   (WrongActionDimPolicy, r"shape \(1, 8, 3\)")])
def test_policy_side_error_fails_the_fit(tmp_path, policy_class, message):
    callback = RolloutCallback("pusht", every_n_epochs=1, n_episodes=1, max_episode_steps=MAX_STEPS, n_videos=0)
    trainer = _trainer(tmp_path, callback, max_epochs=2)
    with pytest.raises(PolicyError, match=message) as info:
        trainer.fit(policy_class(), _loader())
    assert "rollout epoch 0 on pusht" in str(info.value) and "config bug" in str(info.value)
    assert trainer.current_epoch == 0  # it stopped at the first rollout


def test_callback_is_configurable_from_yaml():
    from jsonargparse import ArgumentParser

    parser = ArgumentParser()
    parser.add_argument("--callbacks", type=list[pl.Callback])
    config = parser.parse_string(
        """
callbacks:
  - class_path: affordflow.callbacks.rollout.RolloutCallback
    init_args:
      env: pusht
      env_kwargs: {obs_type: image}
      every_n_epochs: 25
      n_envs: 4
"""
    )
    (callback,) = parser.instantiate_classes(config).callbacks
    assert isinstance(callback, RolloutCallback)
    assert callback.env_kwargs == {"obs_type": "image"} and callback.every_n_epochs == 25 and callback.n_envs == 4
    with pytest.raises(KeyError, match="valid env names are"):
        RolloutCallback("push_t")


# ------------------------------------------------------- the real Policy and the CLI
def test_real_policy_rollout_and_evaluate_cli(tmp_path, capsys, pusht_zarr):
    from affordflow.datamodules.pusht import PushTDataModule
    from affordflow.evaluate import main as evaluate_main
    from affordflow.policies import Policy

    policy = Policy(
        shapes={"keypoint": [18], "agent_pos": [2]},
        action_dim=2,
        network_kwargs={"down_dims": [16, 32], "n_groups": 4, "time_embed_dim": 16},
        sampler_kwargs={"num_inference_steps": 2},
        warmup_steps=1,
    )
    datamodule = PushTDataModule(zarr_path=str(pusht_zarr), max_episodes=3, batch_size=16, val_ratio=0.34)
    callback = RolloutCallback("pusht", every_n_epochs=1, n_episodes=2, n_envs=2, max_episode_steps=16, n_videos=1)
    trainer = _trainer(tmp_path, callback, max_epochs=1, limit_train_batches=2, limit_val_batches=0)
    trainer.fit(policy, datamodule)
    assert float(_csv_rows(trainer)[0]["rollout/n_episodes"]) == 2
    assert callback.last_metrics["rollout/crashed"] == 0.0
    assert (Path(trainer.logger.log_dir) / "videos" / "epoch=0000_ep=0.mp4").stat().st_size > 0

    ckpt = tmp_path / "tiny.ckpt"
    trainer.save_checkpoint(ckpt)
    summary = evaluate_main(
        ["--ckpt", str(ckpt), "--env", "pusht", "--episodes", "2", "--n_envs", "2",
         "--max_episode_steps", "16", "--seed", "100000", "--device", "cpu"]
    )
    assert len(summary["episodes"]) == 2 and 0.0 <= summary["mean_max_score"] <= 1.0
    assert [e["seed"] for e in summary["episodes"]] == [100000, 100001]
    assert "mean" in capsys.readouterr().out


# ------------------------------------------------------------------------------- video
def _expect_fallback_warning(backend: str):
    if backend == "opencv":
        return pytest.warns(UserWarning, match="imageio-ffmpeg is not installed")
    return contextlib.nullcontext()


@pytest.mark.parametrize("backend", ["imageio-ffmpeg", "opencv"])
def test_write_mp4(tmp_path, monkeypatch, backend):
    if backend == "opencv":
        monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails -> OpenCV fallback
    frames = [np.full((45, 63, 3), 20 * i, dtype=np.uint8) for i in range(6)]  # odd size: padded to even
    with _expect_fallback_warning(backend):
        path = write_mp4(tmp_path / "sub" / "v.mp4", frames, fps=5)
    capture = cv2.VideoCapture(str(path))
    decoded = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        decoded.append(frame)
    assert len(decoded) == 6 and decoded[0].shape == (46, 64, 3)
    assert abs(float(decoded[3].mean()) - 60) < 3  # the content survives encoding
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        write_mp4(tmp_path / "bad.mp4", [np.zeros((8, 8))])
