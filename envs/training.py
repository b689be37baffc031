"""Table 1's runs: finding the finished and the interrupted ones in a runs folder, the commands that train the missing
ones, training them on Ray (envs.sweep) and shipping them into data/agents/. A sweep is described by a ``Sweep`` (or
by table1.py's Args, which has every field of one).
"""

import glob
import json
import os
import sys
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import torch

from envs.checkpoint import read_agent
from envs.cli import InputError
from envs.domains import DOMAINS
from envs.experiments import (
    DEFAULT_CONDITIONS,
    PRESETS,
    agents_path,
    block_conditions,
    condition_of,
    condition_spec,
    hyperparameters,
    preset_flags,
    preset_of,
    script_of,
    sections,
    seed_of,
    shipped_files,
)
from envs.files import write_json_atomic


@dataclass
class Sweep:
    """The runs of a sweep: every domain, preset (in the domains it has a budget for) and condition, seeds 1 to
    ``seeds``. The defaults are table1.py's (tests/test_sweep.py checks)."""

    domains: tuple[str, ...] = ("lander", "merge")
    presets: tuple[str, ...] = ("paper", "rlzoo", "tuned")
    conditions: tuple[str, ...] = DEFAULT_CONDITIONS  # with it, a preset adds its own rows (block_conditions)
    seeds: int = 5
    agents_dir: str = "data/agents"  # the shipped agents: <agents_dir>/<domain>[/<preset>]/<condition>_seed<k>.pt
    runs_dir: str = "runs"  # the run directories the runs write, and the sweep reads back
    exp_prefix: tuple[str, ...] = ("table1",)  # runs are named <env>__<first prefix>_<condition>__...; any is read
    skip_shipped: bool = True  # leave out the seeds that already have an agent in agents_dir
    jobs: int = os.cpu_count() or 1  # runs at once on the local Ray (one CPU and one thread each)
    ray_address: str | None = None  # a running Ray cluster instead (envs/sweep.py)
    total_timesteps: int = 0  # 0: each preset's budgets (PRESETS)
    ship_commit: str = ""  # the commit the runs were trained at, if their checkpoints do not record it


def block_budget(args, domain, preset) -> int:
    """The env steps a block's runs train for: --total-timesteps, else the preset's budget in ``domain``."""
    return args.total_timesteps or PRESETS[preset]["total_timesteps"][domain]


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


def trained_for(path: Path, domain: str) -> int | None:
    """The budget (total_timesteps) an agent was trained for: a run's eval.json, or a shipped checkpoint's Args;
    None, with a warning, for a damaged checkpoint (its seed is trained again)."""
    if path.suffix == ".json":
        return json.loads(path.read_text())["args"]["total_timesteps"]
    try:
        return read_agent(path, domain)["args"]["total_timesteps"]
    except (InputError, OSError) as error:
        print(f"warning: {path}: {error}; its seed is trained again", file=sys.stderr)
        return None


def training_commands(args):
    """(section name, domain, condition, seed, total steps, argv) of every run that is not finished yet (in
    --runs-dir, or shipped in --agents-dir unless --no-skip-shipped), seed by seed: a sweep cut short leaves
    whole seeds. A run or agent counts as finished at the block's budget only: a run that finished a smaller one
    (the preset's budget raised) trains on from its checkpoint; a shipped agent of another budget is trained
    anew (it keeps no optimizer state)."""
    todo = []
    for name, domain, preset in sections(args):
        steps = block_budget(args, domain, preset)
        done, specs, cut_short, shorter = {}, {}, {}, {}
        for condition in block_conditions(args, domain, preset):
            specs[condition] = condition_spec(condition, domain)
            if specs[condition] is None and condition.startswith("comm_plain_z"):
                print(
                    f"{domain}: {condition} is comm_plain ({DOMAINS[domain].latent_dim}-d), not trained twice", file=sys.stderr
                )
            finished = finished_runs(args, domain, condition, preset)
            budgets = {seed: trained_for(run / "eval.json", domain) for seed, run in finished.items()}
            done[condition] = {seed for seed, budget in budgets.items() if budget == steps}
            shorter[condition] = {seed: (finished[seed] / "agent.pt", b) for seed, b in budgets.items() if b < steps}
            cut_short[condition] = interrupted_runs(args, domain, condition, preset, steps)
            if args.skip_shipped:
                shipped = {seed_of(path) for path in shipped_files(args, domain, preset, condition)
                           if trained_for(path, domain) == steps}  # fmt: skip
                done[condition] |= shipped - {None}
        prefix = args.exp_prefix[0] if preset == "paper" else f"{args.exp_prefix[0]}-{preset}"
        for seed in range(1, args.seeds + 1):
            for condition, spec in specs.items():
                if spec is None or seed in done[condition]:
                    continue
                if seed in cut_short[condition]:  # goes on from its last checkpoint, with its own options
                    argv = [sys.executable, DOMAINS[domain].script, "--resume", str(cut_short[condition][seed])]
                    todo.append((name, domain, condition, seed, steps, argv))
                    continue
                if seed in shorter[condition]:  # finished a smaller budget: trains on to this one, in its directory
                    run, budget = shorter[condition][seed]
                    print(f"{run.parent}: finished {budget:,} steps, trains on to {steps:,}", file=sys.stderr)
                    argv = [sys.executable, DOMAINS[domain].script, "--resume", str(run)]
                    todo.append((name, domain, condition, seed, steps, [*argv, "--total-timesteps", str(steps)]))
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
                    *preset_flags(preset, domain),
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


def resumed_at(argv: list[str], domain: str) -> int:
    """The env step a training command's ``--resume`` checkpoint was saved at (0 for a new run)."""
    if "--resume" not in argv:
        return 0
    return read_agent(argv[argv.index("--resume") + 1], domain, for_resume=True)["global_step"]


def check_budget(args) -> None:
    """An InputError if --total-timesteps is below one batch (num_envs x num_steps) of a run to train: the
    script would refuse every run of the sweep."""
    if not args.total_timesteps:
        return
    for name, domain, preset in sections(args):
        options = {**vars(script_of(domain).Args()), **hyperparameters(preset, domain)}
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
            resumed_at(argv, domain),
        )
        for sweep, (name, domain, condition, seed, steps, argv) in todo
    ]
    failed = run_sweep(runs, ray_address=args.ray_address, num_cpus=args.jobs, report_every=report_every)
    if failed:
        raise SystemExit(f"{len(failed)} of {len(runs)} runs failed: {failed}")


def drop_replayed(steps, values):
    """The training curve of the agent that was kept. A run resumed from its checkpoint logs again from the
    checkpoint's step, so where the steps go back to s, the records at s and after it are the killed process's
    (a trajectory the resumed run discarded) and are dropped. Its records between the checkpoint and s, at most
    one iteration's episodes, cannot be told apart and stay."""
    kept_steps, kept_values = [], []
    for step, value in zip(steps, values):
        if kept_steps and step < kept_steps[-1]:
            while kept_steps and kept_steps[-1] >= step:
                kept_steps.pop()
                kept_values.pop()
        kept_steps.append(step)
        kept_values.append(value)
    return kept_steps, kept_values


def read_curve(run: Path):
    """(steps, episodic returns) from a run's TensorBoard log (every event file, in the order written)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run), size_guidance={"scalars": 0}, purge_orphaned_data=False).Reload()
    scalars = events.Scalars("charts/episodic_return")
    return drop_replayed([e.step for e in scalars], [e.value for e in scalars])


def ship(args):
    """Finished runs of seeds 1 to ``args.seeds`` -> <agents_dir>/<domain>[/<preset>]/<condition>_seed<k>.pt (no
    optimizer) + _curve.json + _eval.json. A seed ships once every condition of its block (those that exist in
    the domain) has finished it, so a block ships whole seeds while its sweep goes on; a run finished for
    another budget than the block's is not its (``training_commands`` trains it on)."""
    shipped = 0
    for _, domain, preset in sections(args):
        steps = block_budget(args, domain, preset)
        conditions = [c for c in block_conditions(args, domain, preset) if condition_spec(c, domain) is not None]
        finished = {c: finished_runs(args, domain, c, preset) for c in conditions}
        for condition, runs in finished.items():
            for seed, run in list(runs.items()):
                if (budget := trained_for(run / "eval.json", domain)) != steps:
                    print(f"not shipping {run.name}: it finished {budget:,} steps, the block's budget is {steps:,}")
                    del runs[seed]
        whole = set.intersection(*(set(runs) for runs in finished.values())) if finished else set()
        for condition in conditions:
            for seed, run in finished[condition].items():
                if seed > args.seeds:
                    print(f"not shipping {run.name}: seed {seed} is above --seeds {args.seeds}")
                    continue
                if seed not in whole:
                    print(f"not shipping {run.name}: seed {seed} is not finished in every condition")
                    continue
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
