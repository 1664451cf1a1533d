"""The Lightning callback that evaluates a policy in closed loop during training.

`RolloutCallback` calls `affordflow.envs.closed_loop.evaluate_policy` every N training
epochs (and once at the end of training), logs `rollout/mean_max_score`,
`rollout/best_mean_max_score` (the best so far in this run: the paper's max performance),
`rollout/mean_final_score`, `rollout/success_rate`, `rollout/n_episodes`,
`rollout/n_errors` (episodes the simulator crashed in) and `rollout/crashed` (and for
kitchen `rollout/p1`..`p4`, the fraction of episodes with at least k tasks done), writes mp4s of the first episodes, and logs them to wandb when a
WandbLogger is attached.

Failures are told apart by where they are raised: the policy is handed to the engine
wrapped in `PolicySide`, which turns any exception of `predict_action` (a missing key, a
wrong shape: a config bug that every later rollout would repeat) into a `PolicyError`
that fails the fit with its message. A simulator exception inside an episode makes that
episode a failed one (score 0, counted in `rollout/n_errors`, its error printed; the engine
rebuilds the env and goes on); any other exception (an env that cannot even be built) is a
failed rollout (`rollout/crashed` = 1), and training goes on either way.
"""

from __future__ import annotations

import time
import traceback
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from lightning.pytorch.loggers import WandbLogger

from affordflow.callbacks.video import write_mp4
from affordflow.envs.closed_loop import VECTOR_ENVS, accepts_generator, check_actions, evaluate_policy
from affordflow.errors import UserError
from affordflow.metrics.rollout import SCORE_KEYS, BestRolloutScore
from affordflow.registry import ENVS

METRIC_PREFIX = "rollout/"


class PolicyError(UserError):
    """The policy failed on the env's observations (or returned unusable actions)."""


class PolicySide:
    """The policy as the engine calls it; an exception raised by `predict_action`, or
    actions of the wrong shape, become a PolicyError naming the policy as the cause."""

    def __init__(self, policy, action_dim: int | None = None):
        self.policy, self.action_dim = policy, action_dim
        self.n_obs_steps, self.n_action_steps = policy.n_obs_steps, policy.n_action_steps
        self._forward_generator = accepts_generator(policy)

    def predict_action(self, obs, generator=None):
        # the engine's per-episode generators reach a policy that takes them; any other
        # policy draws from the global stream, which the engine seeds once per evaluation
        kwargs = {"generator": generator} if generator is not None and self._forward_generator else {}
        try:
            actions = self.policy.predict_action(obs, **kwargs)
        except Exception as error:
            raise PolicyError(
                f"the policy failed on the env's observations (a config bug, not a simulator crash): "
                f"{type(error).__name__}: {error}"
            ) from error
        try:
            return check_actions(actions, len(next(iter(obs.values()))), self.n_action_steps, self.action_dim)
        except ValueError as error:
            raise PolicyError(f"{error} (a config bug, not a simulator crash)") from error


class RolloutCallback(pl.Callback):
    """Evaluate the policy in closed loop every `every_n_epochs` training epochs.

    Runs on global rank zero only, never during sanity checking or `fast_dev_run`.
    The policy is put in eval mode under `torch.no_grad()` and its train/eval flags
    are restored afterwards. An exception on the policy side (see PolicySide) fails the
    fit with its message; any other exception during a rollout (the simulator) is printed
    with its traceback and logged as a failed rollout (`rollout/crashed` = 1, scores and
    success 0); training goes on. `rollout/best_mean_max_score` is the best mean max
    score of this run so far (kept in the callback's state, so a resumed run goes on from
    it). Videos go to `<log_dir>/videos/epoch=XXXX_ep=Y.mp4`.

    Args:
        env: name of the env in `affordflow.registry.ENVS` (e.g. "pusht").
        env_kwargs: constructor options of that env (e.g. {"obs_type": "image"}).
        every_n_epochs: run after every this many training epochs.
        n_episodes: episodes per evaluation, on seeds `seed, seed + 1, ...`.
        n_envs: sub-envs stepped side by side (one policy batch).
        seed: seed of the first test episode (train data never uses these).
        max_episode_steps: env steps before an episode is cut off.
        n_videos: how many of the first episodes to record.
        video_fps: frame rate of the saved videos.
        vector_env: "sync" (envs stepped in this process) or "async" (one worker process
            per env, see affordflow/envs/closed_loop.py).
        overlap: with "async", step one half of the envs while the policy computes the other.
        run_at_fit_end: also evaluate when training ends, unless the last epoch
            was just evaluated.
    """

    def __init__(
        self,
        env: str,
        env_kwargs: dict[str, Any] | None = None,
        every_n_epochs: int = 50,
        n_episodes: int = 50,
        n_envs: int = 1,
        seed: int = 100000,
        max_episode_steps: int = 300,
        n_videos: int = 2,
        video_fps: int = 10,
        run_at_fit_end: bool = True,
        vector_env: str = "sync",
        overlap: bool = False,
    ):
        super().__init__()
        if every_n_epochs < 1:
            raise ValueError(f"every_n_epochs must be >= 1, got {every_n_epochs}")
        if n_episodes < 1 or n_envs < 1 or max_episode_steps < 1:
            raise ValueError(
                "n_episodes, n_envs and max_episode_steps must be >= 1, got "
                f"{n_episodes}, {n_envs}, {max_episode_steps}"
            )
        if n_videos < 0 or video_fps < 1:
            raise ValueError(f"n_videos must be >= 0 and video_fps >= 1, got {n_videos}, {video_fps}")
        if vector_env not in VECTOR_ENVS:  # checked here too, so a config typo fails before training
            raise ValueError(f"vector_env must be one of {VECTOR_ENVS}, got {vector_env!r}")
        if overlap and vector_env != "async":
            raise ValueError("overlap pipelines async workers: set vector_env: async")
        ENVS.get(env)  # a misspelled env name fails at config time, not after the first epochs
        self.env = env
        self.env_kwargs = dict(env_kwargs or {})
        self.every_n_epochs = every_n_epochs
        self.n_episodes = n_episodes
        self.n_envs = n_envs
        self.seed = seed
        self.max_episode_steps = max_episode_steps
        self.n_videos = n_videos
        self.video_fps = video_fps
        self.run_at_fit_end = run_at_fit_end
        self.vector_env, self.overlap = vector_env, overlap
        self.video_dir: Path | None = None
        self._last_evaluated_step = -1
        self.last_metrics: dict[str, float] = {}
        # rollouts run on rank zero only: the metrics must not wait for the other ranks
        self.best = BestRolloutScore(sync_on_compute=False)
        self._action_dim: int | None = None

    def state_dict(self) -> dict[str, Any]:
        return {"best_mean_max_score": float(self.best.best)}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.best.reset()
        best = state_dict.get("best_mean_max_score", float("-inf"))
        if best > float("-inf"):
            self.best.update(best)

    def _env_action_dim(self) -> int | None:
        if self._action_dim is None:
            env = ENVS.build(self.env, self.env_kwargs)
            try:
                shape = getattr(env.action_space, "shape", None)
                self._action_dim = int(shape[-1]) if shape else None
            finally:
                env.close()
        return self._action_dim

    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        # trainer.log_dir broadcasts across ranks, so it must be read here, on every rank.
        self.video_dir = Path(trainer.log_dir or trainer.default_root_dir) / "videos"

    def _should_run(self, trainer: pl.Trainer) -> bool:
        return trainer.is_global_zero and not trainer.sanity_checking and not trainer.fast_dev_run

    def on_train_epoch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if (trainer.current_epoch + 1) % self.every_n_epochs != 0 or not self._should_run(trainer):
            return
        metrics = self.run_rollouts(trainer, pl_module, epoch=trainer.current_epoch)
        # Through pl_module.log, so that the values reach every logger and callback_metrics.
        pl_module.log_dict(metrics, on_step=False, on_epoch=True, rank_zero_only=True)

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if not self.run_at_fit_end or self._last_evaluated_step == trainer.global_step or not self._should_run(trainer):
            return
        # The epoch counter has already moved past the last (possibly partial) epoch.
        metrics = self.run_rollouts(trainer, pl_module, epoch=max(trainer.current_epoch - 1, 0))
        # self.log is not allowed here; the loggers are still open.
        for logger in trainer.loggers:
            logger.log_metrics(metrics, step=trainer.global_step)
            logger.save()

    def run_rollouts(self, trainer: pl.Trainer, pl_module: pl.LightningModule, epoch: int) -> dict[str, float]:
        """Evaluate now; returns the metrics (prefixed `rollout/`) and writes/logs the videos.

        `epoch` labels the printout and the video files.
        """
        self._last_evaluated_step = trainer.global_step
        modes = {module: module.training for module in pl_module.modules()}
        start = time.perf_counter()
        pl_module.eval()
        try:
            driver = PolicySide(pl_module, self._env_action_dim())
            with torch.no_grad():
                result = evaluate_policy(
                    driver,
                    self.env,
                    self.env_kwargs,
                    n_episodes=self.n_episodes,
                    seed=self.seed,
                    n_envs=self.n_envs,
                    max_episode_steps=self.max_episode_steps,
                    n_videos=self.n_videos,
                    vector_env=self.vector_env,
                    overlap=self.overlap,
                )
        except PolicyError as error:
            raise PolicyError(f"rollout epoch {epoch} on {self.env}: {error}") from error.__cause__
        except Exception:
            traceback.print_exc()
            print(f"rollout epoch {epoch}: {self.env} CRASHED (traceback above); logged as a failed rollout")
            metrics = {"mean_max_score": 0.0, "mean_final_score": 0.0, "success_rate": 0.0, "n_episodes": 0.0,
                       "n_errors": 0.0}
            self.last_metrics = {METRIC_PREFIX + k: v for k, v in metrics.items()} | {METRIC_PREFIX + "crashed": 1.0}
            self.last_metrics[METRIC_PREFIX + "best_mean_max_score"] = self._best_or(0.0)
            return dict(self.last_metrics)
        finally:
            for module, training in modes.items():
                module.training = training  # each module's own flag (frozen parts may stay in eval)

        # the engine's means over the episodes (metrics.coverage.aggregate; RolloutScore is the
        # same measure as a torchmetrics Metric, for accumulating over several evaluations)
        metrics = {key: float(result[key]) for key in SCORE_KEYS}
        if self.env == "kitchen":  # p1..p4 as Diffusion Policy reports them
            from affordflow.envs.kitchen import completion_rates, kitchen_n_success

            n_success = kitchen_n_success(self.env_kwargs)
            metrics.update(completion_rates([e["max_score"] for e in result["episodes"]], n_success))
        self.best.update(metrics["mean_max_score"])
        metrics["best_mean_max_score"] = self._best_or(0.0)
        metrics["n_errors"] = float(result["n_errors"])
        metrics["crashed"] = 0.0
        for episode in result["episodes"]:
            if "error" in episode:
                print(f"rollout epoch {epoch}: episode {episode['episode']} (seed {episode['seed']}) failed in the "
                      f"simulator, counted as a failed episode: {episode['error']}")
        self.last_metrics = {METRIC_PREFIX + k: v for k, v in metrics.items()}
        try:
            paths = self._save_videos(trainer, epoch, result["videos"])
        except Exception:  # a missing codec must not stop training; the metrics are still good
            traceback.print_exc()
            print(f"rollout epoch {epoch}: could not write the rollout videos (traceback above)")
            paths = []
        print(
            f"rollout epoch {epoch}: {self.env} mean max score {metrics['mean_max_score']:.3f} "
            f"(best {metrics['best_mean_max_score']:.3f}), "
            f"final {metrics['mean_final_score']:.3f}, success {metrics['success_rate']:.2f} "
            f"({self.n_episodes} episodes, {time.perf_counter() - start:.1f} s)"
            + (f"; videos in {paths[0].parent}" if paths else "")
        )
        return dict(self.last_metrics)

    def _best_or(self, default: float) -> float:
        best = float(self.best.best)  # the state itself: compute() before any update would warn
        return best if best > float("-inf") else default

    def _save_videos(self, trainer: pl.Trainer, epoch: int, videos: list[list[np.ndarray]]) -> list[Path]:
        video_dir = self.video_dir or Path(trainer.default_root_dir) / "videos"
        paths = [
            write_mp4(video_dir / f"epoch={epoch:04d}_ep={index}.mp4", frames, fps=self.video_fps)
            for index, frames in enumerate(videos)
        ]
        for logger in trainer.loggers:
            if isinstance(logger, WandbLogger) and paths:
                logger.log_video(
                    METRIC_PREFIX + "video",
                    [str(path) for path in paths],
                    step=trainer.global_step,
                    caption=[f"epoch {epoch}, episode {i} (seed {self.seed + i})" for i in range(len(paths))],
                    format=["mp4"] * len(paths),
                )
        return paths
