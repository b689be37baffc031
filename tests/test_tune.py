"""tune.py: the space turns into the scripts' own flags, today's presets are its first point, a trial is scored by
the scripted references on episodes Table 1 does not use, and a tiny search runs, records and resumes on Ray."""

import json

import optuna
import pytest
import tyro
from conftest import REPO, run_script

import tune


def sampled_configs(n=20, seed=0):
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=seed))
    for _ in range(n):
        trial = study.ask()
        follows = tune.search_space(trial)
        yield {**trial.params, **follows}


@pytest.mark.parametrize("domain", list(tune.DOMAINS))
def test_sampled_settings_are_flags_the_script_takes(domain):
    script = __import__(tune.DOMAINS[domain].script.removesuffix(".py"))
    for config in sampled_configs():
        args = tyro.cli(script.Args, args=tune.script_flags(config))
        for key in tune.SPACE_KEYS:
            if key != "minibatch_size":
                assert getattr(args, key) == config[key], key
        batch = args.num_envs * args.num_steps
        assert args.num_minibatches == max(1, batch // config["minibatch_size"])


@pytest.mark.parametrize("domain", list(tune.DOMAINS))
def test_the_first_trial_is_todays_preset(domain):
    """Every registered domain, the tutorial's doors too (no BASELINE_PRESET: its paper preset, the defaults)."""
    script = __import__(tune.DOMAINS[domain].script.removesuffix(".py"))
    point = tune.baseline_point(domain)
    args = tyro.cli(script.Args, args=tune.script_flags(point))
    preset = tune.hyperparameters(tune.baseline_preset(domain), domain)
    today = {**vars(script.Args()), **preset}
    for key in ("num_minibatches", *(k for k in tune.SPACE_KEYS if k != "minibatch_size")):
        assert getattr(args, key) == today[key], key
    distributions = tune.distributions_of()
    assert set(point) == set(distributions)
    for key, value in point.items():  # inside the space, so the sampler can place it
        assert distributions[key]._contains(distributions[key].to_internal_repr(value)), key


def test_score_is_the_mean_share_of_the_scripted_references():
    merge = json.loads((REPO / "results" / "scripted_merge.json").read_text())
    refs = tune.references("merge")
    assert refs == {
        "none": merge["strategies"][merge["best_blind"]]["mean_return"],
        "oracle": merge["strategies"][merge["informed"]]["mean_return"],
    }
    assert tune.score({"none": refs["none"] / 2, "oracle": refs["oracle"]}, refs) == pytest.approx(0.75)
    assert tune.references("doors")["oracle"] > tune.references("doors")["none"]  # a domain of your own has them too
    lander = tune.references("lander")
    assert lander["oracle"] - lander["none"] > 60  # the design Table 1's agents are in (penalty 100, ends episode)


def test_a_reference_at_or_below_zero_is_refused(monkeypatch):
    """return / reference would reward a worse return (a domain whose returns are costs): one line, not a search."""
    costs = {"best_blind": {"mean": -3.0}, "informed": {"mean": 2.0}}
    monkeypatch.setattr(tune, "scripted_references", lambda *a: costs)
    with pytest.raises(tune.InputError, match="the none reference is -3.0; the score needs it above 0"):
        tune.references("merge")


def test_trials_never_evaluate_on_table1s_episodes():
    args = tune.Args()
    first, last = args.eval_seed, args.eval_seed + args.eval_episodes
    assert last <= 100_000 or first >= 100_000 + 10_000  # Table 1: 100 000 on, at most a few thousand episodes
    command = tune.run_command("merge", "none", tune.baseline_point("merge"), {
        "budget": 1000, "eval_seed": first, "eval_episodes": 60, "runs_dir": "r", "exp_name": "t"
    }, seed=args.train_seed)  # fmt: skip
    assert command[command.index("--eval-messages") + 1] == "train"  # never the test split
    assert command[command.index("--seed") + 1] not in {str(s) for s in range(1, 11)}  # nor Table 1's seeds


def test_a_failed_run_fails_its_trial_at_once(tmp_path):
    """The trial's other runs are not left to train their whole budget: the first run to exit with an error
    raises, naming the run and the end of its log."""
    import subprocess
    import sys

    logs = {("oracle", 1000): tmp_path / "oracle.log", ("none", 1000): tmp_path / "none.log"}
    logs["oracle", 1000].write_text("iteration 1\nValueError: Categorical(logits) has invalid values\n")
    failing = subprocess.Popen([sys.executable, "-c", "import sys; sys.exit(3)"])
    running = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        failing.wait()
        with pytest.raises(RuntimeError, match=r"(?s)oracle run \(seed 1000\) exited 3; .*invalid values"):
            tune.failed_run({("oracle", 1000): failing, ("none", 1000): running}, logs)
        tune.failed_run({("none", 1000): running}, logs)  # still running: nothing to say
    finally:
        running.kill()


def test_a_failed_trials_record_names_the_cause_not_rays_task():
    from types import SimpleNamespace

    wrapped = SimpleNamespace(cause=RuntimeError("oracle run (seed 1000) exited 1; log ends:\nboom"))
    assert tune.failure(wrapped) == "oracle run (seed 1000) exited 1; log ends:"
    assert tune.failure(ValueError("\nbad value")) == "bad value"
    assert tune.failure(None) is None


def test_the_first_rung_is_judged_on_training_reports():
    """ASHA's rungs (grace x factor^k below the budget), and a trial's score there: its first training report at
    or past the rung, never its evaluation at the budget."""
    assert tune.asha_milestones(750_000, 3, 3_000_000) == [750_000, 2_250_000]
    assert tune.asha_milestones(50_000, 3, 200_000) == [50_000, 150_000]
    assert tune.score_at([[100, 0.1], [300, 0.2], [900, 0.9]], 300, 900) == 0.2
    assert tune.score_at([[100, 0.1], [900, 0.9]], 300, 900) is None


def test_a_trial_reports_once_per_new_progress_line(tmp_path):
    """A trial polls its runs' logs; it reports the mean training return per condition over the seeds at the
    slowest run's step, once per new progress line: a poll that finds the logs as they were reports nothing."""
    refs = {"none": 100.0, "oracle": 200.0}
    logs = {(c, seed): tmp_path / f"{c}_seed{seed}.log" for c in refs for seed in (1000, 1001)}

    def write(run, step, ret):
        with open(logs[run], "a") as log:
            log.write(f"iteration 1/9  step {step}  SPS 100  return {ret} (last 100 episodes)  ETA 1.0 min\n")

    write(("none", 1000), 200, 50.0)
    report, seen = tune.training_report(logs, refs, 900, None)
    assert report is None  # three runs have no return yet
    for run, ret in [(("none", 1001), 30.0), (("oracle", 1000), 100.0), (("oracle", 1001), 140.0)]:
        write(run, 100, ret)
    report, seen = tune.training_report(logs, refs, 900, seen)
    assert report == {"score": pytest.approx(tune.score({"none": 40.0, "oracle": 120.0}, refs)), "env_steps": 100,
                      "final": False}  # fmt: skip
    assert tune.training_report(logs, refs, 900, seen)[0] is None  # nothing new
    write(("oracle", 1001), 300, 180.0)
    report, seen = tune.training_report(logs, refs, 900, seen)
    assert report["env_steps"] == 100 and report["score"] == pytest.approx(tune.score({"none": 40.0, "oracle": 140.0}, refs))
    for run in logs:
        write(run, 900, 10.0)
    assert tune.training_report(logs, refs, 900, seen)[0] is None  # the budget: the evaluation reports


def test_an_older_record_tells_a_cut_off_trial_from_a_stopped_one():
    """The merge record was written by a tune.py that kept no status, while its search ran: a trial whose last
    report is its first past a rung was stopped by ASHA; one cut off between rungs (trial 8, at 179,200) is left
    out of a continuation, not told to the sampler as ended; the part's wall time comes from its best.json."""
    path = REPO / "results" / "tune" / "merge" / "trials.json"
    record = json.loads(path.read_text())
    args = tune.Args(domain="merge", eval_episodes=record["eval"]["episodes"], eval_seed=record["eval"]["first_seed"])
    meta = tune.record_meta(args, record["references"], record["trial_budget"])
    ended, parts = tune.ended_trials(path, meta)
    status = {t["trial_id"]: t["status"] for t in ended}
    assert "33b8a599" not in status and len(ended) == len(record["trials"]) - 1
    assert status["d6e27b62"] == status["a5e8d8b1"] == "stopped early"
    assert sum(s == "finished" for s in status.values()) == 5
    best = json.loads((path.parent / "best.json").read_text())
    assert parts[0]["search_wall_s"] == best["search_wall_s"]


def test_resume_and_record_only_keep_the_searchs_own_settings():
    args = tune.Args(domain="lander", num_samples=32, grace_fraction=0.5)
    kept = tune.keep_search_settings(args, {"num_samples": 48, "grace_fraction": 0.25, "search_seed": 0})
    assert kept == "--num-samples 48, --grace-fraction 0.25"
    assert (args.num_samples, args.grace_fraction, args.reduction_factor) == (48, 0.25, 3)
    assert tune.keep_search_settings(args, {"grace_fraction": 0.25}) == ""  # an older experiment kept only this


def test_progress_reads_the_last_progress_line(tmp_path):
    log = tmp_path / "run.log"
    assert tune.progress(log) == (0, None)
    log.write_text(
        "iteration 10/40  step 40960  SPS 2020  return -160.22 (last 100 episodes)  ETA 1.0 min\n"
        "iteration 20/40  step 81920  SPS 2468  return 7.50 (last 12 episodes)  ETA 0.6 min\nsomething else\n"
    )
    assert tune.progress(log) == (81920, 7.5)


def test_a_resumed_search_counts_the_trials_that_ended_before_it(capsys):
    from types import SimpleNamespace

    ended = [SimpleNamespace(trial_id=f"t{k}", status="TERMINATED", last_result={}) for k in range(3)]
    running = SimpleNamespace(trial_id="r", status="RUNNING", last_result={"final": False, "env_steps": 10})
    restored = SimpleNamespace(trial_id="q", status="RUNNING", last_result={})
    trials = [*ended, running, restored]  # both cut off by the kill, restarted together
    progress = tune.progress_printer(budget=100, num_samples=6, earlier=1)  # 1 trial in a part it continues
    progress.on_trial_start(0, trials, running)
    progress.on_trial_start(0, trials, restored)
    progress.on_trial_complete(0, trials, running)
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].endswith("trial r started (5 of 6)") and lines[1].endswith("trial q started (6 of 6)")
    assert lines[2].endswith("trial r stopped early at step 10; 5 of 6 trials ended")


def test_a_tiny_search_records_its_trials_and_resumes(tmp_path):
    """Two lander trials of one batch of the rlzoo preset (16 x 1024 steps), both at once on a local Ray: each
    trains none and oracle with two seeds, is scored on its runs' evaluations, and the record holds both; --resume
    of the finished search runs nothing new, and a new search over it is refused."""
    storage, out = tmp_path / "search", tmp_path / "record"
    common = ["--domain", "lander", "--trial-budget", "16384", "--eval-episodes", "4", "--report-every", "1"]
    common += ["--seeds-per-trial", "2"]
    common += ["--storage", storage, "--out-dir", out, "--num-samples", "2", "--jobs", "2"]
    first = run_script("tune.py", *common, subprocess_=True, timeout=400)
    assert "2 trials (2 finished, 0 stopped early, 0 failed, 0 running)" in first.stdout, first.stdout[-3000:]
    record = json.loads((out / "trials.json").read_text())
    assert len(record["trials"]) == 2 and record["eval"] == {"episodes": 4, "first_seed": 500_000, "messages": "train"}
    baseline = tune.baseline_point("lander")
    assert any(t["settings"] == baseline for t in record["trials"])  # the first point is today's preset
    refs = record["references"]
    for t in record["trials"]:
        assert t["finished"] and t["env_steps"] == 16384
        assert t["reports"][-1] == [16384, round(t["score"], 4)]  # read back from Ray's TensorBoard files
        assert t["score"] == pytest.approx(tune.score(t["returns"], refs))
        runs = sorted((storage / "lander" / "trials" / t["trial_id"]).glob("*/eval.json"))
        assert len(runs) == 4
        evals = [json.loads(p.read_text()) for p in runs]
        by_seed = {(e["args"]["comm_mode"], e["args"]["seed"]): e["summary"]["mean_return"] for e in evals}
        assert sorted(by_seed) == [(c, seed) for c in ("none", "oracle") for seed in (1000, 1001)]
        assert t["returns_by_seed"] == {c: [by_seed[c, 1000], by_seed[c, 1001]] for c in ("none", "oracle")}
        assert t["returns"] == {c: pytest.approx((by_seed[c, 1000] + by_seed[c, 1001]) / 2) for c in ("none", "oracle")}
        assert {e["episodes"][0]["seed"] for e in evals} == {500_000}
    best = json.loads((out / "best.json").read_text())
    assert best["best"]["score"] == max(t["score"] for t in record["trials"])
    assert (out / "history.png").stat().st_size > 10_000
    # two trials over 15 settings say nothing of what matters (test_redraw_... draws importances)
    assert best["importances"]["finished"] is None and not (out / "importances.png").exists()

    again = run_script("tune.py", *common, "--resume", subprocess_=True, timeout=400)
    assert "2 trials (2 finished" in again.stdout
    reported = sum(len(t["reports"]) for t in record["trials"])
    assert f"ASHA's rungs: {reported} reports of 2 trials replayed" in again.stdout
    resumed = json.loads((storage / "lander" / "search.json").read_text())["parts"][0]["resumed"]
    assert [r["command"].split()[-1] for r in resumed] == ["--resume"]
    at = common.index("--out-dir")
    no_out = common[:at] + common[at + 2 :]  # the record goes where the search's went before
    recorded = run_script("tune.py", *no_out, "--record-only", "--num-samples", "5", subprocess_=True, timeout=400)
    assert "the search's own settings, kept: --num-samples 2" in recorded.stdout
    assert f"as it stands into {out}" in recorded.stdout, recorded.stdout[-2000:]
    assert {t["trial_id"] for t in json.loads((out / "trials.json").read_text())["trials"]} == {
        t["trial_id"] for t in record["trials"]
    }
    refused = run_script("tune.py", *common, check=False)
    assert refused.returncode == 2 and "holds a search already: --resume continues it" in refused.stderr
    at = common.index("--seeds-per-trial")
    one_seed = common[:at] + common[at + 2 :]
    refused = run_script("tune.py", *one_seed, "--record-only", check=False)
    assert refused.returncode == 2 and "a search with seeds_per_trial 2, not this one's 1; give the same" in refused.stderr

    # the experiment lost (a new machine): a new one goes on from the record, running only the third trial
    common[common.index(storage)] = tmp_path / "elsewhere"
    common[common.index("--num-samples") + 1] = "3"
    go_on = run_script("tune.py", *common, "--continue-from", out / "trials.json", subprocess_=True, timeout=400)
    assert "3 trials (3 finished" in go_on.stdout, go_on.stdout[-3000:]
    continued = json.loads((out / "trials.json").read_text())
    assert continued["trials"][:2] == record["trials"]  # kept as they were, not trained again
    third = continued["trials"][2]
    assert third["number"] == 3 and third["part"] == 1 and third["settings"] != baseline  # the baseline ran already
    assert third["settings"] != record["trials"][1]["settings"]  # a continuation's sampler draws anew
    assert len(list((tmp_path / "elsewhere" / "lander" / "trials").iterdir())) == 1
    assert [p["commit"] for p in continued["parts"]] == [record["parts"][0]["commit"]] * 2
    assert json.loads((out / "best.json").read_text())["finished"] == 3


def record_of(*trials, **meta):
    base = {"domain": "lander", "trial_budget": 1000, "train_seed": 1000, "references": {"none": 1.0, "oracle": 2.0}}
    base |= {"eval": {"episodes": 4, "first_seed": 500_000, "messages": "train"}, "commit": "abc", "command": "python tune.py"}
    return {**base, **meta, "trials": list(trials)}


def a_trial(trial_id, status, score=0.5, reports=((250, 0.4),)):
    trial = {"trial_id": trial_id, "number": 1, "status": status, "finished": status == "finished", "score": score}
    error = "boom" if status == "failed" else None
    return trial | {"settings": tune.baseline_point("lander"), "reports": [list(r) for r in reports], "error": error}


def test_a_continued_search_keeps_the_ended_trials_and_checks_it_is_the_same_search(tmp_path):
    meta = tune.record_meta(tune.Args(domain="lander", eval_episodes=4), {"none": 1.0, "oracle": 2.0}, 1000)
    path = tmp_path / "trials.json"
    trials = [a_trial("a", "finished"), a_trial("b", "stopped early"), a_trial("c", "running"), a_trial("d", "failed")]
    path.write_text(json.dumps(record_of(*trials)))
    ended, parts = tune.ended_trials(path, meta)
    assert [t["trial_id"] for t in ended] == ["a", "b", "d"]  # c was cut off: the sampler proposes anew
    assert parts == [{"commit": "abc", "command": "python tune.py"}]
    storage, name = tune.sampler_study("lander", ended)
    study = optuna.load_study(study_name=name, storage=storage)
    states = [(t.state.name, t.value, t.intermediate_values) for t in study.trials]
    assert states == [("COMPLETE", 0.5, {1: 0.4}), ("COMPLETE", 0.5, {1: 0.4}), ("FAIL", None, {1: 0.4})]
    path.write_text(json.dumps(record_of(*trials, trial_budget=2000)))
    with pytest.raises(tune.InputError, match="a search with trial_budget 2000, not this one's 1000"):
        tune.ended_trials(path, meta)
    path.write_text(json.dumps(record_of(*trials)))  # an older record, without seeds_per_trial: one seed per trial
    two_seeds = tune.record_meta(tune.Args(domain="lander", eval_episodes=4, seeds_per_trial=2), meta["references"], 1000)
    with pytest.raises(tune.InputError, match="a search with seeds_per_trial 1, not this one's 2"):
        tune.ended_trials(path, two_seeds)


def test_asha_stops_a_continued_trial_against_the_earlier_trials_rung_scores():
    from types import SimpleNamespace

    from ray.tune.schedulers import ASHAScheduler, TrialScheduler

    def scheduler():
        return ASHAScheduler(time_attr="env_steps", metric="score", mode="max", max_t=900, grace_period=100)

    new = SimpleNamespace(trial_id="new")
    fresh = scheduler()
    assert fresh._brackets[0].on_result(new, 120, 0.1) == TrialScheduler.CONTINUE  # the first at its rung goes on
    primed = scheduler()
    tune.prime_rungs(primed, [a_trial("a", "finished", reports=[(110, 0.9), (310, 1.0)]), a_trial("b", "stopped early")])
    assert primed._brackets[0].on_result(new, 120, 0.1) == TrialScheduler.STOP
    assert primed._brackets[0].on_result(SimpleNamespace(trial_id="good"), 120, 0.95) == TrialScheduler.CONTINUE


def test_a_restored_asha_gets_the_rung_scores_it_had_before_the_kill():
    """Ray Tune restores a search with its scheduler as it was built (empty rungs): the replay of the trials'
    reports, in the order they were made, fills the rungs, and a trial under way that ASHA stopped in the replay
    stops at its next report, whatever its score by then."""
    from types import SimpleNamespace

    from ray.tune.schedulers import ASHAScheduler, TrialScheduler

    scheduler = ASHAScheduler(
        time_attr="env_steps", metric="score", mode="max", max_t=900, grace_period=100, reduction_factor=3
    )  # rungs at 100, 300, 900
    reports = {
        "a": [(1.0, 110, 0.9), (2.0, 310, 1.0), (5.0, 900, 1.1)],  # finished
        "b": [(1.5, 105, 0.2)],  # stopped at the first rung
        "c": [(3.0, 120, 0.3), (4.0, 140, 0.35)],  # under way: below the rung's cutoff when it got there
        "d": [(3.5, 115, 0.95)],  # under way, above it
    }
    stopped = tune.replay_rungs(scheduler, reports, unended={"c", "d"})
    assert stopped == {"c"}
    assert dict(scheduler._brackets[0]._rungs) == {
        100: {"a": 0.9, "b": 0.2, "c": 0.3, "d": 0.95},
        300: {"a": 1.0},
        900: {"a": 1.1},
    }
    tune.stop_at_next_report(scheduler, stopped)
    c, d, new = (SimpleNamespace(trial_id=t) for t in "cdn")
    for t in (c, d, new):
        scheduler.on_trial_add(None, t)
    assert scheduler.on_trial_result(None, c, {"env_steps": 160, "score": 2.0}) == TrialScheduler.STOP
    assert scheduler.on_trial_result(None, d, {"env_steps": 130, "score": 0.1}) == TrialScheduler.CONTINUE  # passed
    assert scheduler.on_trial_result(None, new, {"env_steps": 101, "score": 0.5}) == TrialScheduler.STOP  # not empty
    assert tune.replay_rungs(ASHAScheduler(time_attr="env_steps", metric="score", mode="max", max_t=900), {}, set()) == set()


def test_trial_reports_reads_every_start_of_a_trial(tmp_path):
    """A restored trial's reports are in one TensorBoard file per start (Ray's logger: the result's numbers under
    ray/tune/, by report number); read together, in time order, and its wall time is the starts' together."""
    from tensorboardX import SummaryWriter

    for start, rows in enumerate([[(100, 0.1), (200, 0.2), (300, 0.25)], [(300, 0.25), (400, 0.4)]]):
        writer = SummaryWriter(str(tmp_path), filename_suffix=f".start{start}")
        for k, (steps, score) in enumerate(rows, start=1):
            when = 1000.0 + 100 * start + k
            writer.add_scalar("ray/tune/env_steps", steps, global_step=k, walltime=when)
            writer.add_scalar("ray/tune/score", score, global_step=k, walltime=when)
            writer.add_scalar("ray/tune/time_since_restore", 10.0 * k, global_step=k, walltime=when)
        writer.close()
    starts = tune.trial_starts(tmp_path)
    reports = tune.trial_reports(starts)
    assert [(steps, pytest.approx(score)) for _, steps, score in reports] == [
        (100, 0.1),
        (200, 0.2),
        (300, 0.25),
        (300, 0.25),
        (400, 0.4),
    ]
    assert tune.trial_wall_s(starts) == 30.0 + 20.0  # each start's time since it started, summed
    nothing = tune.trial_starts(tmp_path / "nothing")
    assert tune.trial_reports(nothing) == [] and tune.trial_wall_s(nothing) is None


def test_redraw_remakes_the_plots_and_importances_from_the_record_alone(tmp_path, monkeypatch):
    """A record whose score follows the learning rate alone: the importances put it first, the same on a second
    draw (a seeded forest); scores without variance give no importances and no stale picture; bad calls are one
    line each."""
    monkeypatch.setattr(tune, "IMPORTANCE_TREES", 64)  # the shipped records' 1024 take seconds each
    trials = []
    for i, config in enumerate(sampled_configs(n=10, seed=3)):
        settings = {k: config[k] for k in tune.SPACE_KEYS}
        score = 1.0 + 1000 * settings["learning_rate"]
        trial = a_trial(f"t{i}", "finished" if i < 8 else "stopped early", score=score, reports=[(250, score)])
        trials.append(trial | {"number": i + 1, "settings": settings})
    out = tmp_path / "record"
    out.mkdir()
    (out / "trials.json").write_text(json.dumps(record_of(*trials)))
    (out / "best.json").write_text(json.dumps(record_of() | {"best": trials[0]}))
    tune.redraw(out, "lander", grace_fraction=0.25)
    best = json.loads((out / "best.json").read_text())
    drawn = best["importances"]
    assert drawn["evaluator"] == "fANOVA, 64 trees, seed 0" and best["best"] == trials[0]
    for rows in ("finished", "first_rung"):
        assert set(drawn[rows]) == set(tune.SPACE_KEYS) and sum(drawn[rows].values()) == pytest.approx(1.0, abs=0.01)
        assert next(iter(drawn[rows])) == "learning_rate" and drawn[rows]["learning_rate"] > 0.3, drawn[rows]
    for plot in ("history", "importances", "importances_first_rung"):
        assert (out / f"{plot}.png").stat().st_size > 10_000, plot
    tune.redraw(out, "lander", grace_fraction=0.25)
    assert json.loads((out / "best.json").read_text())["importances"] == drawn

    # every finished trial scored alike (a task two settings both solve): fANOVA has nothing to explain
    level = [t | {"score": 1.0} if t["finished"] else t for t in trials]
    (out / "trials.json").write_text(json.dumps(record_of(*level)))
    tune.redraw(out, "lander", grace_fraction=0.25)
    drawn = json.loads((out / "best.json").read_text())["importances"]
    assert drawn["finished"] is None and not (out / "importances.png").exists() and (out / "history.png").exists()
    assert drawn["first_rung"] is not None  # the rung's training scores still differ

    def refused(*argv, words):
        proc = run_script("tune.py", "--redraw", *argv, check=False)
        assert proc.returncode == 2 and words in proc.stderr, proc.stderr

    refused("--domain", "merge", "--out-dir", out, words="is the record of a lander search, not --domain merge")
    (out / "best.json").unlink()
    refused("--domain", "lander", "--out-dir", out, words="best.json: No such file or directory; give a search record's")
    for training in (["--resume"], ["--record-only"], ["--continue-from", out / "trials.json"]):
        refused("--domain", "lander", "--out-dir", out, *training, words="--redraw redraws a record and trains nothing")


def test_redraw_judges_the_first_rung_where_the_search_did(tmp_path, monkeypatch):
    """The first rung is the record's own grace_fraction (here 0.5 of 1000 steps), not --grace-fraction's: at 250
    steps every trial reports the same score (nothing to explain), at 500 they differ. Five trials are the fewest
    that get importances."""
    monkeypatch.setattr(tune, "IMPORTANCE_TREES", 16)
    trials = []
    for i, config in enumerate(sampled_configs(n=5, seed=4)):
        reports = [(250, 1.0), (500, 1.0 + i)]
        settings = {k: config[k] for k in tune.SPACE_KEYS}
        trials.append(a_trial(f"t{i}", "stopped early", reports=reports) | {"number": i + 1, "settings": settings})
    out = tmp_path / "record"
    out.mkdir()
    (out / "best.json").write_text(json.dumps(record_of()))
    (out / "trials.json").write_text(json.dumps(record_of(*trials)))  # no grace_fraction: --grace-fraction's
    tune.redraw(out, "lander", grace_fraction=0.25)
    assert json.loads((out / "best.json").read_text())["importances"]["first_rung"] is None
    (out / "trials.json").write_text(json.dumps(record_of(*trials, grace_fraction=0.5)))
    tune.redraw(out, "lander", grace_fraction=0.25)
    rung = json.loads((out / "best.json").read_text())["importances"]["first_rung"]
    assert set(rung) == set(tune.SPACE_KEYS) and (out / "importances_first_rung.png").exists()
    (out / "trials.json").write_text(json.dumps(record_of(*trials[:4], grace_fraction=0.5)))
    tune.redraw(out, "lander", grace_fraction=0.25)
    assert json.loads((out / "best.json").read_text())["importances"]["first_rung"] is None  # 4 trials say nothing
    assert not (out / "importances_first_rung.png").exists()


def test_a_search_never_writes_over_another_searchs_record(tmp_path):
    """The shipped records live where a search of the domain writes by default: a search writes over its own record
    only (resumed, recorded again, or the record it continues); another's sends the default beside the search and
    refuses a given --out-dir."""
    out, storage = tmp_path / "record", tmp_path / "search"
    out.mkdir()
    first, later = {"commit": "abc", "command": "python tune.py --domain lander"}, {"commit": "def", "command": "python x"}
    (out / "trials.json").write_text(json.dumps(record_of(a_trial("a", "finished")) | {"parts": [first]}))
    given, default = tune.Args(domain="lander", out_dir=str(out)), tune.Args(domain="lander")
    experiment = storage / "lander"
    assert tune.record_dir(given, experiment, {"parts": [first]}) == out  # the same search, resumed
    assert tune.record_dir(given, experiment, {"parts": [first, later]}) == out  # a --continue-from of this record
    with pytest.raises(tune.InputError, match=f"--out-dir {out} holds the record of another search; give this one"):
        tune.record_dir(given, experiment, {"parts": [later]})
    (out / "trials.json").write_text(json.dumps(record_of(a_trial("a", "finished"))))  # an older record: no parts
    assert tune.record_dir(given, experiment, {"parts": [{"commit": "abc", "command": "python tune.py"}, later]}) == out
    (out / "trials.json").write_text("[1, 2]")
    with pytest.raises(tune.InputError, match="is not a tune.py record; give the search another --out-dir"):
        tune.record_dir(given, experiment, {"parts": [later]})

    # by default, results/tune/lander: the shipped record is another search's, so this one goes beside its search
    assert tune.record_dir(default, experiment, {"parts": [later]}) == storage / "lander_record"
    shipped = REPO / "results" / "tune" / "lander"
    its_parts = json.loads((shipped / "trials.json").read_text())["parts"]
    assert tune.record_dir(default, experiment, {"parts": its_parts}) == shipped  # the shipped search itself, resumed
    (storage / "lander_record").mkdir(parents=True)
    (storage / "lander_record" / "trials.json").write_text(json.dumps(record_of() | {"parts": [first]}))
    with pytest.raises(tune.InputError, match="lander_record holds the record of another search; give this one an"):
        tune.record_dir(default, experiment, {"parts": [later]})

    # a search that wrote there while this one ran keeps its record: this one's stays in its experiment
    (out / "trials.json").write_text(json.dumps(record_of(a_trial("a", "finished")) | {"parts": [first]}))
    with pytest.raises(tune.InputError, match="got another search's record while this one ran; .* --record-only"):
        tune.write_record(None, given, out, {}, 1000, {"parts": [later], "earlier": []})

    # the script refuses before it makes anything: no experiment, no Ray
    refused = run_script("tune.py", "--domain", "lander", "--storage", storage / "new", "--out-dir", out, check=False)
    assert refused.returncode == 2 and "holds the record of another search" in refused.stderr, refused.stderr
    assert not (storage / "new").exists()
