"""Deep vs shallow prompt wiring, checked with hooks on the vision and text layers."""

import pytest
import torch

from affordflow.peft import AffordanceModule


TINY = dict(model_size="tiny", pretrained=False, image_size=32, vit_depth=4, text_layers=4)
NUM_PATCH_TOKENS = 1 + (32 // 16) ** 2  # class token + 2x2 patches
NUM_PROMPTS = 76


def _run_with_hooks(model):
    """Inputs of every vision layer and outputs of every kept text layer for one forward pass."""
    vision_inputs, text_outputs = {}, {}
    handles = [
        block.register_forward_pre_hook(lambda mod, args, i=i: vision_inputs.__setitem__(i, args[0].detach()))
        for i, block in enumerate(model.method.vit.blocks)
    ] + [
        block.register_forward_hook(lambda mod, args, out, i=i: text_outputs.__setitem__(i, out.detach()))
        for i, block in enumerate(model.method.text.blocks)
    ]
    with torch.no_grad():
        model(torch.rand(2, 3, 32, 32), ["sweep the trash", "comb the hair"])
    for handle in handles:
        handle.remove()
    return vision_inputs, text_outputs


def _fresh_prompts(model, text_output):
    return model.method.prompt_projection(text_output[:, 1:])


@pytest.mark.parametrize("depth", [1, 3])
def test_deep_top_prompts_exactly_the_last_layers_from_matching_text_layers(depth):
    model = AffordanceModule(method="pt_deep", method_kwargs={"depth": depth, "location": "top"}, **TINY)
    vision_inputs, text_outputs = _run_with_hooks(model)
    prompted = [i for i, x in vision_inputs.items() if x.shape[1] == NUM_PROMPTS + NUM_PATCH_TOKENS]
    plain = [i for i, x in vision_inputs.items() if x.shape[1] == NUM_PATCH_TOKENS]
    assert prompted == list(range(4 - depth, 4)) and plain == list(range(4 - depth))
    for i in prompted:  # text layer i feeds vision layer i
        torch.testing.assert_close(vision_inputs[i][:, :NUM_PROMPTS], _fresh_prompts(model, text_outputs[i]))


def test_deep_bottom_replaces_prompts_then_lets_them_travel():
    model = AffordanceModule(method="pt_deep", method_kwargs={"depth": 2, "location": "bottom"}, **TINY)
    assert len(model.method.text.blocks) == 2  # text layers above the last prompted one are not kept
    vision_inputs, text_outputs = _run_with_hooks(model)
    assert all(x.shape[1] == NUM_PROMPTS + NUM_PATCH_TOKENS for x in vision_inputs.values())
    for i in (0, 1):
        torch.testing.assert_close(vision_inputs[i][:, :NUM_PROMPTS], _fresh_prompts(model, text_outputs[i]))
    # layer 3 reads what layer 2 made of the prompts, not fresh prompts
    assert not torch.allclose(vision_inputs[2][:, :NUM_PROMPTS], _fresh_prompts(model, text_outputs[1]))


def test_deep_explicit_layer_list():
    model = AffordanceModule(method="pt_deep", method_kwargs={"location": [2, 4]}, **TINY)
    vision_inputs, text_outputs = _run_with_hooks(model)
    assert [i for i, x in vision_inputs.items() if x.shape[1] > NUM_PATCH_TOKENS] == [1, 2, 3]
    for i in (1, 3):
        torch.testing.assert_close(vision_inputs[i][:, :NUM_PROMPTS], _fresh_prompts(model, text_outputs[i]))
    assert not torch.allclose(vision_inputs[2][:, :NUM_PROMPTS], _fresh_prompts(model, text_outputs[2]))


def test_shallow_prepends_once_and_prompts_travel():
    model = AffordanceModule(method="pt_shallow", **TINY)
    assert len(model.method.text.blocks) == 1  # only text layer 1 computes the prompts
    vision_inputs, text_outputs = _run_with_hooks(model)
    assert all(x.shape[1] == NUM_PROMPTS + NUM_PATCH_TOKENS for x in vision_inputs.values())
    torch.testing.assert_close(vision_inputs[0][:, :NUM_PROMPTS], _fresh_prompts(model, text_outputs[0]))
    # what enters layer 2 is layer 1's output, i.e. the prompts travelled through layer 1
    with torch.no_grad():
        travelled = model.method.vit.blocks[0](vision_inputs[0])
    torch.testing.assert_close(vision_inputs[1], travelled)


def test_shallow_top_inserts_at_the_first_of_the_last_layers():
    model = AffordanceModule(method="pt_shallow", method_kwargs={"depth": 2, "location": "top"}, **TINY)
    vision_inputs, text_outputs = _run_with_hooks(model)
    assert [i for i, x in vision_inputs.items() if x.shape[1] > NUM_PATCH_TOKENS] == [2, 3]
    torch.testing.assert_close(vision_inputs[2][:, :NUM_PROMPTS], _fresh_prompts(model, text_outputs[2]))


@pytest.mark.parametrize(
    "method, kwargs, message",
    [
        ("pt_shallow", {"depth": 2, "location": "bottom"}, "run ending at layer 4"),
        ("pt_deep", {"location": "middle"}, "'bottom', 'top'"),
        ("pt_deep", {"depth": 5}, "between 1 and the 4"),
        ("pt_deep", {"location": [0, 2]}, "within 1..4"),
        ("pt_deep", {"depth": 3, "location": [1, 2]}, "disagrees"),
    ],
)
def test_bad_prompt_layers_are_explained(method, kwargs, message):
    with pytest.raises(ValueError, match=message):
        AffordanceModule(method=method, method_kwargs=kwargs, **TINY)
