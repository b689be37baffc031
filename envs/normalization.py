"""Observation normalisation inside the agent (the PPO scripts' ``--norm-obs``), as SB3's ``VecNormalize``.

``ObservationNorm`` keeps a running mean and variance of the observations as buffers of the network, so they
travel in the checkpoint and an evaluation normalises as training did, with no wrapper to restore. The
scripts update it once per iteration, after the PPO update, with the whole rollout's observations: the
statistics move between iterations, never within one, so the log-probabilities stored while acting are
exactly those the update recomputes (the clipped ratio starts at 1). The first rollout sees the initial
statistics (mean 0, variance 1): the raw observations.
"""

import torch
import torch.nn as nn


class ObservationNorm(nn.Module):
    """``(x - mean) / sqrt(var + eps)``, clipped to [-clip, clip] (SB3's defaults: eps 1e-8, clip 10)."""

    def __init__(self, size: int, clip: float = 10.0, eps: float = 1e-8):
        super().__init__()
        self.clip, self.eps = clip, eps
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("var", torch.ones(size, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(eps, dtype=torch.float64))  # SB3's RunningMeanStd starts so

    def forward(self, x):
        mean, std = self.mean.to(x.dtype), torch.sqrt(self.var + self.eps).to(x.dtype)
        return torch.clamp((x - mean) / std, -self.clip, self.clip)

    @torch.no_grad()
    def update(self, batch):
        """Fold a batch of observations (rows) into the statistics: Chan et al.'s parallel update, as SB3's
        ``RunningMeanStd.update_from_moments``, in float64."""
        batch = batch.reshape(-1, self.mean.shape[0]).to(torch.float64)
        batch_mean, batch_var, batch_count = batch.mean(0), batch.var(0, unbiased=False), batch.shape[0]
        delta = batch_mean - self.mean
        total = self.count + batch_count
        m2 = self.var * self.count + batch_var * batch_count + delta**2 * self.count * batch_count / total
        self.mean += delta * batch_count / total
        self.var.copy_(m2 / total)
        self.count.copy_(total)
