"""The bookkeeping of a PPO script's run, the same in every script and off its training path: the checkpoint (save,
the Args it was trained with, ``--resume``), ``--eval-only``, the message encoder, and the evaluation at the end on
unseen wording. As CleanRL's ``cleanrl_utils/evals``, it is handed what is the script's own (its Args class,
``make_env``, ``Agent``, domain and episode facts) and imports nothing from a script::

    SCRIPT = Script(DOMAIN, Args, make_env, Agent, INTENT_OPTION, episode_facts, ENV_ARGS, ENV_ARGS_ADDED, __doc__)

The training loop stays in the script; it asks ``SCRIPT`` for the run's Args and directory before it starts, saves
with ``SCRIPT.save_agent`` and ends with ``SCRIPT.finish``. Table 1 and robustness.py load agents through the same
``Script`` (``envs.experiments.load_agent``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import tyro

from envs.checkpoint import read_agent, save_atomically, with_digests
from envs.cli import InputError, bad_input_exits, check_at_least
from envs.comm import MessageSource, check_source
from envs.domains import CORPORA
from envs.evaluation import evaluate_policy, evaluated_step, keep_earlier_eval, save_gif, summarise, write_eval
from envs.files import git_commit

COMMIT = git_commit()  # recorded in every checkpoint
RESUME_OPTIONS = ("total_timesteps", "save_every", "eval_episodes", "debug", "compile_update")  # --resume may set anew
# the Args --eval-only takes from the checkpoint: the observation must be built as in training
BUILT_AS_TRAINED = ("comm_mode", "message_dim", "vae_checkpoint", "env_id", "message_every")
NETWORK_ADDED = {"hidden_width": 64, "norm_obs": False}  # the network of checkpoints that predate those options


def messages_name(messages: str) -> str:
    """How a file name says which messages were heard: a corpus split, or the stem of a messages file."""
    return messages if messages in ("train", "test") else Path(messages).stem


@dataclass(frozen=True, eq=False)  # compared and hashed by identity: it holds classes and functions
class Script:
    """What a PPO script hands its bookkeeping: its domain and the pieces of it the bookkeeping calls."""

    domain: str
    Args: type  # the script's tyro dataclass
    make_env: Callable  # make_env(env_id, *, comm_mode, source, encoder, ...) -> a thunk, as the script defines it
    Agent: type  # Agent(obs_dim, n_actions, hidden_width, norm_obs)
    intent_option: str  # reset(options={intent_option: ...}) and info[intent_option]
    episode_facts: Callable  # episode_facts(final info) -> {name: value}
    env_args: tuple[str, ...] = ()  # Args passed to gym.make (restored from a checkpoint by --eval-only)
    env_args_added: dict = field(default_factory=dict)  # their value in checkpoints made before they existed
    description: str = ""  # the script's docstring: --resume parses its command line again
    # an agent that also speaks (ppo_comm_overcooked.py): the Args of its voice (restored by --eval-only too), and
    # voice(args) -> (make_env kwargs, eval.json fields) for its evaluation; (None: the agent only listens)
    voice_args: tuple[str, ...] = ()
    voice: Callable | None = None
    # how --eval-only names the messages in its file name (default: those the agent hears, messages_name)
    eval_name: Callable | None = None

    def env_kwargs(self, args) -> dict:
        """The Args the env is made with (``gym.make``'s keyword arguments)."""
        return {key: getattr(args, key) for key in self.env_args}

    def saved_args(self, saved) -> dict:
        """A checkpoint's Args, with ``env_args_added``'s value for an env argument it predates (its env had none)
        and today's network where it predates --hidden-width and --norm-obs."""
        return {**NETWORK_ADDED, **self.env_args_added, **saved["args"]}

    def save_agent(self, path, agent, optimizer, args, iteration, global_step, obs_dim, n_actions):
        """Weights + optimizer + vars(args) + what is needed to rebuild the observation, written atomically, with the
        SHA-256 of the weights and of the optimizer state (envs.checkpoint: checked on load)."""
        checkpoint = {
            "model": agent.state_dict(),
            "optimizer": optimizer.state_dict(),
            "args": vars(args),
            "iteration": iteration,
            "global_step": global_step,
            "obs_dim": obs_dim,
            "n_actions": n_actions,
            "domain": self.domain,
            "intents": list(CORPORA[self.domain].intents),
            "commit": COMMIT,
        }
        with bad_input_exits(args.debug):  # a full disk: one line naming the file, the last checkpoint kept as it was
            save_atomically(path, with_digests(checkpoint, ("model", "optimizer")))

    def resumed_args(self, saved, resume):
        """The Args of the run that ``saved`` (its agent.pt, at path ``resume``) continues, with this command line
        on top: the options of RESUME_OPTIONS (--total-timesteps only upwards); any other option that differs from
        the run's is an InputError that names it, so nothing given is dropped silently."""
        Args, fields = self.Args, self.Args.__dataclass_fields__
        run = Args(**{k: tuple(v) if isinstance(v, list) else v for k, v in self.saved_args(saved).items() if k in fields})
        run.resume = resume
        args = tyro.cli(Args, default=run, description=self.description)  # the command line again, over the run's Args
        refused = [k for k in fields if getattr(args, k) != getattr(run, k) and k not in RESUME_OPTIONS]
        if refused:
            given = ", ".join(f"--{k.replace('_', '-')} (the run has {getattr(run, k)!r})" for k in refused)
            raise InputError(
                f"{resume}: --resume continues the run with its own options, and {given} cannot change "
                "(only --total-timesteps upwards, --save-every, --eval-episodes, --debug, --compile-update); start a new run "
                "for other settings"
            )
        if args.total_timesteps < run.total_timesteps:
            raise InputError(
                f"{resume}: --total-timesteps {args.total_timesteps} is below the run's "
                f"{run.total_timesteps}; --resume can only raise it"
            )
        return args

    def resume(self, args):
        """(Args, checkpoint) of the run to train: with --resume, the run's own Args (``resumed_args``) and its
        checkpoint, checked (an agent of this domain, not damaged, with its optimizer); else ``args`` and None."""
        if not args.resume:
            return args, None
        saved = read_agent(args.resume, self.domain, for_resume=True)
        return self.resumed_args(saved, args.resume), saved

    def run_dir(self, args, saved) -> Path:
        """The run's directory: a new <runs_dir>/<env>__<exp_name>__<comm_mode>__<seed>__<time>, or the resumed
        run's. A resumed run that has trained its iterations and has its evaluation ends the script here: a
        finished evaluation is never redone or overwritten."""
        if saved is None:
            return Path(args.runs_dir) / f"{args.env_id}__{args.exp_name}__{args.comm_mode}__{args.seed}__{int(time.time())}"
        run_dir = Path(args.resume).parent
        evaluated = evaluated_step(run_dir / "eval.json")
        if evaluated == saved["global_step"] and saved["iteration"] >= args.num_iterations:
            print(
                f"nothing to do: {run_dir} has trained its {args.num_iterations} iterations and has its "
                f"evaluation (eval.json); a --total-timesteps above {args.total_timesteps} trains on, "
                f"--eval-only --checkpoint {args.resume} evaluates it again (into --eval-dir)"
            )
            raise SystemExit(0)
        if evaluated is not None:  # nothing is moved until the new checkpoint is saved
            print(f"training on: the evaluation at step {evaluated} will be kept as eval_step{evaluated}.json")
        return run_dir

    def finish(self, args, agent, encoder, run_dir, start_iteration, global_step, device):
        """After the last iteration: the new checkpoint is saved, so an evaluation of an earlier step is copied aside
        (eval_step<N>.json) and the agent evaluated into eval.json (replaced in one rename), unless
        --eval-episodes 0."""
        if start_iteration > args.num_iterations:
            print(f"nothing to train: the checkpoint is at iteration {start_iteration - 1} of {args.num_iterations}")
        args.checkpoint = str(run_dir / "agent.pt")
        kept = keep_earlier_eval(run_dir / "eval.json", global_step)
        if kept:
            print(f"the evaluation at step {kept.stem.removeprefix('eval_step')} is kept as {kept}")
        if args.eval_episodes > 0:
            with bad_input_exits(args.debug):  # a full disk: one line naming the file; agent.pt is saved
                self.run_evaluation(args, agent, encoder, run_dir / "eval.json", device)
        elif kept:
            (run_dir / "eval.json").unlink()  # it evaluated an earlier agent; eval_step<N>.json has it

    def eval_path(self, args) -> Path:
        """Where --eval-only writes: <eval_dir, default runs_dir/evals>/<agent>__<messages>.json, the agent named by
        its folder and file (a run's agent.pt by its run directory), the messages by their corpus split or file name
        (``eval_name``)."""
        checkpoint = Path(args.checkpoint)
        agent = checkpoint.parent.name if checkpoint.stem == "agent" else f"{checkpoint.parent.name}_{checkpoint.stem}"
        messages = self.eval_name(args) if self.eval_name else messages_name(args.eval_messages)
        return Path(args.eval_dir or Path(args.runs_dir) / "evals") / f"{agent}__{messages}.json"

    def load_message_encoder(self, args, *sources):
        """The encoder --vae-checkpoint names (None unless --comm-mode comm), checked to read every phrasing of the
        message ``sources`` (envs.comm.check_source: an InputError that names the phrasing otherwise)."""
        if args.comm_mode != "comm":
            return None
        from envs.encoder import load_encoder

        encoder = load_encoder(args.vae_checkpoint, self.domain, latent_dim=args.message_dim, on_unknown=args.on_unknown)
        for source in sources:
            check_source(encoder, source)
        return encoder

    def evaluate_checkpoint(self, args, device):
        """--eval-only: --checkpoint evaluated into --eval-dir, named after the agent and the messages (nothing beside
        the checkpoint is replaced), built as it was trained. Bad input (a damaged or foreign checkpoint, a bad
        messages file) ends here: one line, exit code 2."""
        with bad_input_exits(args.debug):
            check_at_least(args, {"eval_episodes": 1, "eval_seed": 0})
            if not args.checkpoint:
                raise InputError("--eval-only needs --checkpoint PATH")
            saved = read_agent(args.checkpoint, self.domain)
            run_args = self.saved_args(saved)
            for key in (*BUILT_AS_TRAINED, *self.env_args, *self.voice_args, *NETWORK_ADDED):
                setattr(args, key, run_args[key])  # the observation must be built as in training
            encoder = self.load_message_encoder(args, MessageSource.resolve(args.eval_messages, self.domain))
            if self.voice:
                self.voice(args)  # what the agent says, and how its partner reads it, checked here
        agent = self.Agent(saved["obs_dim"], saved["n_actions"], args.hidden_width, args.norm_obs).to(device)
        agent.load_state_dict(saved["model"])
        with bad_input_exits(args.debug):  # a full disk: one line naming the file
            self.run_evaluation(args, agent, encoder, self.eval_path(args), device)

    def run_evaluation(self, args, agent, encoder, out_path, device, partner=None):
        """Episodes (--eval-actions: greedy or sampled) on the evaluation phrasings (default: unseen wording) ->
        ``out_path`` (JSON); ``partner`` (envs.partners) replaces the truthful partner, e.g. table1.py's liar."""
        source = MessageSource.resolve(args.eval_messages, self.domain)
        voice, said = self.voice(args) if self.voice else ({}, {})
        env = self.make_env(
            args.env_id,
            comm_mode=args.comm_mode,
            source=source,
            encoder=encoder,
            message_every=args.message_every,
            message_dim=args.message_dim,
            env_kwargs=self.env_kwargs(args),
            render_mode="rgb_array" if args.capture_video else None,
            partner=partner,
            **voice,
        )()
        start = time.time()
        episodes, frames = evaluate_policy(
            env,
            agent,
            list(CORPORA[self.domain].intents),
            args.eval_episodes,
            args.eval_seed,
            self.intent_option,
            self.episode_facts,
            device,
            record_first=args.capture_video,
            actions=args.eval_actions,
        )
        facts = [key for key in episodes[0] if key not in ("episode", "seed", "intent", "return", "length", "message")]
        summary = summarise(episodes, facts)
        partner_info = {"partner": repr(partner)} if partner is not None else {}
        write_eval(
            out_path,
            episodes,
            summary,
            {
                "comm_mode": args.comm_mode,
                "eval_messages": source.name,
                **said,
                **partner_info,
                "vae_checkpoint": args.vae_checkpoint,
                "checkpoint": args.checkpoint,
                "args": vars(args),
            },
        )
        told = f", partner {partner!r}" if partner is not None else ""
        print(
            f"eval on {source.name}{told} ({args.eval_episodes} episodes, {time.time() - start:.0f}s): "
            f"return {summary['mean_return']:.2f} +- {summary['se_return']:.2f} (SE), "
            + ", ".join(f"{key} {summary['mean_' + key]:.2f}" for key in facts)
            + f" -> {out_path}"
        )
        if frames:
            gif = Path(out_path).with_suffix(".gif")
            save_gif(frames, gif)
            print(f"wrote {gif}")
        env.close()
        return summary
