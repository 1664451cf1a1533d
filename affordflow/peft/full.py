"""Full fine-tuning baseline: the deep prompt-tuning model with nothing frozen.

Same wiring as `pt_deep` (text layer i prompts vision layer i), but the ViT, the text
embeddings and every text layer train too.
"""

from __future__ import annotations

from affordflow.peft.base import set_trainable
from affordflow.peft.prompt_tuning import PromptTuning
from affordflow.registry import AFFORDANCE_METHODS


@AFFORDANCE_METHODS.register("full")
class FullFineTuning(PromptTuning):
    mode = "deep"

    def _set_trainable(self) -> None:
        set_trainable(self, True)
