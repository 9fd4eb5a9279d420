"""Stored background samples with cached log q_κ(τ) under every sampling distribution (paper §4.3).

Adding samples computes their log-density under the existing samplers, and a new sampler's
log-density for the stored trajectories, once; nothing is recomputed later, so the cost of the
importance weights grows with the new data only. One store per condition (initial state): a sample
is scored only under its own condition's samplers and demo density, since the dropped p(x_1) and
dynamics terms cancel only within a condition.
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


_CONTROLLER_FIELDS = ("K", "k", "cov")


def stores_to_arrays(stores: dict[int, SampleStore]) -> dict[str, np.ndarray]:
    """Every condition's store as plain arrays: demos and samples concatenated over conditions (in
    label order) with a ``.condition`` column; demo density, samplers and log q tables per condition."""
    labels = sorted(stores)
    parts = [stores[c] for c in labels]
    d = {"demos.X": np.concatenate([s.demo_X for s in parts]), "demos.U": np.concatenate([s.demo_U for s in parts]),
         "demos.condition": np.concatenate([np.full(s.demo_X.shape[0], c, dtype=np.int64)
                                            for c, s in zip(labels, parts)]),
         "samples.X": np.concatenate([s.X for s in parts]), "samples.U": np.concatenate([s.U for s in parts]),
         "samples.condition": np.concatenate([np.full(s.num_samples, c, dtype=np.int64)
                                              for c, s in zip(labels, parts)]),
         "samples.source": np.concatenate([s.source for s in parts])}
    for c, s in zip(labels, parts):
        d.update({f"demo_density.{c}.{k}": v for k, v in s.demo_density.to_arrays().items()})
        for i, q in enumerate(s.samplers):
            d.update({f"sampler.{c}.{i}.{k}": v for k, v in q.to_arrays().items()})
        d[f"log_q.{c}.demos"], d[f"log_q.{c}.samples"] = s.demo_log_q, s.sample_log_q
    return d


def stores_from_arrays(d: dict[str, np.ndarray], num_samplers: dict[int, int]) -> dict[int, SampleStore]:
    """Inverse of :func:`stores_to_arrays` (exact); ``num_samplers[c]`` samplers of condition c."""

    def controller(prefix: str) -> LinearGaussianController:
        return LinearGaussianController.from_arrays({k: d[f"{prefix}.{k}"] for k in _CONTROLLER_FIELDS})

    try:
        demo_c, samp_c = d["demos.condition"].astype(np.int64), d["samples.condition"].astype(np.int64)
        if set(np.unique(demo_c).tolist()) != set(num_samplers):
            raise UserError(f"learner state: demos.condition: labels {np.unique(demo_c).tolist()} do not match "
                            f"the conditions {sorted(num_samplers)}")
        stores: dict[int, SampleStore] = {}
        for c in sorted(num_samplers):
            store = SampleStore.__new__(SampleStore)
            store.demo_X, store.demo_U = d["demos.X"][demo_c == c], d["demos.U"][demo_c == c]
            store.demo_density = controller(f"demo_density.{c}")
            store.samplers = [controller(f"sampler.{c}.{i}") for i in range(num_samplers[c])]
            store.X, store.U = d["samples.X"][samp_c == c], d["samples.U"][samp_c == c]
            store.source = d["samples.source"][samp_c == c].astype(np.int64)
            store.demo_log_q, store.sample_log_q = d[f"log_q.{c}.demos"], d[f"log_q.{c}.samples"]
            stores[c] = store
    except KeyError as e:
        raise UserError(f"learner state: {e.args[0]}: missing") from None
    return stores
