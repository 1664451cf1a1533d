"""The engines that hold and step `evaluate_policy`'s sub-envs (see closed_loop.py for
the queue semantics and failure rules they implement).

- `InProcess` ("sync"): the sub-envs live in this process, stepped one after the other.
- `Workers` ("async"): one worker process per sub-env, all stepping at once; a worker
  killed by its simulator is replaced.
Both take commands per sub-env (`send_reset`, `send_step`) and answer them through
`receive(i)`, so the engine loop does not depend on which one runs.
"""

from __future__ import annotations

import multiprocessing as mp
import traceback
from typing import Any

import numpy as np

from affordflow.envs.multistep import MultiStepWrapper
from affordflow.registry import ENVS


def _error_text(error: BaseException) -> str:
    return f"{type(error).__name__}: {error}"


class EnvFactory:
    """Builds one wrapped sub-env; a plain picklable object (no policy inside)."""

    def __init__(self, env_name: str, env_kwargs: dict, n_obs_steps: int, n_action_steps: int, max_episode_steps: int):
        self.env_name, self.env_kwargs = env_name, env_kwargs
        self.n_obs_steps, self.n_action_steps, self.max_episode_steps = n_obs_steps, n_action_steps, max_episode_steps

    def __call__(self) -> MultiStepWrapper:
        return MultiStepWrapper(
            ENVS.build(self.env_name, self.env_kwargs),
            n_obs_steps=self.n_obs_steps,
            n_action_steps=self.n_action_steps,
            max_episode_steps=self.max_episode_steps,
        )


def _close_quietly(env: Any) -> None:
    try:
        env.close()
    except Exception:
        pass


class _Episodes:
    """What one sub-env does on a command: reset onto a seed, or step a chunk.

    Returns ("ok", payload) or ("crash", error text); a crash closes the env, and the next
    reset builds a new one (a build failure raises: it is a config error, not a crash).
    Shared by the in-process engine and the workers.
    """

    def __init__(self, factory: EnvFactory):
        self.factory = factory
        self.env: MultiStepWrapper | None = factory()

    def reset(self, seed: int, record_frames: bool):
        if self.env is None:
            self.env = self.factory()
        try:
            self.env.record_frames = record_frames
            obs, _ = self.env.reset(seed=seed)
            return "ok", obs
        except Exception as error:
            return self._crash(error)

    def step(self, actions: np.ndarray):
        try:
            obs, _, terminated, truncated, info = self.env.step(actions)
            done = bool(terminated or truncated)
            summary = {
                "max_score": float(info["max_score"]),
                "final_score": float(info["score"]),
                "success": bool(info["success"]),
                "steps": int(info["steps"]),
            }
            frames = list(self.env.frames) if done and self.env.record_frames else None
            return "ok", (obs, done, summary, frames)
        except Exception as error:
            return self._crash(error)

    def _crash(self, error: BaseException):
        text = _error_text(error)
        if self.env is not None:
            _close_quietly(self.env)
            self.env = None
        return "crash", text

    def close(self) -> None:
        if self.env is not None:
            _close_quietly(self.env)
            self.env = None


def _worker(conn, factory: EnvFactory) -> None:
    """Worker process of the async engine: one sub-env, commands from `conn`."""
    try:
        episodes = _Episodes(factory)
    except BaseException as error:  # reported to the parent, which raises it
        conn.send(("build_error", _error_text(error) + "\n" + traceback.format_exc()))
        conn.close()
        return
    conn.send(("ready", None))
    try:
        while True:
            command, argument = conn.recv()
            if command == "reset":
                try:
                    conn.send(episodes.reset(*argument))
                except BaseException as error:
                    conn.send(("build_error", _error_text(error) + "\n" + traceback.format_exc()))
            elif command == "step":
                conn.send(episodes.step(argument))
            elif command == "close":
                break
    except (EOFError, KeyboardInterrupt, BrokenPipeError):
        pass
    finally:
        episodes.close()
        conn.close()


class InProcess:
    """Sub-env slots in this process (vector_env="sync")."""

    def __init__(self, factory: EnvFactory, n: int):
        self.slots: list[_Episodes] = []
        try:
            for _ in range(n):
                self.slots.append(_Episodes(factory))
        except BaseException:
            self.close()
            raise
        self._pending: dict[int, tuple] = {}

    def send_reset(self, i: int, seed: int, record_frames: bool) -> None:
        self._pending[i] = self.slots[i].reset(seed, record_frames)

    def send_step(self, i: int, actions: np.ndarray) -> None:
        self._pending[i] = self.slots[i].step(actions)

    def receive(self, i: int) -> tuple:
        return self._pending.pop(i)

    def close(self) -> None:
        for slot in self.slots:
            slot.close()


class Workers:
    """One worker process per sub-env slot (vector_env="async"). A worker that dies (a
    simulator that kills its process) is reported as a crash and replaced."""

    def __init__(self, factory: EnvFactory, n: int):
        methods = mp.get_all_start_methods()
        self.context = mp.get_context("fork" if "fork" in methods else "spawn")
        self.factory = factory
        self.conns: list = [None] * n
        self.processes: list = [None] * n
        try:
            for i in range(n):
                self._start(i)
            for i in range(n):
                self._check(self.conns[i].recv())
        except BaseException:
            self.close()
            raise

    def _start(self, i: int) -> None:
        parent, child = self.context.Pipe()
        process = self.context.Process(target=_worker, args=(child, self.factory), daemon=True)
        process.start()
        child.close()
        self.conns[i], self.processes[i] = parent, process

    @staticmethod
    def _check(message: tuple) -> tuple:
        if message[0] == "build_error":
            raise RuntimeError(f"building the env in a rollout worker failed: {message[1]}")
        return message

    def send_reset(self, i: int, seed: int, record_frames: bool) -> None:
        self._send(i, ("reset", (seed, record_frames)))

    def send_step(self, i: int, actions: np.ndarray) -> None:
        self._send(i, ("step", actions))

    def _send(self, i: int, message: tuple) -> None:
        try:
            self.conns[i].send(message)
        except (BrokenPipeError, OSError):
            pass  # the worker died; receive() reports it

    def receive(self, i: int) -> tuple:
        try:
            return self._check(self.conns[i].recv())
        except (EOFError, OSError):
            process = self.processes[i]
            process.join(timeout=5)
            self.conns[i].close()
            self._start(i)  # a fresh worker for the next episode
            self._check(self.conns[i].recv())
            return "crash", f"the env's worker process died (exit code {process.exitcode})"

    def close(self) -> None:
        for conn in self.conns:
            if conn is not None:
                try:
                    conn.send(("close", None))
                except (BrokenPipeError, OSError):
                    pass
        for process in self.processes:
            if process is not None:
                process.join(timeout=5)
                if process.is_alive():
                    process.terminate()
                    process.join(timeout=1)
        for conn in self.conns:
            if conn is not None:
                conn.close()
