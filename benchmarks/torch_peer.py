"""The neural BTF in plain PyTorch: the peer that ``bench_train.py`` races.

Benchmark-only: nothing in ``neubtf_mi`` imports this module, and torch is an
optional dependency (``pip install .[bench]``). It is written the way a PyTorch
user would write the poster's network (eager mode, batch-major ``(N, features)``
tensors, ``nn.Linear`` layers, ``F.grid_sample`` lookups, ``torch.optim.Adam``),
and it is the *same* function as :meth:`neubtf_mi.model.NeuralBTF.query`:

* two modules, offset (only with parallax) and decoder, each a neural texture
  pyramid (level ``k`` of ``max(1, resolution >> k)`` texels per side) feeding
  an MLP of ``depth`` hidden layers of ``hidden`` units, ReLU or SIREN sine
  ``sin(omega0 x)``, linear last layer;
* bilinear, periodic lookups, texel centres at ``(i + 0.5) / size`` (what
  ``grid_sample(align_corners=False)`` does); periodicity by padding every
  level by one texel with ``F.pad(mode="circular")``, coordinates wrapped to
  ``[0, 1)`` first;
* ``cat`` sampling: every level is looked up and the ``C × L`` features are
  concatenated, level ``k`` scaled by ``clip(k + 1 - lod, 0, 1)``;
* ``interp`` sampling: the blend of levels ``floor(l)`` and ``min(floor(l)+1,
  L-1)``, ``l = clip(lod, 0, L-1)``, with weights ``1-t`` and ``t``. The level
  is per query, and ``grid_sample`` samples one texture per call, so the
  levels are packed into one *atlas* texture (rebuilt from the parameters in
  every forward, so gradients flow to them), and the two levels of every query
  are two ``grid_sample`` calls into it at per-query atlas coordinates: two
  lookups per query, as in ours. (The simpler alternative, a ``grid_sample``
  of every level blended with per-query hat weights, does ``L`` = 9 lookups
  per query instead of 2, and a slower step: experiments/training-step-layout.)
* offset MLP on ``features(uv) + wo.xy`` -> ``d``; parallax
  ``uv' = uv + offset_scale * d * wo.xy / max(wo.z, z_min)``; decoder MLP on
  ``features(uv') + wi.xy + wo.xy`` -> ``rho``; value ``rho * wi.z``;
* loss ``mean(|d| + 10 d^2)`` over samples and channels (``btf_loss``).

:func:`TorchBTF.load_numpy` copies a Dr.Jit model's weights in, so the two
can be checked to compute the same values (``bench_train.py`` does).
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

MSE_WEIGHT = 10.0


def btf_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """``mean(|d| + 10 d^2)``, ``d = pred - target``, over samples and channels."""
    d = pred - target
    return (d.abs() + MSE_WEIGHT * d.square()).mean()


class Sine(nn.Module):
    """SIREN activation ``sin(omega0 x)``."""

    def __init__(self, omega0: float):
        super().__init__()
        self.omega0 = float(omega0)

    def forward(self, x):
        return torch.sin(self.omega0 * x)


def make_mlp(n_in: int, hidden: int, depth: int, n_out: int, activation: str,
             omega0: float) -> nn.Sequential:
    """``Linear, act, ..., Linear``: ``depth`` hidden layers, no output activation.

    Initialised like :func:`neubtf_mi.model.mlp.init_layers` (PyTorch's default
    for ReLU; SIREN's for sine).
    """
    dims = [n_in] + [hidden] * depth + [n_out]
    layers = []
    for k, (i, o) in enumerate(zip(dims[:-1], dims[1:])):
        lin = nn.Linear(i, o)
        if activation == "sine":
            bound = 1.0 / i if k == 0 else (6.0 / i) ** 0.5 / omega0
            nn.init.uniform_(lin.weight, -bound, bound)
        layers.append(lin)
        if k < depth:
            layers.append(Sine(omega0) if activation == "sine" else nn.ReLU())
    return nn.Sequential(*layers)


class Pyramid(nn.Module):
    """A learned feature mipmap: one ``(1, C, s, s)`` parameter per level."""

    def __init__(self, sizes: list[int], channels: int, sampling: str, scale: float = 0.1):
        super().__init__()
        self.sizes = list(sizes)
        self.channels = channels
        self.sampling = sampling
        self.levels = nn.ParameterList(
            nn.Parameter(torch.empty(1, channels, s, s).uniform_(-scale, scale))
            for s in self.sizes)
        # Atlas layout (interp): levels stacked vertically, each padded by one
        # texel on every side; row of each level's padded block.
        rows, r = [], 0
        for s in self.sizes:
            rows.append(r)
            r += s + 2
        self.atlas_h, self.atlas_w = r, max(self.sizes) + 2
        self.register_buffer("_size", torch.tensor(self.sizes, dtype=torch.float32),
                             persistent=False)
        self.register_buffer("_row", torch.tensor(rows, dtype=torch.float32),
                             persistent=False)

    @property
    def features(self) -> int:
        return self.channels * (len(self.sizes) if self.sampling == "cat" else 1)

    def forward(self, uv: torch.Tensor, lod: torch.Tensor) -> torch.Tensor:
        """Features ``(N, features)`` at ``uv`` ``(N, 2)`` and ``lod`` ``(N,)``."""
        uv = uv - torch.floor(uv)                       # periodic: wrap to [0, 1)
        lod = lod.clamp(0.0, len(self.sizes) - 1.0)
        if self.sampling == "cat":
            return self._cat(uv, lod)
        return self._interp(uv, lod)

    def _cat(self, uv, lod):
        out = []
        for k, level in enumerate(self.levels):
            s = self.sizes[k]
            tex = F.pad(level, (1, 1, 1, 1), mode="circular")
            # padded texel index of uv: u * s + 0.5; grid_sample (align_corners
            # False) maps g to index ((g + 1) W - 1) / 2, W = s + 2.
            g = (2.0 * uv * s + 2.0) / (s + 2) - 1.0
            f = F.grid_sample(tex, g.view(1, 1, -1, 2), mode="bilinear",
                              padding_mode="border", align_corners=False)
            w = (k + 1.0 - lod).clamp(0.0, 1.0)
            out.append(f.view(self.channels, -1).t() * w[:, None])
        return torch.cat(out, dim=1)

    def _atlas(self):
        blocks = []
        for level in self.levels:
            p = F.pad(level, (1, 1, 1, 1), mode="circular")
            blocks.append(F.pad(p, (0, self.atlas_w - p.shape[-1])))
        return torch.cat(blocks, dim=2)                 # (1, C, H, W)

    def _interp(self, uv, lod):
        atlas = self._atlas()
        k0 = torch.floor(lod)
        t = (lod - k0)[:, None]
        k0 = k0.long()
        k1 = (k0 + 1).clamp(max=len(self.sizes) - 1)
        h, w = self.atlas_h, self.atlas_w
        samples = []
        for k in (k0, k1):
            s, row = self._size[k], self._row[k]
            # atlas texel index: x = u*s + 0.5, y = v*s + 0.5 + row
            gx = (2.0 * uv[:, 0] * s + 2.0) / w - 1.0
            gy = (2.0 * (uv[:, 1] * s + row) + 2.0) / h - 1.0
            g = torch.stack([gx, gy], dim=1).view(1, 1, -1, 2)
            f = F.grid_sample(atlas, g, mode="bilinear", padding_mode="border",
                              align_corners=False)
            samples.append(f.view(self.channels, -1).t())
        return torch.lerp(samples[0], samples[1], t)


class Module(nn.Module):
    """A neural texture pyramid feeding a small MLP."""

    def __init__(self, cfg, n_extra: int, n_out: int):
        super().__init__()
        self.pyramid = Pyramid(cfg.level_sizes(), cfg.channels, cfg.pyramid_mode)
        self.mlp = make_mlp(self.pyramid.features + n_extra, cfg.hidden, cfg.depth, n_out,
                            cfg.activation, cfg.omega0)

    def forward(self, uv, lod, extra):
        return self.mlp(torch.cat([self.pyramid(uv, lod), extra], dim=1))


class TorchBTF(nn.Module):
    """The poster's network for a :class:`neubtf_mi.model.config.ModelConfig`.

    ``cfg`` is only read (``level_sizes()``, ``channels``, ``sampling``,
    ``activation``, ``hidden``, ``depth``, ``parallax``, ``omega0``, ``z_min``,
    ``offset_scale``), so this module does not import Dr.Jit.
    """

    def __init__(self, cfg):
        super().__init__()
        if getattr(cfg, "angular", "xy") != "xy":
            raise ValueError(f"torch peer: only the poster's angular inputs 'xy', "
                             f"not {cfg.angular!r}")
        self.offset_scale = float(cfg.offset_scale)
        self.z_min = float(cfg.z_min)
        self.offset = Module(cfg, n_extra=2, n_out=1) if cfg.parallax else None
        self.decoder = Module(cfg, n_extra=4, n_out=3)

    @property
    def float_count(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def forward(self, uv, wi, wo, lod):
        """BTF values ``(N, 3)``; ``uv (N, 2)``, ``wi``, ``wo (N, 3)``, ``lod (N,)``."""
        wo_xy = wo[:, :2]
        if self.offset is not None:
            uv = uv - torch.floor(uv)
            d = self.offset(uv, lod, wo_xy)               # (N, 1)
            uv = uv + self.offset_scale * d * wo_xy / wo[:, 2:].clamp(min=self.z_min)
        rho = self.decoder(uv, lod, torch.cat([wi[:, :2], wo_xy], dim=1))
        return rho * wi[:, 2:]

    @torch.no_grad()
    def load_numpy(self, modules: dict) -> "TorchBTF":
        """Copy weights from numpy: ``{"decoder"|"offset": (levels, layers)}``.

        ``levels``: one ``(s, s, C)`` array per level (``NeuralPyramid.to_numpy``);
        ``layers``: ``[(W (out, in), b (out,)), ...]`` (``Module.layers``).
        """
        for name, (levels, layers) in modules.items():
            mod = getattr(self, name)
            for p, a in zip(mod.pyramid.levels, levels):
                p.copy_(torch.from_numpy(a).permute(2, 0, 1)[None])
            linears = [m for m in mod.mlp if isinstance(m, nn.Linear)]
            for lin, (w, b) in zip(linears, layers):
                lin.weight.copy_(torch.from_numpy(w))
                lin.bias.copy_(torch.from_numpy(b))
        return self


def train_step(model: TorchBTF, opt: torch.optim.Optimizer, uv, wi, wo, lod, rgb):
    """One Adam step; returns the loss (a 0-d tensor)."""
    opt.zero_grad(set_to_none=True)
    loss = btf_loss(model(uv, wi, wo, lod), rgb)
    loss.backward()
    opt.step()
    return loss
