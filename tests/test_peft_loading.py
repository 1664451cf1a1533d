"""Local checkpoint files for the ViT and the text tower, and the quick offline failure."""

import huggingface_hub
import open_clip
import pytest
import timm
import torch
from safetensors.torch import save_file

from affordflow.peft import AffordanceModule, backbones
from affordflow.peft.text import create_text_tower


TINY = dict(model_size="tiny", pretrained=False, image_size=32)


def _tiny_vit():
    return timm.create_model("vit_base_patch16_224.mae", pretrained=False, num_classes=0, img_size=32,
                             embed_dim=64, depth=2, num_heads=2)


def _assert_same_weights(expected: dict, module: torch.nn.Module):
    actual = module.state_dict()
    for key, value in expected.items():
        assert torch.equal(actual[key], value), key


def test_mae_style_pth_loads_bit_identical_and_ignores_decoder(tmp_path):
    source = _tiny_vit()
    weights = source.state_dict()
    # an MAE pre-training checkpoint: {'model': encoder + pixel decoder}
    mae = dict(weights, mask_token=torch.zeros(1, 1, 32), **{"decoder_embed.weight": torch.ones(32, 64)})
    torch.save({"model": mae}, tmp_path / "mae.pth")
    model = AffordanceModule(method="pt_deep", vit_checkpoint=str(tmp_path / "mae.pth"), **TINY)
    _assert_same_weights(weights, model.method.vit)


def test_safetensors_vit_loads_and_missing_keys_are_named(tmp_path):
    weights = _tiny_vit().state_dict()
    save_file(weights, str(tmp_path / "vit.safetensors"))
    model = AffordanceModule(method="lora", vit_checkpoint=str(tmp_path / "vit.safetensors"), **TINY)
    # LoRA wraps qkv as qkv.base_layer: its frozen weights must still be the file's
    loaded = model.method.vit.blocks[0].attn.qkv.base_layer.weight
    assert torch.equal(loaded, weights["blocks.0.attn.qkv.weight"])

    del weights["blocks.1.mlp.fc2.weight"]
    save_file(weights, str(tmp_path / "broken.safetensors"))
    with pytest.raises(ValueError, match=r"missing keys \['blocks.1.mlp.fc2.weight'\]"):
        AffordanceModule(method="pt_deep", vit_checkpoint=str(tmp_path / "broken.safetensors"), **TINY)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        AffordanceModule(method="pt_deep", vit_checkpoint=str(tmp_path / "nope.pth"), **TINY)


def test_clip_text_checkpoint_loads_bit_identical(tmp_path):
    # an open_clip CLIP state dict: text keys at top level, vision keys under visual.
    source = open_clip.transformer.TextTransformer(width=64, heads=2, layers=2, output_dim=32)
    clip_state = dict(source.state_dict(), **{"visual.conv1.weight": torch.ones(3), "logit_scale": torch.ones(())})
    torch.save(clip_state, tmp_path / "clip.pt")
    model = AffordanceModule(method="side", text_checkpoint=str(tmp_path / "clip.pt"), **TINY)
    text = model.method.text
    assert torch.equal(text.token_embedding.weight, source.token_embedding.weight)
    assert torch.equal(text.positional_embedding, source.positional_embedding)
    _assert_same_weights(source.transformer.resblocks.state_dict(), text.blocks)


def _tiny_text_tower(tag):
    return create_text_tower("ViT-B-16", pretrained_tag=tag, width=64, layers=1, heads=2)


def test_unreachable_hub_fails_fast_with_local_file_hint(monkeypatch):
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    monkeypatch.setattr(backbones, "hub_reachable", lambda *a, **k: False)
    with pytest.raises(RuntimeError, match="vit_checkpoint=/path/to/file"):
        AffordanceModule(method="pt_deep", model_size="tiny", pretrained=True, image_size=32)
    with pytest.raises(RuntimeError, match="text_checkpoint=/path/to/file"):
        _tiny_text_tower("openai")


def test_hf_hub_offline_reports_how_to_pass_a_local_file(monkeypatch, tmp_path):
    # huggingface_hub reads HF_HUB_OFFLINE at import and then consults this constant at call time
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", True)
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path))  # an empty cache
    with pytest.raises(RuntimeError, match="could not download timm weights 'vit_base_patch16_224.mae'.*vit_checkpoint="):
        backbones.create_vit("vit_base_patch16_224.mae", pretrained=True, image_size=32, width=64, depth=1, heads=2)


def test_bogus_model_names_are_errors():
    with pytest.raises(ValueError, match="unknown timm model 'vit_bogus'"):
        AffordanceModule(method="pt_deep", vit_name="vit_bogus", **TINY)
    with pytest.raises(ValueError, match="unknown open_clip model"):
        AffordanceModule(method="pt_deep", text_name="NotCLIP", **TINY)
    with pytest.raises(ValueError, match="no pretrained tag"):
        _tiny_text_tower("nonsense-tag")
