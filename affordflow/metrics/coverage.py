"""Push-T style episode metrics from per-step coverage (or any per-step score).

Diffusion Policy reports the "mean score" of a Push-T evaluation: the mean over
episodes of each episode's *maximum* coverage of the goal. We report that, the mean
coverage at the last step, and the success rate (an episode succeeds when its coverage
ever exceeds 0.95, which is also when the env terminates it).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

SUCCESS_THRESHOLD = 0.95


def _as_episodes(scores: Sequence[Sequence[float]]) -> list[np.ndarray]:
    episodes = [np.asarray(episode, dtype=np.float64).reshape(-1) for episode in scores]
    if any(len(episode) == 0 for episode in episodes):
        raise ValueError("every episode needs at least one score (the one at reset)")
    return episodes


def max_coverage(scores: Sequence[Sequence[float]]) -> np.ndarray:
    """(n_episodes,) highest per-step score of each episode."""
    return np.array([episode.max() for episode in _as_episodes(scores)])


def final_coverage(scores: Sequence[Sequence[float]]) -> np.ndarray:
    """(n_episodes,) score at the last step of each episode."""
    return np.array([episode[-1] for episode in _as_episodes(scores)])


def success(scores: Sequence[Sequence[float]], threshold: float = SUCCESS_THRESHOLD) -> np.ndarray:
    """(n_episodes,) bool: the score exceeded `threshold` at some step."""
    return max_coverage(scores) > threshold


def aggregate(
    max_scores: Sequence[float], final_scores: Sequence[float], successes: Sequence[bool]
) -> dict[str, float]:
    """Mean metrics over episodes, given per-episode values (e.g. from vector envs)."""
    max_scores = np.asarray(max_scores, dtype=np.float64)
    final_scores = np.asarray(final_scores, dtype=np.float64)
    successes = np.asarray(successes, dtype=np.float64)
    if not (len(max_scores) == len(final_scores) == len(successes)):
        raise ValueError(
            f"per-episode arrays differ in length: {len(max_scores)}, {len(final_scores)}, {len(successes)}"
        )
    if len(max_scores) == 0:
        raise ValueError("aggregate needs at least one episode")
    return {
        "mean_max_score": float(max_scores.mean()),
        "mean_final_score": float(final_scores.mean()),
        "success_rate": float(successes.mean()),
        "n_episodes": float(len(max_scores)),
    }


def episode_metrics(scores: Sequence[Sequence[float]], threshold: float = SUCCESS_THRESHOLD) -> dict[str, float]:
    """Aggregate metrics straight from per-step score traces, one sequence per episode."""
    return aggregate(max_coverage(scores), final_coverage(scores), success(scores, threshold))
