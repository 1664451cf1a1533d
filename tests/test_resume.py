"""A run killed with SIGKILL and resumed from last.ckpt logs the same losses as the
uninterrupted run (same seed, CPU): RNG states and the sampler position are restored.

One uninterrupted run and two killed ones, side by side: an epoch here is 34 batches and
a checkpoint is written every 17 steps, so one run resumes mid-epoch (step 17) and the
other from the epoch's last batch, right before the validation that the resumed run skips
(step 34)."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import torch
from lightning.pytorch.callbacks import Callback

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs" / "pusht"
STEPS, EVERY = 48, 17


class PauseAt(Callback):
    """Writes `marker` and sleeps at the start of step `step`, so the test can SIGKILL the
    run at a known point."""

    def __init__(self, step: int, marker: str):
        self.step, self.marker = step, marker

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if trainer.global_step == self.step:
            Path(self.marker).touch()
            time.sleep(600)


def fit_command(root: Path, extra=()) -> list[str]:
    return [
        sys.executable, "-m", "affordflow.fit",
        "--config", str(CONFIGS / "lowdim.yaml"), "--config", str(CONFIGS / "lowdim_cpu.yaml"),
        f"--trainer.default_root_dir={root}", "--trainer.logger=lightning.pytorch.loggers.CSVLogger",
        f"--trainer.logger.save_dir={root}", "--trainer.logger.name=run", "--progress_bar.refresh_rate=0",
        "--data.init_args.batch_size=8", "--data.init_args.max_episodes=3", "--data.init_args.num_workers=0",
        "--model.init_args.network_kwargs={down_dims: [16, 32], time_embed_dim: 16}",
        "--model.init_args.warmup_steps=5",
        f"--trainer.max_steps={STEPS}", "--trainer.max_epochs=-1", "--trainer.log_every_n_steps=1",
        "--trainer.check_val_every_n_epoch=1", "--trainer.limit_val_batches=1", "--trainer.callbacks=[]",
        f"--checkpoint.every_n_train_steps={EVERY}", "--checkpoint.every_n_epochs=0",
        *extra,
    ]


def environment(pusht_zarr) -> dict:
    # the worktree first, so subprocesses import this copy; tests/ for PauseAt. The
    # uninterrupted run is a process of its own: it would measure its own convolution
    # kernels (affordflow/nn/conv_kernel.py), which round differently, so the kernel is
    # fixed here; a resumed run takes its own run's measured kernels over (test below)
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(REPO / "tests")]),
            "AFFORDFLOW_PUSHT_ZARR": str(pusht_zarr), "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1",
            "AFFORDFLOW_CONV1D": "direct"}


def losses(version_dir: Path) -> dict[int, float]:
    with open(version_dir / "metrics.csv") as f:
        return {int(row["step"]): float(row["train/loss"]) for row in csv.DictReader(f) if row.get("train/loss")}


def start(command, env, cwd) -> subprocess.Popen:
    return subprocess.Popen(command, env=env, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def test_killed_run_resumes_exactly(tmp_path, pusht_zarr):
    env = environment(pusht_zarr)
    uninterrupted = start(fit_command(tmp_path / "whole"), env, tmp_path)
    victims = {}
    for pause_at in (20, 40):  # killed after the step-17 and the step-34 checkpoint
        root, marker = tmp_path / f"killed_{pause_at}", tmp_path / f"paused_{pause_at}"
        pause = ("--trainer.callbacks+=test_resume.PauseAt", f"--trainer.callbacks.step={pause_at}",
                 f"--trainer.callbacks.marker={marker}")
        victims[pause_at] = (root, marker, start(fit_command(root, pause), env, tmp_path))
    deadline = time.monotonic() + 300
    for root, marker, victim in victims.values():
        while not marker.exists():
            assert victim.poll() is None, f"the run to kill ended early:\n{victim.stderr.read()[-3000:]}"
            assert time.monotonic() < deadline, "the run to kill never reached its pause step"
            time.sleep(0.1)
        victim.send_signal(signal.SIGKILL)
        victim.wait()

    resumed = {}
    for pause_at, (root, _, _) in victims.items():
        ckpt = root / "run" / "version_0" / "checkpoints" / "last.ckpt"
        resumed[pause_at] = (torch.load(ckpt, weights_only=False)["global_step"],
                             start(fit_command(root, [f"--ckpt_path={ckpt}"]), env, tmp_path))
    for process in [uninterrupted] + [p for _, p in resumed.values()]:
        _, err = process.communicate(timeout=300)
        assert process.returncode == 0, err[-3000:]

    expected = losses(tmp_path / "whole" / "run" / "version_0")
    assert sorted(expected) == list(range(STEPS))
    for pause_at, (resume_step, _) in resumed.items():
        assert resume_step == EVERY * (pause_at // EVERY)  # the last checkpoint before the kill
        got = losses(tmp_path / f"killed_{pause_at}" / "run" / "version_1")
        assert sorted(got) == list(range(resume_step, STEPS))
        for step in got:
            assert got[step] == expected[step], (
                f"resumed from step {resume_step}: loss at step {step} is {got[step]}, uninterrupted {expected[step]}"
            )


def test_a_resumed_fit_takes_the_measured_kernels_over(monkeypatch):
    """The measured Conv1d kernel choices travel in the checkpoint and only a resumed fit
    (not an inference load) takes them over."""
    from types import SimpleNamespace

    from affordflow.nn import conv_kernel
    from affordflow.policies import Policy

    policy = Policy(shapes={"state": [3]}, action_dim=2, horizon=8, n_action_steps=4,
                    network_kwargs={"down_dims": [16, 32], "time_embed_dim": 16})
    monkeypatch.delenv(conv_kernel.ENV, raising=False)
    conv_kernel.clear()
    try:
        monkeypatch.setattr(conv_kernel, "_fastest", lambda fn: 0.0)  # ties: torch's convolution
        policy.compute_loss({"obs": {"state": torch.randn(4, 2, 3)}, "action": torch.randn(4, 8, 2)}, policy.model)
        checkpoint = {}
        policy.on_save_checkpoint(checkpoint)
        saved = checkpoint["conv1d_kernels"]
        assert saved and all(choice is False for *_, choice in saved)
        flipped = [(*key, True) for *key, _ in saved]
        checkpoint["conv1d_kernels"] = flipped
        for fn, expected in (("predict", saved), ("fit", flipped)):
            conv_kernel.clear()
            conv_kernel.load_state(saved)
            policy._trainer = SimpleNamespace(state=SimpleNamespace(fn=fn))
            policy.on_load_checkpoint(checkpoint)
            assert sorted(conv_kernel.state()) == sorted(expected)
    finally:
        policy._trainer = None
        conv_kernel.clear()
