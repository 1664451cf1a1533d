"""Warn when a policy stops telling one observation from another.

A policy whose observation encoder gives every item the same features samples the same
chunk whatever it sees, while its training loss can look healthy: DDPM with noise
prediction does this on the ADL 3D task (docs/pipeline.md, "The configs' 1000 steps").
The symptom is cheap to watch: the encoder's features on one fixed batch of training
observations, their standard deviation over the items, averaged over features
(`feature_spread`). It is measured at the start of training (the initial weights) and
every `every_n_steps` optimizer steps after on the weights that validation and rollouts
use (the EMA copy where kept), logged as `diagnostics/obs_feature_spread` and, relative to
the start, `diagnostics/obs_feature_spread_ratio`. When the ratio is below `min_ratio` at a
measurement from step `warn_after_steps` on, one warning says so; training goes on. (The
first steps are no evidence: a fresh encoder's spread often dips before it grows.)
`benchmarks/observation_use.py` probes a finished checkpoint the same way and also samples
with another item's observation.
"""

from __future__ import annotations

import lightning.pytorch as pl
import torch
from lightning.pytorch.utilities import rank_zero_warn
from torch import nn

# noise prediction (DDPM / DDIM with prediction_type epsilon) was measured to let the encoder
# collapse; the fix that was measured to work
NOISE_PREDICTION_HINT = (" Noise prediction rewards knowing the trajectory only at the noisiest levels; clean-chunk "
                         "prediction did not collapse: --model.init_args.sampler_kwargs.prediction_type=sample.")


def feature_spread(policy, model: nn.ModuleDict, obs: dict[str, torch.Tensor]) -> float:
    """Mean over features of the standard deviation over items of `model`'s observation
    features for the raw observations `obs` (normalized by `policy`), in eval mode and
    without gradients; each module's train/eval mode is put back afterwards."""
    modes = [(module, module.training) for module in model.modules()]
    model.eval()
    try:
        with torch.no_grad():
            features = model["obs_encoder"](policy._normalize_obs(obs))
    finally:
        for module, training in modes:
            module.training = training
    return float(features.float().std(0).mean())


class ObservationUseMonitor(pl.Callback):
    """Logs the observation encoder's feature spread and warns once when it collapses.

    every_n_steps: measure every this many optimizer steps; a multiple of the trainer's
        `log_every_n_steps` (Lightning logs step metrics only on those steps).
    min_ratio: warn when the spread is below this fraction of its value at the start...
    warn_after_steps: ... at a measurement from this optimizer step on.
    max_items: items of the first training batch kept as the fixed probe batch.
    """

    def __init__(self, every_n_steps: int = 100, min_ratio: float = 0.1, warn_after_steps: int = 300,
                 max_items: int = 32):
        super().__init__()
        if not isinstance(every_n_steps, int) or every_n_steps < 1:
            raise ValueError(f"ObservationUseMonitor: every_n_steps must be an integer >= 1, got {every_n_steps!r}")
        if not 0 < min_ratio < 1:
            raise ValueError(f"ObservationUseMonitor: min_ratio must lie in (0, 1), got {min_ratio!r}")
        if not isinstance(warn_after_steps, int) or warn_after_steps < 0:
            raise ValueError(f"ObservationUseMonitor: warn_after_steps must be an integer >= 0, got {warn_after_steps!r}")
        if not isinstance(max_items, int) or max_items < 2:
            raise ValueError(f"ObservationUseMonitor: max_items must be an integer >= 2 (a spread needs two items), "
                             f"got {max_items!r}")
        self.every_n_steps, self.min_ratio, self.max_items = every_n_steps, min_ratio, max_items
        self.warn_after_steps = warn_after_steps
        self.initial: float | None = None  # the spread of the initial weights, kept across a resume
        self.warned = False
        self._probe: dict[str, torch.Tensor] | None = None

    def on_fit_start(self, trainer, pl_module) -> None:
        model = getattr(pl_module, "model", None)
        if not (isinstance(model, nn.ModuleDict) and "obs_encoder" in model and hasattr(pl_module, "_eval_model")):
            raise ValueError(f"ObservationUseMonitor watches a policy's observation encoder (affordflow.policies.Policy); "
                             f"{type(pl_module).__name__} has none: leave the callback out of this config")
        interval = int(getattr(trainer, "log_every_n_steps", 1) or 1)
        if self.every_n_steps % interval:
            raise ValueError(f"ObservationUseMonitor: every_n_steps={self.every_n_steps} is not a multiple of the "
                             f"trainer's log_every_n_steps={interval}, so Lightning would not log its measurements; "
                             f"use a multiple of {interval}")

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if self._probe is not None:
            return
        obs = batch["obs"]
        if len(next(iter(obs.values()))) < 2:
            return  # a batch of one has no spread; take the next
        self._probe = {key: value[: self.max_items].detach().clone() for key, value in obs.items()}
        if self.initial is None:  # not resumed: the weights are the initial ones
            self.initial = feature_spread(pl_module, pl_module.model, self._probe)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        step = trainer.global_step
        if self._probe is None or step % self.every_n_steps:
            return
        spread = feature_spread(pl_module, pl_module._eval_model(), self._probe)
        pl_module.log("diagnostics/obs_feature_spread", spread, on_step=True, on_epoch=False)
        if not self.initial:
            return  # features that never varied (no observation to tell apart): no ratio
        ratio = spread / self.initial
        pl_module.log("diagnostics/obs_feature_spread_ratio", ratio, on_step=True, on_epoch=False)
        if ratio < self.min_ratio and step >= self.warn_after_steps and not self.warned:
            self.warned = True
            noise = getattr(getattr(pl_module, "sampler", None), "prediction_type", None) == "epsilon"
            rank_zero_warn(
                f"the observation encoder's features collapsed: their spread over a batch is {spread:.2e} at step "
                f"{step}, {ratio:.1%} of {self.initial:.2e} at the start of training, so the policy samples nearly "
                f"the same chunk whatever it observes (its loss may still fall).{NOISE_PREDICTION_HINT if noise else ''} "
                "See docs/pipeline.md, \"The configs' 1000 steps\".")

    def state_dict(self) -> dict:
        return {"initial": self.initial, "warned": self.warned}

    def load_state_dict(self, state_dict: dict) -> None:
        self.initial = state_dict.get("initial")
        self.warned = bool(state_dict.get("warned", False))
