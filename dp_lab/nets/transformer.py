"""TransformerForDiffusion: the time-series diffusion transformer of Diffusion Policy (DP-T; Chi et al.
2023, Sec. III-B, "Time-series diffusion transformer").

The CNN backbone convolves along time, which smooths: the summer report notes that the CNN policy
"performs well except when action sequence changes quickly and sharply through time". DP-T replaces
the U-Net by a decoder-only transformer (minGPT-style) over the action chunk:

* every action step of the noisy chunk A^k is one **token** (a Linear embedding plus a learned
  position embedding);
* the diffusion step k (sinusoidal embedding) and each of the T_o observation steps (a Linear
  embedding each, plus learned position embeddings) form the **condition tokens**, passed through a
  small MLP (or a transformer encoder, ``n_cond_layers > 0``) and attended through **cross-attention**;
* **causal self-attention**: action token t attends to tokens 0..t only, and to the condition tokens
  up to its own time (the step token always, observation step j when j <= t);
* a **pre-norm** decoder stack (LayerNorm before attention and MLP), a final LayerNorm and a Linear
  head predict the noise of every token.

Shapes::

    sample     (B, T_p, D_a)                  noisy action chunk
    timestep   (B,) or ()                     diffusion step k
    cond       (B, T_o * D_obs) or (B, T_o, D_obs)   observation features, one row per observed step
    returns    (B, T_p, D_a)

At the paper's size (8 layers, 4 heads, width 256, no condition encoder layers), for D_a = 7,
T_p = 16, T_o = 2 and D_obs = 38 it has 8,972,295 parameters, as the reference implementation.
The paper trains it with its own optimiser settings (AdamW, lr 1e-4, weight decay 1e-3 on the
Linear and attention weights only, betas (0.9, 0.95), 1,000 warm-up steps): :meth:`optim_groups`
gives the two decay groups; :data:`dp_lab.config.TransformerConfig` holds the settings.
"""

from __future__ import annotations

import torch
from torch import nn

from .unet1d import SinusoidalPosEmb

__all__ = ["TransformerForDiffusion"]


class TransformerForDiffusion(nn.Module):
    def __init__(self, input_dim: int, output_dim: int, horizon: int, n_obs_steps: int, cond_dim: int,
                 n_layer: int = 8, n_head: int = 4, n_emb: int = 256, p_drop_emb: float = 0.0,
                 p_drop_attn: float = 0.3, causal_attn: bool = True, n_cond_layers: int = 0):
        super().__init__()
        if n_emb % n_head:
            raise ValueError(f"TransformerForDiffusion: n_emb={n_emb} must be divisible by n_head={n_head}")
        self.horizon, self.n_obs_steps, self.cond_dim = horizon, n_obs_steps, cond_dim
        n_cond = 1 + n_obs_steps                       # the step token, then one token per observed step
        # action tokens
        self.input_emb = nn.Linear(input_dim, n_emb)
        self.pos_emb = nn.Parameter(torch.zeros(1, horizon, n_emb))
        self.drop = nn.Dropout(p_drop_emb)
        # condition tokens
        self.time_emb = SinusoidalPosEmb(n_emb)
        self.cond_obs_emb = nn.Linear(cond_dim, n_emb)
        self.cond_pos_emb = nn.Parameter(torch.zeros(1, n_cond, n_emb))
        if n_cond_layers > 0:
            layer = nn.TransformerEncoderLayer(n_emb, n_head, 4 * n_emb, p_drop_attn, activation="gelu",
                                               batch_first=True, norm_first=True)
            self.encoder = nn.TransformerEncoder(layer, n_cond_layers, enable_nested_tensor=False)
        else:
            self.encoder = nn.Sequential(nn.Linear(n_emb, 4 * n_emb), nn.Mish(), nn.Linear(4 * n_emb, n_emb))
        # the decoder: self-attention over action tokens, cross-attention to condition tokens
        layer = nn.TransformerDecoderLayer(n_emb, n_head, 4 * n_emb, p_drop_attn, activation="gelu",
                                           batch_first=True, norm_first=True)
        self.decoder = nn.TransformerDecoder(layer, n_layer)
        # additive masks (0 = may attend, -inf = may not); None when attention is not causal
        if causal_attn:
            t = torch.arange(horizon)
            self.register_buffer("mask", _additive(t[None, :] <= t[:, None]), persistent=False)
            s = torch.arange(n_cond)
            self.register_buffer("memory_mask", _additive(s[None, :] - 1 <= t[:, None]), persistent=False)
        else:
            self.mask = self.memory_mask = None
        self.ln_f = nn.LayerNorm(n_emb)
        self.head = nn.Linear(n_emb, output_dim)
        self.apply(self._init_weights)
        nn.init.normal_(self.pos_emb, std=0.02)
        nn.init.normal_(self.cond_pos_emb, std=0.02)

    @staticmethod
    def _init_weights(module: nn.Module) -> None:
        """GPT-2's initialisation: weights N(0, 0.02), biases 0, LayerNorms 1 and 0."""
        if isinstance(module, nn.Linear):
            nn.init.normal_(module.weight, std=0.02)
            if module.bias is not None:
                nn.init.zeros_(module.bias)
        elif isinstance(module, nn.MultiheadAttention):
            nn.init.normal_(module.in_proj_weight, std=0.02)
            nn.init.zeros_(module.in_proj_bias)
        elif isinstance(module, nn.LayerNorm):
            nn.init.ones_(module.weight)
            nn.init.zeros_(module.bias)

    def optim_groups(self, weight_decay: float) -> list[dict]:
        """Two AdamW groups: Linear and attention weights decay; biases, LayerNorms and the position
        embeddings do not (as minGPT and the reference)."""
        decay, no_decay = [], []
        for mod in self.modules():
            for name, p in mod.named_parameters(recurse=False):
                weight_like = name.endswith("weight") and isinstance(mod, (nn.Linear, nn.MultiheadAttention))
                (decay if weight_like else no_decay).append(p)
        assert len(decay) + len(no_decay) == len(list(self.parameters()))
        return [{"params": decay, "weight_decay": weight_decay}, {"params": no_decay, "weight_decay": 0.0}]

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor | int, cond: torch.Tensor) -> torch.Tensor:
        b, t, _ = sample.shape
        if t != self.horizon:
            raise ValueError(f"TransformerForDiffusion: the chunk has {t} steps, the network was built for "
                             f"T_p={self.horizon}")
        cond = cond.reshape(b, self.n_obs_steps, self.cond_dim)        # (B, T_o, D_obs)
        timestep = torch.as_tensor(timestep, device=sample.device).reshape(-1).expand(b)
        # condition tokens: [step, obs_1 .. obs_To] -> (B, 1 + T_o, n_emb)
        tokens = torch.cat([self.time_emb(timestep)[:, None], self.cond_obs_emb(cond)], dim=1)
        memory = self.encoder(self.drop(tokens + self.cond_pos_emb))
        # action tokens -> (B, T_p, n_emb), decoded against the condition
        x = self.drop(self.input_emb(sample) + self.pos_emb)
        x = self.decoder(x, memory, tgt_mask=self.mask, memory_mask=self.memory_mask)
        return self.head(self.ln_f(x))


def _additive(allowed: torch.Tensor) -> torch.Tensor:
    """A boolean "may attend" matrix as an additive float mask: 0 where allowed, -inf elsewhere."""
    return torch.zeros(allowed.shape).masked_fill(~allowed, float("-inf"))
