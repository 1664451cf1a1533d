"""Every sampler: finite, decreasing loss on a toy problem; right sample shapes; flow
reproduces both modes of a bimodal action distribution where regression averages them."""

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


@pytest.mark.parametrize("name", ["flow", "ddpm", "ddim", "score", "regression"])
def test_loss_finite_and_decreasing(name):
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(0)
    sampler = SAMPLERS.build(name, {})
    network = tiny_unet()
    optimizer = torch.optim.Adam(network.parameters(), lr=3e-3)
    losses = []
    for _ in range(80):
        target, cond = toy_batch(32, generator)
        loss = sampler.loss(network, target, cond)
        assert torch.isfinite(loss)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    first, last = sum(losses[:20]) / 20, sum(losses[-20:]) / 20
    assert last < 0.7 * first, f"{name}: loss did not decrease ({first:.3f} -> {last:.3f})"


@pytest.mark.parametrize("name,steps", [("flow", 1), ("flow", 4), ("ddpm", 16), ("ddim", 1), ("ddim", 8),
                                        ("score", None), ("regression", None)])
def test_sample_shape(name, steps):
    sampler = SAMPLERS.build(name, {})
    cond = torch.randn(3, COND_DIM)
    sample = sampler.sample(tiny_unet(), (3, HORIZON, ACTION_DIM), cond, num_steps=steps)
    assert sample.shape == (3, HORIZON, ACTION_DIM)
    assert torch.isfinite(sample).all()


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


def test_unknown_solver_is_a_clear_error():
    with pytest.raises(ValueError, match="choose one of"):
        SAMPLERS.build("flow", {"solver": "rk45"})


def train_bimodal(name: str, steps: int = 300):
    """Constant condition; half the demonstrations go up (+0.8), half go down (-0.8)."""
    torch.manual_seed(0)
    sampler = SAMPLERS.build(name, {})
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
                             num_steps=8, generator=torch.Generator().manual_seed(0))
    return samples.mean(dim=(1, 2))


def test_flow_reproduces_both_modes_regression_averages():
    flow_means = train_bimodal("flow")
    up, down = (flow_means > 0.5).float().mean(), (flow_means < -0.5).float().mean()
    assert up > 0.25 and down > 0.25, f"flow lost a mode: {up:.2f} up, {down:.2f} down"
    assert (flow_means.abs() < 0.3).float().mean() < 0.15, "flow samples sit between the modes"

    regression_means = train_bimodal("regression")
    assert regression_means.abs().max() < 0.2, "regression should predict the average of the two modes"
