"""Flow matching with the linear (rectified) path — Algorithm 1 of the paper.

Training: x0 ~ N(0, I), x1 = a demonstrated action chunk, t ~ p(t) on [0, 1],
x_t = t * x1 + (1 - t) * x0, and the network regresses the constant velocity
v = x1 - x0 at (x_t, t).
Sampling: start from x0 ~ N(0, I) (the same distribution as in training) and integrate
dx/dt = v(x, t) from t = 0 to t = 1 with Euler or midpoint at any step count, or with
an adaptive Dormand-Prince solver (torchdiffeq) that picks its own steps.

`prediction: sample` keeps the path and the ODE but lets the network predict the clean
chunk x1 instead of the velocity (the x0-prediction of diffusion, "sample" in diffusers;
Li & He 2025 argue for it): the loss is the MSE on x1, and the velocity at (x_t, t) is
(x1_hat - x_t) / (1 - t). On the same path, the velocity error is the x1 error / (1 - t),
so the velocity loss weighs the data end of the path more.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from affordflow.registry import SAMPLERS

from .base import Sampler, check_steps, randn, time_column

SOLVERS = ("euler", "midpoint", "dopri5")
TIME_DISTRIBUTIONS = ("uniform", "logit_normal", "beta")
PREDICTIONS = ("velocity", "sample")
# sample prediction divides by the time left, 1 - t; an adaptive solver may ask at t = 1
MIN_TIME_LEFT = 1e-3


@SAMPLERS.register("flow")
class FlowMatching(Sampler):
    """Flow matching on the linear path (the network sees tau = t, see base.py).

    Args:
        num_inference_steps: Euler/midpoint steps per sample (the paper's 1 to 16).
        solver: euler | midpoint (fixed steps) | dopri5 (adaptive Dormand-Prince, torchdiffeq;
            picks its own steps, so num_inference_steps does not apply).
        time_distribution: where training times t are drawn: uniform | logit_normal | beta.
        logit_normal_mean, logit_normal_std: t = sigmoid(N(mean, std)) for logit_normal.
        beta_alpha, beta_beta: t ~ Beta(alpha, beta) for beta (alpha > beta favours t near 1, the data end).
        rtol, atol: dopri5 tolerances.
        prediction: what the network outputs: velocity (x1 - x0, Algorithm 1 of the paper) |
            sample (the clean chunk x1; the velocity is derived from it).
    """

    def __init__(
        self,
        num_inference_steps: int = 16,
        solver: str = "euler",
        time_distribution: str = "uniform",
        logit_normal_mean: float = 0.0,
        logit_normal_std: float = 1.0,
        beta_alpha: float = 1.5,
        beta_beta: float = 1.0,
        rtol: float = 1e-4,
        atol: float = 1e-4,
        prediction: str = "velocity",
    ):
        super().__init__()
        if prediction not in PREDICTIONS:
            raise ValueError(f"flow: unknown prediction {prediction!r}; choose one of {PREDICTIONS}")
        self.prediction = prediction
        if solver not in SOLVERS:
            raise ValueError(f"flow: unknown solver {solver!r}; choose one of {SOLVERS}")
        if time_distribution not in TIME_DISTRIBUTIONS:
            raise ValueError(f"flow: unknown time_distribution {time_distribution!r}; choose one of {TIME_DISTRIBUTIONS}")
        self.num_inference_steps = check_steps(num_inference_steps, "flow")
        self.solver = solver
        self.time_distribution = time_distribution
        self.logit_normal = (logit_normal_mean, logit_normal_std)
        self.beta = (beta_alpha, beta_beta)
        self.rtol, self.atol = rtol, atol
        self.adaptive = solver == "dopri5"
        self.last_nfe = 0  # network evaluations of the last sample() call

    def sample_time(self, batch: int, like: torch.Tensor) -> torch.Tensor:
        if self.time_distribution == "uniform":
            return torch.rand(batch, device=like.device, dtype=like.dtype)
        if self.time_distribution == "logit_normal":
            mean, std = self.logit_normal
            return torch.sigmoid(torch.randn(batch, device=like.device, dtype=like.dtype) * std + mean)
        alpha, beta = self.beta
        dist = torch.distributions.Beta(torch.tensor(alpha), torch.tensor(beta))
        return dist.sample((batch,)).to(device=like.device, dtype=like.dtype)

    def loss(self, network: nn.Module, target: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        return self.pair_loss(network, torch.randn_like(target), target, cond)

    def pair_loss(self, network: nn.Module, x0: torch.Tensor, x1: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Velocity regression on the straight line from noise `x0` to sample `x1`. `loss`
        pairs fresh noise with the data; reflow pairs noise with what a teacher made of it."""
        t = self.sample_time(x1.shape[0], x1)
        t_ = time_column(t, x1)
        x_t = t_ * x1 + (1.0 - t_) * x0
        goal = x1 if self.prediction == "sample" else x1 - x0
        return F.mse_loss(network(x_t, t, cond), goal)

    @torch.no_grad()
    def sample(self, network, shape, cond, num_steps=None, generator=None):
        return self.integrate(network, randn(shape, cond, generator), cond, num_steps)

    @torch.no_grad()
    def integrate(self, network, x: torch.Tensor, cond: torch.Tensor, num_steps: int | None = None) -> torch.Tensor:
        """Solve the flow ODE from t = 0 (noise `x`) to t = 1 with the sampler's solver."""
        steps = None if self.adaptive and num_steps is None else self.steps(num_steps, "flow")
        batch = x.shape[0]

        def velocity(t: float | torch.Tensor, x: torch.Tensor) -> torch.Tensor:
            self.last_nfe += 1
            output = network(x, torch.full((batch,), float(t), device=x.device, dtype=x.dtype), cond)
            if self.prediction == "sample":  # the straight line from x to the predicted chunk
                return (output - x) / max(1.0 - float(t), MIN_TIME_LEFT)
            return output

        self.last_nfe = 0
        if self.solver == "dopri5":
            from torchdiffeq import odeint

            times = torch.tensor([0.0, 1.0], device=x.device, dtype=x.dtype)
            return odeint(velocity, x, times, method="dopri5", rtol=self.rtol, atol=self.atol)[-1]

        dt = 1.0 / steps
        for i in range(steps):
            t = i * dt
            if self.solver == "euler":
                x = x + dt * velocity(t, x)
            else:  # midpoint: evaluate the velocity half a step ahead
                x_mid = x + 0.5 * dt * velocity(t, x)
                x = x + dt * velocity(t + 0.5 * dt, x_mid)
        return x
