"""int8-weight inference copies: layers and networks stay near fp32, small layers stay fp32,
the source module is untouched, and the policy picks the copy only where it was measured."""

import pytest
import torch
from torch import nn

import affordflow.nn.int8 as int8
from affordflow.nn.int8 import Int8Conv1d, Int8Linear, cpu_has_int8_kernels, has_int8_layers, int8_inference_copy
from affordflow.nn.lowp import bf16_inference_copy, convert_layers
from affordflow.policies import Policy
from affordflow.registry import NETWORKS

pytestmark = pytest.mark.skipif(not cpu_has_int8_kernels(), reason="torch's x86 int8 kernels are not in this build")

# 8-bit weights per channel and 7-bit activations per call: ~1% per layer; a tiny network with
# every layer quantized (the first and last included, which the real copy keeps in fp32:
# MIN_WEIGHTS) drifts up to ~9%, a wrongly converted layer would be off by ~100%
LAYER_RTOL, NETWORK_RTOL = 0.03, 0.15


def relative_error(out: torch.Tensor, ref: torch.Tensor) -> float:
    return float((out - ref).abs().max() / ref.abs().max())


@pytest.mark.parametrize("layer", [
    nn.Conv1d(16, 12, 5, padding=2), nn.Conv1d(16, 16, 3, stride=2, padding=1), nn.Conv1d(16, 8, 1),
    nn.ConvTranspose1d(16, 16, 4, stride=2, padding=1), nn.Linear(16, 10),
], ids=lambda layer: str(layer))
def test_layers_match_fp32(layer):
    torch.manual_seed(0)
    x = torch.randn(3, 5, 16) if isinstance(layer, nn.Linear) else torch.randn(3, 16, 12)
    converted = convert_layers(layer, Int8Linear, Int8Conv1d)  # the layer's own kind of converted layer
    assert isinstance(converted, Int8Linear if isinstance(layer, nn.Linear) else Int8Conv1d)
    with torch.no_grad():
        ref, out = layer(x), converted(x)
    assert out.shape == ref.shape and out.dtype == torch.float32
    assert 0 < relative_error(out, ref) < LAYER_RTOL  # quantized, and close


@pytest.mark.parametrize("name", NETWORKS.names())
def test_every_network_matches_fp32_with_every_layer_quantized(name):
    torch.manual_seed(0)
    net = NETWORKS.build(name, NETWORKS.get(name).SMALL_OPTIONS, input_dim=3, global_cond_dim=10, horizon=16).eval()
    fast = int8_inference_copy(net, min_weights=0)
    x, t, cond = torch.randn(2, 16, 3), torch.rand(2), torch.randn(2, 10)
    with torch.no_grad():
        assert relative_error(fast(x, t, cond), net(x, t, cond)) < NETWORK_RTOL


def test_small_layers_stay_fp32():
    net = nn.Sequential(nn.Linear(4, 300), nn.Mish(), nn.Linear(300, 300), nn.Linear(300, 2))
    copy = int8_inference_copy(net, min_weights=300 * 300)
    assert [type(m) for m in copy] == [nn.Linear, nn.Mish, Int8Linear, nn.Linear]
    assert has_int8_layers(net, 300 * 300) and not has_int8_layers(net, 300 * 300 + 1)


@pytest.mark.parametrize("make_copy", [bf16_inference_copy, lambda net: int8_inference_copy(net, min_weights=0)],
                         ids=["bf16", "int8"])
def test_source_module_is_untouched(make_copy):
    """The copy shares the source's small tensors; building it and switching it to eval mode
    leaves the source's train mode and requires_grad as they were (a policy without EMA
    trains the very module its rollouts copy)."""
    net = nn.Sequential(nn.Linear(4, 8), nn.GroupNorm(2, 8), nn.Mish(), nn.Linear(8, 2)).train()
    make_copy(net)
    assert net.training and all(m.training for m in net)
    assert all(p.requires_grad for p in net.parameters())


def policy(sampler: str, down_dims: list[int], precision: str = "auto") -> Policy:
    torch.manual_seed(0)
    p = Policy(shapes={"state": [3]}, action_dim=2, horizon=8, n_action_steps=4, sampler=sampler,
               sampler_kwargs={} if sampler != "flow" else None, inference_precision=precision,
               network_kwargs={"down_dims": down_dims, "n_groups": 4, "kernel_size": 3, "time_embed_dim": 16})
    p.normalizer.fit({"state": torch.randn(50, 3), "action": torch.randn(50, 2)})
    return p.eval()


def test_policy_int8_inference_matches_fp32_and_follows_weight_changes(monkeypatch):
    monkeypatch.setattr(int8, "MIN_WEIGHTS", 16 * 32 * 3)  # the small U-Net's 32-channel layers
    flow = policy("flow", [16, 32], precision="int8")
    obs = {"state": torch.randn(4, 2, 3)}
    fast = flow.predict_chunk(obs, generator=torch.Generator().manual_seed(1))
    copy = flow._inference_model()
    assert any(isinstance(m, (Int8Linear, Int8Conv1d)) for m in copy.modules())
    flow.inference_precision = "fp32"
    ref = flow.predict_chunk(obs, generator=torch.Generator().manual_seed(1))
    assert 0 < relative_error(fast, ref) < NETWORK_RTOL
    assert not any("int8" in key for key in flow.state_dict())
    flow.inference_precision = "int8"
    with torch.no_grad():
        for p in flow.model.parameters():
            p.add_(0.1)
    flow.ema.update(flow.model, 2)  # the EMA weights change: a new copy
    assert flow._inference_model() is not copy


def test_auto_precision_picks_int8_for_batch_1_flow_with_large_layers_without_amx(monkeypatch):
    import affordflow.policies.policy as policy_module

    monkeypatch.setattr(policy_module, "cpu_has_bf16_kernels", lambda: False)
    monkeypatch.setattr(int8, "MIN_WEIGHTS", 16 * 32 * 3)
    large, ddim = policy("flow", [16, 32]), policy("ddim", [16, 32])
    small = policy("flow", [8, 8])  # no layer reaches MIN_WEIGHTS: nothing to gain
    assert any(isinstance(m, Int8Conv1d) for m in large._inference_model(batch=1).modules())
    assert large._inference_model(batch=10) is large._eval_model()  # one activation scale for 10 items: past tolerance
    assert ddim._inference_model(batch=1) is ddim._eval_model()  # diffusion samplers amplify the error
    assert small._inference_model(batch=1) is small._eval_model()
    # predict_chunk passes its batch size
    used = []
    original = large._inference_model
    monkeypatch.setattr(large, "_inference_model", lambda batch=None: used.append(batch) or original(batch))
    for batch in (1, 3):
        large.predict_chunk({"state": torch.randn(batch, 2, 3)})
    assert used == [1, 3]
