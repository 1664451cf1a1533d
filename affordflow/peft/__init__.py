"""Affordance learning on a frozen ViT: text-conditioned prompt tuning and PEFT baselines.

Importing this package registers every method in `AFFORDANCE_METHODS`:
pt_deep, pt_shallow (prompt_tuning.py), full, decoder_only, adapter, lora, side, xattn, mam.
"""

from affordflow.peft import adapter, decoder_only, full, lora, mam, prompt_tuning, side, xattn  # noqa: F401
from affordflow.peft.module import AffordanceModule

__all__ = ["AffordanceModule"]
