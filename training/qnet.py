"""PackMan's Q-networks (the seed's "Networks Used"): each scores one candidate row at a time.

Input: float32 (K, F) candidate rows of service.policies.features.candidate_features (F = 2 * 800
+ extras), the K candidates of one decision as one batch; output: float32 (K,), one Q each. Both
networks take the same rows, so the ONNX contract (features.INPUT_NAME, [K, F]) is the same for both.

- "mlp" (QNet): the two 800-d views and the extras concatenated at the input (not before the last
  layer: extras such as dz/H and the stability score are what most separates the candidates) and
  one MLP, hidden sizes (256, 64) by default, ReLU, linear output.
- "cnn" (ViewQNet): the seed's suggested state: a small CNN over the current and the projected top
  views as two channels of the 5 x 160 grid, the extras (the box's dimensions, its place, the
  ranking's terms) batch-normed and joined late, before the last hidden layer.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from service.policies.features import GRID, N_FEATURES, VIEW_SIZE

NETS = ("mlp", "cnn")
"""The Q-network kinds a run may train (train_packman --net) and a checkpoint may name."""


def _mlp(width: int, hidden: Sequence[int]) -> nn.Sequential:
    """Linear + ReLU per hidden width, then a linear output of one unit."""
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    layers.append(nn.Linear(width, 1))
    return nn.Sequential(*layers)


class QNet(nn.Module):
    def __init__(self, n_features: int = N_FEATURES, hidden: Sequence[int] = (256, 64)):
        super().__init__()
        self.body = _mlp(n_features, hidden)
        self.n_features = n_features
        self.hidden = tuple(hidden)
        self.kind = "mlp"

    def forward(self, candidates: torch.Tensor) -> torch.Tensor:
        """candidates: (..., F) -> Q (...)."""
        out: torch.Tensor = self.body(candidates).squeeze(-1)
        return out


class ViewQNet(nn.Module):
    """Convolutions over the two views (channels: current, projected; rows: width blocks, columns: the
    lined-up length blocks), then hidden[0] units; the batch-normed extras join there; hidden[1:] and
    a linear output follow.

    The strides are along the length first (160 blocks, 10 a container) and then along both, so the
    last feature map (3 x 40) still has one column per quarter container; two layers of 8 and 16
    channels keep an update on 32 x 10 rows near 70 ms on one CPU thread beside two other jobs (16 and 32
    channels in three layers took 310 ms, too slow for the 2-hour recipe). BatchNorm1d over the extras
    puts ratios of very different spreads (dz/H, a score gap, n_open/C) on one scale, as the seed
    batch-normed the box dimensions; the network must be in eval mode to act (running statistics).
    """

    def __init__(self, n_features: int = N_FEATURES, hidden: Sequence[int] = (256, 64), channels: int = 8):
        super().__init__()
        if len(hidden) < 1:
            raise ValueError("the cnn needs at least one hidden width (the views' embedding)")
        self.n_extras = n_features - 2 * VIEW_SIZE
        if self.n_extras < 1:
            raise ValueError(f"rows of {n_features} features hold no extras after the two views")
        c = channels
        self.conv = nn.Sequential(
            nn.Conv2d(2, c, 3, stride=(1, 2), padding=1),
            nn.ReLU(),
            nn.Conv2d(c, 2 * c, 3, stride=2, padding=1),
            nn.ReLU(),
        )
        with torch.no_grad():  # the flattened feature map's width, from the convolutions themselves
            width = self.conv(torch.zeros(1, 2, *GRID)).numel()
        self.embed = nn.Sequential(nn.Linear(width, hidden[0]), nn.ReLU())
        self.norm = nn.BatchNorm1d(self.n_extras)
        self.head = _mlp(hidden[0] + self.n_extras, hidden[1:])
        self.n_features = n_features
        self.hidden = tuple(hidden)
        self.kind = "cnn"

    def forward(self, candidates: torch.Tensor) -> torch.Tensor:
        """candidates: (..., F) -> Q (...)."""
        lead = candidates.shape[:-1]
        rows = candidates.reshape(-1, self.n_features)
        views = rows[:, : 2 * VIEW_SIZE].reshape(-1, 2, GRID[0], GRID[1])
        seen = self.embed(self.conv(views).flatten(1))
        extras = self.norm(rows[:, 2 * VIEW_SIZE :])
        out: torch.Tensor = self.head(torch.cat([seen, extras], dim=1)).squeeze(-1)
        return out.reshape(lead)


QNetwork = QNet | ViewQNet
"""Either Q-network (same rows in, one Q per row out)."""


def make_qnet(kind: str, n_features: int = N_FEATURES, hidden: Sequence[int] = (256, 64)) -> QNetwork:
    """The Q-network of a kind in NETS."""
    if kind == "mlp":
        return QNet(n_features, hidden)
    if kind == "cnn":
        return ViewQNet(n_features, hidden)
    raise ValueError(f"net must be one of {NETS}, got {kind!r}")
