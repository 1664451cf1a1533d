"""bf16-weight inference copies: each layer and every registered network stays within the
stated tolerance of fp32, and a cached copy follows every change of the source weights."""

import pytest
import torch
from torch import nn

from affordflow.nn.lowp import Bf16Conv1d, Bf16Linear, InferenceCopy, bf16_inference_copy, convert_layers
from affordflow.policies import Policy
from affordflow.registry import NETWORKS

# bf16 keeps 8 significant bits: ~0.4% relative error per rounding, a few % through a network
LAYER_RTOL, NETWORK_RTOL = 0.02, 0.05


def relative_error(out: torch.Tensor, ref: torch.Tensor) -> float:
    return float((out - ref).abs().max() / ref.abs().max())


@pytest.mark.parametrize("layer", [
    nn.Conv1d(8, 6, 5, padding=2), nn.Conv1d(8, 8, 3, stride=2, padding=1), nn.Conv1d(8, 4, 1),
    nn.ConvTranspose1d(8, 8, 4, stride=2, padding=1), nn.Linear(8, 5),
], ids=lambda layer: str(layer))
def test_layers_match_fp32(layer):
    torch.manual_seed(0)
    x = torch.randn(3, 5, 8) if isinstance(layer, nn.Linear) else torch.randn(3, 8, 12)
    converted = convert_layers(layer, Bf16Linear, Bf16Conv1d)  # the layer's own kind of converted layer
    assert isinstance(converted, Bf16Linear if isinstance(layer, nn.Linear) else Bf16Conv1d)
    with torch.no_grad():
        ref, out = layer(x), converted(x)
    assert out.shape == ref.shape and out.dtype == torch.float32
    assert relative_error(out, ref) < LAYER_RTOL


@pytest.mark.parametrize("split", [False, True])
@pytest.mark.parametrize("name", NETWORKS.names())
def test_every_network_matches_fp32(name, split):
    torch.manual_seed(0)
    net = NETWORKS.build(name, NETWORKS.get(name).SMALL_OPTIONS, input_dim=3, global_cond_dim=10, horizon=16).eval()
    fast = bf16_inference_copy(net, split=split)
    x, t, cond = torch.randn(2, 16, 3), torch.rand(2), torch.randn(2, 10)
    with torch.no_grad():
        assert relative_error(fast(x, t, cond), net(x, t, cond)) < NETWORK_RTOL
    # the source network keeps its fp32 weights
    assert all(p.dtype == torch.float32 for p in net.parameters())


def test_cached_copy_follows_weight_changes():
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(4, 8), nn.Mish(), nn.Linear(8, 2)).eval()
    cache, x = InferenceCopy(), torch.randn(5, 4)
    first = cache.get(net)
    assert cache.get(net) is first  # unchanged weights: the same copy
    with torch.no_grad():
        net[0].weight.mul_(2.0)  # an in-place update, as an EMA lerp or an optimizer step
    second = cache.get(net)
    assert second is not first
    torch.testing.assert_close(second(x), net(x), rtol=LAYER_RTOL, atol=LAYER_RTOL)
    net.load_state_dict({k: torch.zeros_like(v) for k, v in net.state_dict().items()})
    assert cache.get(net)(x).abs().max() == 0


def test_policy_bf16_inference_matches_fp32_and_is_not_saved():
    torch.manual_seed(0)
    policy = Policy(shapes={"state": [3]}, action_dim=2, horizon=8, n_action_steps=4,
                    network_kwargs=NETWORKS.get("unet1d").SMALL_OPTIONS, inference_precision="bf16")
    policy.normalizer.fit({"state": torch.randn(50, 3), "action": torch.randn(50, 2)})
    obs = {"state": torch.randn(4, 2, 3)}
    fast = policy.predict_chunk(obs, generator=torch.Generator().manual_seed(1))
    policy.inference_precision = "fp32"
    ref = policy.predict_chunk(obs, generator=torch.Generator().manual_seed(1))
    assert relative_error(fast, ref) < NETWORK_RTOL
    assert not any("inference" in key for key in policy.state_dict())
    # an EMA update (foreach lerp) invalidates the cached bf16 copy
    policy.inference_precision = "bf16"
    before = policy._inference_model()
    assert policy._inference_model() is before
    with torch.no_grad():
        for p in policy.model.parameters():
            p.add_(0.1)
    policy.ema.update(policy.model, 2)
    assert policy._inference_model() is not before
    with pytest.raises(ValueError, match="inference_precision"):
        Policy(shapes={"state": [3]}, action_dim=2, inference_precision="int4")


def test_auto_precision_is_bf16_only_for_flow_with_bf16_kernels():
    from affordflow.nn.lowp import cpu_has_bf16_kernels

    options = NETWORKS.get("unet1d").SMALL_OPTIONS
    flow = Policy(shapes={"state": [3]}, action_dim=2, horizon=8, n_action_steps=4, network_kwargs=options)
    ddim = Policy(shapes={"state": [3]}, action_dim=2, horizon=8, n_action_steps=4, network_kwargs=options,
                  sampler="ddim", sampler_kwargs={})
    assert ddim._inference_model() is ddim._eval_model()  # diffusion samplers amplify bf16 error
    assert (flow._inference_model() is not flow._eval_model()) == cpu_has_bf16_kernels()
