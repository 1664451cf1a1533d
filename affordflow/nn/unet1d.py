"""ConditionalUnet1D: the temporal-convolution noise / velocity network of Diffusion Policy.

A 1-D U-Net over the action horizon. Every residual block is modulated by FiLM: the
condition (time embedding ++ global observation feature) predicts a per-channel scale
and bias that are applied after the block's first convolution.

Horizons: the down path halves the time axis once per entry of `down_dims` except the
last (stride-2 conv), and the up path doubles it again (stride-2 transposed conv), so the
horizon must be a multiple of 2 ** (len(down_dims) - 1). With the default three
`down_dims` that is any multiple of 4 (8, 12, 16, 32, 64, ...); with two `down_dims` any
even horizon; with one `down_dims` any horizon.
"""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from affordflow.nn import conv_kernel
from affordflow.nn.embeddings import TimestepEmbedding, broadcast_timestep
from affordflow.nn.im2col import im2col
from affordflow.registry import NETWORKS


class Conv1d(nn.Conv1d):
    """nn.Conv1d (same parameters and state_dict) that on CPU runs either torch's direct
    convolution or im2col + one matrix multiply, whichever was measured faster for the
    input's shape on this machine (affordflow/nn/conv_kernel.py).

    torch's direct CPU convolution is slow for the short, wide inputs of an action U-Net
    on some CPUs and fast on others: on a 2-core AMD EPYC with AVX2 the matrix multiply
    was 1.05-3.0x faster in training from 128 channels and 1.4-2.4x at batch 1 up to 8
    steps; on a 2-core AMD EPYC with AVX-512 the direct kernel won every training shape
    (benchmarks/conv_kernels.py, docs/performance.md). The matrix multiply is also what
    bf16 autocast runs on AMX, where oneDNN's direct bf16 convolution gains little.
    Grouped, dilated and non-zero-padded layers and other devices use torch's convolution.
    """

    def _direct(self, x: torch.Tensor) -> bool:
        if x.device.type != "cpu" or x.ndim != 3 or self.groups != 1 or self.dilation != (1,):
            return True
        if self.padding_mode != "zeros" or isinstance(self.padding, str):
            return True
        return not conv_kernel.use_matmul(self, x, self._direct_kernel, self._matmul_kernel)

    def _direct_kernel(self, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
        return F.conv1d(x, weight, bias, self.stride, self.padding)

    def _matmul_kernel(self, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
        (kernel,), (stride,), (padding,) = self.kernel_size, self.stride, self.padding
        y = F.linear(im2col(x, kernel, stride, padding), weight.reshape(self.out_channels, -1), bias)
        # (B, T', C_out) -> (B, C_out, T'), copied: a strided output slows the elementwise
        # ops after it (GroupNorm, FiLM, the skip sum) and their backward
        return y.view(x.shape[0], -1, self.out_channels).transpose(1, 2).contiguous()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self._direct(x):
            return super().forward(x)
        return self._matmul_kernel(x, self.weight, self.bias)


class Conv1dBlock(nn.Module):
    """(B, C_in, T) -> (B, C_out, T): Conv1d -> GroupNorm -> Mish."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, n_groups: int):
        super().__init__()
        self.block = nn.Sequential(
            Conv1d(in_channels, out_channels, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, out_channels),
            nn.Mish(),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block(x)


class FiLMResidualBlock(nn.Module):
    """Two Conv1dBlocks with FiLM (scale, bias from `cond`) between them, plus a skip path.

    x: (B, C_in, T), cond: (B, cond_dim) -> (B, C_out, T).
    """

    def __init__(self, in_channels: int, out_channels: int, cond_dim: int, kernel_size: int, n_groups: int):
        super().__init__()
        self.out_channels = out_channels
        self.conv1 = Conv1dBlock(in_channels, out_channels, kernel_size, n_groups)
        self.conv2 = Conv1dBlock(out_channels, out_channels, kernel_size, n_groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * out_channels))
        # 1x1 conv so the skip path matches the channel count
        self.skip = Conv1d(in_channels, out_channels, 1) if in_channels != out_channels else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        h = self.conv1(x)
        scale, bias = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        h = scale * h + bias
        h = self.conv2(h)
        return h + self.skip(x)


@NETWORKS.register("unet1d")
class ConditionalUnet1D(nn.Module):
    """net(sample (B, T, Da), timestep tau (B,) in [0, 1], global_cond (B, C)) -> (B, T, Da).

    tau follows the samplers' one time convention (policies/samplers/base.py): 0 = noise, 1 = data.

    Args:
        input_dim: action dimension Da (filled by code).
        global_cond_dim: size C of the observation feature (filled by code); 0 means
            unconditional, then `global_cond` may be None.
        horizon: number of action steps T (filled by code); must be a multiple of
            2 ** (len(down_dims) - 1).
        down_dims: channel widths of the U-Net levels, from the top.
        kernel_size: temporal convolution kernel (odd).
        n_groups: GroupNorm groups; must divide every entry of down_dims.
        time_embed_dim: width of the timestep embedding.
    """

    #: options of a small, fast instance (tests and smoke runs)
    SMALL_OPTIONS = {"down_dims": [16, 32], "n_groups": 4, "kernel_size": 3, "time_embed_dim": 16}

    def __init__(
        self,
        input_dim: int,
        global_cond_dim: int,
        horizon: int,
        down_dims: Sequence[int] = (256, 512, 1024),
        kernel_size: int = 5,
        n_groups: int = 8,
        time_embed_dim: int = 128,
    ):
        super().__init__()
        down_dims = [int(d) for d in down_dims]
        if not down_dims:
            raise ValueError("unet1d down_dims must list at least one channel width, e.g. [256, 512, 1024]")
        bad = [d for d in down_dims if d % n_groups != 0]
        if bad:
            raise ValueError(f"unet1d n_groups={n_groups} must divide every entry of down_dims; {bad} are not divisible")
        if kernel_size % 2 != 1:
            raise ValueError(f"unet1d kernel_size must be odd so the horizon length is kept, got {kernel_size}")
        self.input_dim = input_dim
        self.global_cond_dim = global_cond_dim
        self.horizon = horizon
        self.num_levels = len(down_dims)
        self.length_multiple = 2 ** (self.num_levels - 1)
        self._check_horizon(horizon)

        self.time_embedding = TimestepEmbedding(time_embed_dim)
        cond_dim = time_embed_dim + global_cond_dim

        def block(c_in: int, c_out: int) -> FiLMResidualBlock:
            return FiLMResidualBlock(c_in, c_out, cond_dim, kernel_size, n_groups)

        widths = [input_dim] + down_dims
        level_io = list(zip(widths[:-1], widths[1:]))
        self.down = nn.ModuleList()
        for level, (c_in, c_out) in enumerate(level_io):
            is_last = level == len(level_io) - 1
            downsample = nn.Identity() if is_last else Conv1d(c_out, c_out, 3, stride=2, padding=1)
            self.down.append(nn.ModuleList([block(c_in, c_out), block(c_out, c_out), downsample]))

        mid = down_dims[-1]
        self.mid = nn.ModuleList([block(mid, mid), block(mid, mid)])

        # Up path: one level per downsample, each concatenating the skip of the matching
        # down level (channels double) and then doubling the length. As in Diffusion
        # Policy, the skip of the top (full-resolution) level is not used.
        self.up = nn.ModuleList()
        for c_in, c_out in reversed(level_io[1:]):
            upsample = nn.ConvTranspose1d(c_in, c_in, 4, stride=2, padding=1)
            self.up.append(nn.ModuleList([block(2 * c_out, c_in), block(c_in, c_in), upsample]))

        self.final = nn.Sequential(
            Conv1dBlock(down_dims[0], down_dims[0], kernel_size, n_groups),
            Conv1d(down_dims[0], input_dim, 1),
        )

    def _check_horizon(self, length: int) -> None:
        if length < 1 or length % self.length_multiple != 0:
            raise ValueError(
                f"unet1d with {self.num_levels} down_dims levels needs a horizon that is a "
                f"multiple of {self.length_multiple}, got {length}; change the horizon or use fewer down_dims"
            )

    def forward(
        self, sample: torch.Tensor, timestep: torch.Tensor | float, global_cond: torch.Tensor | None = None
    ) -> torch.Tensor:
        if sample.ndim != 3 or sample.shape[-1] != self.input_dim:
            raise ValueError(f"unet1d sample must be (B, T, {self.input_dim}), got {tuple(sample.shape)}")
        self._check_horizon(sample.shape[1])
        batch = sample.shape[0]
        cond = self.time_embedding(broadcast_timestep(timestep, batch, sample.device))
        if self.global_cond_dim > 0:
            if global_cond is None or global_cond.shape != (batch, self.global_cond_dim):
                got = None if global_cond is None else tuple(global_cond.shape)
                raise ValueError(f"unet1d global_cond must be (B, {self.global_cond_dim}) = ({batch}, {self.global_cond_dim}), got {got}")
            cond = torch.cat([cond, global_cond], dim=-1)

        x = sample.transpose(1, 2)  # (B, Da, T): channels first for Conv1d
        skips = []
        for res1, res2, downsample in self.down:
            x = res2(res1(x, cond), cond)
            skips.append(x)
            x = downsample(x)
        for res in self.mid:
            x = res(x, cond)
        for res1, res2, upsample in self.up:
            x = torch.cat([x, skips.pop()], dim=1)
            x = res2(res1(x, cond), cond)
            x = upsample(x)
        return self.final(x).transpose(1, 2)
