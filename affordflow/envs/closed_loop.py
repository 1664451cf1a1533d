"""The closed-loop engine: run a policy in a simulator for N episodes and score it.

`evaluate_policy` runs `n_episodes` episodes on the fixed seeds `seed, seed + 1, ...`,
each in a `MultiStepWrapper(ENVS.build(env_name, env_kwargs))`, `n_envs` of them side by
side, the policy called once per step for all of them as one batch.

Queue semantics. The sub-envs work as a queue: episode i runs on seed `seed + i`; a
sub-env that finishes its episode is reset onto the next pending episode, and a sub-env
with no episode left is idle (neither stepped nor given to the policy). Each episode's
policy noise comes from its own generator, seeded from (`noise_seed`, the episode's
seed), passed to `predict_action(obs, generator=[one per row])` when the policy takes a
`generator` argument. So an episode's result depends on its seed alone, not on how many
sub-envs run side by side, which sub-env runs it, or which engine steps it. (Exactly so
where the policy's numerics do not depend on the batch size: the bf16 inference copy's
are batch-invariant bit for bit; fp32 oneDNN/MKL kernels differ across batch sizes in the
last bits, ~1e-6, which a long contact-rich episode may amplify. A policy whose
`predict_action` takes no `generator` draws from torch's global RNG, seeded with
`noise_seed` once per evaluation; its results then depend on the batch composition.)

Engines (`vector_env`, in affordflow/envs/engines.py):
- "sync": the sub-envs live in this process and are stepped one after the other.
- "async": each sub-env lives in its own worker process (as gymnasium's AsyncVectorEnv,
  which this does not use: its workers shut down on the first env exception, and it
  steps every sub-env, idle or not). All sub-envs step their action chunks at once,
  spread over the cores, while the main process waits; then the policy runs on the
  whole batch. Workers are forked where the platform can (cheap start), spawned elsewhere.
- "async" with `overlap=True`: the sub-envs are split into two fixed halves; while one
  half steps in the workers, the policy computes the other half's next actions, so env
  stepping overlaps with the policy. The price is two policy calls of half the batch
  instead of one: it pays where env stepping costs more than that difference
  (docs/performance.md measures both on Push-T: there it does not). The workers
  compete with the policy's intra-op threads for the cores, and OpenMP threads that wait
  on a descheduled peer are very slow (on the project's 2-core machine with other
  processes busy, a 2-thread call of the Push-T policy took 5-25x its 1-thread time), so
  while it runs the policy gets `policy_threads` threads: by default torch's thread count
  less the workers of one half, at least 1; torch's count is restored afterwards.

Failures. An exception raised by the env's `reset` or `step` (a simulator crash) ends
that episode as a failed one: score 0, not a success, and an `"error"` field with the
exception's type and message; the sub-env is rebuilt for its next episode and the
evaluation goes on (`n_errors` counts them). The async engine also survives a simulator
that kills its worker process (a segfault): that episode fails the same way and a new
worker takes the slot. Exceptions raised by the policy
(`predict_action`: a shape or key error, a config bug) and by building an env (bad
`env_kwargs`) propagate unchanged.

Both the training-time `RolloutCallback` (callbacks/rollout.py) and the
`python -m affordflow.evaluate` CLI call it, so their numbers are comparable.
"""

from __future__ import annotations

import inspect
import time
from typing import Any, Callable

import numpy as np
import torch

from affordflow.envs.engines import EnvFactory, InProcess, Workers
from affordflow.metrics.coverage import aggregate
from affordflow.registry import ENVS

VECTOR_ENVS = ("sync", "async")


def check_actions(actions: Any, n_rows: int, n_action_steps: int | None = None,
                  action_dim: int | None = None) -> np.ndarray:
    """`predict_action`'s output as a (n_rows, n_action_steps, action_dim) numpy array; a
    ValueError naming the expected shape otherwise (None: that size is not checked)."""
    if isinstance(actions, torch.Tensor):
        actions = actions.detach().float().cpu().numpy()
    actions = np.asarray(actions)
    expected = (n_rows, n_action_steps, action_dim)
    if actions.ndim != 3 or any(want is not None and got != want for got, want in zip(actions.shape, expected)):
        shown = tuple(want if want is not None else name for want, name in zip(expected, ("B", "n_action_steps", "action_dim")))
        raise ValueError(f"predict_action must return actions of shape (B, n_action_steps, action_dim) = {shown}, "
                         f"got shape {actions.shape}")
    return actions


def accepts_generator(policy: Any) -> bool:
    try:
        params = inspect.signature(policy.predict_action).parameters
    except (TypeError, ValueError):
        return False
    return "generator" in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())


def episode_generator(noise_seed: int, episode_seed: int) -> torch.Generator:
    """The policy-noise generator of the episode on `episode_seed` (CPU)."""
    state = np.random.SeedSequence([noise_seed % 2**63, episode_seed % 2**63]).generate_state(2, np.uint32)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


def evaluate_policy(
    policy: Any,
    env_name: str,
    env_kwargs: dict[str, Any] | None = None,
    n_episodes: int = 50,
    seed: int = 100000,
    n_envs: int = 1,
    max_episode_steps: int = 300,
    n_videos: int = 0,
    on_episode_end: Callable[[int, int, dict[str, Any]], None] | None = None,
    vector_env: str = "sync",
    noise_seed: int | None = None,
    overlap: bool = False,
    policy_threads: int | None = None,
) -> dict[str, Any]:
    """Run `n_episodes` closed-loop episodes of `policy` and return their metrics.

    `policy` needs `n_obs_steps`, `n_action_steps` and `predict_action(obs) -> (B, Ta, Da)`
    (obs: dict of numpy arrays `(B, n_obs_steps, ...)`; optionally a `generator` argument
    taking one torch.Generator per row); put it in eval mode before calling.
    `vector_env`: "sync" or "async"; `overlap`: with "async", pipeline two halves of the
    sub-envs (see the module docstring). `noise_seed` seeds the
    policy noise (default: `seed`); the same `seed` with another `noise_seed` replays the
    same initial conditions with other policy noise. `policy_threads`: torch's intra-op
    threads while the engine runs (default: unchanged, except with `overlap`: see the
    module docstring).
    Returns the aggregate metrics (`mean_max_score`, `mean_final_score`, `success_rate`,
    `n_episodes`, `n_errors`), `"episodes"`: one dict per episode (episode, seed, max_score,
    final_score, success, steps, and `error` for a crashed one), `"videos"`: rendered frames
    of the first `n_videos` episodes, and `"timing"`: seconds spent in the policy
    (`predict_action`), waiting for the envs (`env`: stepping and resets; in the async engine
    only the time the main process is blocked on them), building the policy's batch
    (`obs`), and in all (`total`, from the first reset on), plus `env_steps` (simulator steps).
    `on_episode_end(n_done, n_episodes, episode)` is called as each episode finishes.
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs}")
    if vector_env not in VECTOR_ENVS:
        raise ValueError(f"vector_env must be one of {VECTOR_ENVS}, got {vector_env!r}")
    if overlap and vector_env != "async":
        raise ValueError("overlap=True needs vector_env='async' (the envs must step in worker processes)")
    env_kwargs = dict(env_kwargs or {})
    ENVS.get(env_name)  # unknown name: error listing the valid ones, before any env is built
    n_envs = min(n_envs, n_episodes)
    noise_seed = seed if noise_seed is None else noise_seed
    per_row_noise = accepts_generator(policy)
    factory = EnvFactory(env_name, env_kwargs, int(policy.n_obs_steps), int(policy.n_action_steps), max_episode_steps)

    episodes: list[dict[str, Any] | None] = [None] * n_episodes
    videos: list[list[np.ndarray] | None] = [None] * min(n_videos, n_episodes)
    timing = {"policy": 0.0, "env": 0.0, "obs": 0.0, "total": 0.0, "env_steps": 0}
    running = [-1] * n_envs  # episode index run by each sub-env; -1: idle
    obs: list[dict[str, np.ndarray] | None] = [None] * n_envs
    steps = [0] * n_envs  # env steps of each running episode so far
    generators: list[torch.Generator | None] = [None] * n_envs
    next_episode = 0
    n_done = 0

    def finish(i: int, result: dict[str, Any]) -> None:
        nonlocal n_done
        index = running[i]
        episode = {"episode": index, "seed": seed + index, **result}
        episodes[index] = episode
        running[i] = -1
        n_done += 1
        if on_episode_end is not None:
            on_episode_end(n_done, n_episodes, episode)

    def crashed(i: int, error: str) -> None:
        finish(i, {"max_score": 0.0, "final_score": 0.0, "success": False, "steps": steps[i], "error": error})

    def start_next(engine, i: int) -> None:
        """Reset sub-env `i` onto the next pending episode (waiting for it), or leave it idle."""
        nonlocal next_episode
        while next_episode < n_episodes:
            index = next_episode
            next_episode += 1
            running[i], steps[i] = index, 0
            generators[i] = episode_generator(noise_seed, seed + index) if per_row_noise else None
            t = time.perf_counter()
            engine.send_reset(i, seed + index, index < len(videos))
            status, payload = engine.receive(i)
            timing["env"] += time.perf_counter() - t
            if status == "ok":
                obs[i] = payload
                return
            crashed(i, payload)  # the reset itself crashed: next episode on a rebuilt env
        obs[i] = None

    def act(engine, rows: list[int]) -> None:
        """The policy's actions for the sub-envs `rows`, sent to them as step commands."""
        t0 = time.perf_counter()
        batch = {key: np.stack([obs[i][key] for i in rows]) for key in obs[rows[0]]}
        t1 = time.perf_counter()
        if per_row_noise:
            actions = policy.predict_action(batch, generator=[generators[i] for i in rows])
        else:
            actions = policy.predict_action(batch)
        actions = check_actions(actions, len(rows), getattr(policy, "n_action_steps", None))
        t2 = time.perf_counter()
        for row, i in enumerate(rows):
            engine.send_step(i, actions[row])
        timing["obs"] += t1 - t0
        timing["policy"] += t2 - t1
        timing["env"] += time.perf_counter() - t2

    def collect(engine, rows: list[int]) -> None:
        """Wait for the step results of `rows`; finished episodes make room for the next."""
        for i in rows:
            t = time.perf_counter()
            status, payload = engine.receive(i)
            timing["env"] += time.perf_counter() - t
            if status == "crash":
                crashed(i, payload)
            else:
                obs[i], done, summary, frames = payload
                timing["env_steps"] += summary["steps"] - steps[i]
                steps[i] = summary["steps"]
                if done:
                    if frames is not None:
                        videos[running[i]] = frames
                    finish(i, summary)
            if running[i] < 0:
                start_next(engine, i)

    threads = torch.get_num_threads()
    overlap = overlap and n_envs > 1
    if policy_threads is None and overlap:
        policy_threads = max(1, threads - (n_envs + 1) // 2)  # one group stepping: ceil(n/2) workers
    if policy_threads is not None and policy_threads < 1:
        raise ValueError(f"policy_threads must be >= 1, got {policy_threads}")
    engine = (InProcess if vector_env == "sync" else Workers)(factory, n_envs)
    if policy_threads is not None:
        torch.set_num_threads(policy_threads)
    # fork_rng: the policy's noise is seeded (per episode, or globally for a policy without
    # a generator argument) and the caller's (training run's) random state stays untouched
    with torch.random.fork_rng():
        torch.manual_seed(noise_seed)
        try:
            start = time.perf_counter()
            for i in range(n_envs):
                start_next(engine, i)
            # one group: all sub-envs in one batch. overlap: two fixed halves, one
            # stepping in the workers while the policy computes for the other.
            groups = [list(range(n_envs))]
            if overlap:
                groups = [list(range(0, n_envs, 2)), list(range(1, n_envs, 2))]
            in_flight: list[list[int]] = [[] for _ in groups]
            while n_done < n_episodes:
                for g, group in enumerate(groups):
                    collect(engine, in_flight[g])
                    rows = [i for i in group if running[i] >= 0]
                    in_flight[g] = rows
                    if rows:
                        act(engine, rows)
            for rows in in_flight:  # nothing should be left; drain to keep the pipes clean
                for i in rows:
                    engine.receive(i)
            timing["total"] = time.perf_counter() - start
        finally:
            engine.close()
            torch.set_num_threads(threads)

    metrics: dict[str, Any] = aggregate(
        [e["max_score"] for e in episodes],
        [e["final_score"] for e in episodes],
        [e["success"] for e in episodes],
    )
    metrics["n_errors"] = float(sum("error" in e for e in episodes))
    metrics["episodes"] = episodes
    metrics["videos"] = videos
    metrics["timing"] = timing
    return metrics
