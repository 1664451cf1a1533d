"""Samplers: each file holds one generative method (training loss + sampling loop)."""

from .base import Sampler
from .ddim import DDIM
from .ddpm import DDPM
from .flow import FlowMatching
from .regression import Regression
from .score import ScoreVPSDE

__all__ = ["Sampler", "FlowMatching", "DDPM", "DDIM", "ScoreVPSDE", "Regression"]
