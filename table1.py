"""Table 1 of the paper, reproduced: evaluation return with vs without communication on unseen wording."""

#   python table1.py                          # evaluate the shipped agents (data/agents/) -> results/table1.{md,json}
#   python table1.py --messages lander=a.json merge=b.json   # your own phrasings {"<intent>": [...]}, one file per
#                                             # domain (or one file {"lander": {...}, "merge": {...}}) -> runs/table1__a__b/
#   python table1.py --train                  # retrain every agent (5 seeds per preset, its budgets), then aggregate
#   python table1.py --train --presets rlzoo  # only the lander agents of RL Zoo's PPO settings (PRESETS)
#   python table1.py --print-commands         # one training command per line, for your scheduler
#   python table1.py --from-runs --runs-dir runs   # aggregate finished runs (their end-of-training eval.json)
#   python table1.py --ship                   # copy finished runs into data/agents/ (weights, Args, curves)
#   python table1.py --eval-actions greedy    # only argmax actions (default: greedy, the headline, and sampled)
# Besides the paper's mean +- SE, Cohen's d and Welch's p against `none`, each row has the interquartile mean
# with a 95% stratified bootstrap CI over seeds and the probability of improvement over `none` (rliable's
# definitions, envs/rl_statistics.py), and, for the conditions that hear a message, the same episodes with the
# message of a wrong intent (envs.partners.WrongIntentPartner): does the agent read the message? Greedy is the
# headline (the recorded evaluations of the shipped agents are greedy); a second table has sampled actions.
import glob
import importlib
import json
import os
import re
import shlex
import sys
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import tyro

from envs.checkpoint import read_agent
from envs.cli import InputError, bad_input_exits, check_at_least, check_ray_address
from envs.comm import MessageSource, check_source
from envs.domains import DOMAINS, DomainName
from envs.evaluation import compare, compare_with_baseline, pool_seeds, returns_by_intent
from envs.files import git_commit, write_json_atomic
from envs.messages import INTENTS, SPLITS
from envs.partners import WrongIntentPartner, derangement
from envs.references import lander_design, scripted_references
from envs.rl_statistics import interval_estimate, pooled_iqm, probability_of_improvement

# Training hyperparameters on top of the scripts' defaults (CleanRL's PPO, which the paper used) and budgets.
# rlzoo: RL Baselines3 Zoo's tuned PPO for LunarLander (hyperparams/ppo.yml: 16 envs x 1024 steps, minibatch 64,
# 4 epochs, gamma 0.999, GAE lambda 0.98, entropy 0.01; SB3's constant learning rate 3e-4, no value clipping),
# lander only: with the paper's settings `none` seldom learned to land in the per-step design
# (results/lander_pilot/). Its budget, 6M, is six times RL Zoo's 1M for the zone-free lander: in the pilot of
# the design that ends the episode in the zone (results/lander_ends_pilot/), comm at 3M barely led none.
PRESETS = {
    "paper": {
        "title": "the paper's PPO settings (CleanRL's defaults)",
        # a domain the paper has no runs of: the same settings, titled truthfully
        "titles": {"overcooked": "CleanRL's default PPO settings (the paper has no Overcooked runs)"},
        "hyperparameters": {},
        "total_timesteps": {d: spec.total_timesteps for d, spec in DOMAINS.items()},
    },
    "rlzoo": {
        "title": "RL Zoo's tuned LunarLander PPO",
        "hyperparameters": {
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
        },
        "total_timesteps": {"lander": 6_000_000},
    },
}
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
    return {k: v.format(domain=domain, n_intents=len(INTENTS[domain])) for k, v in CONDITIONS[condition].items()}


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
    sorted; ``args`` is any Args with an ``agents_dir`` (this script's, robustness.py's)."""
    return sorted(agents_path(args, domain, preset).glob(f"{condition}_seed*{suffix}"))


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
    hyperparameters it has; paper if it has the scripts' defaults for all of them; other if neither."""
    fields = script_of("lander").Args.__dataclass_fields__  # the other scripts' PPO defaults are the same
    keys = {k for preset in PRESETS.values() for k in preset["hyperparameters"]}
    values = {k: run_args.get(k, fields[k].default) for k in keys}
    for name, preset in PRESETS.items():
        if preset["hyperparameters"] and all(values[k] == v for k, v in preset["hyperparameters"].items()):
            return name
    return "paper" if all(values[k] == fields[k].default for k in keys) else "other"


def preset_flags(preset: str) -> list[str]:
    """A preset's hyperparameters as the scripts' command-line flags."""
    flags = []
    for key, value in PRESETS[preset]["hyperparameters"].items():
        flag = key.replace("_", "-")
        flags += [f"--{flag}" if value else f"--no-{flag}"] if isinstance(value, bool) else [f"--{flag}", str(value)]
    return flags


@dataclass
class Args:
    agents_dir: str = "data/agents"
    """the trained agents: <agents_dir>/<domain>/<condition>_seed<k>.pt"""
    domains: tuple[DomainName, ...] = ("lander", "merge")
    """which domains to tabulate"""
    presets: tuple[Preset, ...] = ("paper", "rlzoo")
    """training hyperparameter sets (PRESETS), each in the domains it has a budget for: paper (the scripts'
    CleanRL defaults; agents in <agents_dir>/<domain>/) and rlzoo (lander only; <agents_dir>/<domain>/rlzoo/)"""
    conditions: tuple[Condition, ...] = ("none", "comm_plain", "comm", "oracle")
    """which conditions (rows); missing agents are reported, not invented"""
    messages: tuple[str, ...] = ("test",)
    """phrasings the partner uses: test (unseen wording: Table 1) or train; or your own, a JSON file {intent: [...]}
    per domain (lander=a.json merge=b.json; a bare file serves the one domain of --domains), or one file with a
    section per domain {"lander": {intent: [...]}, "merge": {...}}. Every file is checked before any evaluation"""
    episodes: int = 100
    """evaluation episodes per agent, balanced over intents, the same seeds for every agent"""
    eval_actions: tuple[Literal["greedy", "sampled"], ...] = ("greedy", "sampled")
    """how the agents act: greedy (argmax) and/or sampled from the policy (a generator seeded per episode);
    the first is the headline table, the others a compact table each"""
    out_dir: str = ""
    """where table1.md, table1.json, the per-agent evaluations and the plots go; default results/ (tracked) for
    Table 1 itself (the shipped agents, every default domain, preset, condition and action mode, 100 episodes,
    test wording), else <runs_dir>/table1__<what differs>, so no other table replaces the shipped one"""
    from_runs: bool = False
    """aggregate the end-of-training eval.json of finished runs in --runs-dir instead of evaluating agents_dir"""
    runs_dir: str = "runs"
    """run directories (written by --train, read by --from-runs and --ship)"""
    exp_prefix: tuple[str, ...] = ("table1",)
    """--train names its runs <env>__<first prefix>_<condition>__<mode>__<seed>__<time>; aggregation reads the
    runs whose exp_name starts with any prefix, and tells a run's condition from its Args"""
    train: bool = False
    """train every missing run (each preset's budgets), as many at once as --jobs, then aggregate them"""
    print_commands: bool = False
    """print one training command per line (finished runs skipped) and exit"""
    seeds: int = 5
    """seeds per domain and condition for --train / --print-commands"""
    skip_shipped: bool = True
    """--train / --print-commands leave out the seeds that already have an agent in --agents-dir"""
    jobs: int = os.cpu_count() or 1
    """evaluations at once (processes, one thread each), and training runs at once on the local Ray that --train
    starts (each run gets one CPU and one thread)"""
    ray_address: str | None = None
    """--train on a running Ray cluster (auto, or ray://host:port) instead of a local Ray; every node needs this
    repository at the same path, and --runs-dir on a shared filesystem (see envs/sweep.py)"""
    total_timesteps: int = 0
    """override the budgets for --train (0: each preset's, PRESETS: paper 5M lander and 200k merge, rlzoo 6M)"""
    ship: bool = False
    """copy the finished runs into --agents-dir (weights without optimizer, Args, commit, curves) and exit"""
    ship_commit: str = ""
    """with --ship: the commit the runs were trained at, if their checkpoints do not record it"""
    plots: bool = True
    """write learning curves (from the shipped curves or the runs' TensorBoard logs) and the lander latent"""
    debug: bool = False
    """on bad input (a messages file that breaks a rule, a damaged agent) show the traceback too (or SEEDS_DEBUG=1)"""


def messages_of(args) -> dict[str, str]:
    """{domain: what its agents hear (test, train, or a file)} from --messages, every file read and checked
    (envs.comm.MessageSource: the domain's intents, valid phrasings that all-MiniLM-L6-v2, the encoders' SBERT,
    can read) before any evaluation starts; an InputError that names the file and the rule otherwise."""
    given, shared = {}, []
    for item in args.messages:
        domain, _, spec = item.rpartition("=")
        if not domain:
            shared.append(spec)
        elif domain not in args.domains:
            raise InputError(f"--messages {item}: {domain!r} is not one of --domains ({', '.join(args.domains)})")
        else:
            given[domain] = spec
    rest = [d for d in args.domains if d not in given]
    if len(shared) > 1 or (shared and not rest):
        raise InputError(f"--messages {' '.join(args.messages)}: give one source per domain (lander=a.json merge=b.json)")
    if shared and shared[0] not in SPLITS and len(rest) > 1:
        try:
            sections = json.loads(Path(shared[0]).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            sections = None  # MessageSource below says what is wrong with the file
        if not (isinstance(sections, dict) and sections and set(sections) <= set(DOMAINS)):
            raise InputError(
                f"{shared[0]}: a file of one domain's intents, but --domains has {' and '.join(rest)}: "
                f"give each domain its own (--messages {rest[0]}={shared[0]} {rest[1]}=FILE), one file "
                f"with a section per domain, or one domain (--domains {rest[0]})"
            )
    messages = {domain: given.get(domain, shared[0] if shared else "test") for domain in args.domains}
    for domain, spec in messages.items():
        if spec not in SPLITS:  # the corpus splits are checked by the corpus tests
            from envs.encoder import SbertEncoder  # the shipped encoders read with its SBERT (its tokenizer only)

            check_source(SbertEncoder(), MessageSource.resolve(spec, domain))
    return messages


def messages_label(messages: dict[str, str]) -> str:
    """How table1.md and table1.json name the messages: one source for all domains, or one per domain."""
    sources = set(messages.values())
    return sources.pop() if len(sources) == 1 else ", ".join(f"{d}={m}" for d, m in messages.items())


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


def run_files(args, domain, name):
    """``<runs_dir>/<env_id>__*/<name>`` of the domain's runs, oldest run first (by the time in its name)."""
    paths = glob.glob(str(Path(args.runs_dir) / f"{DOMAINS[domain].env_id}__*" / name))
    return sorted(map(Path, paths), key=lambda p: int(p.parent.name.rsplit("__", 1)[-1]))


def is_sweep_run(args, run_args, condition, preset) -> bool:
    """Whether a run's Args make it a run of this sweep's ``condition`` with ``preset``."""
    return (
        run_args["exp_name"].startswith(tuple(args.exp_prefix))
        and condition_of(run_args) == condition
        and preset_of(run_args) == preset
    )


def finished_runs(args, domain, condition, preset="paper"):
    """Run directories of ``condition`` trained with ``preset`` that have an end-of-training eval.json (the last
    thing a run writes) and their agent.pt, by seed; the latest finished run of a seed wins. A run with an
    eval.json but no agent.pt is left out with a warning that names it (that seed is trained again)."""
    runs = {}
    for path in run_files(args, domain, "eval.json"):
        run_args = json.loads(path.read_text())["args"]
        if is_sweep_run(args, run_args, condition, preset):
            if not (path.parent / "agent.pt").exists():
                print(f"warning: {path.parent} has an eval.json but no agent.pt: left out", file=sys.stderr)
                continue
            runs[int(run_args["seed"])] = path.parent
    return dict(sorted(runs.items()))


def lacks(args, domain, condition, preset, seed) -> str | None:
    """What a run of ``seed`` that exited 0 failed to write: None once ``finished_runs`` has it."""
    if seed in finished_runs(args, domain, condition, preset):
        return None
    return f"exit 0 but no run of seed {seed} in {args.runs_dir} with its agent.pt and eval.json"


def interrupted_runs(args, domain, condition, preset, steps):
    """Checkpoints (``agent.pt``) of runs of ``condition`` trained with ``preset`` for ``steps`` that were cut
    short (a checkpoint, no eval.json), by seed; the latest of a seed wins. A damaged checkpoint is left out
    with a warning (that run is trained again from the start)."""
    runs = {}
    for path in run_files(args, domain, "agent.pt"):
        if (path.parent / "eval.json").exists():
            continue
        try:
            run_args = read_agent(path, domain, for_resume=True)["args"]
        except (InputError, OSError) as error:
            print(f"warning: not resuming {path}: {error}", file=sys.stderr)
            continue
        if is_sweep_run(args, run_args, condition, preset) and run_args["total_timesteps"] == steps:
            runs[int(run_args["seed"])] = path
    return runs


def training_commands(args):
    """(section name, domain, condition, seed, total steps, argv) of every run that is not finished yet (in
    --runs-dir, or shipped in --agents-dir unless --no-skip-shipped), seed by seed: a sweep cut short leaves
    whole seeds."""
    todo = []
    for name, domain, preset in sections(args):
        steps = args.total_timesteps or PRESETS[preset]["total_timesteps"][domain]
        done, specs, cut_short = {}, {}, {}
        for condition in args.conditions:
            specs[condition] = condition_spec(condition, domain)
            if specs[condition] is None and condition.startswith("comm_plain_z"):
                print(
                    f"{domain}: {condition} is comm_plain ({DOMAINS[domain].latent_dim}-d), not trained twice", file=sys.stderr
                )
            done[condition] = set(finished_runs(args, domain, condition, preset))
            cut_short[condition] = interrupted_runs(args, domain, condition, preset, steps)
            if args.skip_shipped:
                done[condition] |= {
                    int(path.stem.rsplit("_seed", 1)[1]) for path in shipped_files(args, domain, preset, condition)
                }
        prefix = args.exp_prefix[0] if preset == "paper" else f"{args.exp_prefix[0]}-{preset}"
        for seed in range(1, args.seeds + 1):
            for condition, spec in specs.items():
                if spec is None or seed in done[condition]:
                    continue
                if seed in cut_short[condition]:  # goes on from its last checkpoint, with its own options
                    argv = [sys.executable, DOMAINS[domain].script, "--resume", str(cut_short[condition][seed])]
                    todo.append((name, domain, condition, seed, steps, argv))
                    continue
                argv = [
                    sys.executable,
                    DOMAINS[domain].script,
                    "--comm-mode",
                    spec["comm_mode"],
                    "--vae-checkpoint",
                    spec["vae_checkpoint"],
                    "--seed",
                    str(seed),
                    "--total-timesteps",
                    str(steps),
                    "--exp-name",
                    f"{prefix}_{condition}",
                    *preset_flags(preset),
                ]
                for key, value in spec.items():  # the condition's other options (--message-dim, --partner-deception, ...)
                    if key not in ("comm_mode", "vae_checkpoint"):
                        argv += [f"--{key.replace('_', '-')}", *value.split()]
                if args.runs_dir != "runs":
                    argv += ["--runs-dir", args.runs_dir]
                # one thread per run: the envs step in the run's own process unless it has the machine alone and its
                # script steps them in worker processes by default (merge: a highway-env step is slow)
                argv.append("--async-envs" if script_of(domain).Args.async_envs and args.jobs == 1 else "--no-async-envs")
                todo.append((name, domain, condition, seed, steps, argv))
    return todo


def check_budget(args) -> None:
    """An InputError if --total-timesteps is below one batch (num_envs x num_steps) of a run to train: the
    script would refuse every run of the sweep."""
    if not args.total_timesteps:
        return
    for name, domain, preset in sections(args):
        options = {**vars(script_of(domain).Args()), **PRESETS[preset]["hyperparameters"]}
        batch = options["num_envs"] * options["num_steps"]
        if args.total_timesteps < batch:
            raise InputError(
                f"--total-timesteps {args.total_timesteps}: less than one batch of the {name} runs; they train at "
                f"least {options['num_envs']} envs x {options['num_steps']} steps = {batch} steps"
            )


def train(args, *more, report_every: float = 30.0):
    """Run the missing runs (of ``args`` and of any ``more`` sweeps with other conditions or seeds, in one
    sweep) as Ray tasks, one CPU each, on a local Ray with ``--jobs`` CPUs or the cluster at ``--ray-address``;
    overall progress and ETA every 30 s. Finished runs are skipped; raises if any run failed, after the rest."""
    from envs.sweep import Run, run_sweep

    todo = [(sweep, run) for sweep in (args, *more) for run in training_commands(sweep)]
    if not todo:
        print("every run is finished")
        return
    presets = {(id(sweep), name): preset for sweep in (args, *more) for name, _, preset in sections(sweep)}
    runs = [
        Run(
            f"{name}/{condition}/seed{seed}",
            steps,
            argv,
            Path(sweep.runs_dir) / "logs" / f"{sweep.exp_prefix[0]}_{name}_{condition}_{seed}.log",
            # finished only with its agent.pt and eval.json, as aggregation reads them
            partial(lacks, sweep, domain, condition, presets[id(sweep), name], seed),
        )
        for sweep, (name, domain, condition, seed, steps, argv) in todo
    ]
    failed = run_sweep(runs, ray_address=args.ray_address, num_cpus=args.jobs, report_every=report_every)
    if failed:
        raise SystemExit(f"{len(failed)} of {len(runs)} runs failed: {failed}")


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


def collect(args, messages=None):
    """{section: {condition: {setting: [eval JSON per seed]}}} (sections: ``sections``) from the shipped agents
    or from finished runs, with the ``messages`` of each domain (default: ``messages_of(args)``). The
    settings are the action modes of --eval-actions (greedy, sampled) and, for the conditions that hear a
    message, each of them with the wrong message (greedy_wrong, sampled_wrong). A finished run's own eval.json
    stands for its setting when it has the test wording; the other settings re-evaluate its agent on as many
    episodes as that has."""
    evals, todo, tasks = {}, [], []  # todo: (the list of a setting, the position of a task's result in it)
    messages = messages or messages_of(args)
    for section, domain, preset in sections(args):
        evals[section] = {}
        for condition in args.conditions:
            if args.from_runs:
                runs = finished_runs(args, domain, condition, preset)
                agents = {f"{section}_{condition}_seed{s}": run / "agent.pt" for s, run in runs.items()}
                recorded = (
                    {f"{section}_{condition}_seed{s}": json.loads((run / "eval.json").read_text()) for s, run in runs.items()}
                    if messages[domain] == "test"
                    else {}
                )
            else:
                checkpoints = shipped_files(args, domain, preset, condition)
                agents, recorded = {f"{section}_{path.stem}": path for path in checkpoints}, {}
            if not agents:
                continue
            settings = {}
            for actions in args.eval_actions:
                for wrong in (False, True) if hears_message(condition) else (False,):
                    setting = f"{actions}_wrong" if wrong else actions
                    settings[setting] = []
                    for name, path in agents.items():
                        own = recorded.get(name)
                        if own and not wrong and own["args"].get("eval_actions", "greedy") == actions:
                            settings[setting].append(own)
                            continue
                        episodes = len(own["episodes"]) if own else args.episodes
                        out_path = (
                            Path(args.out_dir)
                            / "evals"
                            / (f"{name}.json" if setting == "greedy" else f"{name}_{setting}.json")
                        )
                        todo.append((settings[setting], len(settings[setting])))  # filled in below
                        settings[setting].append(None)
                        tasks.append((domain, path, messages[domain], episodes, out_path, actions, wrong))
            evals[section][condition] = settings
    # every evaluation still to do, --jobs at a time (one process and one thread each), results in place
    if args.jobs > 1 and len(tasks) > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=args.jobs, initializer=torch.set_num_threads, initargs=(1,)) as pool:
            done = list(pool.map(_evaluate_task, tasks))
    else:
        done = [_evaluate_task(task) for task in tasks]
    for (seeds, k), result in zip(todo, done):
        seeds[k] = result
    return evals


def episode_counts(evals) -> list[int]:
    """The episode counts of the evaluations ``collect`` made or reused, sorted (one, unless runs differ)."""
    return sorted(
        {
            len(e["episodes"])
            for section in evals.values()
            for settings in section.values()
            for seeds in settings.values()
            for e in seeds
        }
    )


def _evaluate_task(task):
    return evaluate_agent(*task)


def pool(domain, episodes_per_seed):
    """``pool_seeds`` with the domain's facts, each over the episodes it applies to (``fact_intents``)."""
    return pool_seeds(episodes_per_seed, DOMAINS[domain].facts, DOMAINS[domain].fact_intents)


def by_intent(domain, episodes_per_seed, facts=None) -> dict[str, dict]:
    """``{intent: pool_seeds' summary of that intent's episodes}``, with each of ``facts`` (default: the domain's
    intent_facts) that applies to the intent (a lander zone can be entered only where there is one)."""
    intents = dict.fromkeys(e["intent"] for episodes in episodes_per_seed for e in episodes)
    applies = DOMAINS[domain].fact_intents
    facts = DOMAINS[domain].intent_facts if facts is None else facts
    return {
        intent: pool_seeds(
            [[e for e in episodes if e["intent"] == intent] for episodes in episodes_per_seed],
            [fact for fact in facts if intent in applies.get(fact, (intent,))],
        )[0]
        for intent in intents
    }


def speech_by_intent(domain, episodes_per_seed) -> dict[str, dict]:
    """What an agent that speaks said: ``{intent or "all": {speech fact: its mean over the episodes}}``, over the
    episodes of each true intent (all seeds pooled) and over all of them; empty for an agent that does not speak
    (its episodes lack the domain's ``speech_facts``)."""
    facts = DOMAINS[domain].speech_facts
    if not facts or not all(fact in e for episodes in episodes_per_seed for e in episodes for fact in facts):
        return {}
    pooled = {"all": pool_seeds(episodes_per_seed, facts)[0], **by_intent(domain, episodes_per_seed, facts)}
    return {name: {fact: figures[fact] for fact in facts} for name, figures in pooled.items()}


def condition_rows(domain, conditions, actions):
    """One row per condition for one action mode: the episodes of all seeds pooled (mean, SE, facts, and per
    intent: ``by_intent``), the IQM with its stratified bootstrap CI; against `none`, Cohen's d, Welch's p and
    the probability of improvement with its CI; for a condition that hears a message, the wrong-message
    episodes pooled (and per intent) and true vs wrong."""
    rows, returns, scores = {}, {}, {}
    for condition, settings in conditions.items():
        results = settings[actions]
        episodes_per_seed = [r["episodes"] for r in results]
        rows[condition], returns[condition] = pool(domain, episodes_per_seed)
        scores[condition] = returns_by_intent(episodes_per_seed)
        rows[condition].update(
            {
                "messages": sorted({r["eval_messages"] for r in results}),
                "total_timesteps": sorted({r["args"]["total_timesteps"] for r in results}),
                "iqm": interval_estimate(pooled_iqm, scores[condition]),
                "by_intent": by_intent(domain, episodes_per_seed),
            }
        )
        speech = speech_by_intent(domain, episodes_per_seed)
        if speech:
            rows[condition]["speech"] = speech
        if f"{actions}_wrong" in settings:
            wrong_episodes = [r["episodes"] for r in settings[f"{actions}_wrong"]]
            wrong, wrong_returns = pool(domain, wrong_episodes)
            wrong["by_intent"] = by_intent(domain, wrong_episodes)
            rows[condition].update({"wrong_message": wrong, "true_vs_wrong": compare(returns[condition], wrong_returns)})
    compare_with_baseline(rows, returns, "none")
    for condition in conditions:
        if "vs_none" in rows[condition]:
            improvement = interval_estimate(probability_of_improvement, scores[condition], scores["none"])
            rows[condition]["vs_none"]["probability_of_improvement"] = improvement
            if "oracle" in conditions and condition != "oracle":  # how far from none towards the oracle
                gap = rows["oracle"]["mean"] - rows["none"]["mean"]
                rows[condition]["gap_closed"] = (rows[condition]["mean"] - rows["none"]["mean"]) / gap if gap > 0 else None
    return rows


def tabulate(evals, blocks, paper, messages, eval_actions=("greedy",)):
    """Per section of ``blocks`` ((name, domain, preset), as ``sections`` gives them): its domain and preset,
    ``rows`` for the headline action mode (the first of ``eval_actions``), ``rows_<mode>`` for each other one
    (see ``condition_rows``), and the paper's figures."""
    table = {}
    for section, domain, preset in blocks:
        conditions = evals[section]
        block = {
            "domain": domain,
            "preset": preset,
            "rows": condition_rows(domain, conditions, eval_actions[0]),
            "scripted": scripted_references(
                domain,
                DOMAINS[domain].scripted,
                {lander_design(r["args"]) for s in conditions.values() for r in s[eval_actions[0]]},
            ),
        }
        block.update({f"rows_{actions}": condition_rows(domain, conditions, actions) for actions in eval_actions[1:]})
        table[section] = {**block, "paper": paper["table1"].get(domain)}  # None: a domain the paper did not run
    wrong = {domain: derangement(INTENTS[domain]) for _, domain, _ in blocks}
    return {
        "messages": messages,
        "headline_actions": eval_actions[0],
        "eval_actions": list(eval_actions),
        "wrong_intent": wrong,
        "domains": table,
    }


def estimate(interval, digits=2) -> str:
    """A value with its CI, or with the reason it has none (a sample of a single seed)."""
    ci = interval["ci"]
    return (
        f"{interval['value']:.{digits}f} [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"
        if ci
        else f"{interval['value']:.{digits}f} (1 seed, no CI)"
    )


def fact_cell(fact: str, value: float) -> str:
    return f"{value:.1f}" if fact.startswith("steps") else f"{value:.2f}"  # a count of steps, or a rate


def cells(row, facts) -> dict[str, str]:
    """The markdown cells of one row, by column name (the wrong message is shown by its first fact)."""
    vs, wrong, lied = row.get("vs_none"), row.get("wrong_message"), row.get("true_vs_wrong")
    budget = "/".join(f"{t / 1e6:g}M" if t >= 1e6 else f"{t / 1e3:g}k" for t in row["total_timesteps"])
    return {
        "steps": budget,
        "seeds x episodes": f"{row['seeds']} x {row['episodes'] // max(row['seeds'], 1)}",
        "return": f"{row['mean']:.2f} +- {row['se']:.2f}",
        "IQM [95% CI]": estimate(row["iqm"]),
        "per-seed means": ", ".join(f"{m:.1f}" for m in row["seed_means"]),
        **{fact: fact_cell(fact, row[fact]) for fact in facts},
        "d vs none": f"{vs['cohens_d']:.3f}" if vs else "",
        "p vs none": f"{vs['p_value']:.2g}" if vs else "",
        "P(> none) [95% CI]": estimate(vs["probability_of_improvement"]) if vs else "",
        "gap closed": (
            ""
            if "gap_closed" not in row
            else "n/a (oracle <= none)"
            if row["gap_closed"] is None
            else f"{row['gap_closed']:.0%}"
        ),
        "wrong msg: return": f"{wrong['mean']:.2f} +- {wrong['se']:.2f}" if wrong else "n/a",
        f"wrong msg: {facts[0]}": fact_cell(facts[0], wrong[facts[0]]) if wrong else "n/a",
        "true vs wrong: d (p)": f"{lied['cohens_d']:.3f} ({lied['p_value']:.2g})" if lied else "n/a",
    }


def table_lines(rows, columns, facts) -> list[str]:
    lines = ["| condition | " + " | ".join(columns) + " |", "|---|" + "---|" * len(columns)]
    for condition, row in rows.items():
        row_cells = cells(row, facts)
        lines.append(f"| {LABELS[condition]} | " + " | ".join(row_cells[c] for c in columns) + " |")
    return lines


def scripted_lines(block, facts) -> list[str]:
    """What scripted strategies score (no learning): the best blind one and the informed one, and where
    `none` and `comm` stand between them."""
    ref = block["scripted"]
    if ref is None:
        return [f"Scripted references: not shipped for this setting ({DOMAINS[block['domain']].scripted})", ""]
    blind, informed, speaking = ref["best_blind"], ref["informed"], ref.get("informed_speaking")
    strategies = [("best blind", blind), ("informed", informed)] + ([("informed and speaking", speaking)] if speaking else [])
    described = [
        f"{name} ({r['name']}) {r['mean']:.2f} +- {r['se']:.2f}, "
        + ", ".join(f"{fact} {r[fact]:.2f}" for fact in facts if fact in r)
        for name, r in strategies
    ]
    where = "".join(
        f"; `{c}` {block['rows'][c]['mean'] - blind['mean']:+.2f} from the best blind"
        for c in ("none", "comm")
        if c in block["rows"]
    )
    penalty = ""
    if "penalty" in ref:
        penalty = f" at zone_penalty {ref['penalty']:g}" + (", ending the episode" if ref["ends_episode"] else "")
    spoken = ""
    if speaking:
        spoken = f" {described[2]}: speaking is worth {speaking['mean'] - informed['mean']:+.2f} more."
    return [
        f"Scripted, no learning{penalty} (`{ref['command']}`, commit {ref['commit'][:7]}): {described[0]}; "
        f"{described[1]}: the message is worth {informed['mean'] - blind['mean']:+.2f} to them{where}.{spoken}",
        "",
    ]


def intent_lines(block) -> list[str]:
    """The headline rows per intent (the true intent of the episode: the zone, the side, the order): return and
    the domain's intent facts, with the true message and, below, the wrong one."""
    rows, domain = block["rows"], block["domain"]
    intents = [i for i in INTENTS[domain] if any(i in row["by_intent"] for row in rows.values())]
    short = {"entered_zone": "entered", "right_soups": "right soups"}

    def cell(figures):
        facts = ", ".join(f"{short.get(f, f)} {figures[f]:.2f}" for f in DOMAINS[domain].intent_facts if f in figures)
        return f"{figures['mean']:.1f}" + (f" ({facts})" if facts else "")

    lines = ["| condition | message | " + " | ".join(intents) + " |", "|---|---|" + "---|" * len(intents)]
    for condition, row in rows.items():
        for name, figures in (("true", row), ("wrong", row.get("wrong_message"))):
            if figures is None:  # no wrong message for a condition that hears none
                continue
            per = figures["by_intent"]
            lines.append(
                f"| {LABELS[condition] if name == 'true' else ''} | {name if hears_message(condition) else 'none'} | "
                + " | ".join(cell(per[i]) if i in per else "" for i in intents)
                + " |"
            )
    return lines


def speech_lines(block) -> list[str]:
    """For the conditions that speak (``speech_by_intent``): by the episode's true intent, the share of the
    agent's messages of each of its intents and the share its partner understood; [] if none speaks."""
    facts = DOMAINS[block["domain"]].speech_facts
    speakers = {c: row["speech"] for c, row in block["rows"].items() if row.get("speech")}
    if not speakers:
        return []
    lines = [
        f"What the agent said, by the episode's true {DOMAINS[block['domain']].intent_name}: the share of its "
        "messages of each of its intents (a phrasing of it, unseen wording) and the share its partner's encoder "
        "read as meant.",
        "",
        f"| condition | {DOMAINS[block['domain']].intent_name} | " + " | ".join(facts) + " |",
        "|---|---|" + "---|" * len(facts),
    ]
    for condition, speech in speakers.items():
        for name, figures in speech.items():
            label = LABELS[condition] if name == "all" else ""
            lines.append(f"| {label} | {name} | " + " | ".join(f"{figures[f]:.2f}" for f in facts) + " |")
    return [*lines, ""]


def block_title(domain: str, preset: str) -> str:
    """The heading of a domain's block: the preset's title, or its own for a domain the paper has no runs of."""
    return f"{domain}, {PRESETS[preset].get('titles', {}).get(domain, PRESETS[preset]['title'])}"


def markdown(result) -> str:
    headline, others = result["headline_actions"], result["eval_actions"][1:]
    cycles = {
        domain: " <-> ".join(wrong) if len(wrong) == 2 else " -> ".join([*wrong, next(iter(wrong))])
        for domain, wrong in result["wrong_intent"].items()
    }
    why = " (argmax, as in the shipped agents' recorded evaluations; the paper does not say which it used)"
    lines = [
        f"# Table 1, reproduced (messages: {result['messages']})",
        "",
        "Evaluation return, mean +- standard error over all episodes of all seeds; Cohen's d (pooled SD) "
        "and Welch's t-test p-value against `none`. Our reward scales differ from the paper's (its zone "
        "geometry, penalty and merge road are not published): compare the sign and size of the effect "
        "and its significance, not the absolute returns.",
        "",
        "As deep-RL papers now report them (rliable): IQM, the interquartile mean of all episodes, with a 95% "
        "stratified bootstrap CI (seeds resampled within each intent, 2000 replicates; none for a single "
        "seed); P(> none), the probability of improvement over `none` (per intent, the chance that a seed's "
        "mean return beats a `none` seed's, ties half, averaged over intents), with the same CI. Seeds, not "
        "episodes, are the unit of both: with 1-2 seeds the intervals are wide and P takes few values.",
        "",
        f"Wrong msg: the same episodes with a partner that names a wrong intent every episode "
        f"({'; '.join(f'{domain} {cycle}' for domain, cycle in cycles.items())}); "
        "true vs wrong: Cohen's d and Welch's p of the true-message return against it. An agent that reads "
        "the message does clearly worse when lied to (d > 0); `none` hears no message (n/a). Gap closed: "
        "(condition - `none`) / (`oracle` - `none`), of the mean return. Lander's steps_in_zone (mean steps "
        "inside the zone) and entered_zone (share of episodes that enter it) are over the episodes that have "
        "a zone (left, right, center).",
        "",
        f"Headline: {headline} actions{why if headline == 'greedy' else ''}"
        + "".join(
            f"; {mode} actions (drawn from the policy, seeded per episode) in the second table of each domain"
            for mode in others
        )
        + ".",
        "",
    ]
    for block in result["domains"].values():
        domain, paper = block["domain"], block["paper"]
        facts = DOMAINS[domain].facts
        main = [
            "steps",
            "seeds x episodes",
            "return",
            "IQM [95% CI]",
            "per-seed means",
            *facts,
            "d vs none",
            "p vs none",
            "P(> none) [95% CI]",
            "gap closed",
            "wrong msg: return",
            f"wrong msg: {facts[0]}",
            "true vs wrong: d (p)",
        ]
        compact = [
            "return",
            "IQM [95% CI]",
            *facts,
            "d vs none",
            "p vs none",
            "P(> none) [95% CI]",
            "wrong msg: return",
            "true vs wrong: d (p)",
        ]
        title = block_title(domain, block["preset"])
        lines += [
            f"## {title}",
            "",
            *table_lines(block["rows"], main, facts),
            "",
            *scripted_lines(block, facts),
            f"By the episode's true {DOMAINS[domain].intent_name} ({headline} actions; wrong: the partner names the "
            f"next {DOMAINS[domain].intent_name} of {cycles[domain]}): the return and, in brackets, "
            + ", ".join(DOMAINS[domain].intent_facts)
            + ".",
            "",
            *intent_lines(block),
            "",
            *speech_lines(block),
            f"Paper: w/ comm {paper['comm']['mean']} +- {paper['comm']['se']}, w/o comm "
            f"{paper['none']['mean']} +- {paper['none']['se']}, Cohen's d {paper['cohens_d']}, "
            f"p < {paper['p_below']}."
            if paper
            else "Paper: not a domain of the paper (it proposes Overcooked as future work).",
            "",
        ]
        for mode in others:
            lines += [f"### {title}, {mode} actions", "", *table_lines(block[f"rows_{mode}"], compact, facts), ""]
    return "\n".join(lines)


def read_curve(run: Path):
    """(steps, episodic returns) from a run's TensorBoard log."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run), size_guidance={"scalars": 0}).Reload()
    scalars = events.Scalars("charts/episodic_return")
    return [e.step for e in scalars], [e.value for e in scalars]


def binned(steps, values, edges):
    steps, values = np.asarray(steps), np.asarray(values)
    index = np.digitize(steps, edges) - 1
    return np.array([values[index == i].mean() if (index == i).any() else np.nan for i in range(len(edges) - 1)])


def plot_curves(args, curves, out):
    """Mean and SE band over seeds of the binned training return, per section (domain and preset) and condition."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [name for name in curves if curves[name]]
    if not names:
        return None
    fig, axes = plt.subplots(1, len(names), figsize=(6 * len(names), 4), squeeze=False)
    for ax, name in zip(axes[0], names):
        for condition, runs in curves[name].items():
            last = max(max(s) for s, _ in runs)
            edges = np.linspace(0, last, 41)
            per_seed = np.array([binned(s, v, edges) for s, v in runs])
            mean = np.nanmean(per_seed, axis=0)
            se = np.nanstd(per_seed, axis=0, ddof=1) / np.sqrt(len(runs)) if len(runs) > 1 else 0 * mean
            centres = (edges[:-1] + edges[1:]) / 2
            ax.plot(centres, mean, label=f"{condition} ({len(runs)} seeds)")
            ax.fill_between(centres, mean - se, mean + se, alpha=0.25)
        ax.set_title(name)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("training episodic return")
        ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def collect_curves(args):
    curves = {}
    for section, domain, preset in sections(args):
        curves[section] = {}
        for condition in args.conditions:
            if args.from_runs:
                runs = [read_curve(run) for run in finished_runs(args, domain, condition, preset).values()]
            else:
                runs = []
                for path in shipped_files(args, domain, preset, condition, "_curve.json"):
                    curve = json.loads(path.read_text())
                    runs.append((curve["steps"], curve["episodic_return"]))
            if runs:
                curves[section][condition] = runs
    return curves


def plot_latent(out):
    """The 2-d lander message latent of the corpus, train (o) and test (x), coloured by intent."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from envs.encoder import MessageEncoder
    from envs.latent_cache import encode_cached
    from envs.messages import load_corpus

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, name in zip(axes, ("lander_plain", "lander")):
        encoder = MessageEncoder(name)
        for intent, splits in load_corpus("lander")["intents"].items():
            for split, marker in (("train", "o"), ("test", "x")):
                z = encode_cached(encoder, splits[split])
                ax.scatter(z[:, 0], z[:, 1], s=6, marker=marker, alpha=0.5, label=f"{intent} ({split})")
        ax.set_title(f"{name}: 2-d message latent")
    axes[1].legend(fontsize=7, markerscale=2)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def ship(args):
    """Finished runs -> <agents_dir>/<domain>[/<preset>]/<condition>_seed<k>.pt (no optimizer) + _curve.json +
    _eval.json."""
    shipped = 0
    for _, domain, preset in sections(args):
        for condition in args.conditions:
            for seed, run in finished_runs(args, domain, condition, preset).items():
                saved = torch.load(run / "agent.pt", map_location="cpu", weights_only=True)
                commit = saved.get("commit") or args.ship_commit
                if not commit:
                    raise SystemExit(f"{run}: the checkpoint records no commit; pass --ship-commit")
                out = agents_path(args, domain, preset)
                out.mkdir(parents=True, exist_ok=True)
                stem = f"{condition}_seed{seed}"
                torch.save(
                    {k: v for k, v in saved.items() if k != "optimizer"} | {"commit": commit, "run": run.name},
                    out / f"{stem}.pt",
                )
                steps, returns = read_curve(run)
                keep = max(1, len(steps) // 2000)  # at most ~2000 points: enough for the plots, small on disk
                write_json_atomic(
                    out / f"{stem}_curve.json",
                    {"run": run.name, "steps": steps[::keep], "episodic_return": [round(v, 3) for v in returns[::keep]]},
                )
                write_json_atomic(out / f"{stem}_eval.json", json.loads((run / "eval.json").read_text()))
                shipped += 1
                print(f"shipped {run.name} -> {out / stem}.pt (commit {commit[:12]})")
    print(f"{shipped} agents in {args.agents_dir}; record the shipped files in the manifest: python -m envs.manifest")


if __name__ == "__main__":
    args = tyro.cli(Args, description=__doc__)
    if not args.eval_actions or len(set(args.eval_actions)) < len(args.eval_actions):
        raise SystemExit(f"--eval-actions needs greedy and/or sampled, each once; got {list(args.eval_actions)}")
    with bad_input_exits(args.debug):  # every option and messages file is checked before anything runs
        check_at_least(args, {"episodes": 1, "seeds": 0, "jobs": 1, "total_timesteps": 0})
        if args.train:  # before any run starts
            check_ray_address(args.ray_address)
            check_budget(args)
        messages = messages_of(args)
    if not args.out_dir:  # the tracked results/ holds Table 1 itself: any other table goes under --runs-dir
        tags = list(dict.fromkeys(Path(m).stem for m in messages.values()))
        defaults = Args()
        partial = [
            f"{k}_{'_'.join(getattr(args, k))}"
            for k in ("domains", "presets", "conditions", "eval_actions")
            if getattr(args, k) != getattr(defaults, k)
        ]
        runs = ["from_runs"] if args.from_runs or args.train else []
        reused = runs and tags == ["test"]  # the runs' own evaluations, with their episodes: --episodes is not used
        partial += [f"episodes_{args.episodes}"] if args.episodes != defaults.episodes and not reused else []
        if args.agents_dir != defaults.agents_dir:
            runs.append("agents_" + Path(args.agents_dir).name)
        whole = tags == ["test"] and not partial and not runs
        args.out_dir = "results" if whole else str(Path(args.runs_dir) / "__".join(["table1", *tags, *partial, *runs]))
    if args.print_commands:
        for *_, argv in training_commands(args):
            print(shlex.join(["OMP_NUM_THREADS=1", "python"] + argv[1:]))
        raise SystemExit(0)
    if args.ship:
        ship(args)
        raise SystemExit(0)
    if args.train:
        train(args)
        args.from_runs = True
        if args.skip_shipped:
            print(
                f"the table below has the runs of {args.runs_dir} only; python table1.py --ship, then python table1.py, "
                f"tabulates them with the agents already in {args.agents_dir}"
            )
    start = time.time()
    with bad_input_exits(args.debug):  # and every agent (of its domain, not damaged) before any evaluation
        for _, domain, preset in [] if args.from_runs else sections(args):
            for path in shipped_files(args, domain, preset):
                read_agent(path, domain)
    with bad_input_exits(args.debug):  # a run's damaged agent.pt is named in one line
        evals = collect(args, messages)
    blocks = sections(args)
    missing = missing_agents(evals, [(name, domain) for name, domain, _ in blocks], args.conditions)
    if not any(evals.values()):
        source = args.runs_dir if args.from_runs else args.agents_dir
        raise SystemExit(f"no agents found in {source} for {args.domains} x {args.conditions}")
    episodes = episode_counts(evals)
    if episodes != [args.episodes]:  # a run's recorded evaluation is reused with as many episodes as it has
        print(f"note: the agents were evaluated on {' or '.join(map(str, episodes))} episodes, not --episodes {args.episodes}")
    paper = json.loads(Path("seeds/paper.json").read_text())
    result = tabulate(evals, [b for b in blocks if evals[b[0]]], paper, messages_label(messages), args.eval_actions)
    result.update(
        {
            "source": args.runs_dir if args.from_runs else args.agents_dir,
            "missing": missing,
            "episodes_per_agent": episodes[0] if len(episodes) == 1 else episodes,
            "commit": git_commit(),
            "wall_time_s": round(time.time() - start, 1),
        }
    )
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    text = markdown(result) + ("\n" + "Not available (no agents): " + ", ".join(missing) + "\n" if missing else "")
    (out / "table1.md").write_text(text)
    write_json_atomic(out / "table1.json", result)
    print(text)
    if args.plots:
        curves = plot_curves(args, collect_curves(args), out / "learning_curves.png")
        latent = plot_latent(out / "lander_latent.png") if "lander" in args.domains else None
        print("plots:", ", ".join(str(p) for p in (curves, latent) if p))
    print(f"wrote {out / 'table1.md'} and {out / 'table1.json'} ({time.time() - start:.0f} s)")
