"""Vision backbone: a timm ViT, from the hub by name or from a local checkpoint file.

Default weights are MAE self-supervised (`vit_base_patch16_224.mae`); the supervised
alternative is e.g. `vit_base_patch16_224.augreg_in21k`. Without network the hub cannot be
used: we fail within seconds (instead of huggingface_hub's ~50 s of retries) and say how
to pass a local `.pth` / `.safetensors` file.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

import torch
import timm
from timm.models.vision_transformer import VisionTransformer

HUB_HOST = "huggingface.co"

# keys of an MAE pre-training checkpoint that belong to its pixel decoder, not the encoder
_MAE_DECODER_PREFIXES = ("decoder", "mask_token")
# the classification head is not used (the affordance decoder replaces it)
_HEAD_PREFIXES = ("head.", "fc_norm.")


def hub_reachable(host: str = HUB_HOST, timeout_s: float = 2.0) -> bool:
    """True when a TCP connection to `host`:443 opens within `timeout_s` (DNS included)."""
    try:
        with socket.create_connection((host, 443), timeout=timeout_s):
            return True
    except OSError:
        return False


def hub_offline() -> bool:
    return os.environ.get("HF_HUB_OFFLINE", "").strip().lower() in ("1", "true", "yes", "on")


def check_hub_or_fail(what: str, local_option: str) -> None:
    """Fail fast with instructions when the hub cannot be reached and HF_HUB_OFFLINE is unset.

    With HF_HUB_OFFLINE=1 huggingface_hub only looks in its cache, which is quick, so we
    let it try (cached weights then still work).
    """
    if hub_offline() or hub_reachable():
        return
    raise RuntimeError(
        f"cannot download {what}: {HUB_HOST} is unreachable (no network). Either pass a local "
        f"weights file with {local_option}=/path/to/file(.pth|.safetensors), set pretrained "
        f"to false for random initialisation, or, if the weights are already in your Hugging "
        f"Face cache, set HF_HUB_OFFLINE=1."
    )


def load_state_dict_file(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """Read a `.safetensors` or torch-pickled state dict; unwrap `{'model': ...}` / `{'state_dict': ...}`."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint file {str(path)!r} does not exist")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        state = load_file(str(path))
    else:
        state = torch.load(path, map_location="cpu", weights_only=True)
    for wrapper_key in ("model", "state_dict"):  # MAE saves {'model': ...}, Lightning {'state_dict': ...}
        if isinstance(state, dict) and isinstance(state.get(wrapper_key), dict):
            state = state[wrapper_key]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"{str(path)!r} does not hold a state dict of tensors (got {type(state).__name__})")
    return {k.removeprefix("module."): v for k, v in state.items()}


# where a ViT's weights sit in affordflow's own Lightning checkpoints (.ckpt): the encoder of
# an MAE pretraining run (affordflow.pretrain.MAEPretrainModule), the backbone of an affordance model
_CKPT_VIT_PREFIXES = ("encoder.", "method.vit.")


def vit_state_from_lightning_checkpoint(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """The ViT weights of an affordflow `.ckpt` (MAE pretraining or affordance model)."""
    from affordflow.checkpoints import read_checkpoint

    state = read_checkpoint(path)["state_dict"]
    for prefix in _CKPT_VIT_PREFIXES:
        found = {k.removeprefix(prefix): v for k, v in state.items() if k.startswith(prefix)}
        if found:
            return found
    raise ValueError(
        f"{str(path)!r} holds no ViT weights (no keys under {', '.join(_CKPT_VIT_PREFIXES)}); pass the "
        "checkpoint of an MAE pretraining run (configs/affordance_cpu/mae_pretrain.yaml) or a .pth/.safetensors file"
    )


def load_vit_checkpoint(vit: VisionTransformer, path: str | os.PathLike) -> None:
    """Load encoder weights from a local file into `vit`; every encoder weight must be present.

    The file is a `.pth`/`.safetensors` state dict (e.g. MAE's released weights) or an
    affordflow `.ckpt` (an MAE pretraining run's encoder, or an affordance model's ViT)."""
    if str(path).endswith(".ckpt"):
        if not Path(path).expanduser().is_file():
            raise FileNotFoundError(f"checkpoint file {str(path)!r} does not exist")
        loaded = vit_state_from_lightning_checkpoint(Path(path).expanduser())
    else:
        loaded = load_state_dict_file(path)
    state = {k: v for k, v in loaded.items() if not k.startswith(_MAE_DECODER_PREFIXES + _HEAD_PREFIXES)}
    expected = vit.state_dict()
    missing = sorted(k for k in expected if k not in state and not k.startswith(_HEAD_PREFIXES))
    unexpected = sorted(k for k in state if k not in expected)
    wrong_shape = sorted(
        f"{k}: file {tuple(state[k].shape)} vs model {tuple(expected[k].shape)}"
        for k in state
        if k in expected and state[k].shape != expected[k].shape
    )
    if missing or unexpected or wrong_shape:
        raise ValueError(
            f"ViT checkpoint {str(path)!r} does not match the model "
            f"({type(vit).__name__}, width {vit.embed_dim}, depth {len(vit.blocks)}): "
            f"missing keys {missing[:10]}{' ...' if len(missing) > 10 else ''}; "
            f"unexpected keys {unexpected[:10]}{' ...' if len(unexpected) > 10 else ''}; "
            f"shape mismatches {wrong_shape[:5]}. Decoder keys (decoder_*, mask_token) and the "
            "classification head are ignored; everything else must match."
        )
    vit.load_state_dict(state, strict=False)


def create_vit(
    name: str = "vit_base_patch16_224.mae",
    pretrained: bool = False,
    checkpoint: str | None = None,
    image_size: int = 224,
    width: int | None = None,
    depth: int | None = None,
    heads: int | None = None,
    patch_size: int | None = None,
) -> VisionTransformer:
    """Build a timm ViT without classifier head.

    width/depth/heads/patch_size left as None keep the named model's architecture; tests set
    them small. Weights: `checkpoint` (local file) wins over `pretrained` (hub download).
    """
    overrides = {
        k: v
        for k, v in dict(embed_dim=width, depth=depth, num_heads=heads, patch_size=patch_size).items()
        if v is not None
    }
    download = pretrained and checkpoint is None
    if download:
        check_hub_or_fail(f"timm weights {name!r}", "vit_checkpoint")
    try:
        vit = timm.create_model(name, pretrained=download, num_classes=0, img_size=image_size, **overrides)
    except RuntimeError as error:
        if "Unknown model" in str(error):
            raise ValueError(f"unknown timm model {name!r}: {error}") from error
        raise
    except OSError as error:  # huggingface_hub's LocalEntryNotFoundError is an OSError
        raise RuntimeError(
            f"could not download timm weights {name!r} ({type(error).__name__}: {error}). Pass a "
            "local file with vit_checkpoint=/path/to/file(.pth|.safetensors) or set pretrained to false."
        ) from error
    if not isinstance(vit, VisionTransformer):
        raise ValueError(f"{name!r} builds a {type(vit).__name__}; a timm VisionTransformer is needed")
    if checkpoint is not None:
        load_vit_checkpoint(vit, checkpoint)
    return vit
