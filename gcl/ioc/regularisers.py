"""Cost regularisers of paper §5: local constant rate (Eq. 5) and monotonic demo cost (Eq. 6)."""

from __future__ import annotations

import torch


def g_lcr(state_costs: torch.Tensor) -> torch.Tensor:
    """Eq. 5: Σ_t [(c(x_{t+1}) − c(x_t)) − (c(x_t) − c(x_{t−1}))]², per trajectory; (B, T) → (B,)."""
    second = state_costs[:, 2:] - 2.0 * state_costs[:, 1:-1] + state_costs[:, :-2]
    return (second * second).sum(-1)


def g_mono(state_costs: torch.Tensor, margin: float = 1.0) -> torch.Tensor:
    """Eq. 6: Σ_t max(0, c(x_t) − c(x_{t−1}) − margin)², per trajectory; (B, T) → (B,)."""
    rise = torch.relu(state_costs[:, 1:] - state_costs[:, :-1] - margin)
    return (rise * rise).sum(-1)
