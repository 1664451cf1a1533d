"""Reflow (Liu et al. 2023, "Flow Straight and Fast"): straighten a trained flow policy so
that one Euler step gives what the teacher needs several for.

A flow policy trained on (independent noise, data) pairs learns, at t = 0, the mean of the
chunks its observation allows: one Euler step returns that conditional mean, a blurred
action when the demonstrations branch. Reflow trains the student on the teacher's own
coupling instead: for each training observation, noise z is drawn and the teacher (its EMA
weights, `teacher_steps` Euler steps) maps it to a chunk x1; the student regresses the
velocity x1 - z on the straight line between them (`Flow.pair_loss`). Where z determines
x1 the straight line is the whole path, and one step follows it.

The student has the teacher's architecture and starts from its weights
(`init_from_teacher`); its checkpoint is a plain flow `Policy` checkpoint (the teacher's
arguments are left out of it), so `affordflow.evaluate` and `Policy.load_from_checkpoint`
read it like any other.

    python -m affordflow.fit --config configs/pusht/lowdim.yaml --config configs/pusht/lowdim_cpu.yaml \\
        --config configs/pusht/reflow_cpu.yaml --model.init_args.teacher_checkpoint=TEACHER.ckpt
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from .policy import Policy

TEACHER_ARGS = ("teacher_checkpoint", "teacher_steps", "init_from_teacher")


class ReflowPolicy(Policy):
    def __init__(self, teacher_checkpoint: str, teacher_steps: int = 4, init_from_teacher: bool = True, **kwargs):
        """
        Args:
            teacher_checkpoint: a trained flow Policy checkpoint with this architecture.
            teacher_steps: Euler steps the teacher takes to make each training target.
            init_from_teacher: start the student (and its EMA) from the teacher's EMA weights.
            **kwargs: Policy's arguments (the sampler must be flow).
        """
        super().__init__(**kwargs)
        if self.hparams.sampler != "flow":
            raise ValueError(f"reflow straightens a flow policy; sampler must be 'flow', got {self.hparams.sampler!r}")
        if teacher_steps < 1:
            raise ValueError(f"teacher_steps must be >= 1, got {teacher_steps}")
        teacher = Policy.load_from_checkpoint(teacher_checkpoint, map_location="cpu").eval()
        if teacher.hparams.get("sampler") != "flow":
            raise ValueError(f"the teacher {teacher_checkpoint} is a {teacher.hparams.get('sampler')!r} policy; "
                             "reflow needs a flow teacher")
        for name in ("shapes", "action_dim", "n_obs_steps", "horizon"):
            mine, theirs = getattr(self, name), getattr(teacher, name)
            if mine != theirs:
                raise ValueError(f"the teacher's {name} is {theirs}, the student's {mine}; reflow needs the same data")
        teacher.requires_grad_(False)
        self.teacher_steps = teacher_steps
        self._teacher = [teacher]  # a list: not a submodule, so neither trained nor saved
        if init_from_teacher:
            weights = teacher._eval_model().state_dict()
            try:
                self.model.load_state_dict(weights)
                if self.ema is not None:
                    self.ema.averaged.load_state_dict(weights)
            except RuntimeError as error:
                raise ValueError(f"the teacher's network differs from the student's; give the student the "
                                 f"teacher's network options: {' '.join(str(error).split())[:400]}") from error
            self.normalizer.load_state_dict(teacher.normalizer.state_dict())

    def teacher(self) -> Policy:
        teacher = self._teacher[0]
        if teacher.device != self.device:
            teacher.to(self.device)
        return teacher

    def compute_loss(self, batch: dict, model: nn.ModuleDict) -> torch.Tensor:
        target = self.normalizer.normalize("action", batch["action"])
        noise = torch.randn_like(target)
        with torch.no_grad():
            teacher = self.teacher()
            teacher_model = teacher._eval_model()
            teacher_cond = teacher_model["obs_encoder"](teacher._normalize_obs(batch["obs"]))
            chunk = teacher.sampler.integrate(teacher_model["network"], noise, teacher_cond, self.teacher_steps)
            # the teacher's normalised actions -> the student's (the same statistics when fitted
            # on the same data; explicit so a teacher from other data still means the same)
            chunk = self.normalizer.normalize("action", teacher.normalizer.unnormalize("action", chunk))
        cond = model["obs_encoder"](self._normalize_obs(batch["obs"]))
        return self.sampler.pair_loss(model["network"], noise, chunk, cond)

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        super().on_save_checkpoint(checkpoint)
        hparams = checkpoint.get("hyper_parameters")
        if hparams is not None:  # a plain flow Policy checkpoint
            for name in TEACHER_ARGS:
                hparams.pop(name, None)
            if "_class_path" in hparams:  # LightningCLI's record of the class to rebuild
                hparams["_class_path"] = f"{Policy.__module__}.{Policy.__qualname__}"
