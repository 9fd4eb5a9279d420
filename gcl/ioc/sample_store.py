"""Stored background samples with cached log q_κ(τ) under every sampling distribution (paper §4.3).

Adding samples computes their log-density under the existing samplers, and a new sampler's
log-density for the stored trajectories, once; nothing is recomputed later, so the cost of the
importance weights grows with the new data only.
"""

from __future__ import annotations

import numpy as np

from gcl.errors import UserError
from gcl.policy import LinearGaussianController


def _same_controller(a: LinearGaussianController, b: LinearGaussianController) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("K", "k", "cov"))


class SampleStore:
    """Demos and samples with the log q table: column 0 is the demo density, column 1+κ sampler κ."""

    def __init__(self, demo_X: np.ndarray, demo_U: np.ndarray, demo_density: LinearGaussianController) -> None:
        T, dX, dU = demo_X.shape[1], demo_X.shape[2], demo_U.shape[2]
        self.demo_X, self.demo_U = demo_X, demo_U
        self.demo_density = demo_density
        self.samplers: list[LinearGaussianController] = []
        self.X = np.empty((0, T, dX))
        self.U = np.empty((0, T, dU))
        self.source = np.empty(0, dtype=np.int64)
        self.demo_log_q = demo_density.log_prob(demo_X, demo_U)[:, None]
        self.sample_log_q = np.empty((0, 1))

    @property
    def num_samples(self) -> int:
        return int(self.X.shape[0])

    def sampler_index(self, controller: LinearGaussianController) -> int | None:
        for i, c in enumerate(self.samplers):
            if _same_controller(c, controller):
                return i
        return None

    def add(self, X: np.ndarray, U: np.ndarray, controller: LinearGaussianController) -> int:
        """Store trajectories drawn from ``controller``; returns the sampler's index κ."""
        kappa = self.sampler_index(controller)
        if kappa is None:
            kappa = len(self.samplers)
            self.samplers.append(controller)
            new_col_demo = controller.log_prob(self.demo_X, self.demo_U)[:, None]
            new_col_samp = controller.log_prob(self.X, self.U)[:, None] if self.num_samples else np.empty((0, 1))
            self.demo_log_q = np.concatenate([self.demo_log_q, new_col_demo], axis=1)
            self.sample_log_q = np.concatenate([self.sample_log_q, new_col_samp], axis=1)
        rows = np.stack([self.demo_density.log_prob(X, U)] + [c.log_prob(X, U) for c in self.samplers], axis=1)
        own = rows[:, 1 + kappa]
        if not np.all(np.isfinite(own)):
            bad = int(np.flatnonzero(~np.isfinite(own))[0])
            raise UserError(f"samples: episode {bad}: actions: log-density under its own sampler is not finite")
        self.X = np.concatenate([self.X, X])
        self.U = np.concatenate([self.U, U])
        self.source = np.concatenate([self.source, np.full(X.shape[0], kappa, dtype=np.int64)])
        self.sample_log_q = np.concatenate([self.sample_log_q, rows], axis=0)
        return kappa

    def mixture_log_weights(self, n_demo: int, n_samp: int, demos_in_background: bool) -> np.ndarray:
        """log π of the background batch's proposal: demo share n_demo/B and, for sampler κ,
        (n_samp/B)·(M_κ/M) — the paper's 1/k when every sampler contributed equally (§4.3)."""
        counts = np.bincount(self.source, minlength=len(self.samplers)).astype(np.float64)
        B = n_samp + (n_demo if demos_in_background else 0)
        with np.errstate(divide="ignore"):
            log_demo = np.log(n_demo / B) if demos_in_background and n_demo else -np.inf
            log_samp = np.log(n_samp / B) + np.log(counts / counts.sum())
        return np.concatenate([[log_demo], log_samp])

    def to_arrays(self) -> dict[str, np.ndarray]:
        d = {"demos.X": self.demo_X, "demos.U": self.demo_U, "demos.log_q": self.demo_log_q,
             "samples.X": self.X, "samples.U": self.U, "samples.source": self.source,
             "samples.log_q": self.sample_log_q}
        d.update({f"demo_density.{k}": v for k, v in self.demo_density.to_arrays().items()})
        for i, c in enumerate(self.samplers):
            d.update({f"sampler.{i}.{k}": v for k, v in c.to_arrays().items()})
        return d

    @classmethod
    def from_arrays(cls, d: dict[str, np.ndarray], num_samplers: int) -> "SampleStore":
        try:
            density = LinearGaussianController.from_arrays(
                {k: d[f"demo_density.{k}"] for k in ("K", "k", "cov")})
            store = cls.__new__(cls)
            store.demo_X, store.demo_U = d["demos.X"], d["demos.U"]
            store.demo_density = density
            store.samplers = [LinearGaussianController.from_arrays({k: d[f"sampler.{i}.{k}"] for k in ("K", "k", "cov")})
                              for i in range(num_samplers)]
            store.X, store.U = d["samples.X"], d["samples.U"]
            store.source = d["samples.source"].astype(np.int64)
            store.demo_log_q, store.sample_log_q = d["demos.log_q"], d["samples.log_q"]
        except KeyError as e:
            raise UserError(f"learner state: {e.args[0]}: missing") from None
        return store
