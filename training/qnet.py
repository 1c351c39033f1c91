"""PackMan's Q-network (the seed's "Networks Used"): an MLP scoring one candidate row at a time.

Input: float32 (K, F) candidate rows of service.policies.features.candidate_features (F = 2 * 800
+ extras), the K candidates of one decision as one batch; output: float32 (K,), one Q each.
Decided here: the two 800-d views and the extras are concatenated at the input (not before the
last layer: extras such as dz/H and the stability score are what most separates WallE's
candidates) and go through one MLP, hidden sizes (256, 64) by default, ReLU, linear output.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from service.policies.features import N_FEATURES


class QNet(nn.Module):
    def __init__(self, n_features: int = N_FEATURES, hidden: Sequence[int] = (256, 64)):
        super().__init__()
        layers: list[nn.Module] = []
        width = n_features
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, 1))
        self.body = nn.Sequential(*layers)
        self.n_features = n_features
        self.hidden = tuple(hidden)

    def forward(self, candidates: torch.Tensor) -> torch.Tensor:
        """candidates: (..., F) -> Q (...)."""
        out: torch.Tensor = self.body(candidates).squeeze(-1)
        return out
