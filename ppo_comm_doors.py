"""PPO with communication (paper Algorithm 1) in a room of three doors, in CleanRL's ppo.py structure.

The tutorial domain (docs/new_domain.md): a copy of ppo_comm_merge.py (`diff` the two: only the domain differs).

    python ppo_comm_doors.py --comm-mode comm           # the paper's method (message latent from the VAE)
    python ppo_comm_doors.py --comm-mode none           # same network, zeros instead of the message
    python ppo_comm_doors.py --comm-mode oracle         # one-hot of the true door (upper bound)
    python ppo_comm_doors.py --resume runs/<run>/agent.pt --total-timesteps 100000        # train a run on
    python ppo_comm_doors.py --eval-only --checkpoint runs/<run>/agent.pt --eval-messages my.json
                                                        # -> runs/evals/<run>__my.json

Input that is not what an option asks for (a damaged or truncated checkpoint, an agent of the other domain, a
messages file that breaks a rule) stops the script with one line and exit code 2 (--debug: with the traceback).
"""

import os
import random
import time
from collections import deque
from dataclasses import dataclass
from typing import Literal

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.optim as optim
import tyro
from torch.distributions.categorical import Categorical
from torch.utils.tensorboard import SummaryWriter

from envs.cli import InputError, bad_input_exits, check_training_args
from envs.comm import CommWrapper, MessageSource, PrecomputedLatents
from envs.compile import CompiledLoss
from envs.evaluation import info_at
from envs.files import claim_dir
from envs.normalization import ObservationNorm
from envs.partners import UnreliablePartner, with_noisy_copies
from envs.runs import Script
from envs.wrappers import FinalInfoOnly

DOMAIN = "doors"
INTENT_OPTION = "door"  # reset(options={"door": ...}) and info["door"]
ENV_ARGS = ()  # Args passed to gym.make (and restored from a checkpoint by --eval-only)
ENV_ARGS_ADDED = {}  # their value in checkpoints made before they existed


def episode_facts(info) -> dict[str, float]:
    """What a finished episode is judged by besides its return, from its final info: TensorBoard
    charts/<name> during training, per-episode fields and their means in eval.json."""
    return {"found_exit": float(info["found_exit"]), "locked_door": float(info["locked_door"]), "steps": float(info["steps"])}


@dataclass
class Args:
    exp_name: str = os.path.basename(__file__)[: -len(".py")]
    """the name of this experiment"""
    seed: int = 1
    """seed of the experiment"""
    torch_deterministic: bool = True
    """set torch.backends.cudnn.deterministic, so that cuDNN uses deterministic algorithms only (CleanRL's flag: it
    matters for --cuda runs; CPU runs repeat from their seed either way)"""
    cuda: bool = False
    """if toggled, cuda will be enabled (the MLP is small: the CPU is usually as fast)"""
    compile_update: bool = False
    """compile the minibatch loss with torch.compile (envs.compile: inductor, needs a C++ compiler, else eager)"""
    capture_video: bool = False
    """write a GIF of the first evaluation episode, with the message the agent heard, beside the eval JSON"""
    debug: bool = False
    """on bad input (a damaged or foreign file, a messages file that breaks a rule) show the traceback too, not only
    the one-line error (or set SEEDS_DEBUG=1)"""

    # Algorithm specific arguments
    env_id: str = "ThreeDoors-v0"
    """the id of the environment"""
    total_timesteps: int = 50_000
    """total timesteps of the experiments (envs/domains/doors.py: under a minute on one core)"""
    learning_rate: float = 2.5e-4
    """the learning rate of the optimizer"""
    num_envs: int = 4
    """the number of parallel game environments"""
    async_envs: bool = False
    """step the environments in worker processes (gym.vector.AsyncVectorEnv); a step in the room is far too
    cheap for that to pay off"""
    num_steps: int = 128
    """the number of steps to run in each environment per policy rollout"""
    anneal_lr: bool = True
    """Toggle learning rate annealing for policy and value networks"""
    gamma: float = 0.99
    """the discount factor gamma"""
    gae_lambda: float = 0.95
    """the lambda for the general advantage estimation"""
    num_minibatches: int = 4
    """the number of mini-batches"""
    update_epochs: int = 4
    """the K epochs to update the policy"""
    norm_adv: bool = True
    """Toggles advantages normalization"""
    clip_coef: float = 0.2
    """the surrogate clipping coefficient"""
    clip_vloss: bool = True
    """Toggles whether or not to use a clipped loss for the value function, as per the paper."""
    ent_coef: float = 0.01
    """coefficient of the entropy"""
    vf_coef: float = 0.5
    """coefficient of the value function"""
    max_grad_norm: float = 0.5
    """the maximum norm for the gradient clipping"""
    target_kl: float | None = None
    """the target KL divergence threshold"""
    hidden_width: int = 64
    """units in each of the two hidden layers of the actor and of the critic"""
    norm_obs: bool = False
    """normalise the observations by running statistics kept in the agent (envs.normalization, as SB3's VecNormalize)"""

    # Communication
    comm_mode: Literal["comm", "none", "oracle"] = "comm"
    """comm: the message as --vae-checkpoint encodes it; none: zeros in its place; oracle: one-hot of the true door"""
    message_dim: int = 2
    """size of the message latent (envs/domains/doors.py: 2); must match the encoder (--vae-checkpoint)"""
    vae_checkpoint: str = "doors"
    """the message encoder: a shipped VAE (doors, doors_plain: the paper's kind) or a checkpoint path; or a
    baseline: keywords (one-hot of the keyword rules' intent; --message-dim 3), sbert[:<model>] (--message-dim 384)"""
    train_messages: str = "train"
    """phrasings the partner uses in training: a corpus split (train/test) or a JSON file {intent: [...]}"""
    on_unknown: Literal["error", "warn", "ignore"] = "error"
    """a phrasing the encoder's SBERT cannot read (more than half [UNK] word pieces: all-MiniLM-L6-v2 reads English,
    not Chinese or emoji, and such phrasings would all encode alike): an error, a warning, or ignored"""
    message_every: int = 1
    """the partner speaks at reset and every N steps, a new phrasing each time (1: every step, as in
    Algorithm 1; 0: only at reset)"""
    partner_deception: tuple[float, float] = (0.0, 0.0)
    """training partner names a wrong intent for the episode with a probability drawn per episode from [low, high] (a
    population of partners, Strouse et al. 2021); 0 0: truthful, as in the paper. Evaluation is always truthful"""
    partner_silence: tuple[float, float] = (0.0, 0.0)
    """training partner drops each message (zeros in the slot) with a probability drawn per episode from
    [low, high]; 0 0: never silent"""
    train_noise_copies: int = 0
    """the training partner also speaks this many noisy copies of each phrasing (envs.partners.augment, the robust
    encoder's noise), drawn once from --seed; 0: the clean phrasings, as in the paper. Evaluation stays clean"""

    # Checkpoints and evaluation
    runs_dir: str = "runs"
    """where the run directory <runs_dir>/<run> goes (TensorBoard logs, agent.pt, eval.json)"""
    save_every: int = 100
    """save <runs_dir>/<run>/agent.pt every N iterations (and at the end)"""
    resume: str = ""
    """continue the run of this checkpoint (runs/<run>/agent.pt) with its Args: only --total-timesteps (upwards),
    --save-every, --eval-episodes and --debug may be given anew; its evaluation so far is kept as eval_step<N>.json"""
    eval_episodes: int = 100
    """evaluation episodes at the end, balanced over the doors (0: no evaluation and no eval.json; --eval-only
    needs 1 or more)"""
    eval_messages: str = "test"
    """phrasings the partner uses in evaluation: test (unseen wording), train, or a JSON file"""
    eval_seed: int = 100_000
    """seed of the first evaluation episode (episode k uses eval_seed + k)"""
    eval_actions: Literal["greedy", "sampled"] = "greedy"
    """evaluation actions: greedy (argmax) or sampled from the policy (a generator seeded per episode)"""
    eval_only: bool = False
    """only evaluate --checkpoint (no training), into --eval-dir"""
    checkpoint: str = ""
    """the agent to evaluate with --eval-only: a run's agent.pt or a shipped agent (data/agents/...)"""
    eval_dir: str = ""
    """where --eval-only writes <agent>__<messages>.json (and .gif); default <runs_dir>/evals. Never beside the
    checkpoint: a run's eval.json and the shipped agents' folders stay as they are"""

    # to be filled in runtime (not options: tyro.conf.Suppress)
    batch_size: tyro.conf.Suppress[int] = 0
    """the batch size (computed in runtime)"""
    minibatch_size: tyro.conf.Suppress[int] = 0
    """the mini-batch size (computed in runtime)"""
    num_iterations: tyro.conf.Suppress[int] = 0
    """the number of iterations (computed in runtime)"""


def make_env(
    env_id,
    *,
    comm_mode,
    source,
    encoder,
    message_every,
    message_dim,
    env_kwargs,
    render_mode=None,
    partner=None,
    training=False,
):
    def thunk():
        env = gym.make(env_id, render_mode=render_mode, **env_kwargs)
        env = gym.wrappers.RecordEpisodeStatistics(env)
        env = CommWrapper(
            env,
            comm_mode,
            source,
            encoder=encoder,
            message_every=message_every,
            intent_key=INTENT_OPTION,
            message_dim=message_dim,
            partner=partner,
        )
        return FinalInfoOnly(env) if training else env  # the training loop reads only final_info

    return thunk


def layer_init(layer, std=np.sqrt(2), bias_const=0.0):
    torch.nn.init.orthogonal_(layer.weight, std)
    torch.nn.init.constant_(layer.bias, bias_const)
    return layer


class Agent(nn.Module):
    def __init__(self, obs_dim, n_actions, hidden_width=64, norm_obs=False):
        super().__init__()
        self.obs_norm = ObservationNorm(obs_dim) if norm_obs else nn.Identity()
        self.critic = nn.Sequential(
            layer_init(nn.Linear(obs_dim, hidden_width)),
            nn.Tanh(),
            layer_init(nn.Linear(hidden_width, hidden_width)),
            nn.Tanh(),
            layer_init(nn.Linear(hidden_width, 1), std=1.0),
        )
        self.actor = nn.Sequential(
            layer_init(nn.Linear(obs_dim, hidden_width)),
            nn.Tanh(),
            layer_init(nn.Linear(hidden_width, hidden_width)),
            nn.Tanh(),
            layer_init(nn.Linear(hidden_width, n_actions), std=0.01),
        )

    def get_value(self, x):
        return self.critic(self.obs_norm(x))

    def get_action_and_value(self, x, action=None):
        x = self.obs_norm(x)
        logits = self.actor(x)
        probs = Categorical(logits=logits, validate_args=False)  # the actor's logits are finite: skip the checks
        if action is None:
            action = probs.sample()
        return action, probs.log_prob(action), probs.entropy(), self.critic(x)

    def act(self, x):
        """Rollout sampling: the same draws as ``get_action_and_value(x)`` (tested) without building a torch
        ``Categorical``, which at 4 envs on a CPU costs more than the MLP; returns (action, logprob). The critic
        is left out: the training loop evaluates it on the whole rollout at once."""
        log_probs = torch.log_softmax(self.actor(self.obs_norm(x)), dim=-1)
        action = torch.multinomial(log_probs.exp(), 1, True).squeeze(-1)
        return action, log_probs.gather(-1, action.unsqueeze(-1)).squeeze(-1)


def compute_gae(rewards, values, dones, next_value, next_done, gamma, gae_lambda):
    """Generalised advantage estimation over a (num_steps, num_envs) rollout; ``dones[t]`` marks that
    ``obs[t]`` starts a new episode. Returns (advantages, returns) as tensors on the device of ``rewards``.

    CleanRL's loop, run on numpy views of the tensors: the same float32 operations in the same order, so the
    same numbers, without torch's per-operation overhead on rows of 4 values (~6x faster here)."""
    device = rewards.device
    rewards, values, dones, next_value, next_done = (x.cpu().numpy() for x in (rewards, values, dones, next_value, next_done))
    num_steps = rewards.shape[0]
    advantages = np.zeros_like(rewards)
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
    return torch.from_numpy(advantages).to(device), torch.from_numpy(advantages + values).to(device)


def ppo_loss(agent, obs, actions, logprobs, mb_advantages, returns, values, args):
    """CleanRL's PPO loss on one minibatch, and its diagnostics; a function, so that --compile-update can compile it."""
    _, newlogprob, entropy, newvalue = agent.get_action_and_value(obs, actions)
    logratio = newlogprob - logprobs
    ratio = logratio.exp()

    with torch.no_grad():
        # calculate approx_kl http://joschu.net/blog/kl-approx.html
        old_approx_kl = (-logratio).mean()
        approx_kl = ((ratio - 1) - logratio).mean()
        clipfrac = ((ratio - 1.0).abs() > args.clip_coef).float().mean()

    if args.norm_adv:
        mb_advantages = (mb_advantages - mb_advantages.mean()) / (mb_advantages.std() + 1e-8)

    # Policy loss
    pg_loss1 = -mb_advantages * ratio
    pg_loss2 = -mb_advantages * torch.clamp(ratio, 1 - args.clip_coef, 1 + args.clip_coef)
    pg_loss = torch.max(pg_loss1, pg_loss2).mean()

    # Value loss
    newvalue = newvalue.view(-1)
    if args.clip_vloss:
        v_loss_unclipped = (newvalue - returns) ** 2
        v_clipped = values + torch.clamp(newvalue - values, -args.clip_coef, args.clip_coef)
        v_loss_clipped = (v_clipped - returns) ** 2
        v_loss_max = torch.max(v_loss_unclipped, v_loss_clipped)
        v_loss = 0.5 * v_loss_max.mean()
    else:
        v_loss = 0.5 * ((newvalue - returns) ** 2).mean()

    entropy_loss = entropy.mean()
    loss = pg_loss - args.ent_coef * entropy_loss + v_loss * args.vf_coef
    return loss, pg_loss, v_loss, entropy_loss, old_approx_kl, approx_kl, clipfrac


SCRIPT = Script(DOMAIN, Args, make_env, Agent, INTENT_OPTION, episode_facts, ENV_ARGS, ENV_ARGS_ADDED, __doc__)


if __name__ == "__main__":
    args = tyro.cli(Args, description=__doc__)
    device = torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")

    if args.eval_only:  # --checkpoint evaluated into --eval-dir (envs.runs), no training
        SCRIPT.evaluate_checkpoint(args, device)
        raise SystemExit(0)

    with bad_input_exits(args.debug):  # checked before anything is written (the run's directory, its logs)
        args, saved = SCRIPT.resume(args)  # --resume: the run's own Args and checkpoint; it trains on to its budget
        check_training_args(args)  # seeds, counts, a budget of at least one batch
        train_source = MessageSource.resolve(args.train_messages, DOMAIN)
        if args.train_noise_copies < 0:
            raise InputError(f"--train-noise-copies {args.train_noise_copies}: a number of copies, 0 or more")
        if args.train_noise_copies:  # fixed for the run, encoded once with the rest
            train_source = with_noisy_copies(train_source, args.train_noise_copies, args.seed)
            print(f"training partner: {sum(map(len, train_source.phrasings.values()))} phrasings, {train_source.name}")
        eval_source = MessageSource.resolve(args.eval_messages, DOMAIN)  # heard at the end, checked now
    args.batch_size = int(args.num_envs * args.num_steps)
    args.minibatch_size = int(args.batch_size // args.num_minibatches)
    args.num_iterations = args.total_timesteps // args.batch_size
    run_dir = SCRIPT.run_dir(args, saved)  # a new one, or the resumed run's (which exits if it has nothing to do)

    # TRY NOT TO MODIFY: seeding
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.backends.cudnn.deterministic = args.torch_deterministic

    # env setup: the partner speaks the training phrasings, encoded once here (the envs get a latent
    # table, not SBERT); SAME_STEP autoreset keeps CleanRL's rollout semantics (no extra transition across
    # episode boundaries), episode stats come in infos["final_info"]. The encoder is made after seeding, as it
    # always was (a VAE's construction draws from torch's generator), and must read every phrasing of the run
    with bad_input_exits(args.debug):
        encoder = SCRIPT.load_message_encoder(args, train_source, eval_source)
        if saved is None:  # this run's alone: another one of the same name started in the same second is refused
            claim_dir(run_dir)
    writer = SummaryWriter(str(run_dir))
    writer.add_text(
        "hyperparameters",
        "|param|value|\n|-|-|\n%s" % ("\n".join([f"|{key}|{value}|" for key, value in vars(args).items()])),
    )
    train_latents = PrecomputedLatents(encoder, train_source) if encoder is not None else None
    partner = UnreliablePartner(args.partner_deception, args.partner_silence)
    vector_env = gym.vector.AsyncVectorEnv if args.async_envs else gym.vector.SyncVectorEnv
    envs = vector_env(
        [
            make_env(
                args.env_id,
                comm_mode=args.comm_mode,
                source=train_source,
                encoder=train_latents,
                message_every=args.message_every,
                message_dim=args.message_dim,
                env_kwargs=SCRIPT.env_kwargs(args),
                partner=partner,
                training=True,
            )
            for _ in range(args.num_envs)
        ],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
    )
    assert isinstance(envs.single_action_space, gym.spaces.Discrete), "only discrete action space is supported"
    obs_dim = int(np.prod(envs.single_observation_space.shape))
    n_actions = int(envs.single_action_space.n)

    agent = Agent(obs_dim, n_actions, args.hidden_width, args.norm_obs).to(device)
    # fused: Adam's update in one kernel instead of a Python loop over the 12 tensors (same rule; rounding differs
    # in the 7th digit), a quarter of each minibatch step at this network size
    optimizer = optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5, fused=True)
    minibatch_loss = CompiledLoss(ppo_loss, args.compile_update)  # ppo_loss itself unless --compile-update
    start_iteration, global_step = 1, 0
    if saved is not None:
        agent.load_state_dict(saved["model"])
        optimizer.load_state_dict(saved["optimizer"])
        start_iteration, global_step = saved["iteration"] + 1, saved["global_step"]
        print(f"resuming {run_dir} at iteration {start_iteration}, step {global_step}")

    # ALGO Logic: Storage setup
    obs = torch.zeros((args.num_steps, args.num_envs) + envs.single_observation_space.shape).to(device)
    actions = torch.zeros((args.num_steps, args.num_envs) + envs.single_action_space.shape).to(device)
    logprobs = torch.zeros((args.num_steps, args.num_envs)).to(device)
    rewards = torch.zeros((args.num_steps, args.num_envs)).to(device)
    dones = torch.zeros((args.num_steps, args.num_envs)).to(device)

    # TRY NOT TO MODIFY: start the game
    start_time, start_step = time.time(), global_step
    recent_returns = deque(maxlen=100)  # the progress line's mean return (SB3's ep_rew_mean)
    next_obs, _ = envs.reset(seed=args.seed + 1000 * (start_iteration - 1))
    next_obs = torch.from_numpy(next_obs).to(device)
    next_done = torch.zeros(args.num_envs).to(device)

    for iteration in range(start_iteration, args.num_iterations + 1):
        # Annealing the rate if instructed to do so.
        if args.anneal_lr:
            frac = 1.0 - (iteration - 1.0) / args.num_iterations
            lrnow = frac * args.learning_rate
            optimizer.param_groups[0]["lr"] = lrnow

        for step in range(0, args.num_steps):
            global_step += args.num_envs
            obs[step] = next_obs
            dones[step] = next_done

            # ALGO LOGIC: action logic (inference mode: no autograd bookkeeping while acting)
            with torch.inference_mode():
                action, logprob = agent.act(next_obs)
            actions[step] = action
            logprobs[step] = logprob

            # TRY NOT TO MODIFY: execute the game and log data.
            next_obs, reward, terminations, truncations, infos = envs.step(action.cpu().numpy())
            next_done = np.logical_or(terminations, truncations)
            rewards[step] = torch.from_numpy(reward).to(device)
            next_obs, next_done = torch.from_numpy(next_obs).to(device), torch.from_numpy(next_done).float().to(device)

            if "final_info" in infos:
                final = infos["final_info"]
                for i in np.flatnonzero(final.get("_episode", [])):
                    writer.add_scalar("charts/episodic_return", final["episode"]["r"][i], global_step)
                    recent_returns.append(float(final["episode"]["r"][i]))
                    writer.add_scalar("charts/episodic_length", final["episode"]["l"][i], global_step)
                    for name, value in episode_facts(info_at(final, i)).items():
                        writer.add_scalar(f"charts/{name}", value, global_step)

        # the critic's values of the rollout in one batch (the networks do not change during a rollout: the same
        # values as CleanRL's step-by-step calls, up to float rounding), and bootstrap value if not done
        with torch.no_grad():
            values = agent.get_value(obs.reshape((-1,) + envs.single_observation_space.shape)).reshape(obs.shape[:2])
            next_value = agent.get_value(next_obs).reshape(1, -1)
            advantages, returns = compute_gae(rewards, values, dones, next_value, next_done, args.gamma, args.gae_lambda)

        # flatten the batch
        b_obs = obs.reshape((-1,) + envs.single_observation_space.shape)
        b_logprobs = logprobs.reshape(-1)
        b_actions = actions.reshape((-1,) + envs.single_action_space.shape)
        b_advantages = advantages.reshape(-1)
        b_returns = returns.reshape(-1)
        b_values = values.reshape(-1)

        # Optimizing the policy and value network
        b_inds = np.arange(args.batch_size)
        clipfracs = []
        for epoch in range(args.update_epochs):
            np.random.shuffle(b_inds)
            for start in range(0, args.batch_size, args.minibatch_size):
                end = start + args.minibatch_size
                mb_inds = torch.from_numpy(b_inds[start:end])  # one index tensor for the 6 lookups below
                minibatch = (b_obs, b_actions.long(), b_logprobs, b_advantages, b_returns, b_values)
                loss, pg_loss, v_loss, entropy_loss, old_approx_kl, approx_kl, clipfrac = minibatch_loss(
                    agent, *(x[mb_inds] for x in minibatch), args
                )
                clipfracs += [clipfrac.item()]

                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm, foreach=True)  # same norm, one call
                optimizer.step()

            if args.target_kl is not None and approx_kl > args.target_kl:
                break

        if args.norm_obs:  # between iterations only: the rollout's log-probs stay those the update recomputes
            agent.obs_norm.update(b_obs)

        y_pred, y_true = b_values.cpu().numpy(), b_returns.cpu().numpy()
        var_y = np.var(y_true)
        explained_var = np.nan if var_y == 0 else 1 - np.var(y_true - y_pred) / var_y

        # TRY NOT TO MODIFY: record rewards for plotting purposes
        writer.add_scalar("charts/learning_rate", optimizer.param_groups[0]["lr"], global_step)
        writer.add_scalar("losses/value_loss", v_loss.item(), global_step)
        writer.add_scalar("losses/policy_loss", pg_loss.item(), global_step)
        writer.add_scalar("losses/entropy", entropy_loss.item(), global_step)
        writer.add_scalar("losses/old_approx_kl", old_approx_kl.item(), global_step)
        writer.add_scalar("losses/approx_kl", approx_kl.item(), global_step)
        writer.add_scalar("losses/clipfrac", np.mean(clipfracs), global_step)
        writer.add_scalar("losses/explained_variance", explained_var, global_step)
        sps = int((global_step - start_step) / (time.time() - start_time))
        writer.add_scalar("charts/SPS", sps, global_step)
        if iteration % 10 == 0 or iteration == args.num_iterations:
            eta = (args.total_timesteps - global_step) / max(sps, 1)
            recent = (
                f"return {np.mean(recent_returns):.2f} (last {len(recent_returns)} episodes)"
                if recent_returns
                else "return - (no episode finished yet)"
            )
            print(
                f"iteration {iteration}/{args.num_iterations}  step {global_step}  SPS {sps}  {recent}  "
                f"ETA {eta / 60:.1f} min",
                flush=True,
            )
        if iteration % args.save_every == 0 or iteration == args.num_iterations:
            SCRIPT.save_agent(run_dir / "agent.pt", agent, optimizer, args, iteration, global_step, obs_dim, n_actions)

    envs.close()
    writer.close()
    SCRIPT.finish(args, agent, encoder, run_dir, start_iteration, global_step, device)  # keeps an earlier eval, evaluates
