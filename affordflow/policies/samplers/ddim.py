"""DDIM (Song et al. 2021): the same epsilon model as DDPM, trained once, sampled
deterministically (eta = 0) with few steps (1, 4, 8, 16, ...)."""

from __future__ import annotations

from diffusers import DDIMScheduler

from affordflow.registry import SAMPLERS

from .diffusers_base import DiffusersSampler


@SAMPLERS.register("ddim")
class DDIM(DiffusersSampler):
    def __init__(
        self,
        num_train_timesteps: int = 100,
        num_inference_steps: int = 8,
        beta_schedule: str = "squaredcos_cap_v2",
        prediction_type: str = "epsilon",
        clip_sample: bool = True,
    ):
        scheduler = DDIMScheduler(
            num_train_timesteps=num_train_timesteps,
            beta_schedule=beta_schedule,
            prediction_type=prediction_type,
            clip_sample=clip_sample,
            set_alpha_to_one=True,
            steps_offset=0,
        )
        super().__init__(scheduler, num_inference_steps, "ddim")
