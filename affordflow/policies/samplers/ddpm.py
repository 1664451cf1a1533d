"""DDPM (Ho et al. 2020) as in Diffusion Policy: 100 training timesteps, squared-cosine
noise schedule, epsilon prediction, clipped samples; ancestral sampling at any number of
steps (diffusers' DDPMScheduler skips timesteps evenly below 100)."""

from __future__ import annotations

from diffusers import DDPMScheduler

from affordflow.registry import SAMPLERS

from .diffusers_base import DiffusersSampler


@SAMPLERS.register("ddpm")
class DDPM(DiffusersSampler):
    def __init__(
        self,
        num_train_timesteps: int = 100,
        num_inference_steps: int = 100,
        beta_schedule: str = "squaredcos_cap_v2",
        prediction_type: str = "epsilon",
        clip_sample: bool = True,
        variance_type: str = "fixed_small",
    ):
        scheduler = DDPMScheduler(
            num_train_timesteps=num_train_timesteps,
            beta_schedule=beta_schedule,
            prediction_type=prediction_type,
            clip_sample=clip_sample,
            variance_type=variance_type,
        )
        super().__init__(scheduler, num_inference_steps, "ddpm")
