"""IQM, probability of improvement and the stratified bootstrap (envs/rl_statistics.py) on known values."""

import numpy as np
import pytest

from envs.rl_statistics import interval_estimate, iqm, pooled_iqm, probability_of_improvement, stratified_bootstrap_ci


def scores(per_stratum_seed_means, episodes=1):
    """{stratum: [one array per seed]} with each seed's episodes all at its given mean."""
    return {s: [np.full(episodes, float(m)) for m in means] for s, means in per_stratum_seed_means.items()}


def test_iqm_known_values():
    assert iqm(np.arange(8)) == 3.5  # the mean of 2, 3, 4, 5
    assert iqm([1, 2, 3, 4, 100]) == 3.0  # one value cut from each end: the outlier is gone
    assert iqm([[1, 2], [3, 4]]) == 2.5  # flattened
    assert iqm(np.arange(100)) == pytest.approx(np.arange(25, 75).mean())
    x = {"a": [np.array([0.0, 1.0]), np.array([2.0, 3.0])], "b": [np.array([4.0, 5.0]), np.array([6.0, 7.0])]}
    assert pooled_iqm(x) == 3.5


def test_probability_of_improvement_known_values():
    better, worse = scores({"a": [10, 11, 12], "b": [20, 21]}), scores({"a": [0, 1, 2], "b": [5, 6]})
    assert probability_of_improvement(better, worse) == 1.0
    assert probability_of_improvement(worse, better) == 0.0
    assert probability_of_improvement(better, better) == 0.5  # every tie counts half
    assert probability_of_improvement(scores({"a": [3, 5]}), scores({"a": [2, 4]})) == 0.75  # 3 of the 4 pairs
    assert probability_of_improvement(scores({"a": [1], "b": [0]}), scores({"a": [0], "b": [1]})) == 0.5  # mean of 1, 0
    # the score of a run is its mean over episodes: one bad episode does not make a better run worse
    assert probability_of_improvement({"a": [np.array([10.0, 10.0, -5.0])]}, {"a": [np.array([1.0, 1.0, 1.0])]}) == 1.0
    with pytest.raises(ValueError, match="no stratum"):
        probability_of_improvement(scores({"a": [1]}), scores({"b": [1]}))


def seeded_scores(n_seeds, rng, strata=("left", "right"), episodes=20):
    """Seeds of different skill (a per-seed offset) each with noisy episodes."""
    return {s: [rng.normal(rng.normal(0.0, 1.0), 0.5, episodes) for _ in range(n_seeds)] for s in strata}


def test_bootstrap_ci_contains_the_iqm_narrows_with_seeds_and_is_reproducible():
    rng = np.random.default_rng(1)
    few, many = seeded_scores(4, rng), seeded_scores(64, rng)
    widths = []
    for sample in (few, many):
        estimate = interval_estimate(pooled_iqm, sample, reps=500)
        low, high = estimate["ci"]
        assert low < estimate["value"] < high and estimate["value"] == pooled_iqm(sample)
        widths.append(high - low)
    assert widths[1] < widths[0] / 2, widths  # ~1/sqrt(seeds): 4 -> 64 seeds should narrow it ~4x
    assert stratified_bootstrap_ci(pooled_iqm, few, reps=300, seed=5) == stratified_bootstrap_ci(
        pooled_iqm, few, reps=300, seed=5
    )
    assert stratified_bootstrap_ci(pooled_iqm, few, reps=300, seed=5) != stratified_bootstrap_ci(
        pooled_iqm, few, reps=300, seed=6
    )
    # the unit is the seed: many episodes of one seed give no interval, whatever their spread
    assert stratified_bootstrap_ci(pooled_iqm, seeded_scores(1, rng, episodes=500)) is None
    assert interval_estimate(pooled_iqm, seeded_scores(1, rng))["ci"] is None


def test_bootstrap_ci_is_stratified():
    # within a stratum all seeds score the same, across strata they differ: resampling seeds within each
    # stratum cannot move the pooled IQM, resampling across strata would
    x = {"left": [np.zeros(4), np.zeros(4)], "right": [np.full(4, 10.0), np.full(4, 10.0)]}
    assert stratified_bootstrap_ci(pooled_iqm, x, reps=200) == (pooled_iqm(x), pooled_iqm(x))


def test_probability_of_improvement_ci():
    rng = np.random.default_rng(2)
    a, b = seeded_scores(8, rng), seeded_scores(8, rng)
    a_better = {s: [run + 3.0 for run in runs] for s, runs in a.items()}
    estimate = interval_estimate(probability_of_improvement, a_better, b, reps=300)
    low, high = estimate["ci"]
    assert 0.5 < low <= estimate["value"] <= high <= 1.0
    same = interval_estimate(probability_of_improvement, a, a, reps=300)
    assert same["value"] == 0.5 and same["ci"][0] < 0.5 < same["ci"][1]
