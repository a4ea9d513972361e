"""ConditionalUnet1D: the denoising network of Diffusion Policy (Chi et al. 2023, Sec. III-B).

A 1D U-Net over the *time* axis of an action sequence. It takes a noisy action chunk, the
diffusion step ``k`` and a global observation condition, and predicts the noise (or the clean
chunk, depending on the scheduler's ``prediction_type``).

Shapes::

    sample       (B, T_p, D_a)   noisy action chunk (time first, as the data is stored)
    timestep     (B,) or ()      diffusion step k, int or float
    global_cond  (B, D_cond)     flattened observation features of the last T_o steps
    returns      (B, T_p, D_a)

Inside, the chunk is transposed to (B, D_a, T_p) so Conv1d slides along time. The down path halves
T_p once per level but the last, so T_p must be divisible by 2**(len(down_dims) - 1).

Every residual block is conditioned by FiLM (Perez et al. 2018): a linear map of
[step embedding, global_cond] gives a per-channel scale and bias, ``h <- scale * h + bias``.

The layer layout and parameter names follow the reference implementation, so that the paper size
(``down_dims=(256, 512, 1024)``, ``kernel_size=5``, ``n_groups=8``, step embedding 256, ``D_a=7``,
``D_cond=38``) has exactly its 65,763,591 parameters. The reference's optional *local* condition
path (and its ``idx == len(self.up_modules)`` off-by-one, which never fires) is left out.
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from ..runtime import cpu_vendor

__all__ = ["ConditionalUnet1D", "SinusoidalPosEmb", "Conv1dBlock", "ConditionalResidualBlock1D"]


class Conv1d(nn.Conv1d):
    """``nn.Conv1d`` that, on the CPU and for wide layers, runs as one matrix product.

    At the tiny horizons of action chunks (16, 8, 4 steps) oneDNN's convolution backward is slow
    for wide layers: measured on a 2-core Xeon at batch 256, a 1024->1024, k=5 conv at length 4
    took 202 ms forward+backward, against 122 ms as a GEMM. Unfolding the ``k`` shifted copies of
    the input and multiplying once by the ``(out, in * k)`` weight does the same sums. For narrow
    layers (64 or 128 channels) oneDNN is as fast or faster, so they keep it. Weights and
    state-dict keys are those of ``nn.Conv1d``: checkpoints do not depend on which path ran.
    """

    #: Set to False to use ``nn.Conv1d.forward`` everywhere (the benchmark compares both).
    use_gemm: bool = True
    #: fp32 training-size batches (more than 8 chunks) take the GEMM path only where it was measured
    #: faster: on an Intel Xeon the paper-size training step ran 1.29x faster through it, on an AMD
    #: EPYC 0.66x (torch's fp32 GEMM there reached 181 GFLOP/s, oneDNN's convs 230). Batch-1 chunks
    #: (inference) take it on both: 1.27x at paper size on the EPYC.
    gemm_for_training: bool = cpu_vendor() == "Intel"
    #: Layers with in_channels * out_channels at least this large take the GEMM path.
    gemm_min_size: int = 2 ** 17
    #: Under bf16 autocast on the CPU every layer takes it: oneDNN's bf16 1D-conv backward is slower
    #: than its fp32 one at these shapes (measured: the ``cpu`` preset's training step 0.77x fp32's
    #: speed through oneDNN), while bf16 GEMMs run at several times the fp32 rate.
    all_gemm_under_autocast: bool = True

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # x: (B, C_in, L)
        k = self.kernel_size[0]
        bf16 = x.device.type == "cpu" and torch.is_autocast_enabled("cpu") and Conv1d.all_gemm_under_autocast
        wide = self.in_channels * self.out_channels >= Conv1d.gemm_min_size or self.in_channels < 16
        wide = bf16 or (wide and (Conv1d.gemm_for_training or x.shape[0] <= 8))
        if not (Conv1d.use_gemm and wide and x.device.type == "cpu" and k > 1 and self.stride[0] == 1
                and self.groups == 1 and self.dilation[0] == 1 and self.padding_mode == "zeros"):
            return super().forward(x)
        if bf16:   # unfold the half-size copy; the GEMM would cast it anyway
            x = x.to(torch.get_autocast_dtype("cpu"))
        p = self.padding[0]
        b, c, length = x.shape
        xp = F.pad(x, (p, p))
        l_out = length + 2 * p - k + 1
        # cols[b, t, c * k + j] = xp[b, c, t + j]  ->  (B, L_out, C_in * k)
        cols = xp.unfold(2, k, 1).permute(0, 2, 1, 3).reshape(b, l_out, c * k)
        w = self.weight.reshape(self.out_channels, c * k)
        out = torch.addmm(self.bias, cols.reshape(b * l_out, c * k), w.t()) if self.bias is not None \
            else cols.reshape(b * l_out, c * k) @ w.t()
        return out.reshape(b, l_out, self.out_channels).transpose(1, 2)


class SinusoidalPosEmb(nn.Module):
    """Transformer-style sinusoidal embedding of the diffusion step: (B,) -> (B, dim)."""

    def __init__(self, dim: int):
        super().__init__()
        if dim % 2:
            raise ValueError(f"SinusoidalPosEmb needs an even dim, got {dim}")
        self.dim = dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(torch.arange(half, device=x.device) * -(math.log(10000) / (half - 1)))
        emb = x.float()[:, None] * freqs[None, :]
        return torch.cat((emb.sin(), emb.cos()), dim=-1)


class Conv1dBlock(nn.Module):
    """Conv1d -> GroupNorm -> Mish, length preserving: (B, C_in, L) -> (B, C_out, L)."""

    def __init__(self, inp_channels: int, out_channels: int, kernel_size: int, n_groups: int = 8):
        super().__init__()
        if out_channels % n_groups:
            raise ValueError(f"GroupNorm: {out_channels} channels are not divisible by n_groups={n_groups}")
        self.block = nn.Sequential(
            Conv1d(inp_channels, out_channels, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, out_channels),
            nn.Mish(),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block(x)


class ConditionalResidualBlock1D(nn.Module):
    """Two Conv1dBlocks with FiLM in between and a residual connection.

    x (B, C_in, L), cond (B, D_cond) -> (B, C_out, L).
    """

    def __init__(self, in_channels: int, out_channels: int, cond_dim: int, kernel_size: int = 3,
                 n_groups: int = 8, cond_predict_scale: bool = True):
        super().__init__()
        self.blocks = nn.ModuleList([
            Conv1dBlock(in_channels, out_channels, kernel_size, n_groups),
            Conv1dBlock(out_channels, out_channels, kernel_size, n_groups),
        ])
        self.out_channels = out_channels
        self.cond_predict_scale = cond_predict_scale
        cond_channels = out_channels * 2 if cond_predict_scale else out_channels
        # Index 1 holds the Linear, as in the reference (Mish, Linear, Rearrange).
        self.cond_encoder = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, cond_channels))
        self.residual_conv = (nn.Conv1d(in_channels, out_channels, 1)
                              if in_channels != out_channels else nn.Identity())

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        out = self.blocks[0](x)
        embed = self.cond_encoder(cond).unsqueeze(-1)  # (B, C_out or 2*C_out, 1)
        if self.cond_predict_scale:
            scale, bias = embed.split(self.out_channels, dim=1)
            out = scale * out + bias  # FiLM
        else:
            out = out + embed
        out = self.blocks[1](out)
        return out + self.residual_conv(x)


class ConditionalUnet1D(nn.Module):
    """The Diffusion Policy CNN backbone. See the module docstring for shapes.

    Args:
        input_dim: D_a, the action dimension.
        global_cond_dim: D_cond, the size of the observation condition (0 for none).
        diffusion_step_embed_dim: size of the step embedding.
        down_dims: channels per U-Net level; the horizon is halved len(down_dims) - 1 times.
        kernel_size: temporal kernel of every conv block.
        n_groups: GroupNorm groups.
        cond_predict_scale: FiLM with scale and bias (True, the paper) or bias only.
    """

    def __init__(self, input_dim: int, global_cond_dim: int = 0, diffusion_step_embed_dim: int = 256,
                 down_dims: Sequence[int] = (256, 512, 1024), kernel_size: int = 5, n_groups: int = 8,
                 cond_predict_scale: bool = True):
        super().__init__()
        if input_dim <= 0:
            raise ValueError(f"input_dim must be positive, got {input_dim}")
        if not down_dims:
            raise ValueError("down_dims must name at least one level")
        down_dims = list(down_dims)
        self.input_dim = input_dim
        self.global_cond_dim = global_cond_dim
        self.n_downsample = len(down_dims) - 1

        dsed = diffusion_step_embed_dim
        self.diffusion_step_encoder = nn.Sequential(
            SinusoidalPosEmb(dsed), nn.Linear(dsed, dsed * 4), nn.Mish(), nn.Linear(dsed * 4, dsed))
        cond_dim = dsed + global_cond_dim

        all_dims = [input_dim] + down_dims
        in_out = list(zip(all_dims[:-1], all_dims[1:]))

        def res(i, o):
            return ConditionalResidualBlock1D(i, o, cond_dim, kernel_size, n_groups, cond_predict_scale)

        mid = down_dims[-1]
        self.mid_modules = nn.ModuleList([res(mid, mid), res(mid, mid)])
        self.down_modules = nn.ModuleList()
        for idx, (dim_in, dim_out) in enumerate(in_out):
            last = idx == len(in_out) - 1
            self.down_modules.append(nn.ModuleList([
                res(dim_in, dim_out), res(dim_out, dim_out),
                nn.Conv1d(dim_out, dim_out, 3, 2, 1) if not last else nn.Identity()]))
        self.up_modules = nn.ModuleList()
        # Every up level upsamples (len(down_dims) - 1 of them), undoing the down path's halvings.
        # The first level's skip is never concatenated, as in the reference.
        for dim_in, dim_out in reversed(in_out[1:]):
            self.up_modules.append(nn.ModuleList([
                res(dim_out * 2, dim_in), res(dim_in, dim_in),
                nn.ConvTranspose1d(dim_in, dim_in, 4, 2, 1)]))
        self.final_conv = nn.Sequential(
            Conv1dBlock(down_dims[0], down_dims[0], kernel_size, n_groups),
            nn.Conv1d(down_dims[0], input_dim, 1))

    def check_horizon(self, horizon: int) -> None:
        """Raise ValueError unless the down path can halve ``horizon`` cleanly."""
        m = 2 ** self.n_downsample
        if horizon < m or horizon % m:
            raise ValueError(
                f"horizon T_p={horizon} cannot be halved {self.n_downsample} times by the U-Net's down "
                f"path (len(down_dims)={self.n_downsample + 1}); use a multiple of {m}, e.g. {max(m, 16)}")

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor | int | float,
                global_cond: torch.Tensor | None = None) -> torch.Tensor:
        if sample.ndim != 3 or sample.shape[-1] != self.input_dim:
            raise ValueError(f"sample must be (B, T_p, {self.input_dim}), got {tuple(sample.shape)}")
        b, horizon, _ = sample.shape
        self.check_horizon(horizon)
        timesteps = torch.as_tensor(timestep, device=sample.device)
        if timesteps.ndim == 0:
            timesteps = timesteps[None]
        timesteps = timesteps.expand(b)

        cond = self.diffusion_step_encoder(timesteps)
        if self.global_cond_dim:
            if global_cond is None or global_cond.shape != (b, self.global_cond_dim):
                got = None if global_cond is None else tuple(global_cond.shape)
                raise ValueError(f"global_cond must be (B={b}, {self.global_cond_dim}), got {got}")
            cond = torch.cat([cond, global_cond], dim=-1)

        x = sample.transpose(1, 2)  # (B, D_a, T_p)
        skips = []
        for res1, res2, down in self.down_modules:
            x = res2(res1(x, cond), cond)
            skips.append(x)
            x = down(x)
        for m in self.mid_modules:
            x = m(x, cond)
        for res1, res2, up in self.up_modules:
            x = torch.cat((x, skips.pop()), dim=1)
            x = res2(res1(x, cond), cond)
            x = up(x)
        x = self.final_conv(x)
        return x.transpose(1, 2)
