"""Compiled inference (`Policy(inference_compile=...)`): the networks and encoders trace as
one graph, a compiled chunk is the eager one up to rounding, follows in-place weight
updates (EMA), and bad settings fail at construction with the allowed values."""

import pytest
import torch
from torch._dynamo.utils import counters

from affordflow.policies import Policy
from affordflow.registry import NETWORKS, OBS_ENCODERS

# inductor fuses and reorders fp32 arithmetic: differences of a few ulps through the network
COMPILED_ATOL = 1e-5


@pytest.mark.parametrize("name", NETWORKS.names())
def test_networks_trace_without_graph_breaks(name):
    # unet1d's Conv1d picks a CPU kernel by measuring; under a trace it must not read its
    # choice table or the environment, or every layer would break the graph
    torch.manual_seed(0)
    net = NETWORKS.build(name, NETWORKS.get(name).SMALL_OPTIONS, input_dim=2, global_cond_dim=6, horizon=16).eval()
    explanation = torch._dynamo.explain(net)(torch.randn(1, 16, 2), torch.rand(1), torch.randn(1, 6))
    assert explanation.graph_break_count == 0, explanation.break_reasons
    assert explanation.graph_count == 1


@pytest.mark.parametrize("name", OBS_ENCODERS.names())
def test_obs_encoders_trace_without_graph_breaks(name):
    torch.manual_seed(0)
    shapes = {"agent_pos": (2,)} if name == "lowdim" else {"image": (3, 40, 40), "agent_pos": (2,)}
    encoder = OBS_ENCODERS.build(name, OBS_ENCODERS.get(name).SMALL_OPTIONS, shapes=shapes, n_obs_steps=2).eval()
    obs = {key: torch.rand(1, 2, *shape) for key, shape in shapes.items()}
    explanation = torch._dynamo.explain(encoder)(obs)
    assert explanation.graph_break_count == 0, explanation.break_reasons


def small_policy(**kwargs) -> Policy:
    torch.manual_seed(0)
    policy = Policy(shapes={"agent_pos": [2]}, action_dim=2, horizon=16, n_action_steps=8,
                    network_kwargs=NETWORKS.get("unet1d").SMALL_OPTIONS, **kwargs)
    policy.normalizer.fit({"agent_pos": torch.randn(50, 2), "action": torch.randn(50, 2)})
    return policy


def test_compiled_chunk_matches_eager_and_follows_ema_updates():
    policy = small_policy(inference_compile="default")
    eager = small_policy(inference_compile="off", inference_precision="fp32")
    obs = {"agent_pos": torch.randn(3, 2, 2)}

    def chunks(seed: int = 1):
        return [p.predict_chunk(obs, num_steps=4, generator=torch.Generator().manual_seed(seed))
                for p in (policy, eager)]

    compiled, reference = chunks()
    torch.testing.assert_close(compiled, reference, rtol=0, atol=COMPILED_ATOL)
    assert len(policy._compiled_modules) == 2  # the EMA model's encoder and network
    compiled_frames = counters["frames"]["ok"]
    again, _ = chunks()
    assert counters["frames"]["ok"] == compiled_frames  # the same shapes: no new compilation
    torch.testing.assert_close(again, compiled, rtol=0, atol=0)

    # an EMA update changes the averaged weights in place: the compiled network must see them
    for p in (policy, eager):
        with torch.no_grad():
            for parameter in p.model.parameters():
                parameter.add_(0.05)
        p.ema.update(p.model, 10)
    compiled, reference = chunks()
    torch.testing.assert_close(compiled, reference, rtol=0, atol=COMPILED_ATOL)
    assert (compiled - again).abs().max() > 1e-3
    assert not any("_orig_mod" in key or "compiled" in key for key in policy.state_dict())


def test_bad_compile_settings_fail_at_construction():
    with pytest.raises(ValueError, match="inference_compile must be one of .*reduce-overhead"):
        small_policy(inference_compile="fast")
    with pytest.raises(ValueError, match="inference_precision=fp32"):
        small_policy(inference_compile="default", inference_precision="bf16")
    policy = small_policy(inference_compile="default")
    policy.inference_precision = "int8"  # set after construction: refused at the call
    with pytest.raises(ValueError, match="inference_precision=fp32"):
        policy.predict_chunk({"agent_pos": torch.randn(1, 2, 2)})
    # set_inference_options checks as the constructor does, and a refused call changes nothing
    policy = small_policy(inference_precision="bf16")
    with pytest.raises(ValueError, match="inference_precision=fp32"):
        policy.set_inference_options(compile="reduce-overhead")
    assert (policy.inference_precision, policy.inference_compile) == ("bf16", "off")
    with pytest.raises(ValueError, match="inference_precision must be one of"):
        policy.set_inference_options(precision="fp16")
    policy.set_inference_options(precision="fp32", compile="reduce-overhead")
    assert (policy.inference_precision, policy.inference_compile) == ("fp32", "reduce-overhead")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA graphs need a GPU")
def test_cuda_graph_chunks_match_eager_and_are_not_overwritten():
    policy = small_policy(inference_compile="reduce-overhead").cuda()
    eager = small_policy(inference_compile="off").cuda()
    obs = {"agent_pos": torch.randn(2, 2, 2, device="cuda")}

    def chunk(p: Policy, seed: int) -> torch.Tensor:
        return p.predict_chunk(obs, num_steps=4, generator=torch.Generator().manual_seed(seed))

    with torch.backends.cudnn.flags(enabled=True, allow_tf32=False):  # fp32 convolutions on both sides
        first = chunk(policy, 1)
        second = chunk(policy, 2)  # replays the same graphs: the first chunk must survive it
        for _ in range(3):
            chunk(policy, 3)
        torch.testing.assert_close(first, chunk(eager, 1), rtol=0, atol=1e-4)
        torch.testing.assert_close(second, chunk(eager, 2), rtol=0, atol=1e-4)
        torch.testing.assert_close(first, chunk(policy, 1), rtol=0, atol=0)
