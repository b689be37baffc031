"""Statistics as deep-RL papers now report them (Agarwal et al. 2021, "Deep reinforcement learning at the
edge of the statistical precipice", and its library rliable), beside Table 1's mean +- SE, Cohen's d and
Welch's p.

Scores come as ``{stratum: [one array of episode scores per run]}`` (``envs.evaluation.returns_by_intent``
builds it): the strata are the intents (rliable's tasks), the runs are the training seeds.

- ``iqm``: the interquartile mean, the mean of the middle half of the values (a quarter cut from each
  end): robust to a few outlying episodes, less noisy than the median.
- ``probability_of_improvement``: P(X > Y), in each stratum the probability that a run of X has a higher
  mean score than a run of Y (ties count half: the Mann-Whitney U statistic over all pairs), averaged
  over the strata.
- ``stratified_bootstrap_ci``: the percentile confidence interval of such a statistic from resampling
  *runs* with replacement, independently within each stratum. Seeds, not episodes, are the unit: the
  episodes of one seed share its training outcome, so resampling them would understate the uncertainty.

rliable itself (1.2.0) is not a dependency, as it pulls in arch, statsmodels, formulaic and seaborn; these
are its definitions (``metrics.aggregate_iqm``, ``metrics.probability_of_improvement``,
``StratifiedBootstrap`` with percentile intervals), unit-tested on known values.
"""

from __future__ import annotations

import numpy as np
from scipy import stats


def iqm(values) -> float:
    """The interquartile mean of ``values`` (flattened): ``scipy.stats.trim_mean(values, 0.25)``, as rliable."""
    return float(stats.trim_mean(np.ravel(np.asarray(values, dtype=np.float64)), 0.25))


def pooled_iqm(scores: dict) -> float:
    """The IQM of every episode of every run in every stratum."""
    return iqm(np.concatenate([run for runs in scores.values() for run in runs]))


def probability_of_improvement(x: dict, y: dict) -> float:
    """P(X > Y): per stratum both have, the fraction of (run of ``x``, run of ``y``) pairs in which the run
    of ``x`` has the higher mean score, ties counting half; averaged over those strata."""
    strata = [s for s in x if s in y]
    if not strata:
        raise ValueError(f"no stratum in common: {sorted(x)} vs {sorted(y)}")
    per_stratum = []
    for s in strata:
        a = np.array([run.mean() for run in x[s]])[:, None]
        b = np.array([run.mean() for run in y[s]])[None, :]
        per_stratum.append(float(np.mean((a > b) + 0.5 * (a == b))))
    return float(np.mean(per_stratum))


def stratified_bootstrap_ci(
    statistic, *samples: dict, reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float] | None:
    """The percentile interval of ``statistic(*samples)`` over ``reps`` bootstrap replicates; each replicate
    redraws, in every sample and every stratum independently, as many runs as there are, with replacement.
    The same ``seed`` gives the same interval. None where a sample has a single run in every stratum: its
    runs cannot vary, and an interval of width zero would claim what one seed cannot show."""
    if any(all(len(runs) < 2 for runs in sample.values()) for sample in samples):
        return None
    rng = np.random.default_rng(seed)
    replicates = np.empty(reps)
    for r in range(reps):
        resampled = [
            {s: [runs[i] for i in rng.integers(len(runs), size=len(runs))] for s, runs in sample.items()} for sample in samples
        ]
        replicates[r] = statistic(*resampled)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(replicates, [tail, 100 - tail])
    return float(low), float(high)


def interval_estimate(statistic, *samples: dict, reps: int = 2000, confidence: float = 0.95, seed: int = 0) -> dict:
    """``{"value": statistic(*samples), "ci": [low, high] or None, "confidence", "reps"}`` (see
    ``stratified_bootstrap_ci``)."""
    ci = stratified_bootstrap_ci(statistic, *samples, reps=reps, confidence=confidence, seed=seed)
    return {"value": statistic(*samples), "ci": list(ci) if ci else None, "confidence": confidence, "reps": reps}
