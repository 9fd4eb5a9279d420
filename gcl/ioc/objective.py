"""The sample-based MaxEnt IOC objective with fusion importance weights (paper §4.1, §4.3, Algorithm 2).

L(θ) = 1/N Σ_demo c_θ(τ_i) + log Σ_j ẑ_j exp(−c_θ(τ_j)),  ẑ_j = z_j / Σ_k z_k,
z_j = [Σ_κ π_κ q_κ(τ_j)]⁻¹ over every sampling distribution κ (the fusion distribution; the demo
density is one of them when the demos are in the background batch). Everything is in log space.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass(frozen=True)
class ObjectiveTerms:
    """The IOC loss and its parts for one batch (tensors keep the graph; floats do not)."""

    ioc: torch.Tensor          # L(θ)
    log_partition: float       # log Σ_j ẑ_j exp(−c_θ(τ_j))
    ess: float                 # effective sample size of the gradient weights, as a fraction of the batch


def log_fusion_weights(log_q: np.ndarray, log_mix: np.ndarray) -> np.ndarray:
    """Normalised log importance weights log ẑ_j from log q_κ(τ_j) (B, K) and mixture log π_κ (K,).

    log q_fusion(τ_j) = logsumexp_κ(log π_κ + log q_κ(τ_j)); log z_j = −log q_fusion; normalised so
    that Σ_j ẑ_j = 1. Finite as long as every τ_j has a finite density under one component.
    """
    a = log_q + log_mix[None, :]
    m = np.max(a, axis=1, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    log_fusion = (m + np.log(np.sum(np.exp(a - m), axis=1, keepdims=True)))[:, 0]
    log_z = -log_fusion
    top = np.max(log_z)
    return log_z - (top + np.log(np.sum(np.exp(log_z - top))))


def ioc_objective(demo_costs: torch.Tensor, background_costs: torch.Tensor,
                  background_log_weights: torch.Tensor) -> ObjectiveTerms:
    """L(θ) for per-trajectory costs c_θ(τ) of the demo batch (Bd,) and the background batch (B,).

    ``background_log_weights`` are normalised log ẑ_j (uniform −log B when the importance weights
    are dropped, as in PI-IRL). Its gradient is 1/N per demo and −w_j = −softmax(log ẑ − c)_j per
    background trajectory (paper §4.1).
    """
    logits = background_log_weights - background_costs
    log_partition = torch.logsumexp(logits, dim=0)
    ioc = demo_costs.mean() + log_partition
    with torch.no_grad():
        w = torch.softmax(logits, dim=0)
        ess = float(1.0 / (w * w).sum() / w.numel())
    return ObjectiveTerms(ioc=ioc, log_partition=float(log_partition.detach()), ess=ess)
