"""Closed-loop rollout scores as torchmetrics Metrics.

`RolloutScore` accumulates per-episode results (max score, final score, success) and
computes the means that `affordflow.envs.closed_loop.evaluate_policy` reports; its states
are sums reduced by addition, so episodes rolled out on several ranks combine exactly.
`BestRolloutScore` keeps the best mean max score over evaluations: the paper's "max
performance" over the checkpoints of a training run (the rollout callback logs it beside
the current score).
"""

from __future__ import annotations

import torch
from torchmetrics import Metric

SCORE_KEYS = ("mean_max_score", "mean_final_score", "success_rate", "n_episodes")


class RolloutScore(Metric):
    """Means over every episode seen: mean max score (Diffusion Policy's "mean score"),
    mean final score and success rate; `n_episodes` counts them."""

    higher_is_better = True
    full_state_update = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name in ("max_score", "final_score", "success"):
            self.add_state(name, default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    def update(self, max_scores, final_scores, successes) -> None:
        max_scores = torch.as_tensor(max_scores, dtype=torch.float64).reshape(-1)
        final_scores = torch.as_tensor(final_scores, dtype=torch.float64).reshape(-1)
        successes = torch.as_tensor(successes, dtype=torch.float64).reshape(-1)
        if not (len(max_scores) == len(final_scores) == len(successes)):
            raise ValueError(f"per-episode values differ in length: {len(max_scores)}, {len(final_scores)}, "
                             f"{len(successes)}")
        self.max_score += max_scores.sum().to(self.max_score)
        self.final_score += final_scores.sum().to(self.final_score)
        self.success += successes.sum().to(self.success)
        self.count += len(max_scores)

    def update_episodes(self, episodes: list[dict]) -> None:
        """Update from evaluate_policy's per-episode dicts."""
        self.update([e["max_score"] for e in episodes], [e["final_score"] for e in episodes],
                    [float(e["success"]) for e in episodes])

    def compute(self) -> dict[str, torch.Tensor]:
        if int(self.count) == 0:
            raise ValueError("RolloutScore has seen no episode; update it before compute")
        n = self.count.to(torch.float64)
        return {"mean_max_score": (self.max_score / n).float(), "mean_final_score": (self.final_score / n).float(),
                "success_rate": (self.success / n).float(), "n_episodes": n.float()}


class BestRolloutScore(Metric):
    """The highest score passed to `update` so far (one value per evaluation); -inf before any."""

    higher_is_better = True
    full_state_update = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.add_state("best", default=torch.tensor(float("-inf"), dtype=torch.float64), dist_reduce_fx="max")

    def update(self, score) -> None:
        score = torch.as_tensor(score, dtype=torch.float64).reshape(-1)
        self.best = torch.maximum(self.best, score.max().to(self.best))

    def compute(self) -> torch.Tensor:
        return self.best.float()
