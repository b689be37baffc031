"""Hyperparameter search for a domain's PPO: Optuna's TPE sampler on Ray Tune, ASHA stopping the trials that lag.

    python tune.py --domain merge                        # 32 trials, 2 at a time on a local Ray
    python tune.py --domain lander --trial-budget 3000000 --num-samples 24
    python tune.py --domain merge --resume               # a killed search goes on where it stopped
    python tune.py --domain merge --ray-address auto     # trials spread over a running Ray cluster
    python tune.py --domain merge --record-only          # the record and plots of the search so far, no training
    python tune.py --domain merge --redraw               # the record's plots again, from its trials.json
    python tune.py --domain lander --trial-budget 3000000 --num-samples 64 --continue-from results/tune/lander/trials.json
    python tune.py --domain overcooked --trial-budget 1500000 --seeds-per-trial 2   # score each setting on 2 seeds

Modelled on CleanRL's ``cleanrl_utils/tuner.py``: each trial runs the domain's PPO script unchanged, with the
sampled settings as its flags, and its score is normalised by two reference scores. Here a trial trains the
script twice, ``--comm-mode none`` and ``--comm-mode oracle`` (two processes sharing the trial's one CPU, one
torch thread each), and its score is the mean of their shares of the scripted references
(results/scripted_<domain>.json): ``none`` / the best blind plan and ``oracle`` / the informed plan, so neither
end of Table 1 is tuned at the other's expense. With --seeds-per-trial N (CleanRL's tuner's num_seeds) it trains
both N times, seeds --train-seed on, and scores the mean over the seeds, so that a setting is not chosen for one
lucky seed. While they train, the trial reports the same mean on the runs'
recent training returns (their progress lines) and ASHA stops the trials below the rung's top 1/3; a trial that
finishes is scored on its runs' own greedy evaluation, on evaluation seeds and wording Table 1 never uses (seeds
from --eval-seed, the train split's phrasings; Table 1 evaluates seeds 100000 on, on the test split).

The search lives in <storage>/<domain> (Ray Tune's experiment: --resume restores it, with the sampler's
history and ASHA's rungs replayed from the trials' reports; a trial cut off mid-run continues its PPO runs from
their last checkpoint with the scripts' --resume).
The record goes to <out_dir> (default results/tune/<domain>/, or <storage>/<domain>_record/ beside the search
where another search's record is there, as the shipped ones are): trials.json (every trial's settings, score, env
steps, wall time, status), best.json (the best finished trial and its command line) and history.png /
importances.png / importances_first_rung.png (Optuna's optimisation history, and fANOVA parameter importances
over the finished trials and at ASHA's first rung, each from 5 trials on; --redraw remakes them from the record).
When the experiment itself is lost (it lives in ignored runs/, so a new machine has none), --continue-from goes
on from the record: its ended trials are told to the sampler and to ASHA's rungs as they ended; the trials it
cut off are left out, and the sampler proposes new ones in their place.
"""

import json
import os
import re
import signal
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import tyro

from envs.cli import InputError, bad_input_exits, check_at_least, check_ray_address
from envs.domains import DOMAINS, DomainName
from envs.experiments import PRESETS, hyperparameters, script_of
from envs.files import git_commit, write_json_atomic
from envs.references import scripted_references

REPO = Path(__file__).resolve().parent
# the settings each search starts from (its first trial): the preset of the headline block before the search;
# a domain not named here (your own) starts from the paper preset, its script's defaults
BASELINE_PRESET = {"lander": "rlzoo", "merge": "paper", "overcooked": "paper"}
LANDER_DESIGN = {(100.0, True)}  # the lander agents' design (zone penalty 100, entering it ends the episode)
IMPORTANCE_TREES = 1024  # fANOVA's forest in the record's importances (importance_evaluator)
IMPORTANCE_MIN_TRIALS = 5  # fewer points than this over 15 settings say nothing: no importances drawn


@dataclass
class Args:
    domain: DomainName = "merge"
    """the domain whose PPO script is tuned"""
    num_samples: int = 32
    """trials in the search, those of the records it continues included (--resume and --record-only keep the
    search's own, as they keep its --grace-fraction, --reduction-factor and --search-seed)"""
    trial_budget: int = 0
    """env steps each finished trial trains for; 0: the budget of the preset the domain's search starts from
    (BASELINE_PRESET: lander rlzoo 6M, merge 200k, overcooked 3M; another domain its paper budget)"""
    grace_fraction: float = 0.25
    """ASHA's first rung, as a share of --trial-budget: no trial is stopped before it"""
    reduction_factor: int = 3
    """ASHA keeps the best 1/N of the trials at each rung (rungs at grace x N^k)"""
    train_seed: int = 1000
    """the training seed of every trial's runs (none of Table 1's seeds 1-10): trials differ only in settings"""
    seeds_per_trial: int = 1
    """training seeds of each trial, --train-seed on: both conditions train with each (all on the trial's one
    CPU) and the trial's score is the mean over them"""
    eval_episodes: int = 60
    """greedy evaluation episodes of each finished run, balanced over intents"""
    eval_seed: int = 500_000
    """seed of the first evaluation episode (Table 1: 100000 on; the scripted references: 1000-1199)"""
    search_seed: int = 0
    """seed of the TPE sampler (a --continue-from part draws with this + its part number, so that it does not
    propose the earlier part's first random trials again)"""
    jobs: int = 2
    """trials at once (each one CPU) and the CPUs of the local Ray"""
    ray_address: str | None = None
    """run on a running Ray cluster (auto, or ray://host:port) instead of a local Ray; every node needs this
    repository at the same path, and --storage on a shared filesystem"""
    storage: str = "runs/tune"
    """where the search (Ray Tune's experiment <storage>/<domain>) and its trials' PPO runs are kept; relative to
    the repository (--out-dir and --continue-from: to the working directory)"""
    resume: bool = False
    """continue the search in <storage>/<domain> (after a kill): ended trials are kept, unfinished ones go on from
    their runs' checkpoints, failed ones run again (the sampler keeps them as failed; the record has how they
    ended); ASHA's rungs are replayed from the trials' reports"""
    continue_from: str = ""
    """a search's record (its trials.json) to go on from when its experiment is gone: its ended trials are told to
    the sampler and to ASHA's rungs as they ended, trials it cut off mid-run are left out, and the search runs to
    --num-samples trials in all, in a new experiment at <storage>/<domain>; relative to the working directory"""
    record_only: bool = False
    """write the record and plots of the search in <storage>/<domain> as it stands, and exit"""
    redraw: bool = False
    """redraw the plots and importances of the record in --out-dir from its trials.json (into its best.json) and
    exit; no experiment is needed, so it redraws a record whose search ran elsewhere (the first rung at the
    record's grace_fraction; a record without one: --grace-fraction)"""
    out_dir: str = ""
    """where the record goes, relative to the working directory; default results/tune/<domain>, or
    <storage>/<domain>_record where another search's record is there (the shipped one): a search writes over its
    own record only, and a given --out-dir holding another's is refused. --resume and --record-only write where
    the search's record went before"""
    report_every: float = 20.0
    """seconds between a trial's looks at its runs' progress (it reports where a run moved on) and Ray's status lines"""
    debug: bool = False
    """on bad input show the traceback too (or SEEDS_DEBUG=1)"""


def search_space(trial) -> dict:
    """Optuna's define-by-run space (``trial.suggest_*``); returns the flags that follow from the draws.
    num_minibatches comes from the batch (num_envs x num_steps) and the drawn minibatch size."""
    trial.suggest_float("learning_rate", 5e-5, 2e-3, log=True)
    num_envs = trial.suggest_categorical("num_envs", [4, 8, 16])
    num_steps = trial.suggest_categorical("num_steps", [64, 128, 256, 512, 1024])
    minibatch_size = trial.suggest_categorical("minibatch_size", [32, 64, 128, 256, 512])
    trial.suggest_int("update_epochs", 2, 10)
    trial.suggest_categorical("gamma", [0.95, 0.98, 0.99, 0.995, 0.999])
    trial.suggest_categorical("gae_lambda", [0.8, 0.9, 0.95, 0.98, 1.0])
    trial.suggest_float("ent_coef", 1e-4, 0.05, log=True)
    trial.suggest_categorical("clip_coef", [0.1, 0.2, 0.3])
    trial.suggest_categorical("clip_vloss", [True, False])
    trial.suggest_float("vf_coef", 0.25, 1.0)
    trial.suggest_categorical("max_grad_norm", [0.3, 0.5, 1.0, 5.0])
    trial.suggest_categorical("anneal_lr", [True, False])
    trial.suggest_categorical("hidden_width", [64, 128, 256])
    trial.suggest_categorical("norm_obs", [True, False])
    return {"num_minibatches": max(1, num_envs * num_steps // minibatch_size)}


def baseline_preset(domain: str) -> str:
    """The preset a domain's search starts from (BASELINE_PRESET, else paper)."""
    return BASELINE_PRESET.get(domain, "paper")


def baseline_point(domain: str) -> dict:
    """Today's settings of the domain (its baseline_preset over the script's defaults) in the space's terms: the
    search's first trial, so the record says what the search gained over them."""
    script = script_of(domain)
    settings = {**vars(script.Args()), **hyperparameters(baseline_preset(domain), domain)}
    point = {key: settings[key] for key in SPACE_KEYS if key != "minibatch_size"}
    point["minibatch_size"] = settings["num_envs"] * settings["num_steps"] // settings["num_minibatches"]
    return point


SPACE_KEYS = (
    "learning_rate",
    "num_envs",
    "num_steps",
    "minibatch_size",
    "update_epochs",
    "gamma",
    "gae_lambda",
    "ent_coef",
    "clip_coef",
    "clip_vloss",
    "vf_coef",
    "max_grad_norm",
    "anneal_lr",
    "hidden_width",
    "norm_obs",
)


def script_flags(config: dict) -> list[str]:
    """A trial's settings as the PPO script's flags (minibatch_size becomes --num-minibatches)."""
    flags = []
    settings = {k: v for k, v in config.items() if k != "minibatch_size"}
    if "num_minibatches" not in settings:
        batch = config["num_envs"] * config["num_steps"]
        settings["num_minibatches"] = max(1, batch // config["minibatch_size"])
    for key, value in settings.items():
        flag = "--" + key.replace("_", "-")
        if isinstance(value, bool):
            flags.append(flag if value else "--no-" + key.replace("_", "-"))
        else:
            flags += [flag, str(value)]
    return flags


def references(domain: str) -> dict[str, float]:
    """{"none": the best blind plan's mean return, "oracle": the informed plan's}: the scores a trial's runs are
    measured against."""
    refs = scripted_references(domain, DOMAINS[domain].scripted, LANDER_DESIGN)
    if refs is None:
        raise InputError(f"{DOMAINS[domain].scripted}: the scripted references are missing; the search scores by them")
    refs = {"none": refs["best_blind"]["mean"], "oracle": refs["informed"]["mean"]}
    for condition, ref in refs.items():  # a share of a non-positive reference would reward a lower return
        if not ref > 0:
            raise InputError(f"{DOMAINS[domain].scripted}: the {condition} reference is {ref}; the score needs it above 0")
    return refs


def score(returns: dict[str, float], refs: dict[str, float]) -> float:
    """The mean over conditions of return / reference: 1.0 is each end at its scripted plan."""
    return sum(returns[c] / refs[c] for c in refs) / len(refs)


PROGRESS = re.compile(r"^iteration \d+/\d+  step (\d+)  SPS \d+  return (-?[\d.]+|nan) ")


def progress(log: Path) -> tuple[int, float | None]:
    """(env step, mean return of the last 100 training episodes) of the last progress line a PPO script wrote to
    ``log``; (0, None) before the first."""
    try:
        lines = log.read_text().splitlines()
    except OSError:
        return 0, None
    for line in reversed(lines):
        match = PROGRESS.match(line)
        if match:
            return int(match.group(1)), float(match.group(2))
    return 0, None


def training_report(logs: dict, refs: dict[str, float], budget: int, before: dict | None):
    """(report or None, progress seen) of a trial's runs from the last progress line of each run's log
    (``logs``: {(condition, seed): path}): the mean training return per condition over the seeds, scored, at the
    slowest run's step. None before every run has a return, at the full budget (a report there would end the trial,
    ASHA's max_t, before its evaluation: the final report does), and where no log moved on since ``before``."""
    seen = {run: progress(log) for run, log in logs.items()}
    steps = min(step for step, _ in seen.values())
    if any(ret is None for _, ret in seen.values()) or steps >= budget or seen == before:
        return None, seen
    returns = {c: mean(ret for (condition, _), (_, ret) in seen.items() if condition == c) for c in refs}
    return {"score": score(returns, refs), "env_steps": steps, "final": False}, seen


def train_seeds(run_args: dict) -> list[int]:
    """The training seeds of each trial's runs."""
    return [run_args["train_seed"] + k for k in range(run_args["seeds_per_trial"])]


def run_command(domain: str, condition: str, config: dict, run_args, seed: int) -> list[str]:
    """The PPO command line of one of a trial's runs; ``run_args``: budget, episodes, runs_dir, exp_name."""
    script = REPO / DOMAINS[domain].script
    argv = [sys.executable, str(script), "--comm-mode", condition, *script_flags(config)]
    argv += ["--total-timesteps", str(run_args["budget"]), "--seed", str(seed)]
    argv += ["--eval-messages", "train", "--eval-seed", str(run_args["eval_seed"])]
    argv += ["--eval-episodes", str(run_args["eval_episodes"]), "--runs-dir", run_args["runs_dir"]]
    argv += ["--exp-name", run_args["exp_name"], "--save-every", "10"]
    argv.append("--no-async-envs")  # the trial's one CPU: no env worker processes (merge's default has them)
    return argv


def _die_with_parent():
    import ctypes

    ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG: a stopped trial's runs stop


def mean(values) -> float:
    values = list(values)
    return sum(values) / len(values)


def failed_run(procs: dict, logs: dict) -> None:
    """Raise, naming the run and the end of its log, if one of a trial's runs has exited with an error."""
    for run, proc in procs.items():
        if proc.poll() not in (None, 0):
            tail = "\n".join(logs[run].read_text().splitlines()[-5:])
            raise RuntimeError(f"{run[0]} run (seed {run[1]}) exited {proc.returncode}; {logs[run]} ends:\n{tail}")


def trial(config: dict, domain: str, run_args: dict, refs: dict[str, float]):
    """One trial, in a Ray worker: its runs (each condition with each training seed) in subprocesses, progress
    polled every report_every seconds and reported where it moved on, the final score from their eval.json. A
    trial restarted after a kill resumes its runs' checkpoints."""
    from ray import tune

    runs_dir, budget = Path(run_args["runs_dir"]) / tune.get_context().get_trial_id(), run_args["budget"]
    runs_dir.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    seeds = train_seeds(run_args)
    runs = [(condition, seed) for condition in refs for seed in seeds]
    procs, logs = {}, {}
    try:
        for condition, seed in runs:
            logs[condition, seed] = runs_dir / f"{condition}_seed{seed}.log"
            argv = run_command(domain, condition, config, {**run_args, "runs_dir": str(runs_dir)}, seed)
            earlier = sorted(runs_dir.glob(f"*__{condition}__{seed}__*/agent.pt"))
            if earlier:  # the script continues the run with its own Args (or says it has nothing to do)
                argv = [sys.executable, argv[1], "--resume", str(earlier[-1])]
            with open(logs[condition, seed], "a") as log:
                procs[condition, seed] = subprocess.Popen(
                    argv, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, env=env, preexec_fn=_die_with_parent
                )
        seen = None
        while any(proc.poll() is None for proc in procs.values()):
            time.sleep(run_args["report_every"])
            failed_run(procs, logs)  # one run failing fails the trial now, not after the others' whole budget
            report, seen = training_report(logs, refs, budget, seen)
            if report is not None:
                tune.report(report)
        failed_run(procs, logs)
        by_seed = {
            c: [
                json.loads(sorted(runs_dir.glob(f"*__{c}__{seed}__*/eval.json"))[-1].read_text())["summary"]["mean_return"]
                for seed in seeds
            ]
            for c in refs
        }
        returns = {c: mean(by_seed[c]) for c in refs}
        tune.report(
            {
                "score": score(returns, refs),  # the mean of the seeds' scores: the score is linear in the returns
                "env_steps": budget,
                "final": True,
                **{f"{c}_return": r for c, r in returns.items()},
                **{f"{c}_returns_by_seed": by_seed[c] for c in refs},
            }
        )
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()


def progress_printer(budget: int, num_samples: int, earlier: int = 0):
    """A Ray Tune callback printing one line when a trial starts, passes each tenth of the budget, and ends;
    ``earlier``: the trials that ended in the parts this search continues, counted in."""
    from ray.tune import Callback

    class Progress(Callback):
        def __init__(self):
            self.tenths, self.start = {}, time.time()

        def line(self, text):
            print(f"[{(time.time() - self.start) / 60:5.1f} min] {text}", flush=True)

        def ended_count(self, trials, trial) -> int:
            # read off the trials' states, so those that ended before a --resume are counted in
            return earlier + 1 + sum(t.status in ("TERMINATED", "ERROR") for t in trials if t is not trial)

        def on_trial_start(self, iteration, trials, trial, **info):
            number = earlier + trials.index(trial) + 1  # a trial restored by --resume keeps its place
            self.line(f"trial {trial.trial_id} started ({number} of {num_samples})")

        def on_trial_result(self, iteration, trials, trial, result, **info):
            tenth = int(10 * result["env_steps"] / budget)
            if not result["final"] and tenth > self.tenths.get(trial.trial_id, 0):
                self.tenths[trial.trial_id] = tenth
                self.line(f"trial {trial.trial_id}: step {result['env_steps']:,}, training score {result['score']:.3f}")

        def on_trial_complete(self, iteration, trials, trial, **info):
            last = trial.last_result or {}
            if last.get("final"):
                returns = ", ".join(f"{k.removesuffix('_return')} {v:.2f}" for k, v in last.items() if k.endswith("_return"))
                ended = f"finished: score {last['score']:.3f} ({returns})"
            else:
                ended = f"stopped early at step {last.get('env_steps', 0):,}"
            self.line(f"trial {trial.trial_id} {ended}; {self.ended_count(trials, trial)} of {num_samples} trials ended")

        def on_trial_error(self, iteration, trials, trial, **info):
            ended = self.ended_count(trials, trial)
            self.line(f"trial {trial.trial_id} FAILED; see {trial.path}/error.txt; {ended} of {num_samples} trials ended")

    return Progress()


RECORD_MUST_MATCH = ("domain", "trial_budget", "references", "train_seed", "seeds_per_trial", "eval")
RECORD_DEFAULTS = {"seeds_per_trial": 1}  # what a record of an older tune.py, without the key, did
# how a search runs, kept from its start: Ray restores the sampler and ASHA as they were built, whatever is given
SEARCH_OWN = ("num_samples", "grace_fraction", "reduction_factor", "search_seed")
ENDED = ("finished", "stopped early", "failed")  # a record's statuses of the trials a continued search keeps
UNENDED = ("RUNNING", "PENDING", "PAUSED")  # Ray Tune's statuses of a trial that has not ended


def trial_status(finished: bool, error, running: bool = False) -> str:
    """A trial's status in the record: failed, finished, running (when the record was written) or stopped early."""
    return "failed" if error else "finished" if finished else "running" if running else "stopped early"


def record_meta(args, refs: dict[str, float], budget: int) -> dict:
    """What a search is, in its record: two searches with the same RECORD_MUST_MATCH keys score alike."""
    return {
        "domain": args.domain,
        "trial_budget": budget,
        "train_seed": args.train_seed,
        "seeds_per_trial": args.seeds_per_trial,
        "eval": {"episodes": args.eval_episodes, "first_seed": args.eval_seed, "messages": "train"},
        "references": refs,
        "score": "mean over none and oracle of their evaluation return / the scripted reference (best blind, informed)",
        "baseline_preset": baseline_preset(args.domain),
        **{key: getattr(args, key) for key in SEARCH_OWN},
    }


def keep_search_settings(args, stored: dict) -> str:
    """Set ``args``' SEARCH_OWN settings to those of the search being resumed or recorded (``stored``: its
    search.json meta; an experiment of an older tune.py kept only grace_fraction); what changed, as flags."""
    kept = []
    for key in SEARCH_OWN:
        if key in stored and getattr(args, key) != stored[key]:
            setattr(args, key, stored[key])
            kept.append(f"--{key.replace('_', '-')} {stored[key]}")
    return ", ".join(kept)


def check_same_search(earlier: dict, meta: dict, where: str, when: str) -> None:
    """Refuse, in one line, to go on from a search (``earlier``: a record, or an experiment's search.json meta) of
    another kind than this call's ``meta``: RECORD_MUST_MATCH keys, those an older tune.py did not write at their
    RECORD_DEFAULTS."""
    for key in RECORD_MUST_MATCH:
        theirs = earlier.get(key, RECORD_DEFAULTS.get(key))
        if theirs != meta[key]:
            raise InputError(
                f"{where}: a search with {key} {theirs!r}, not this one's {meta[key]!r}; give the same --domain, "
                f"--trial-budget, --train-seed, --seeds-per-trial and --eval-* as {when}"
            )


def record_dir(args, experiment: Path, search: dict) -> Path:
    """Where this search's record goes: --out-dir, or by default results/tune/<domain>, where the shipped record
    is. A record there is this search's when its parts (commit and command of each) begin this search's: the same
    search resumed or recorded again, or the record a --continue-from goes on from. Another search's record is
    never written over: the default moves beside the search (<storage>/<domain>_record), a given --out-dir is
    refused in one line."""
    out = given_record_dir(args)
    if record_is_this_searchs(out, search):
        return out
    if args.out_dir:
        raise InputError(f"--out-dir {out} holds the record of another search; give this one another --out-dir")
    out = experiment.parent / f"{args.domain}_record"
    if not record_is_this_searchs(out, search):
        raise InputError(f"{out} holds the record of another search; give this one an --out-dir")
    return out


def given_record_dir(args) -> Path:
    """--out-dir, or results/tune/<domain> (where the shipped records are)."""
    return Path(args.out_dir or REPO / "results" / "tune" / args.domain)


def record_parts(record: dict) -> list[dict]:
    """The parts (commit, command, ...) of a search's record; a record of an older tune.py has one, at its top."""
    return record.get("parts") or [{"commit": record["commit"], "command": record["command"]}]


def record_is_this_searchs(out: Path, search: dict) -> bool:
    """Whether ``out`` has no record yet or this search's (see ``record_dir``); a file there that is no record of
    tune.py is refused in one line."""
    path = out / "trials.json"
    if not path.exists():
        return True
    try:
        record = json.loads(path.read_text())
        theirs = [(p["commit"], p["command"]) for p in record_parts(record)]
    except (OSError, json.JSONDecodeError, KeyError, TypeError, AttributeError):
        raise InputError(f"{path} is not a tune.py record; give the search another --out-dir") from None
    return theirs == [(p["commit"], p["command"]) for p in search["parts"]][: len(theirs)]


def ended_trials(record_path: Path, meta: dict) -> tuple[list[dict], list[dict]]:
    """(the trials of an earlier search's record that ended: finished, stopped early or failed; its parts), after
    checking the record is a search of the same kind (RECORD_MUST_MATCH). Trials still running when the record
    was written were cut off: they are left out, and the sampler proposes anew in their place."""
    try:
        record = json.loads(record_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"--continue-from {record_path}: not a search record ({exc})") from None
    if not isinstance(record, dict) or "trials" not in record:
        raise InputError(f"--continue-from {record_path}: not a search record (no trials); give its trials.json")
    check_same_search(record, meta, f"--continue-from {record_path}", "that search")
    grace = int(record["trial_budget"] * record.get("grace_fraction", meta["grace_fraction"]))
    milestones = asha_milestones(grace, record.get("reduction_factor", meta["reduction_factor"]), record["trial_budget"])
    for t in record["trials"]:  # a record of an older tune.py has no status: read it off the reports
        if "status" not in t:
            stopped = stopped_at_a_rung(t["reports"], milestones)
            t["status"] = trial_status(t["finished"], t["error"]) if t["finished"] or t["error"] or stopped else "running"
        t.setdefault("part", 0)
    parts = record_parts(record)
    best = record_path.parent / "best.json"
    if len(parts) == 1 and "search_wall_s" not in parts[0] and best.exists():  # an older record kept it there only
        parts[0]["search_wall_s"] = json.loads(best.read_text()).get("search_wall_s")
    return [t for t in record["trials"] if t["status"] in ENDED], parts


def asha_milestones(grace: int, reduction_factor: int, budget: int) -> list[int]:
    """ASHA's rungs, as Ray's own ASHA (one bracket) lays them out: grace x reduction_factor^k."""
    from ray.tune.schedulers import ASHAScheduler

    asha = ASHAScheduler(max_t=budget, grace_period=grace, reduction_factor=reduction_factor)
    return sorted(int(milestone) for milestone, _ in asha._brackets[0]._rungs)


def stopped_at_a_rung(reports: list, milestones: list[int]) -> bool:
    """Whether a trial's last report is its first at or past a rung, where ASHA stops trials (a trial cut off by
    a kill stops anywhere)."""
    if not reports:
        return False
    last, before = reports[-1][0], reports[-2][0] if len(reports) > 1 else -1
    return any(before < milestone <= last for milestone in milestones)


def sampler_study(domain: str, ended: list[dict]):
    """An in-memory Optuna study holding the ended trials as Ray's OptunaSearch told them: a finished or stopped
    trial complete with its last score (reports numbered from 1, as Ray numbers them), a failed one failed."""
    import optuna

    storage, distributions = optuna.storages.InMemoryStorage(), distributions_of()
    study = optuna.create_study(storage=storage, study_name=f"tune_{domain}", direction="maximize")
    for t in ended:
        failed = t["status"] == "failed"
        frozen = optuna.trial.create_trial(
            state=optuna.trial.TrialState.FAIL if failed else optuna.trial.TrialState.COMPLETE,
            value=None if failed else t["score"],
            params=t["settings"],
            distributions=distributions,
            intermediate_values={i + 1: score for i, (_, score) in enumerate(t["reports"])},
        )
        study.add_trial(frozen)
    return storage, study.study_name


def prime_rungs(scheduler, ended: list[dict]) -> None:
    """Give ASHA's rungs the ended trials' reports, in order, as if they had run under it: a new trial is then
    stopped against the whole search's rung scores, not only the continuation's. Ray's AsyncHyperBandScheduler
    keeps its rungs in its brackets (``_brackets``, one bracket by default): there is no public way in."""
    from types import SimpleNamespace

    (bracket,) = scheduler._brackets
    for t in ended:
        earlier = SimpleNamespace(trial_id=f"earlier_{t['trial_id']}")
        for steps, score in t["reports"]:
            bracket.on_result(earlier, steps, scheduler._metric_op * score)


def failure(error) -> str | None:
    """The first line of what failed a trial (Ray wraps it in a RayTaskError whose first line names Ray's task)."""
    if not error:
        return None
    cause = getattr(error, "cause", None) or error
    return next((line for line in str(cause).splitlines() if line.strip()), type(cause).__name__)


REPORT_TAGS = {"ray/tune/env_steps": "env_steps", "ray/tune/score": "score", "ray/tune/time_since_restore": "since_start"}


def trial_starts(trial_dir: Path) -> list[list[dict]]:
    """Each start of a trial, in order: its reports ({time, env_steps, score, since_start}). Ray Tune starts a
    restored trial's result.json anew, so it holds only the reports since the last --resume (and its time_total_s
    only the time since); each start leaves its own TensorBoard event file (Ray's default logger), and together
    they hold them all."""
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader
    from tensorboard.util import tensor_util

    def number(value) -> float:
        if value.WhichOneof("value") == "simple_value":
            return value.simple_value
        return float(tensor_util.make_ndarray(value.tensor))

    starts = []
    for events in sorted(trial_dir.glob("events.out.tfevents.*")):
        by_report = {}
        for event in EventFileLoader(str(events)).Load():
            for value in event.summary.value:
                if value.tag in REPORT_TAGS:
                    by_report.setdefault(event.step, {"time": event.wall_time})[REPORT_TAGS[value.tag]] = number(value)
        starts.append(sorted((r for r in by_report.values() if "env_steps" in r and "score" in r), key=lambda r: r["time"]))
    return sorted((s for s in starts if s), key=lambda s: s[0]["time"])


def trial_reports(starts: list[list[dict]]) -> list[tuple[float, int, float]]:
    """(time, env steps, score) of every report in a trial's ``trial_starts``, in order (a restored trial's first
    report repeats its last one: its runs' logs end where they were cut off)."""
    return [(r["time"], int(r["env_steps"]), r["score"]) for start in starts for r in start]


def trial_wall_s(starts: list[list[dict]]) -> float | None:
    """Seconds a trial ran, over all its ``trial_starts`` (None without event files)."""
    return sum(max(r.get("since_start", 0.0) for r in start) for start in starts) if starts else None


def replay_rungs(scheduler, reports: dict[str, list], unended: set[str]) -> set[str]:
    """Give a restored search's ASHA the rung scores it had before the kill. Ray Tune does not keep the
    scheduler with the experiment: a restored one has empty rungs (or those ``prime_rungs`` gave it), so the
    first trial at each rung would go on whatever its score. ``reports`` (trial id -> ``trial_reports``) are
    replayed in the order they were made, through ASHA's own bookkeeping; returned: the trials still under way
    that ASHA stopped in the replay (``stop_at_next_report`` stops them)."""
    from types import SimpleNamespace

    from ray.tune.schedulers import TrialScheduler

    (bracket,) = scheduler._brackets
    stopped = set()
    for _, trial_id, steps, value in sorted((r[0], t, *r[1:]) for t, rows in reports.items() for r in rows):
        if trial_id in stopped:  # past the report it was stopped at
            continue
        action = bracket.on_result(SimpleNamespace(trial_id=trial_id), steps, scheduler._metric_op * value)
        if action == TrialScheduler.STOP and trial_id in unended:
            stopped.add(trial_id)
    return stopped


def stop_at_next_report(scheduler, trial_ids: set[str]) -> None:
    """Have ``scheduler`` stop these trials at their next report (ASHA stopped them in ``replay_rungs``). The
    wrapper is this instance's alone: Ray pickled the scheduler (tuner.pkl) before the restore handed it over."""
    from ray.tune.schedulers import TrialScheduler

    decide = scheduler.on_trial_result

    def on_trial_result(controller, trial, result):
        return TrialScheduler.STOP if trial.trial_id in trial_ids else decide(controller, trial, result)

    scheduler.on_trial_result = on_trial_result


def restore_rungs(tuner, experiment: Path) -> str:
    """``replay_rungs`` and ``stop_at_next_report`` for a restored ``tuner`` from its experiment's trials; a line
    saying what they did."""
    from ray.tune import ExperimentAnalysis

    local = getattr(tuner, "_local_tuner", None)  # None through a ray:// client: no scheduler to reach
    if local is None:
        return "ASHA's rungs start empty (a Ray client's tuner keeps its scheduler remote)"
    scheduler = local._tune_config.scheduler
    trials = ExperimentAnalysis(str(experiment)).trials
    reports = {t.trial_id: trial_reports(trial_starts(Path(t.path))) for t in trials}
    going_on = {t.trial_id for t in trials if t.status in (*UNENDED, "ERROR")}  # a failed trial runs again
    stopped = replay_rungs(scheduler, reports, going_on)
    stop_at_next_report(scheduler, stopped)
    said = f"ASHA's rungs: {sum(map(len, reports.values()))} reports of {len(trials)} trials replayed"
    return said + (f"; ASHA stopped {', '.join(sorted(stopped))} meanwhile: they stop at the next report" if stopped else "")


def write_record(results, args, out: Path, refs: dict[str, float], budget: int, search: dict) -> dict:
    """trials.json, best.json, history.png, importances.png and importances_first_rung.png from Ray Tune's
    ``ResultGrid`` and ``search`` (the experiment's search.json: the parts it continues and their ended trials);
    returns best.json."""
    from ray.tune import ExperimentAnalysis

    if not record_is_this_searchs(out, search):  # another search wrote there while this one ran: its record stays
        raise InputError(
            f"{out} got another search's record while this one ran; this one's is in its experiment: write it with "
            f"--record-only --out-dir <another folder>"
        )
    running = {t.trial_id for t in ExperimentAnalysis(results.experiment_path).trials if t.status in UNENDED}
    trials, earlier = [], search["earlier"]
    first = 1 + max((t["number"] for t in earlier), default=0)
    starts_of = {result.path: trial_starts(Path(result.path)) for result in results if result.path}  # read once
    for result in results:
        if result.config is None:  # a trial the sampler had not proposed yet when the search stopped
            continue
        metrics = result.metrics or {}
        history = result.metrics_dataframe
        starts = starts_of.get(result.path, [])
        reports = [[steps, round(value, 4)] for _, steps, value in trial_reports(starts)]
        if not reports and history is not None and "score" in history:  # no event files: Ray's, since the last restore
            reports = [[int(s), round(float(v), 4)] for s, v in zip(history["env_steps"], history["score"])]
        trial_id = metrics.get("trial_id") or Path(result.path).name.split("_")[1]
        finished = bool(metrics.get("final"))
        trials.append(
            {
                "trial_id": trial_id,
                # Ray Tune's trial_<id>_<n>_...: the order of trials, after those of the parts it continues
                "number": first - 1 + int(Path(result.path).name.split("_")[2]),
                "part": len(search["parts"]) - 1,  # the parts count from 0
                "status": trial_status(finished, result.error, trial_id in running),
                "settings": {k: result.config[k] for k in SPACE_KEYS},
                "num_minibatches": result.config.get("num_minibatches"),
                "finished": finished,
                "score": metrics.get("score"),
                "returns": {c: metrics.get(f"{c}_return") for c in refs},
                "returns_by_seed": {c: metrics.get(f"{c}_returns_by_seed") for c in refs},
                "env_steps": metrics.get("env_steps", 0),
                "wall_s": round(trial_wall_s(starts) or metrics.get("time_total_s", 0.0), 1),
                "reports": reports,
                "error": failure(result.error),
            }
        )
    trials = earlier + sorted(trials, key=lambda t: t["number"])  # the order the sampler proposed them in
    finished = [t for t in trials if t["finished"]]
    best = max(finished, key=lambda t: t["score"], default=None)
    parts = [*search["parts"][:-1], {**search["parts"][-1], "search_wall_s": search_wall_s(results, starts_of)}]
    # commit and command: the search's own (search.json), not those of a --record-only call
    meta = {**record_meta(args, refs, budget), "commit": parts[-1]["commit"], "command": parts[-1]["command"]}
    write_json_atomic(out / "trials.json", {**meta, "parts": parts, "trials": trials})
    record = {
        **meta,
        "parts": parts,
        "trials": len(trials),
        "finished": len(finished),
        "stopped_early": sum(1 for t in trials if t["status"] == "stopped early"),
        "running": sum(1 for t in trials if t["status"] == "running"),
        "failed": sum(1 for t in trials if t["status"] == "failed"),
        "search_wall_s": round(sum(p.get("search_wall_s") or 0.0 for p in parts), 1),
        "best": best,
        "best_flags": script_flags({**best["settings"], "num_minibatches": best["num_minibatches"]}) if best else None,
    }
    write_json_atomic(out / "best.json", record)  # before the pictures: a drawing that fails leaves the record
    record["importances"] = draw_record(trials, args.domain, int(budget * args.grace_fraction), budget, out)
    write_json_atomic(out / "best.json", record)
    return record


def draw_record(trials: list[dict], domain: str, grace: int, budget: int, out: Path) -> dict:
    """history.png, importances.png and importances_first_rung.png of a record's ``trials`` in ``out``; returns
    the two importances drawn (``finished``, ``first_rung``: {setting: share}). Where there is nothing to explain
    (``explainable``), that importance is None and its picture absent (an older one removed)."""
    import matplotlib

    matplotlib.use("Agg")
    import optuna
    from optuna.visualization.matplotlib import plot_optimization_history

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)  # the matplotlib plots
    finished = [(t["settings"], t["score"]) for t in trials if t["finished"]]
    # every trial reports at ASHA's first rung: importances over all of them there, not only the few that finished
    at_rung = [(t["settings"], v) for t in trials if (v := score_at(t["reports"], grace, budget)) is not None]
    for name in ("history", "importances", "importances_first_rung"):
        (out / f"{name}.png").unlink(missing_ok=True)  # no picture of an earlier state beside this record
    drawn = {"evaluator": f"fANOVA, {IMPORTANCE_TREES} trees, seed 0", "finished": None, "first_rung": None}
    study = study_of(finished)
    if len(finished) >= 2:
        title = f"{domain}: {{}} ({len(finished)} finished trials)"
        draw(plot_optimization_history, study, out / "history.png", title)
    if explainable(finished):
        title = f"{domain}: fANOVA importances\n({len(finished)} finished trials, scored on their evaluation)"
        drawn["finished"] = draw_importances(study, out / "importances.png", title)
    if explainable(at_rung):
        title = f"{domain}: fANOVA importances at the first rung\n({len(at_rung)} trials, training score at {grace:,} steps)"
        drawn["first_rung"] = draw_importances(study_of(at_rung), out / "importances_first_rung.png", title)
    return drawn


def explainable(points: list[tuple[dict, float]]) -> bool:
    """Whether importances of these (settings, score) points say anything: IMPORTANCE_MIN_TRIALS of them, and
    scores that differ (fANOVA refuses scores without variance)."""
    return len(points) >= IMPORTANCE_MIN_TRIALS and len({score for _, score in points}) >= 2


def redraw(out: Path, domain: str, grace_fraction: float) -> None:
    """--redraw: the pictures and importances of the record in ``out`` (its trials.json), best.json updated; the
    first rung at the record's own grace fraction (a record without one: ``grace_fraction``)."""
    record = {}
    for name, keys in (("trials", {"domain", "trial_budget", "trials"}), ("best", {"domain", "trial_budget"})):
        path = out / f"{name}.json"
        try:
            record[name] = json.loads(path.read_text())
        except OSError as exc:
            raise InputError(f"--redraw: {path}: {exc.strerror}; give a search record's folder with --out-dir") from None
        except json.JSONDecodeError as exc:
            raise InputError(f"--redraw: {path}: not JSON ({exc})") from None
        if not isinstance(record[name], dict) or not keys <= set(record[name]):
            raise InputError(f"--redraw: {path}: not a tune.py record (it lacks {', '.join(sorted(keys))})")
    trials, best = record["trials"], record["best"]
    if trials["domain"] != domain:
        raise InputError(f"--redraw: {out} is the record of a {trials['domain']} search, not --domain {domain}")
    grace = int(trials["trial_budget"] * trials.get("grace_fraction", grace_fraction))
    best["importances"] = draw_record(trials["trials"], domain, grace, trials["trial_budget"], out)
    write_json_atomic(out / "best.json", best)
    tops = [
        f"{rows} ({', '.join(f'{name} {share:.2f}' for name, share in list(shares.items())[:3])})"
        if shares
        else f"{rows}: none (under {IMPORTANCE_MIN_TRIALS} trials, or all one score)"
        for rows, shares in best["importances"].items()
        if rows != "evaluator"
    ]
    print(f"redrew the plots of {len(trials['trials'])} trials in {out}/; importances, top 3: {'; '.join(tops)}", flush=True)


def importance_evaluator():
    """fANOVA (each setting's single effect on the score's variance, as a share of all of them), with a fixed seed
    and many trees. Not the pinned Optuna's default, PED-ANOVA, which ranks what sets the best tenth of the trials
    apart: 1-3 trials in these searches (5 at the lander's first rung), where its docs ask for at least 5. With
    fANOVA's default 64 trees an importance moved by up to 0.21 between ten forest seeds on the shipped records
    (5-48 trials); with 1024 by up to 0.05."""
    from optuna.importance import FanovaImportanceEvaluator

    return FanovaImportanceEvaluator(n_trees=IMPORTANCE_TREES, seed=0)


def draw_importances(study, path: Path, title: str) -> dict[str, float]:
    """Optuna's importances plot of ``study`` to ``path``; returns the importances drawn, largest first."""
    import optuna
    from optuna.importance import BaseImportanceEvaluator
    from optuna.visualization.matplotlib import plot_param_importances

    shares = optuna.importance.get_param_importances(study, evaluator=importance_evaluator())

    class Computed(BaseImportanceEvaluator):  # the plot shows these shares: the forest is grown once (seconds)
        def evaluate(self, study, params=None, *, target=None):
            return shares

    draw(lambda s: plot_param_importances(s, evaluator=Computed()), study, path, title)
    return {name: round(float(share), 4) for name, share in shares.items()}


def score_at(reports: list[list], step: int, budget: int) -> float | None:
    """The training score of the first report at or after ``step`` (ASHA judges a trial there), None if it never
    got there; a finished trial's report at the budget is its evaluation score, not a training one."""
    return next((score for at, score in reports if step <= at < budget), None)


def study_of(points: list[tuple[dict, float]]):
    """An Optuna study of (settings, score) points, for Optuna's plots."""
    import optuna

    study, distributions = optuna.create_study(direction="maximize"), distributions_of()
    for settings, value in points:
        study.add_trial(optuna.trial.create_trial(params=settings, distributions=distributions, value=value))
    return study


def draw(plot, study, path: Path, title: str) -> None:
    """One of Optuna's matplotlib plots of ``study`` to ``path``, titled ``title`` with Optuna's title in its {}."""
    import matplotlib.pyplot as plt

    ax = plot(study)
    ax.figure.set_size_inches(8, 5)
    optuna_title = ax.get_title(loc="left") or ax.get_title()  # Optuna sets one or the other
    ax.set_title("")
    ax.set_title(title.format(optuna_title), loc="left")
    ax.figure.tight_layout()
    ax.figure.savefig(path, dpi=100)
    plt.close(ax.figure)


def search_wall_s(results, starts_of: dict) -> float:
    """Seconds from the first trial's start to the last trial's last report (a resumed search: the pauses too),
    from each trial's ``trial_starts`` (``starts_of``: trial path -> them)."""
    starts = [start for trial in starts_of.values() for start in trial]
    spans = [(start[0]["time"] - start[0].get("since_start", 0.0), start[-1]["time"]) for start in starts]
    if not spans:  # no event files: Ray's own account, which starts a restored trial at its restore
        ended = [m for m in (r.metrics or {} for r in results) if "timestamp" in m]
        spans = [(m["timestamp"] - m.get("time_total_s", 0.0), m["timestamp"]) for m in ended]
    return round(max(e for _, e in spans) - min(s for s, _ in spans), 1) if spans else 0.0


def distributions_of() -> dict:
    """The search space as Optuna distributions (for the record's study): read off one draw of ``search_space``,
    which has no conditional parameters, so the ranges are written in one place."""
    import optuna

    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0)).ask()
    search_space(trial)
    return trial.distributions


if __name__ == "__main__":
    args = tyro.cli(Args, description=__doc__)
    with bad_input_exits(args.debug):
        check_at_least(
            args, {"num_samples": 1, "trial_budget": 0, "seeds_per_trial": 1, "eval_episodes": 1, "eval_seed": 0, "jobs": 1}
        )
        check_at_least(args, {"reduction_factor": 2})
        if not 0 < args.grace_fraction <= 1:
            raise InputError(f"--grace-fraction {args.grace_fraction}: a share of the budget, above 0 and at most 1")
        check_ray_address(args.ray_address)
        out = given_record_dir(args)
        if args.redraw:
            if args.resume or args.record_only or args.continue_from:
                raise InputError(
                    "--redraw redraws a record and trains nothing: not with --resume, --record-only or --continue-from"
                )
            redraw(out, args.domain, args.grace_fraction)
            sys.exit(0)
        refs = references(args.domain)
        budget = args.trial_budget or PRESETS[baseline_preset(args.domain)]["total_timesteps"][args.domain]
        experiment = (REPO / args.storage / args.domain).resolve()
        if args.continue_from and (args.resume or args.record_only):
            raise InputError("--continue-from starts a new experiment from a record: not with --resume or --record-only")
        if (args.resume or args.record_only) and not (experiment / "tuner.pkl").exists():
            flag = "--resume" if args.resume else "--record-only"
            raise InputError(f"{experiment}: no search there to go on with (start one without {flag})")
        if not (args.resume or args.record_only) and (experiment / "tuner.pkl").exists():
            raise InputError(f"{experiment} holds a search already: --resume continues it, another --storage starts anew")
        part = {"commit": git_commit(), "command": "python " + " ".join(sys.argv)}
        search = {}  # the experiment's own account of what it is (none before search.json)
        if (args.resume or args.record_only) and (experiment / "search.json").exists():
            search = json.loads((experiment / "search.json").read_text())
            if kept := keep_search_settings(args, search.get("meta", {})):
                print(f"the search's own settings, kept: {kept}", flush=True)
            if search.get("out_dir") and not args.out_dir:
                args.out_dir = search["out_dir"]
        meta = record_meta(args, refs, budget)
        if args.resume or args.record_only:
            if "meta" in search:  # an experiment of an older tune.py did not keep it
                check_same_search(search["meta"], meta, str(experiment), "when it started")
            search = {**search, "earlier": search.get("earlier", []), "parts": search.get("parts", [part]), "meta": meta}
        elif args.continue_from:
            ended, parts = ended_trials(Path(args.continue_from), meta)
            if len(ended) >= args.num_samples:
                raise InputError(
                    f"--continue-from {args.continue_from}: {len(ended)} trials ended there already, "
                    f"--num-samples {args.num_samples}: give more trials in all"
                )
            search = {"earlier": ended, "parts": [*parts, part], "meta": meta}
        else:
            search = {"earlier": [], "parts": [part], "meta": meta}
        out = record_dir(args, experiment, search)
        search["out_dir"] = str(out.resolve())

    import ray
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler
    from ray.tune.search.optuna import OptunaSearch

    os.environ["RAY_CHDIR_TO_TRIAL_DIR"] = "0"  # the trials run in the repository, as the scripts expect
    # a resumed trial numbers its reports from 1 again; Optuna keeps the first report of each number
    warnings.filterwarnings("ignore", message="The reported value is ignored because this `step=")
    if args.ray_address:
        ray.init(address=args.ray_address, logging_level="ERROR")
    else:
        ray.init(num_cpus=args.jobs, include_dashboard=False, logging_level="ERROR", object_store_memory=100 * 1024**2)
    run_args = {
        "budget": budget,
        "train_seed": args.train_seed,
        "seeds_per_trial": args.seeds_per_trial,
        "eval_seed": args.eval_seed,
        "eval_episodes": args.eval_episodes,
        "runs_dir": str(experiment / "trials"),
        "exp_name": f"tune_{args.domain}",
        "report_every": args.report_every,
    }
    trainable = tune.with_resources(tune.with_parameters(trial, domain=args.domain, run_args=run_args, refs=refs), {"cpu": 1})
    if args.resume or args.record_only:
        tuner = tune.Tuner.restore(str(experiment), trainable, resume_unfinished=True, restart_errored=True)
        if args.resume:
            print(restore_rungs(tuner, experiment), flush=True)
            search["parts"][-1].setdefault("resumed", []).append({**part, "at": time.strftime("%Y-%m-%d %H:%M:%S")})
            write_json_atomic(experiment / "search.json", search)
    else:
        earlier = search["earlier"]
        baseline = baseline_point(args.domain)
        storage, study_name = sampler_study(args.domain, earlier) if earlier else (None, None)
        sampler = OptunaSearch(
            search_space,
            metric="score",
            mode="max",
            points_to_evaluate=[] if any(t["settings"] == baseline for t in earlier) else [baseline],
            seed=args.search_seed + len(search["parts"]) - 1,  # a continuation draws anew
            storage=storage,
            study_name=study_name,
        )
        scheduler = ASHAScheduler(
            time_attr="env_steps",
            metric="score",
            mode="max",
            max_t=budget,
            grace_period=int(budget * args.grace_fraction),
            reduction_factor=args.reduction_factor,
        )
        prime_rungs(scheduler, earlier)
        tuner = tune.Tuner(
            trainable,
            tune_config=tune.TuneConfig(
                search_alg=sampler,
                scheduler=scheduler,
                num_samples=args.num_samples - len(earlier),
                max_concurrent_trials=args.jobs,
            ),
            run_config=tune.RunConfig(
                name=args.domain,
                storage_path=str(experiment.parent),
                verbose=0,
                callbacks=[progress_printer(budget, args.num_samples, len(search["earlier"]))],
            ),
        )
        write_json_atomic(experiment / "search.json", search)  # after the Tuner's tuner.pkl: --resume needs both
    if args.record_only:
        print(f"recording the search in {experiment} as it stands into {out}", flush=True)
    else:
        print(
            f"tuning {args.domain}: {args.num_samples} trials of {budget:,} steps (none + oracle"
            + (f", {args.seeds_per_trial} seeds each" if args.seeds_per_trial > 1 else "")
            + f"), {args.jobs} at once"
            + (f" ({len(search['earlier'])} ended before: {args.continue_from})" if search["earlier"] else "")
            + f"; references: best blind {refs['none']:.2f}, informed {refs['oracle']:.2f}; search in {experiment}"
            + f", record in {out}",
            flush=True,
        )
    start = time.time()
    results = tuner.get_results() if args.record_only else tuner.fit()
    with bad_input_exits(args.debug):
        try:
            record = write_record(results, args, out, refs, budget, search)
        finally:
            ray.shutdown()
    best = record["best"]
    print(
        f"{record['trials']} trials ({record['finished']} finished, {record['stopped_early']} stopped early, "
        f"{record['failed']} failed, {record['running']} running) in {(time.time() - start) / 60:.1f} min; "
        + (
            f"best score {best['score']:.3f} ({best['trial_id']}): {' '.join(record['best_flags'])}"
            if best
            else "none finished"
        )
        + f"; record in {out}/",
        flush=True,
    )
