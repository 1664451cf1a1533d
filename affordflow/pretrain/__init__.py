"""Self-supervised pretraining of the affordance backbone (MAE on generated ADL renders)."""

from affordflow.pretrain.mae import MAEPretrainModule

__all__ = ["MAEPretrainModule"]
