"""Sweeps on Ray (envs/sweep.py): runs as one-CPU tasks on a tiny local Ray, a failing run reported with its log
while the others finish, progress from the runs' logs."""

import json
import sys

import pytest

from envs import experiments, training
from envs.sweep import Run, last_step, run_sweep

# a stand-in for a training script: progress lines as the PPO scripts print them, its thread setting, a marker
FAKE_RUN = """
import os, sys, time
for i in (1, 2):
    print(f"iteration {i}/2  step {i * 256}  SPS 1000  ETA 0.0 min", flush=True)
    time.sleep(0.5)
print("threads", os.environ.get("OMP_NUM_THREADS"))
open(sys.argv[1], "w").write("done")
"""


@pytest.fixture
def ray_cleanup():
    yield
    import ray

    ray.shutdown()  # run_sweep shuts down the Ray it started; this is for a test that failed half-way


def test_sweep_runs_every_task_and_reports_the_failed_one(tmp_path, capsys, ray_cleanup):
    logs = tmp_path / "logs"
    runs = [
        Run("ok/1", 512, [sys.executable, "-c", FAKE_RUN, str(tmp_path / "one.done")], logs / "one.log"),
        Run("broken", 512, [sys.executable, "-c", "import sys; print('boom'); sys.exit(3)"], logs / "broken.log"),
        Run("ok/2", 512, [sys.executable, "-c", FAKE_RUN, str(tmp_path / "two.done")], logs / "two.log"),
        # resumed from a checkpoint at step 256: its log (appended to: "--resume") goes on from the earlier run's
        Run(
            "resumed",
            512,
            [sys.executable, "-c", FAKE_RUN, str(tmp_path / "three.done"), "--resume"],
            logs / "three.log",
            resumed_at=256,
        ),
    ]
    logs.mkdir()  # the earlier run's last line
    (logs / "three.log").write_text("iteration 1/2  step 256  SPS 1000  ETA 0.0 min\n")
    failed = run_sweep(runs, num_cpus=2, report_every=0.5)
    out = capsys.readouterr().out

    assert failed == ["broken"]
    assert (tmp_path / "one.done").exists() and (tmp_path / "two.done").exists(), "the others went on"
    assert f"FAILED broken (exit 3); see {logs / 'broken.log'}" in out
    assert "boom" in (logs / "broken.log").read_text()
    assert "threads 1" in (logs / "one.log").read_text(), "one torch thread per run"
    assert "4 runs to train (1,792 steps, 1 of them resumed from a checkpoint) on a local Ray with 2 CPUs" in out
    # the resumed run's 256 steps before the sweep count neither in the progress nor in the rate of its ETA
    assert "progress 1,792/1,792 steps (100.0%): 3 finished, 1 failed, 0 running, 0 queued" in out
    assert all(int(line.split()[1].split("/")[0].replace(",", "")) <= 1792 for line in out.splitlines()
               if line.startswith("progress "))  # fmt: skip
    assert last_step(logs / "two.log") == 512
    import ray

    assert not ray.is_initialized(), "the local Ray it started is shut down"


def test_table1_train_skips_when_every_run_is_finished(tmp_path, capsys):
    import table1

    args = table1.Args(domains=("merge",), conditions=("none",), seeds=0, runs_dir=str(tmp_path / "runs"))
    training.train(args)  # nothing to do: Ray is not even started
    assert "every run is finished" in capsys.readouterr().out


def test_table1_train_resumes_a_run_that_was_cut_short(tmp_path):
    from conftest import make_agent

    import table1
    from envs.checkpoint import read_agent

    runs = tmp_path / "runs"
    steps = experiments.PRESETS["paper"]["total_timesteps"]["merge"]

    def checkpoint(seed, stamp, **overrides):
        path = runs / f"SideMerge-v0__table1_none__none__{seed}__{stamp}" / "agent.pt"
        path.parent.mkdir(parents=True)
        make_agent("merge", "none", seed, path, **{"exp_name": "table1_none", "total_timesteps": steps, **overrides})
        return path

    cut_short = checkpoint(1, 100, global_step=4096)
    checkpoint(2, 101, total_timesteps=steps // 2)  # another sweep's run: not this one's to resume
    damaged = checkpoint(3, 102)
    damaged.write_bytes(damaged.read_bytes()[:500])
    args = table1.Args(
        domains=("merge",), presets=("paper",), conditions=("none",), seeds=3, runs_dir=str(runs), skip_shipped=False
    )
    argv = {seed: argv for _, _, _, seed, _, argv in training.training_commands(args)}
    assert argv[1][1:] == ["ppo_comm_merge.py", "--resume", str(cut_short)]
    assert "--resume" not in argv[2] and "--resume" not in argv[3]  # trained from the start
    # the sweep's progress counts the resumed run from its checkpoint's step on
    assert training.resumed_at(argv[1], "merge") == 4096
    assert training.resumed_at(argv[2], "merge") == 0
    finished = {"args": read_agent(cut_short, "merge", for_resume=True)["args"]}
    (cut_short.parent / "eval.json").write_text(json.dumps(finished))  # it finished after all: nothing to do
    assert 1 not in {seed for _, _, _, seed, _, _ in training.training_commands(args)}


def test_table1_train_trains_on_a_run_that_finished_a_smaller_budget(tmp_path, capsys):
    """The preset's budget raised (a tuned preset's curve still rising): a run that finished the old one is not
    the block's; it trains on from its checkpoint to the new budget, and a shipped agent of the old budget
    (no optimizer state) does not count as the block's either."""
    from conftest import make_agent

    import table1
    from envs.checkpoint import read_agent

    runs, agents = tmp_path / "runs", tmp_path / "agents"
    steps = experiments.PRESETS["paper"]["total_timesteps"]["merge"]
    path = runs / "SideMerge-v0__table1_none__none__1__100" / "agent.pt"
    path.parent.mkdir(parents=True)
    make_agent("merge", "none", 1, path, exp_name="table1_none", total_timesteps=steps // 2)
    (path.parent / "eval.json").write_text(json.dumps({"args": read_agent(path, "merge")["args"]}))
    (agents / "merge").mkdir(parents=True)
    make_agent("merge", "none", 2, agents / "merge" / "none_seed2.pt", total_timesteps=steps // 2)
    make_agent("merge", "none", 3, agents / "merge" / "none_seed3.pt", total_timesteps=steps)
    args = table1.Args(
        domains=("merge",), presets=("paper",), conditions=("none",), seeds=3, runs_dir=str(runs), agents_dir=str(agents)
    )
    argv = {seed: argv for _, _, _, seed, _, argv in training.training_commands(args)}
    assert argv[1][1:] == ["ppo_comm_merge.py", "--resume", str(path), "--total-timesteps", str(steps)]
    assert f"finished {steps // 2:,} steps, trains on to {steps:,}" in capsys.readouterr().err
    assert "--resume" not in argv[2] and argv[2][argv[2].index("--total-timesteps") + 1] == str(steps)  # anew
    assert 3 not in argv  # shipped at the block's budget
    training.ship(args)  # nor is the run of the smaller budget shipped as the block's
    assert f"not shipping {path.parent.name}: it finished {steps // 2:,} steps, the block's budget is {steps:,}" in (
        capsys.readouterr().out
    )
    assert sorted(p.name for p in (agents / "merge").iterdir()) == ["none_seed2.pt", "none_seed3.pt"]


def test_a_sweep_has_table1s_defaults():
    # robustness.py --train describes its runs as a Sweep, table1.py --train by its Args: the same runs either way
    import dataclasses

    import table1

    for field in dataclasses.fields(training.Sweep):
        assert getattr(training.Sweep(), field.name) == getattr(table1.Args(), field.name), field.name


def test_ship_takes_whole_seeds_into_the_presets_folder(tmp_path, capsys):
    import torch
    from conftest import make_agent
    from torch.utils.tensorboard import SummaryWriter

    import table1
    from envs.checkpoint import read_agent

    runs, agents = tmp_path / "runs", tmp_path / "agents"
    steps = experiments.PRESETS["tuned"]["total_timesteps"]["merge"]
    # finished runs of the tuned preset (checkpoint, evaluation, learning curve): none seeds 1-3, oracle 1 and 3
    for mode, seed in [("none", 1), ("none", 2), ("none", 3), ("oracle", 1), ("oracle", 3)]:
        run = runs / f"SideMerge-v0__table1-tuned_{mode}__{mode}__{seed}__{100 + seed}"
        run.mkdir(parents=True)
        options = {**experiments.hyperparameters("tuned", "merge"), "total_timesteps": steps}
        options["exp_name"] = f"table1-tuned_{mode}"
        make_agent("merge", mode, seed, run / "agent.pt", **options)
        run_args = read_agent(run / "agent.pt", "merge", for_resume=True)["args"]
        (run / "eval.json").write_text(json.dumps({"args": run_args, "summary": {"mean_return": float(seed)}}))
        with SummaryWriter(str(run)) as writer:
            for step in (512, 1024):
                writer.add_scalar("charts/episodic_return", step / 100, step)
    args = table1.Args(domains=("merge",), presets=("tuned",), conditions=("none", "oracle"), seeds=2)
    args.runs_dir, args.agents_dir = str(runs), str(agents)
    training.ship(args)

    shipped = sorted(p.name for p in (agents / "merge" / "tuned").iterdir())
    assert shipped == [f"{mode}_seed1{end}" for mode in ("none", "oracle") for end in (".pt", "_curve.json", "_eval.json")]
    out = capsys.readouterr().out
    assert "not shipping SideMerge-v0__table1-tuned_none__none__2__102: seed 2 is not finished in every condition" in out
    assert "not shipping SideMerge-v0__table1-tuned_none__none__3__103: seed 3 is above --seeds 2" in out
    saved = torch.load(agents / "merge" / "tuned" / "none_seed1.pt", weights_only=True)
    trained = torch.load(runs / "SideMerge-v0__table1-tuned_none__none__1__101" / "agent.pt", weights_only=True)
    assert "optimizer" not in saved and saved["commit"] == trained["commit"]
    assert saved["model"].keys() == trained["model"].keys()
    assert experiments.preset_of(saved["args"]) == "tuned"
    curve = json.loads((agents / "merge" / "tuned" / "none_seed1_curve.json").read_text())
    assert curve["steps"] == [512, 1024] and curve["episodic_return"] == [5.12, 10.24]


def test_a_resumed_runs_curve_keeps_the_trajectory_of_the_agent_it_ships(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    # the first process checkpointed at step 1024 and was killed after logging 1536 and 2048; the resumed one
    # logs again from 1024's next episode on, so its 1536 and 2048 replace the killed process's
    run = tmp_path / "run"
    for order, points in enumerate([[(512, 1.0), (1024, 2.0), (1536, -50.0), (2048, -60.0)], [(1536, 3.0), (2048, 4.0)]]):
        with SummaryWriter(str(tmp_path / f"part{order}")) as writer:
            for step, value in points:
                writer.add_scalar("charts/episodic_return", value, step)
        run.mkdir(exist_ok=True)
        (written,) = (tmp_path / f"part{order}").iterdir()
        written.rename(run / f"events.out.tfevents.{order + 1:010d}.host")  # the order the files were written in
    assert training.read_curve(run) == ([512, 1024, 1536, 2048], [1.0, 2.0, 3.0, 4.0])
    # curves shipped before this rule (data/agents/*_curve.json) are read through it too
    assert training.drop_replayed([1, 2, 3, 2, 3, 4], "abcdef") == ([1, 2, 3, 4], list("adef"))
    assert training.drop_replayed([1, 2, 2, 3], "abcd") == ([1, 2, 2, 3], list("abcd"))  # two episodes ending at 2
