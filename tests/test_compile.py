"""--compile-update: the compiled minibatch update tracks the eager one, and without a C++ compiler the script
says so in one line and trains eagerly."""

import copy

import numpy as np
import pytest
import torch
from conftest import find_run, run_script

from envs.compile import CompiledLoss

STEPS = 300  # minibatch updates compared
TOLERANCE = {"rtol": 1e-3, "atol": 1e-5}  # float32 rounding of fused kernels, grown over 300 Adam steps


def updates(loss_fn, agent, batch, args, steps=STEPS, minibatch=128, seed=0):
    """``steps`` PPO minibatch updates of ``agent`` (fused Adam, clipped gradients, as the scripts run them) on
    minibatches drawn from ``batch`` with a seeded generator; returns the losses of every step."""
    optimizer = torch.optim.Adam(agent.parameters(), lr=3e-4, eps=1e-5, fused=True)
    generator = torch.Generator().manual_seed(seed)
    losses = []
    for _ in range(steps):
        idx = torch.randint(0, batch["obs"].shape[0], (minibatch,), generator=generator)
        out = loss_fn(agent, *(batch[k][idx] for k in ("obs", "actions", "logprobs", "advantages", "returns", "values")), args)
        optimizer.zero_grad()
        out[0].backward()
        torch.nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm, foreach=True)
        optimizer.step()
        losses.append([x.item() for x in out])
    return np.array(losses)


@pytest.mark.parametrize("clip_vloss", [True, False])
def test_compiled_update_tracks_the_eager_one(clip_vloss):
    script = __import__("ppo_comm_lander")
    args = script.Args(clip_vloss=clip_vloss)
    torch.manual_seed(0)
    obs_dim, n_actions, size = 10, 4, 2048
    agent = script.Agent(obs_dim, n_actions)
    with torch.no_grad():
        obs = torch.randn(size, obs_dim)
        actions = torch.randint(0, n_actions, (size,))
        _, logprobs, _, values = agent.get_action_and_value(obs, actions)
    batch = {
        "obs": obs,
        "actions": actions,
        "logprobs": logprobs,
        "advantages": torch.randn(size),
        "returns": values.view(-1) + torch.randn(size),
        "values": values.view(-1),
    }
    initial = copy.deepcopy(agent.state_dict())
    eager_agent, compiled_agent = agent, copy.deepcopy(agent)
    eager = updates(script.ppo_loss, eager_agent, batch, args)
    compiled = updates(CompiledLoss(script.ppo_loss, True), compiled_agent, batch, args)
    np.testing.assert_allclose(compiled, eager, **TOLERANCE)  # every loss term and diagnostic, every step
    for (name, a), b in zip(eager_agent.state_dict().items(), compiled_agent.state_dict().values()):
        torch.testing.assert_close(b, a, **TOLERANCE, msg=name)
    assert (eager_agent.critic[0].weight - initial["critic.0.weight"]).abs().max() > 1e-3  # the updates moved it


def tiny_compiled_run(tmp_path, exp_name, env=None):
    """A two-iteration lander run with --compile-update, no evaluation."""
    argv = ("--compile-update", "--comm-mode", "none", "--num-envs", "2", "--num-steps", "64", "--total-timesteps", "256")
    argv += ("--eval-episodes", "0", "--runs-dir", tmp_path / "runs", "--exp-name", exp_name)
    return run_script("ppo_comm_lander.py", *argv, env=env)


def test_without_a_compiler_the_script_says_so_and_trains_eagerly(tmp_path):
    proc = tiny_compiled_run(tmp_path, "nocxx", env={"CXX": "/nonexistent/g++"})
    lines = [line for line in proc.stderr.splitlines() if "--compile-update" in line]
    assert lines == ["--compile-update: no C++ compiler (/nonexistent/g++ not on the PATH); the update runs eagerly"]
    assert (find_run(tmp_path, "DangerZoneLander-v0__nocxx", "none") / "agent.pt").exists()


def test_a_compiled_run_trains_and_says_how_long_compiling_took(tmp_path):
    proc = tiny_compiled_run(tmp_path, "cxx")
    assert "--compile-update: the loss compiled in " in proc.stdout
    saved = torch.load(find_run(tmp_path, "DangerZoneLander-v0__cxx", "none") / "agent.pt", weights_only=False)
    assert saved["args"]["compile_update"] and saved["iteration"] == 2
