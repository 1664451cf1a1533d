"""Every affordance method: output shapes, and exactly the intended parameters train."""

import pytest
import torch

from affordflow.peft import AffordanceModule
from affordflow.registry import AFFORDANCE_METHODS


TINY = dict(model_size="tiny", pretrained=False, image_size=32)
TEXTS = ["sweep the trash", "hang the towel"]


def _is_projection_or_decoder(name: str) -> bool:
    return name.startswith(("decoder.", "method.prompt_projection.", "method.text_projection."))


def _text_layer(name: str) -> bool:  # the trainable text path every text-conditioned method shares
    return name.startswith("method.text.blocks.")


# parameter name -> should it train, per method
TRAINABLE = {
    "pt_deep": lambda n: _is_projection_or_decoder(n) or n.startswith("method.text.blocks."),
    "pt_shallow": lambda n: _is_projection_or_decoder(n) or n.startswith("method.text.blocks."),
    "side": lambda n: _is_projection_or_decoder(n) or n.startswith("method.text.blocks."),
    "full": lambda n: True,
    "decoder_only": _is_projection_or_decoder,
    "adapter": lambda n: _is_projection_or_decoder(n) or _text_layer(n) or "_adapter." in n,
    "lora": lambda n: _is_projection_or_decoder(n) or _text_layer(n) or "lora_" in n,
    "xattn": lambda n: _is_projection_or_decoder(n) or n.startswith(("method.text.blocks.", "method.fusion.")),
    "mam": lambda n: _is_projection_or_decoder(n) or _text_layer(n) or ".prefix_" in n or ".adapter_" in n,
}


def test_every_registered_method_has_an_expectation():
    assert sorted(TRAINABLE) == AFFORDANCE_METHODS.names()


@pytest.mark.parametrize("method", sorted(TRAINABLE))
def test_shapes_and_trainable_set(method):
    torch.manual_seed(0)
    model = AffordanceModule(method=method, **TINY)
    names = dict(model.named_parameters())
    wrong = [n for n, p in names.items() if p.requires_grad != TRAINABLE[method](n)]
    assert not wrong, f"{method}: requires_grad differs from the intended set for {wrong[:8]}"

    before = {n: p.detach().clone() for n, p in names.items()}
    optimizer = torch.optim.AdamW([p for p in names.values() if p.requires_grad], lr=1e-2)
    images, target = torch.rand(2, 3, 32, 32), torch.rand(2, 32, 32)
    # three steps: behind the zero-initialised heatmap head and adapter/LoRA/fusion outputs some
    # weights get their first gradient only at step 2 or 3
    for _ in range(3):
        heatmap = model(images, TEXTS)
        assert heatmap.shape == (2, 32, 32)
        optimizer.zero_grad()
        torch.nn.functional.mse_loss(heatmap, target).backward()
        optimizer.step()
    for name, parameter in names.items():
        if parameter.requires_grad:
            assert not torch.equal(parameter, before[name]), f"{method}: trainable {name} did not change"
        else:
            assert torch.equal(parameter, before[name]), f"{method}: frozen {name} changed"


def test_unknown_method_lists_valid_names():
    with pytest.raises(KeyError, match="pt_deep"):
        AffordanceModule(method="pt_dep", **TINY)


def test_unknown_method_option_lists_accepted_ones():
    with pytest.raises(TypeError, match="location"):
        AffordanceModule(method="pt_deep", method_kwargs={"detph": 2}, **TINY)


def test_image_only_decoder_memory_and_size_check():
    model = AffordanceModule(method="pt_deep", decoder_memory="image", **TINY)
    assert model(torch.rand(1, 3, 32, 32), TEXTS[:1]).shape == (1, 32, 32)
    with pytest.raises(ValueError, match="image_size"):
        model(torch.rand(1, 3, 64, 64), TEXTS[:1])
    with pytest.raises(ValueError, match="'all', 'image'"):
        AffordanceModule(method="pt_deep", decoder_memory="prompts", **TINY)


def test_adapter_is_houlsby_two_per_block_starting_from_the_frozen_vit():
    from affordflow.peft.adapter import HoulsbyBlock

    torch.manual_seed(0)
    model = AffordanceModule(method="adapter", **TINY).eval()
    blocks = list(model.method.vit.blocks)
    assert blocks and all(isinstance(b, HoulsbyBlock) for b in blocks)
    x = torch.randn(2, 5, model.method.vit.embed_dim)
    for block in blocks:  # zero-initialised up-projections: each block computes the frozen block
        torch.testing.assert_close(block(x), block.block(x))
        with torch.no_grad():
            block.mlp_adapter.up.bias.fill_(1.0)
        assert not torch.allclose(block(x), block.block(x))  # ...and the adapter is on the path


def test_prompt_locations_of_one_depth_train_equal_budgets():
    sizes = dict(TINY, vit_depth=6, text_layers=6)

    def trainable(**method_kwargs):
        model = AffordanceModule(method="pt_deep", method_kwargs=method_kwargs, **sizes)
        text = [i for i, block in enumerate(model.method.text.blocks) if any(p.requires_grad for p in block.parameters())]
        return sum(p.numel() for p in model.parameters() if p.requires_grad), text

    bottom, top, spread = (trainable(depth=2, location="bottom"), trainable(depth=2, location="top"),
                           trainable(location=[2, 5]))
    assert bottom[0] == top[0] == spread[0]
    assert (bottom[1], top[1], spread[1]) == ([0, 1], [4, 5], [1, 4])  # the text layers that make prompts
    more, text = trainable(depth=2, location="top", train_unprompted_text_layers=True)
    assert more > top[0] and text == [0, 1, 2, 3, 4, 5]
