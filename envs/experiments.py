"""The experiment registry: the training presets and conditions of Table 1 and robustness.py, how a run's Args tell
its preset and condition, where the shipped agents live and how to load and evaluate one. The scripts (table1.py,
robustness.py, tune.py, results/*.py) read it from here, so that none imports another; a domain's PPO script is
imported by name only for what it alone has (its Args, its ``SCRIPT``: envs.runs.Script).
"""

import importlib
import json
import re
from pathlib import Path
from typing import Literal

import torch

from envs.checkpoint import read_agent
from envs.domains import DOMAINS
from envs.evaluation import pool_seeds
from envs.partners import WrongIntentPartner

# Training hyperparameters on top of the scripts' defaults (CleanRL's PPO, which the paper used) and budgets, per
# domain: a preset exists in the domains it has a budget for.
# rlzoo: RL Baselines3 Zoo's tuned PPO for LunarLander (hyperparams/ppo.yml: 16 envs x 1024 steps, minibatch 64,
# 4 epochs, gamma 0.999, GAE lambda 0.98, entropy 0.01; SB3's constant learning rate 3e-4, no value clipping),
# lander only: with the paper's settings `none` seldom learned to land in the per-step design
# (results/lander_pilot/). Its budget, 6M, is six times RL Zoo's 1M for the zone-free lander: in the pilot of
# the design that ends the episode in the zone (results/lander_ends_pilot/), comm at 3M barely led none.
# tuned: the best trial of each domain's hyperparameter search (tune.py; its record under "search"), at the
# search's trial budget, or up to twice that where the learning curves were still rising (why: beside each).
RLZOO_LANDER = {
    "num_envs": 16,
    "num_steps": 1024,
    "num_minibatches": 256,
    "update_epochs": 4,
    "gamma": 0.999,
    "gae_lambda": 0.98,
    "ent_coef": 0.01,
    "learning_rate": 3e-4,
    "anneal_lr": False,
    "clip_vloss": False,
}
PRESETS = {
    "paper": {
        "title": "the paper's PPO settings (CleanRL's defaults)",
        # a domain the paper has no runs of: the same settings, titled truthfully
        "titles": {"overcooked": "CleanRL's default PPO settings (the paper has no Overcooked runs)"},
        # Overcooked's block was trained without the plain VAE's agents, and with the cook that speaks too
        "rows": {"overcooked": ("none", "comm", "two_way", "oracle")},
        "hyperparameters": {d: {} for d in DOMAINS},
        "total_timesteps": {d: spec.total_timesteps for d, spec in DOMAINS.items()},
    },
    "rlzoo": {
        "title": "RL Zoo's tuned LunarLander PPO",
        "hyperparameters": {"lander": RLZOO_LANDER},
        "total_timesteps": {"lander": 6_000_000},
    },
    "tuned": {
        "title": "tuned by a hyperparameter search of this task (tune.py)",
        # Table 1's rows of this preset's block where they differ from DEFAULT_CONDITIONS (table1.py with its
        # default --conditions): lander, the plain VAE the sweep of docs/plain_vae.md chose (32-d) beside the
        # paper's 2-d; Overcooked, the cook that speaks too (two_way)
        "rows": {
            "lander": ("none", "comm_plain", "comm_plain_z32", "comm", "oracle"),
            "overcooked": ("none", "comm_plain", "comm", "two_way", "oracle"),
        },
        "hyperparameters": {
            # trial 6738e8c4 (45 of 48), its values to 3 significant digits: mean ceiling ratio 0.696 against the
            # rlzoo preset's 0.426 (at the same 3M). Its training score was still rising at the trial's 3M (0.30 at
            # 2M, 0.58 at 3M): trained for 2x that, the rlzoo preset's 6M. Training on to 12M was begun and lost
            # before it could decide (docs/tune.md, "The lander tuned block at 12M steps")
            "lander": {
                "learning_rate": 2.72e-4,
                "num_envs": 16,
                "num_steps": 512,
                "num_minibatches": 256,
                "update_epochs": 9,
                "gamma": 0.995,
                "gae_lambda": 0.98,
                "ent_coef": 0.0098,
                "clip_coef": 0.2,
                "clip_vloss": False,
                "vf_coef": 0.326,
                "max_grad_norm": 0.5,
                "anneal_lr": False,
                "hidden_width": 64,
                "norm_obs": False,
            },
            # trial 09e6bf31 of 8 (the search was cut short at 8 of 32), its values to 3 significant digits: mean
            # ceiling ratio 1.105 against the paper settings' 0.675. Its training score peaked at 123k steps
            # (1.097) and ended at 1.074: the search's 200k budget stays
            "merge": {
                "learning_rate": 8.2e-4,
                "num_envs": 16,
                "num_steps": 256,
                "num_minibatches": 64,
                "update_epochs": 8,
                "gamma": 0.99,
                "gae_lambda": 1.0,
                "ent_coef": 0.0215,
                "clip_coef": 0.2,
                "clip_vloss": True,
                "vf_coef": 0.674,
                "max_grad_norm": 1.0,
                "anneal_lr": True,
                "hidden_width": 128,
                "norm_obs": False,
            },
            # trial 39ff9183 (21 of 24), its values to 3 significant digits: mean ceiling ratio 0.759 against the
            # paper settings' 0.429-0.434 (at the same 1.5M). Its training score was level from ~0.5M (0.68 to
            # 0.80 from then on), but under the paper settings two_way and oracle still rose from 1.5M to 3M:
            # trained for the domain's 3M, the paper-settings block's budget
            "overcooked": {
                "learning_rate": 1.13e-3,
                "num_envs": 8,
                "num_steps": 128,
                "num_minibatches": 4,
                "update_epochs": 8,
                "gamma": 0.95,
                "gae_lambda": 0.9,
                "ent_coef": 0.000199,
                "clip_coef": 0.1,
                "clip_vloss": True,
                "vf_coef": 0.487,
                "max_grad_norm": 1.0,
                "anneal_lr": False,
                "hidden_width": 64,
                "norm_obs": True,
            },
        },
        "search": {
            "lander": "results/tune/lander/best.json",
            "merge": "results/tune/merge/best.json",
            "overcooked": "results/tune/overcooked/best.json",
        },
        "total_timesteps": {"lander": 6_000_000, "merge": 200_000, "overcooked": 3_000_000},
    },
}
# the PPO settings a preset may set (the scripts' Args); a run that differs from every preset in any of them is "other"
PPO_FIELDS = (
    "learning_rate",
    "num_envs",
    "num_steps",
    "anneal_lr",
    "gamma",
    "gae_lambda",
    "num_minibatches",
    "update_epochs",
    "norm_adv",
    "clip_coef",
    "clip_vloss",
    "ent_coef",
    "vf_coef",
    "max_grad_norm",
    "target_kl",
    "hidden_width",
    "norm_obs",
)
PLAIN_LATENT_SIZES = (2, 8, 32)  # the latent-size ablation of the plain VAE (robustness.py)
# condition -> how the agent's messages are encoded; {domain} is filled in
CONDITIONS = {
    "none": {"comm_mode": "none", "vae_checkpoint": "{domain}"},
    "comm_plain": {"comm_mode": "comm", "vae_checkpoint": "{domain}_plain"},
    "comm": {"comm_mode": "comm", "vae_checkpoint": "{domain}"},
    "oracle": {"comm_mode": "oracle", "vae_checkpoint": "{domain}"},
    # the agent speaks too (Overcooked: the cook tells the waiter which pot it fills, every step); only in the
    # domains whose script has --speak-every
    "two_way": {"comm_mode": "comm", "vae_checkpoint": "{domain}", "speak_every": "1"},
    # beyond Table 1 (robustness.py): trained with a population of partners that lie with a probability drawn
    # per episode from [0, 0.5]; not in the default --conditions
    "comm_population": {"comm_mode": "comm", "vae_checkpoint": "{domain}", "partner_deception": "0 0.5"},
    # beyond Table 1 (robustness.py): the robust encoder, trained on noisy copies of the train phrasings
    # (vae_train.py --augment-copies; data/vae/<domain>_robust.pt); not in the default --conditions
    "comm_robust": {"comm_mode": "comm", "vae_checkpoint": "{domain}_robust"},
    # ... and with a training partner that also speaks noisy copies of the train phrasings (--train-noise-copies:
    # the robust encoder's kind of noise), so the policy learns on the latents of misspelt messages too
    "comm_robust_noisy": {"comm_mode": "comm", "vae_checkpoint": "{domain}_robust", "train_noise_copies": "3"},
    # beyond Table 1 (robustness.py): other message encoders; {n_intents}: the domain's number of intents.
    # A plain VAE of the paper's size (lander 2, merge 32) is comm_plain itself, so lander has no comm_plain_z2
    # and merge no comm_plain_z32 (condition_spec returns None for them)
    "comm_keywords": {"comm_mode": "comm", "vae_checkpoint": "keywords", "message_dim": "{n_intents}"},
    "comm_sbert": {"comm_mode": "comm", "vae_checkpoint": "sbert", "message_dim": "384"},
    **{
        f"comm_plain_z{k}": {"comm_mode": "comm", "vae_checkpoint": f"{{domain}}_plain_z{k}", "message_dim": str(k)}
        for k in PLAIN_LATENT_SIZES
    },
}
DEFAULT_CONDITIONS = ("none", "comm_plain", "comm", "oracle")  # Table 1's rows (a preset may add some: "rows")
# the choices of --domains, --presets, --conditions: tyro refuses any other
Preset, Condition = Literal[tuple(PRESETS)], Literal[tuple(CONDITIONS)]
LABELS = {
    "none": "w/o comm (`none`)",
    "comm_plain": "w/ comm, plain VAE (the paper's method)",
    "comm": "w/ comm, intent-aware encoder (ours)",
    "oracle": "oracle (true intent, upper bound)",
    "two_way": "two-way: hears (intent-aware) and speaks",
    "comm_population": "w/ comm, intent-aware, trained with deceptive partners",
    "comm_robust": "w/ comm, robust encoder (noise-augmented)",
    "comm_robust_noisy": "w/ comm, robust encoder, trained on noisy messages too",
    "comm_keywords": "w/ comm, keyword rules (templated baseline)",
    "comm_sbert": "w/ comm, frozen SBERT, no VAE",
    **{f"comm_plain_z{k}": f"w/ comm, plain VAE, {k}-d latent" for k in PLAIN_LATENT_SIZES},
}


def script_of(domain: str):
    """The PPO script of a domain, imported by name (its Args, Agent and bookkeeping, as CleanRL's evals are handed
    the model class)."""
    return importlib.import_module(Path(DOMAINS[domain].script).stem)


def condition_spec(condition: str, domain: str) -> dict | None:
    """The training arguments of a condition in a domain ({domain}, {n_intents} filled in); None where the
    condition is another name for one that exists (a plain VAE of the paper's latent size is comm_plain) or
    does not exist there: one with an option the domain's script lacks (two_way where the agent cannot speak,
    --speak-every; comm_robust_noisy where the partner cannot speak noisy copies, --train-noise-copies)."""
    if condition == f"comm_plain_z{DOMAINS[domain].latent_dim}":
        return None
    if any(key not in script_of(domain).Args.__dataclass_fields__ for key in CONDITIONS[condition]):
        return None
    return {k: v.format(domain=domain, n_intents=len(DOMAINS[domain].intents)) for k, v in CONDITIONS[condition].items()}


def block_conditions(args, domain: str, preset: str) -> tuple[str, ...]:
    """The conditions (rows) of a block: --conditions as given, or, left at Table 1's DEFAULT_CONDITIONS, the
    preset's own rows for the domain where it names them (PRESETS[preset]["rows"])."""
    if tuple(args.conditions) != DEFAULT_CONDITIONS:
        return tuple(args.conditions)
    return PRESETS[preset].get("rows", {}).get(domain, DEFAULT_CONDITIONS)


def sections(args) -> list[tuple[str, str, str]]:
    """(name, domain, preset) of each block of the table: every domain with every preset that has a budget for
    it. A paper-preset block is named by its domain, the others <domain>_<preset> (lander_rlzoo)."""
    return [
        (domain if preset == "paper" else f"{domain}_{preset}", domain, preset)
        for domain in args.domains
        for preset in args.presets
        if domain in PRESETS[preset]["total_timesteps"]
    ]


def agents_path(args, domain: str, preset: str) -> Path:
    """Where the shipped agents of a domain and preset are: <agents_dir>/<domain>/, or its <preset>/ subfolder."""
    return Path(args.agents_dir) / domain / ("" if preset == "paper" else preset)


def shipped_files(args, domain: str, preset: str = "paper", condition: str = "*", suffix: str = ".pt") -> list[Path]:
    """The shipped files of a condition's agents (``<condition>_seed<k><suffix>``, every condition for ``*``),
    by condition, then by seed as a number (seed10 after seed9); ``args`` is any Args with an ``agents_dir``
    (table1.py's, robustness.py's)."""
    paths = agents_path(args, domain, preset).glob(f"{condition}_seed*{suffix}")
    return sorted(paths, key=_condition_and_seed)


def seed_of(path: Path) -> int | None:
    """The seed k of a shipped file ``<condition>_seed<k><suffix>``; None for a name with no number there."""
    digits = re.match(r"\d+", path.name.rpartition("_seed")[2])
    return int(digits.group()) if digits else None


def _condition_and_seed(path: Path) -> tuple[str, int, str]:
    """``<condition>_seed<k><suffix>`` -> (condition, k, name): the order of ``shipped_files`` (no k: first)."""
    seed = seed_of(path)
    return path.name.rpartition("_seed")[0], -1 if seed is None else seed, path.name


def missing_agents(found: dict, blocks, conditions) -> list[str]:
    """``<block>/<condition>`` of each condition that exists in a block's domain (``condition_spec``) but has no
    agents in ``found`` ({block: {condition: ...}}); ``blocks``: (block name, domain) pairs."""
    return [
        f"{name}/{c}"
        for name, domain in blocks
        for c in conditions
        if c not in found.get(name, {}) and condition_spec(c, domain) is not None
    ]


def preset_of(run_args: dict) -> str:
    """The preset a run was trained with, from its Args (a field they lack has its default): the one whose
    hyperparameters (of any domain) it has, with the scripts' defaults for every other PPO_FIELDS setting (paper:
    the defaults for all of them); other if none is."""
    fields = script_of("lander").Args.__dataclass_fields__  # the other scripts' PPO defaults are the same
    settings = [(name, h) for name, preset in PRESETS.items() for h in preset["hyperparameters"].values()]
    keys = set(PPO_FIELDS).union(*(h for _, h in settings))
    values = {k: run_args.get(k, fields[k].default) for k in keys}
    for name, ours in settings:
        others = keys - set(ours)  # at the scripts' defaults
        if all(values[k] == v for k, v in ours.items()) and all(values[k] == fields[k].default for k in others):
            return name
    return "other"


def hyperparameters(preset: str, domain: str) -> dict:
    """A preset's hyperparameters in a domain (over the script's defaults)."""
    return PRESETS[preset]["hyperparameters"][domain]


def preset_flags(preset: str, domain: str) -> list[str]:
    """A preset's hyperparameters in a domain as the scripts' command-line flags."""
    flags = []
    for key, value in hyperparameters(preset, domain).items():
        flag = key.replace("_", "-")
        flags += [f"--{flag}" if value else f"--no-{flag}"] if isinstance(value, bool) else [f"--{flag}", str(value)]
    return flags


def condition_of(run_args: dict) -> str:
    """A run's condition from its Args: the comm mode; for comm, the encoder (a plain VAE is a checkpoint
    named *_plain, like the shipped data/vae/<domain>_plain.pt, or *_plain_z<K> for other latent sizes; the
    keyword and SBERT baselines by name; any other checkpoint is intent-aware); and whether the training
    partner was unreliable or noisy (then it is none of the paper's conditions)."""
    deceptive = any(float(x) for x in run_args.get("partner_deception", ()))
    silent = any(float(x) for x in run_args.get("partner_silence", ()))
    noisy = int(run_args.get("train_noise_copies", 0)) > 0  # the partner also spoke noisy phrasings
    if run_args.get("speak_every"):  # the agent speaks too: two_way is table1's own setting only
        ours = int(run_args["speak_every"]) == int(CONDITIONS["two_way"]["speak_every"]) and run_args["comm_mode"] == "comm"
        ours = ours and Path(str(run_args["vae_checkpoint"])).stem == "overcooked" and not deceptive and not silent
        waiter = Path(str(run_args.get("waiter_encoder", "overcooked_cook"))).stem  # the default, before it was saved
        return "two_way" if ours and waiter == "overcooked_cook" else "other_speaker"
    if deceptive or silent:
        return "comm_population" if run_args["comm_mode"] == "comm" and not silent and not noisy else "other_partner"
    if noisy:  # the partner also spoke noisy copies of the phrasings: one of ours with the robust encoder only
        robust = run_args["comm_mode"] == "comm" and Path(str(run_args["vae_checkpoint"])).stem.endswith("_robust")
        return "comm_robust_noisy" if robust else "other_partner"
    if run_args["comm_mode"] != "comm":
        return run_args["comm_mode"]
    encoder = str(run_args["vae_checkpoint"])
    if encoder == "keywords":
        return "comm_keywords"
    if encoder == "sbert" or encoder.startswith("sbert:"):
        return "comm_sbert"
    stem = Path(encoder).stem
    if stem.endswith("_plain"):
        return "comm_plain"
    if stem.endswith("_robust"):  # vae_train.py --augment-copies
        return "comm_robust"
    size = re.search(r"_plain_z(\d+)$", stem)
    if size:
        paper = any(stem == f"{name}_plain_z{domain.latent_dim}" for name, domain in DOMAINS.items())
        return "comm_plain" if paper else f"comm_plain_z{size.group(1)}"
    return "comm"


def pool(domain, episodes_per_seed):
    """``pool_seeds`` with the domain's facts, each over the episodes it applies to (``fact_intents``)."""
    return pool_seeds(episodes_per_seed, DOMAINS[domain].facts, DOMAINS[domain].fact_intents)


_ENCODERS = {}  # (domain, encodes messages, --vae-checkpoint) -> the encoder, loaded once per process


def load_agent(domain, checkpoint):
    """(the domain script's bookkeeping, ``SCRIPT`` (envs.runs.Script: its Args, make_env, Agent, evaluation), the
    agent's training Args, the agent) from a saved checkpoint, checked (envs.checkpoint.read_agent: an agent of the
    domain, not damaged)."""
    script = script_of(domain).SCRIPT
    saved = read_agent(checkpoint, domain)
    args = script.Args(**{k: v for k, v in script.saved_args(saved).items() if k in script.Args.__dataclass_fields__})
    args.checkpoint = str(checkpoint)
    agent = script.Agent(saved["obs_dim"], saved["n_actions"], args.hidden_width, args.norm_obs)
    agent.load_state_dict(saved["model"])
    return script, args, agent


def message_encoder(script, run_args):
    """The message encoder of an agent (``script.load_message_encoder``: None unless it hears encoded messages),
    loaded once per process for all the agents that share it."""
    key = (script.domain, run_args.comm_mode == "comm", run_args.vae_checkpoint)
    if key not in _ENCODERS:
        _ENCODERS[key] = script.load_message_encoder(run_args)
    return _ENCODERS[key]


def hears_message(condition: str) -> bool:
    """Whether the agents of a condition are given the partner's message (comm or oracle), so that a wrong
    one can be put to them."""
    return CONDITIONS[condition]["comm_mode"] != "none"


def evaluate_agent(domain, checkpoint, messages, episodes, out_path, actions="greedy", wrong_message=False):
    """Evaluate one saved agent in-process; returns the eval JSON. With the truthful partner it is the domain
    script's own evaluation (``run_evaluation`` with ``--eval-actions``); with ``wrong_message``, the same
    episodes (seeds, intents, phrasing draws) with ``WrongIntentPartner``, which names a wrong intent."""
    script, args, agent = load_agent(domain, checkpoint)
    args.eval_messages, args.eval_episodes, args.capture_video = messages, episodes, False
    args.eval_actions = actions
    partner = WrongIntentPartner() if wrong_message else None
    script.run_evaluation(args, agent, message_encoder(script, args), out_path, torch.device("cpu"), partner=partner)
    return json.loads(Path(out_path).read_text())
