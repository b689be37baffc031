"""Table 1 of the paper, reproduced: evaluation return with vs without communication on unseen wording."""

import json
import os
import shlex
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch
import tyro

from envs.checkpoint import read_agent
from envs.cli import InputError, bad_input_exits, check_at_least, check_ray_address
from envs.comm import MessageSource, check_source
from envs.domains import DOMAINS, DomainName
from envs.evaluation import compare, compare_with_baseline, pool_seeds, returns_by_intent
from envs.experiments import (
    DEFAULT_CONDITIONS,
    Condition,
    Preset,
    block_conditions,
    evaluate_agent,
    hears_message,
    missing_agents,
    pool,
    sections,
    shipped_files,
)
from envs.files import git_commit, write_json_atomic
from envs.messages import INTENTS, SPLITS
from envs.partners import derangement
from envs.references import lander_design, scripted_references
from envs.report import collect_curves, markdown, plot_curves, plot_latent
from envs.rl_statistics import interval_estimate, pooled_iqm, probability_of_improvement
from envs.training import check_budget, finished_runs, ship, train, training_commands


@dataclass
class Args:
    agents_dir: str = "data/agents"
    """the trained agents: <agents_dir>/<domain>/<condition>_seed<k>.pt"""
    domains: tuple[DomainName, ...] = ("lander", "merge")
    """which domains to tabulate"""
    presets: tuple[Preset, ...] = ("paper", "rlzoo", "tuned")
    """training hyperparameter sets (envs.experiments.PRESETS), each in the domains it has a budget for: paper (the
    scripts' CleanRL defaults; agents in <agents_dir>/<domain>/), rlzoo (lander only; <agents_dir>/<domain>/rlzoo/)
    and tuned (each domain's hyperparameter search, tune.py, where one has run; <agents_dir>/<domain>/tuned/)"""
    conditions: tuple[Condition, ...] = DEFAULT_CONDITIONS
    """which conditions (rows); missing agents are reported, not invented. Left at its default, a preset may add
    rows to its block (envs.experiments.PRESETS[preset]["rows"]: the lander's tuned block has comm_plain_z32)"""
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
    """seeds per domain and condition for --train / --print-commands; --ship ships seeds 1 to this many"""
    skip_shipped: bool = True
    """--train / --print-commands leave out the seeds that already have an agent in --agents-dir"""
    jobs: int = os.cpu_count() or 1
    """evaluations at once (processes, one thread each), and training runs at once on the local Ray that --train
    starts (each run gets one CPU and one thread)"""
    ray_address: str | None = None
    """--train on a running Ray cluster (auto, or ray://host:port) instead of a local Ray; every node needs this
    repository at the same path, and --runs-dir on a shared filesystem (see envs/sweep.py)"""
    total_timesteps: int = 0
    """override the budgets for --train (0: each preset's, envs.experiments.PRESETS: paper 5M lander, 200k merge, 3M
    overcooked; rlzoo 6M)"""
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
        for condition in block_conditions(args, domain, preset):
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
    missing = [
        m
        for name, domain, preset in blocks
        for m in missing_agents(evals, [(name, domain)], block_conditions(args, domain, preset))
    ]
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
