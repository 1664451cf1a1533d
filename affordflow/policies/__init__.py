"""Generative visuomotor policies: one LightningModule, networks and samplers from registries."""

from .policy import Policy

__all__ = ["Policy"]
