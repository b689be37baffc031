"""--norm-obs and --hidden-width: the running statistics are those of all observations seen, they travel in the
checkpoint (an evaluation from agent.pt is the run's own), and the defaults build today's network."""

import json

import numpy as np
import pytest
import torch
from conftest import find_run, run_script

from envs.normalization import ObservationNorm


def test_running_statistics_are_those_of_every_batch_together():
    rng = np.random.default_rng(0)
    batches = [rng.normal(loc=[3.0, -1.0, 0.0], scale=[2.0, 0.5, 1e-3], size=(n, 3)) for n in (7, 128, 1, 40)]
    norm = ObservationNorm(3)
    for batch in batches:
        norm.update(torch.tensor(batch, dtype=torch.float32))
    everything = np.concatenate([b.astype(np.float32) for b in batches]).astype(np.float64)
    np.testing.assert_allclose(norm.mean.numpy(), everything.mean(0), rtol=1e-6, atol=1e-9)
    # the prior (variance 1 at a count of 1e-8, SB3's start) adds 1e-8 / n to the variance: seen in the 1e-6 column
    np.testing.assert_allclose(norm.var.numpy(), everything.var(0), rtol=1e-5, atol=1e-10)
    x = torch.tensor(everything, dtype=torch.float32)
    normalised = norm(x).numpy()
    np.testing.assert_allclose(normalised[:, :2].mean(0), 0.0, atol=1e-4)
    np.testing.assert_allclose(normalised[:, :2].std(0), 1.0, atol=1e-3)
    assert np.abs(normalised).max() <= 10.0  # SB3's clip


def test_a_fresh_norm_passes_observations_through():
    x = torch.randn(5, 4)
    torch.testing.assert_close(ObservationNorm(4)(x), x)


@pytest.mark.parametrize("script", ["ppo_comm_lander", "ppo_comm_merge", "ppo_comm_overcooked"])
def test_default_network_is_the_one_the_shipped_agents_have(script):
    module = __import__(script)
    torch.manual_seed(0)
    agent = module.Agent(10, 4)
    assert isinstance(agent.obs_norm, torch.nn.Identity)
    assert [tuple(p.shape) for p in agent.parameters()][:2] == [(64, 10), (64,)]
    assert all(not key.startswith("obs_norm") for key in agent.state_dict())  # old checkpoints load unchanged
    wide = module.Agent(10, 4, hidden_width=128, norm_obs=True)
    assert tuple(wide.critic[0].weight.shape) == (128, 10)
    assert {"obs_norm.mean", "obs_norm.var", "obs_norm.count"} <= set(wide.state_dict())


def test_normalised_run_evaluates_from_its_checkpoint_as_it_did_at_the_end(tmp_path):
    """Trained with --norm-obs --hidden-width 32: the checkpoint holds the statistics of every rollout (folded in
    after each PPO update), and --eval-only from it repeats the run's own evaluation exactly."""
    common = ["--comm-mode", "oracle", "--num-envs", "2", "--num-steps", "64", "--eval-episodes", "3"]
    run_script(
        "ppo_comm_lander.py",
        *common,
        "--total-timesteps",
        "384",
        "--norm-obs",
        "--hidden-width",
        "32",
        "--runs-dir",
        tmp_path / "runs",
        "--exp-name",
        "norm",
    )
    run = find_run(tmp_path, "DangerZoneLander-v0__norm", "oracle")
    saved = torch.load(run / "agent.pt", weights_only=False)
    assert saved["args"]["norm_obs"] and saved["args"]["hidden_width"] == 32
    assert saved["model"]["obs_norm.count"].item() == pytest.approx(3 * 128, abs=1e-3)  # 3 iterations of 128
    assert saved["model"]["critic.0.weight"].shape == (32, saved["obs_dim"])
    assert not torch.equal(saved["model"]["obs_norm.mean"], torch.zeros_like(saved["model"]["obs_norm.mean"]))
    run_script(
        "ppo_comm_lander.py",
        "--eval-only",
        "--checkpoint",
        run / "agent.pt",
        "--eval-messages",
        "test",
        "--eval-episodes",
        "3",
        "--eval-dir",
        tmp_path / "evals",
    )
    trained = json.loads((run / "eval.json").read_text())
    again = json.loads(next((tmp_path / "evals").glob("*.json")).read_text())
    assert [e["return"] for e in again["episodes"]] == [e["return"] for e in trained["episodes"]]
