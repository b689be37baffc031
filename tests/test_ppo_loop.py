"""The PPO scripts' training loop, sped up, still computes what CleanRL's loop computes.

The rollout runs under ``torch.inference_mode``, the training envs pass on infos only at episode ends
(``FinalInfoOnly``), observations and rewards become tensors without copies, GAE runs on numpy views, the
minibatch update skips ``Categorical``'s argument checks and clips gradients in one ``foreach`` call. None of
that may change a number: a script run must end with bit-for-bit the weights of the plain loop below (the loop
as these scripts ran it before, CleanRL's ``ppo.py`` with ``Agent.act`` in the rollout), from the same seed,
over a few iterations of hundreds of steps. Two changes do round differently from CleanRL, so both loops make
them and each is tested on its own: the fused Adam kernel (it is Adam), and the critic's values of a rollout
computed in one batch after it (they are the step-by-step values, to float rounding).
"""

import random

import gymnasium as gym
import numpy as np
import pytest
import torch
import torch.nn as nn
import torch.optim as optim
from conftest import REPO, find_run, run_script
from torch.distributions.categorical import Categorical

from envs.comm import MessageSource
from envs.partners import UnreliablePartner


def plain_gae(rewards, values, dones, next_value, next_done, gamma, gae_lambda):
    num_steps = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    lastgaelam = 0
    for t in reversed(range(num_steps)):
        if t == num_steps - 1:
            nextnonterminal = 1.0 - next_done
            nextvalues = next_value
        else:
            nextnonterminal = 1.0 - dones[t + 1]
            nextvalues = values[t + 1]
        delta = rewards[t] + gamma * nextvalues * nextnonterminal - values[t]
        advantages[t] = lastgaelam = delta + gamma * gae_lambda * nextnonterminal * lastgaelam
    return advantages, advantages + values


def plain_loop(script, args) -> dict:
    """CleanRL's ppo.py loop on ``script``'s envs and Agent; returns the final state_dict."""
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    source = MessageSource.resolve(args.train_messages, script.DOMAIN)
    partner = UnreliablePartner(args.partner_deception, args.partner_silence)
    envs = gym.vector.SyncVectorEnv(
        [
            script.make_env(
                args.env_id,
                comm_mode=args.comm_mode,
                source=source,
                encoder=None,
                message_every=args.message_every,
                message_dim=args.message_dim,
                env_kwargs=script.SCRIPT.env_kwargs(args),
                partner=partner,
            )
            for _ in range(args.num_envs)
        ],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
    )
    agent = script.Agent(int(np.prod(envs.single_observation_space.shape)), int(envs.single_action_space.n))
    optimizer = optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5, fused=True)
    batch_size = args.num_envs * args.num_steps
    minibatch_size = batch_size // args.num_minibatches
    num_iterations = args.total_timesteps // batch_size
    obs = torch.zeros((args.num_steps, args.num_envs) + envs.single_observation_space.shape)
    actions = torch.zeros((args.num_steps, args.num_envs) + envs.single_action_space.shape)
    logprobs, rewards, dones = (torch.zeros((args.num_steps, args.num_envs)) for _ in range(3))
    next_obs, _ = envs.reset(seed=args.seed)
    next_obs = torch.Tensor(next_obs)
    next_done = torch.zeros(args.num_envs)
    for iteration in range(1, num_iterations + 1):
        optimizer.param_groups[0]["lr"] = (1.0 - (iteration - 1.0) / num_iterations) * args.learning_rate
        for step in range(args.num_steps):
            obs[step] = next_obs
            dones[step] = next_done
            with torch.no_grad():
                action, logprob = agent.act(next_obs)
            actions[step] = action
            logprobs[step] = logprob
            next_obs, reward, terminations, truncations, infos = envs.step(action.cpu().numpy())
            next_done = np.logical_or(terminations, truncations)
            rewards[step] = torch.tensor(reward).view(-1)
            next_obs, next_done = torch.Tensor(next_obs), torch.Tensor(next_done)
        with torch.no_grad():
            values = agent.get_value(obs.reshape((-1,) + envs.single_observation_space.shape)).reshape(obs.shape[:2])
            next_value = agent.get_value(next_obs).reshape(1, -1)
            advantages, returns = plain_gae(rewards, values, dones, next_value, next_done, args.gamma, args.gae_lambda)
        b_obs = obs.reshape((-1,) + envs.single_observation_space.shape)
        b_logprobs, b_actions = logprobs.reshape(-1), actions.reshape((-1,) + envs.single_action_space.shape)
        b_advantages, b_returns, b_values = advantages.reshape(-1), returns.reshape(-1), values.reshape(-1)
        b_inds = np.arange(batch_size)
        for epoch in range(args.update_epochs):
            np.random.shuffle(b_inds)
            for start in range(0, batch_size, minibatch_size):
                mb_inds = b_inds[start : start + minibatch_size]
                x = b_obs[mb_inds]
                probs = Categorical(logits=agent.actor(x))
                newlogprob = probs.log_prob(b_actions.long()[mb_inds])
                entropy, newvalue = probs.entropy(), agent.critic(x)
                logratio = newlogprob - b_logprobs[mb_inds]
                ratio = logratio.exp()
                mb_advantages = b_advantages[mb_inds]
                mb_advantages = (mb_advantages - mb_advantages.mean()) / (mb_advantages.std() + 1e-8)
                pg_loss = torch.max(
                    -mb_advantages * ratio, -mb_advantages * torch.clamp(ratio, 1 - args.clip_coef, 1 + args.clip_coef)
                ).mean()
                newvalue = newvalue.view(-1)
                v_clipped = b_values[mb_inds] + torch.clamp(newvalue - b_values[mb_inds], -args.clip_coef, args.clip_coef)
                v_loss = 0.5 * torch.max((newvalue - b_returns[mb_inds]) ** 2, (v_clipped - b_returns[mb_inds]) ** 2).mean()
                loss = pg_loss - args.ent_coef * entropy.mean() + v_loss * args.vf_coef
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()
    envs.close()
    return agent.state_dict()


@pytest.mark.parametrize(
    "domain, env_id, steps, num_envs", [("lander", "DangerZoneLander-v0", 1536, 4), ("merge", "SideMerge-v0", 768, 2)]
)
def test_script_loop_gives_the_plain_loops_weights(domain, env_id, steps, num_envs, tmp_path, monkeypatch):
    script = __import__(f"ppo_comm_{domain}")
    argv = [
        "--comm-mode",
        "oracle",
        "--seed",
        "3",
        "--total-timesteps",
        str(steps),
        "--num-envs",
        str(num_envs),
        "--eval-episodes",
        "0",
        "--no-async-envs",
    ]
    run_script(REPO / f"ppo_comm_{domain}.py", *argv, cwd=tmp_path, env={"OMP_NUM_THREADS": "1"})
    saved = torch.load(find_run(tmp_path, f"{env_id}__ppo_comm_{domain}", "oracle") / "agent.pt", weights_only=True)
    assert saved["iteration"] == 3

    args = script.Args(comm_mode="oracle", seed=3, total_timesteps=steps, num_envs=num_envs)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the script ran
    try:
        expected = plain_loop(script, args)
    finally:
        torch.set_num_threads(threads)
    assert expected.keys() == saved["model"].keys()
    different = [name for name in expected if not torch.equal(expected[name], saved["model"][name])]
    assert not different, f"weights differ from the plain loop's: {different}"
    untrained = script.Agent(saved["obs_dim"], saved["n_actions"]).state_dict()
    assert any(not torch.equal(expected[k], untrained[k]) for k in expected)  # it did train


def test_fused_adam_is_adam():
    # the scripts use Adam's fused kernel; over 300 steps of a small regression it tracks PyTorch's per-tensor Adam
    # to float32 rounding (the two are not bit-for-bit: they order the same arithmetic differently)
    torch.manual_seed(0)
    nets = [nn.Sequential(nn.Linear(10, 64), nn.Tanh(), nn.Linear(64, 4)) for _ in range(2)]
    nets[1].load_state_dict(nets[0].state_dict())
    optimizers = [
        optim.Adam(nets[0].parameters(), lr=1e-3, eps=1e-5),
        optim.Adam(nets[1].parameters(), lr=1e-3, eps=1e-5, fused=True),
    ]
    x, y = torch.randn(256, 10), torch.randn(256, 4)
    for _ in range(300):
        for net, optimizer in zip(nets, optimizers):
            loss = ((net(x) - y) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    moved = max((a - b).abs().max().item() for a, b in zip(nets[0].parameters(), nets[1].parameters()))
    assert moved < 1e-4
    assert ((nets[0](x) - y) ** 2).mean() < 0.9 * (y**2).mean()  # and it learned something


@pytest.mark.parametrize(
    "script, n_actions",
    [("ppo_comm_lander", 5), ("ppo_comm_merge", 5), ("ppo_comm_overcooked", 5), ("ppo_comm_overcooked", [5, 3])],
)
def test_rollout_sampling_matches_the_categorical(script, n_actions):
    # Agent.act replaces torch's Categorical in the rollout for speed; it must draw the same actions with the
    # same log-probabilities, or the PPO ratio would be computed against the wrong policy ([5, 3]: the
    # Overcooked cook that speaks, one categorical per action head)
    agent_class = __import__(script).Agent
    torch.manual_seed(0)
    agent = agent_class(12, n_actions)
    obs = torch.randn(256, 12) * 3
    for seed in range(10):
        torch.manual_seed(seed)
        action, logprob, _, _ = agent.get_action_and_value(obs)
        torch.manual_seed(seed)
        fast_action, fast_logprob = agent.act(obs)
        assert torch.equal(action, fast_action)
        torch.testing.assert_close(logprob, fast_logprob)
        _, again, _, _ = agent.get_action_and_value(obs, action)  # the update's log-probability of the same draw
        torch.testing.assert_close(again, logprob)
    heads = action.T if action.dim() == 2 else action[None]
    for head, n in zip(heads, [n_actions] if isinstance(n_actions, int) else n_actions):
        assert len(set(head.tolist())) == n  # every action drawn: the comparison covers the whole distribution


@pytest.mark.parametrize("obs_dim", [10, 27, 416])  # lander, merge and merge with frozen SBERT messages
def test_batched_critic_values_equal_the_step_by_step_ones(obs_dim):
    # the scripts evaluate the critic on a whole (128 steps x 4 envs) rollout at once, not at every step
    torch.manual_seed(obs_dim)
    agent = __import__("ppo_comm_lander").Agent(obs_dim, 4)
    obs = torch.randn(128, 4, obs_dim) * 2
    with torch.no_grad():
        step_by_step = torch.stack([agent.get_value(obs[t]).flatten() for t in range(128)])
        batched = agent.get_value(obs.reshape(-1, obs_dim)).reshape(128, 4)
    torch.testing.assert_close(batched, step_by_step, rtol=1e-6, atol=1e-6)
    assert step_by_step.std() > 0.05  # values that vary: the comparison is not between constants
