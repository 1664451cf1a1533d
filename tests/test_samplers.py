"""Sampler-specific checks (the contract every sampler keeps is in test_contract_samplers.py):
flow's solvers integrate a known field; flow keeps both modes of a bimodal action
distribution where regression averages them; few-step diffusion timestep spacing; the
time convention; adaptive solvers refuse a step count."""

import pytest
import torch

from affordflow.registry import NETWORKS, SAMPLERS

HORIZON, ACTION_DIM, COND_DIM = 8, 2, 4


def tiny_unet():
    return NETWORKS.build("unet1d", {"down_dims": [16, 32], "time_embed_dim": 16},
                          input_dim=ACTION_DIM, global_cond_dim=COND_DIM, horizon=HORIZON)


def toy_batch(n: int, generator: torch.Generator):
    # the condition decides the target chunk: a ramp whose slope is cond[:, 0]
    cond = torch.randn(n, COND_DIM, generator=generator)
    ramp = torch.linspace(-1, 1, HORIZON)
    target = (cond[:, :1, None] * ramp[None, :, None]).expand(n, HORIZON, ACTION_DIM).clamp(-1, 1)
    return target.contiguous(), cond


@pytest.mark.parametrize("solver", ["euler", "midpoint", "dopri5"])
def test_flow_solvers_integrate_a_known_field(solver):
    # v(x, t) = 1 everywhere: every solver must move x by exactly 1 from t=0 to t=1
    class Constant(torch.nn.Module):
        def forward(self, x, t, cond):
            return torch.ones_like(x)

    sampler = SAMPLERS.build("flow", {"solver": solver, "num_inference_steps": 3})
    generator = torch.Generator().manual_seed(1)
    x = sampler.sample(Constant(), (2, HORIZON, ACTION_DIM), torch.zeros(2, COND_DIM), generator=generator)
    start = torch.randn((2, HORIZON, ACTION_DIM), generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(x, start + 1.0, atol=1e-4, rtol=0)
    assert sampler.last_nfe >= (3 if solver == "euler" else 2)


@pytest.mark.parametrize("steps", [1, 3, 16])
def test_flow_sample_prediction_walks_straight_to_the_predicted_chunk(steps):
    # a network that always predicts the chunk c: every Euler step heads for c and the last lands on it
    target = torch.linspace(-1, 1, HORIZON)[None, :, None].expand(2, HORIZON, ACTION_DIM)

    class Predicts(torch.nn.Module):
        def forward(self, x, t, cond):
            return target.clone()

    sampler = SAMPLERS.build("flow", {"prediction": "sample", "num_inference_steps": steps})
    x = sampler.sample(Predicts(), (2, HORIZON, ACTION_DIM), torch.zeros(2, COND_DIM))
    torch.testing.assert_close(x, target, atol=1e-5, rtol=0)


def test_flow_sample_prediction_regresses_the_clean_chunk():
    # the loss compares the network's output with x1 itself: a network that outputs x1 has loss 0
    target = torch.randn(4, HORIZON, ACTION_DIM)

    class Oracle(torch.nn.Module):
        def forward(self, x, t, cond):
            return target

    assert SAMPLERS.build("flow", {"prediction": "sample"}).loss(Oracle(), target, torch.zeros(4, COND_DIM)) == 0


def test_unknown_solver_is_a_clear_error():
    with pytest.raises(ValueError, match="choose one of"):
        SAMPLERS.build("flow", {"solver": "rk45"})
    with pytest.raises(ValueError, match="unknown prediction"):
        SAMPLERS.build("flow", {"prediction": "epsilon"})


def train_bimodal(name: str, steps: int = 300, kwargs: dict | None = None):
    """Constant condition; half the demonstrations go up (+0.8), half go down (-0.8)."""
    torch.manual_seed(0)
    sampler = SAMPLERS.build(name, kwargs or {})
    network = tiny_unet()
    optimizer = torch.optim.Adam(network.parameters(), lr=3e-3)
    cond = torch.zeros(64, COND_DIM)
    for _ in range(steps):
        sign = torch.randint(0, 2, (64, 1, 1)).float() * 2 - 1
        target = (0.8 * sign).expand(64, HORIZON, ACTION_DIM).contiguous()
        loss = sampler.loss(network, target, cond)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    samples = sampler.sample(network, (200, HORIZON, ACTION_DIM), torch.zeros(200, COND_DIM),
                             num_steps=8 if sampler.generative else None, generator=torch.Generator().manual_seed(0))
    return samples.mean(dim=(1, 2))


@pytest.mark.parametrize("prediction", ["velocity", "sample"])
def test_flow_reproduces_both_modes(prediction):
    flow_means = train_bimodal("flow", kwargs={"prediction": prediction})
    up, down = (flow_means > 0.5).float().mean(), (flow_means < -0.5).float().mean()
    assert up > 0.25 and down > 0.25, f"flow lost a mode: {up:.2f} up, {down:.2f} down"
    assert (flow_means.abs() < 0.3).float().mean() < 0.15, "flow samples sit between the modes"


def test_regression_averages_the_two_modes():
    regression_means = train_bimodal("regression")
    assert regression_means.abs().max() < 0.2, "regression should predict the average of the two modes"


@pytest.mark.parametrize("name", ["ddpm", "ddim"])
def test_trailing_spacing_starts_at_the_noisiest_timestep(name):
    # "leading" would evaluate 1-step sampling at k = 0 (clean data) on pure noise
    sampler = SAMPLERS.build(name, {"num_inference_steps": 1})
    sampler.scheduler.set_timesteps(1)
    assert sampler.scheduler.timesteps.tolist() == [99]
    leading = SAMPLERS.build(name, {"timestep_spacing": "leading"})
    leading.scheduler.set_timesteps(1)
    assert leading.scheduler.timesteps.tolist() == [0]
    with pytest.raises(ValueError, match="choose one of"):
        SAMPLERS.build(name, {"timestep_spacing": "middle"})


class RecordTime(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.seen = []

    def forward(self, x, tau, cond):
        self.seen.append(torch.as_tensor(tau).float().mean().item())
        return torch.zeros_like(x)


@pytest.mark.parametrize("name,kwargs", [("flow", {"num_inference_steps": 4}), ("ddim", {"num_inference_steps": 4}),
                                         ("ddpm", {"num_inference_steps": 4}), ("score", {"solver": "euler", "num_inference_steps": 4})])
def test_one_time_convention_noise_at_zero_data_at_one(name, kwargs):
    # every sampler walks the network's clock from the noise end (tau near 0) to the data end
    network = RecordTime()
    SAMPLERS.build(name, kwargs).sample(network, (2, HORIZON, ACTION_DIM), torch.zeros(2, COND_DIM))
    assert network.seen[0] < 0.05 and network.seen[-1] > 0.7, network.seen
    assert all(a <= b + 1e-6 for a, b in zip(network.seen, network.seen[1:])), network.seen


@pytest.mark.parametrize("name", ["flow", "score"])
def test_adaptive_solver_refuses_a_step_count(name):
    sampler = SAMPLERS.build(name, {"solver": "dopri5"})
    with pytest.raises(ValueError, match="adaptive"):
        sampler.sample(RecordTime(), (2, HORIZON, ACTION_DIM), torch.zeros(2, COND_DIM), num_steps=4)


def test_cpu_generator_seeds_noise_for_any_device():
    from affordflow.policies.samplers.base import randn

    like = torch.zeros(1, dtype=torch.float64)
    a = randn((3, 2), like, torch.Generator().manual_seed(0))
    assert a.dtype == torch.float64
    torch.testing.assert_close(a, torch.randn((3, 2), generator=torch.Generator().manual_seed(0)).double())
