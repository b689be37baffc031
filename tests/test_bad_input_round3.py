"""Bad input, round 3 (issue #36): budgets below one batch, counts and seeds out of range, unreachable Ray
addresses, two runs in one folder, a full disk, replies of a chat model that are not phrasings, small rows.
Most checks run the scripts in-process (``runpy``); they stop before training, so each takes a second or two."""

import errno
import io
import json
import sys
import types
from pathlib import Path

import pytest
import torch
import tyro
from conftest import REPO, FakeLLM, assert_one_line_error, chat, run_script

from envs import report, training
from envs.cli import InputError

SCRIPTS = ("ppo_comm_lander.py", "ppo_comm_merge.py", "ppo_comm_overcooked.py")


def run_here(script, *argv, cwd):
    """``python script argv`` in ``cwd``, in this process (conftest.run_in_process); it may fail."""
    return run_script(REPO / script, *argv, cwd=cwd, check=False)


# row A: --total-timesteps below one batch: rc 0, "nothing to train", eval.json of an untrained agent, no agent.pt
@pytest.mark.parametrize("script", SCRIPTS)
@pytest.mark.parametrize("steps", ["100", "0"])
def test_a_budget_below_one_batch_is_refused_before_anything_is_written(script, steps, tmp_path):
    proc = run_here(script, "--total-timesteps", steps, cwd=tmp_path)
    assert_one_line_error(proc, f"--total-timesteps {steps}", "less than one batch", "= 512 steps")
    assert not (tmp_path / "runs").exists(), "no run folder"


def test_a_sweep_never_reports_a_run_without_its_checkpoint_as_finished(tmp_path):
    import table1
    from envs.sweep import Run, problem_of

    args = table1.Args(domains=("merge",), conditions=("none",), runs_dir=str(tmp_path / "runs"))
    run = Run("merge/none/seed1", 512, [], tmp_path / "log", lambda: training.lacks(args, "merge", "none", "paper", 1))
    assert problem_of(run, 3) == "exit 3"
    assert "no run of seed 1" in problem_of(run, 0), "exit 0 without agent.pt and eval.json is a failure"
    folder = tmp_path / "runs" / "SideMerge-v0__table1_none__none__1__100"
    folder.mkdir(parents=True)
    run_args = {**vars(__import__("ppo_comm_merge").Args()), "exp_name": "table1_none", "comm_mode": "none"}
    (folder / "eval.json").write_text(json.dumps({"args": run_args}))
    assert "no run of seed 1" in problem_of(run, 0), "an eval.json alone is not a finished run"
    (folder / "agent.pt").write_bytes(b"")
    assert problem_of(run, 0) is None


def test_a_table1_budget_below_one_batch_is_refused_before_any_run(tmp_path):
    argv = ("--train", "--total-timesteps", "100", "--domains", "merge", "--conditions", "none")
    proc = run_here("table1.py", *argv, cwd=tmp_path)
    assert_one_line_error(proc, "--total-timesteps 100", "less than one batch", "512 steps")
    assert not (tmp_path / "runs").exists()


def test_a_table1_aggregation_names_a_run_without_agent_pt(tmp_path, capsys):
    import table1

    folder = tmp_path / "runs" / "SideMerge-v0__table1_none__none__1__100"
    folder.mkdir(parents=True)
    run_args = {**vars(__import__("ppo_comm_merge").Args()), "exp_name": "table1_none", "comm_mode": "none"}
    (folder / "eval.json").write_text(json.dumps({"args": run_args}))
    args = table1.Args(
        domains=("merge",), presets=("paper",), conditions=("none",), runs_dir=str(tmp_path / "runs"), from_runs=True
    )
    assert table1.collect(args, {"merge": "test"}) == {"merge": {}}, "left out, not a CheckpointError traceback"
    assert f"warning: {folder} has an eval.json but no agent.pt" in capsys.readouterr().err


# row B: counts and seeds out of range gave numpy ValueError / ZeroDivisionError / IndexError tracebacks
@pytest.mark.parametrize(
    "script, argv, words",
    [
        ("ppo_comm_lander.py", ("--seed", "-1"), ("--seed -1", "0 or more")),
        ("ppo_comm_merge.py", ("--num-envs", "0"), ("--num-envs 0", "1 or more")),
        ("ppo_comm_overcooked.py", ("--num-minibatches", "0"), ("--num-minibatches 0", "1 or more")),
        ("ppo_comm_lander.py", ("--eval-episodes", "-1"), ("--eval-episodes -1", "0 or more")),
        ("ppo_comm_merge.py", ("--eval-only", "--eval-episodes", "0"), ("--eval-episodes 0", "1 or more")),
        ("table1.py", ("--episodes", "0"), ("--episodes 0", "1 or more")),
        ("table1.py", ("--episodes", "-5"), ("--episodes -5", "1 or more")),
        ("robustness.py", ("--timing-repeats", "0"), ("--timing-repeats 0", "1 or more")),
    ],
)
def test_b_counts_and_seeds_are_checked_at_parse_time(script, argv, words, tmp_path):
    proc = run_here(script, *argv, cwd=tmp_path)
    assert_one_line_error(proc, *words)
    assert not any(tmp_path.iterdir()), "nothing written"


def test_b_eval_episodes_0_is_documented_as_no_evaluation():
    for script in SCRIPTS:
        source = (REPO / script).read_text()
        assert "(0: no evaluation and no eval.json;" in source, script


# row C: ray://127.0.0.1:1 took 35 s then a 33-line traceback; 127.0.0.1:1 waited for ever
@pytest.mark.parametrize("address", ["ray://127.0.0.1:1", "127.0.0.1:1"])
def test_c_an_unreachable_ray_address_is_one_line_before_any_run(address, tmp_path):
    argv = ("--train", "--ray-address", address, "--domains", "merge", "--conditions", "none")
    proc = run_here("table1.py", *argv, cwd=tmp_path)
    assert_one_line_error(proc, f"--ray-address {address}", "nothing answers at 127.0.0.1:1", "host:port", "ray://host:port")
    assert not (tmp_path / "runs").exists()


def test_c_robustness_and_run_sweep_check_the_address_too(tmp_path):
    from envs.sweep import Run, run_sweep

    proc = run_here("robustness.py", "--train", "--ray-address", "127.0.0.1:1", cwd=tmp_path)
    assert_one_line_error(proc, "--ray-address 127.0.0.1:1", "nothing answers")
    with pytest.raises(InputError, match="not an address Ray takes"):
        run_sweep([Run("x", 1, [], tmp_path / "log")], ray_address="localhost")


# row D: two runs started in the same second with the same options wrote into one folder
def test_d_a_run_folder_is_claimed_by_one_run(tmp_path, monkeypatch):
    from envs.files import claim_dir

    folder = claim_dir(tmp_path / "runs" / "DangerZoneLander-v0__x__none__1__100")
    assert folder.is_dir()
    with pytest.raises(InputError, match="is the folder of another run"):
        claim_dir(folder)
    monkeypatch.setattr("time.time", lambda: 100.0)  # the second run starts in the same second
    argv = ("--comm-mode", "none", "--exp-name", "x", "--total-timesteps", "512")
    proc = run_here("ppo_comm_lander.py", *argv, cwd=tmp_path)
    assert_one_line_error(proc, str(Path("runs") / folder.name), "another run")
    assert not any(folder.iterdir()), "nothing written into the other run's folder"


# row E: a full disk at a checkpoint gave torch's "[enforce fail at inline_container.cc:672] . unexpected pos"
@pytest.mark.parametrize("raised", ["oserror", "torch"])
def test_e_a_full_disk_at_a_checkpoint_is_one_line(raised, tmp_path, monkeypatch, capsys):
    import ppo_comm_merge as script

    real_save = torch.save

    def full_disk(obj, f, *a, **k):  # memory is not full: the size is measured in a buffer
        if isinstance(f, io.BytesIO):
            return real_save(obj, f, *a, **k)
        if raised == "oserror":
            raise OSError(errno.ENOSPC, "No space left on device")
        monkeypatch.setattr("shutil.disk_usage", lambda path: types.SimpleNamespace(free=10))
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 64 vs 0")

    monkeypatch.setattr(torch, "save", full_disk)
    agent = script.Agent(8, 3)
    optimizer = torch.optim.Adam(agent.parameters())
    path = tmp_path / "run" / "agent.pt"
    with pytest.raises(SystemExit) as exit:
        script.SCRIPT.save_agent(path, agent, optimizer, script.Args(), 1, 512, 8, 3)
    err = capsys.readouterr().err.strip()
    assert exit.value.code == 2 and err.startswith(f"error: {path}: no space left") and "\n" not in err
    assert "bytes needed" in err and " free)" in err
    assert not list(path.parent.iterdir()), "no temporary file left"


def test_e_resume_keeps_the_earlier_evaluation_until_the_new_one_exists(tmp_path):
    from envs.evaluation import evaluated_step, keep_earlier_eval

    path = tmp_path / "eval.json"
    path.write_text(json.dumps({"args": {"num_iterations": 2, "batch_size": 512}, "episodes": [1]}))
    assert evaluated_step(path) == 1024
    assert keep_earlier_eval(path, 1024) is None, "the evaluation of this step stays as it is"
    kept = keep_earlier_eval(path, 2048)
    assert kept == tmp_path / "eval_step1024.json" and kept.read_bytes() == path.read_bytes(), "copied, not moved"
    source = (REPO / "ppo_comm_lander.py").read_text()
    assert 'os.replace(run_dir / "eval.json"' not in source, "nothing renamed at the start of a resume"


# row F: a reply in another format (a code fence, a refusal) went into the tracked corpus, nothing said
@pytest.mark.parametrize(
    "content, why",
    [
        ("```python\nprint(1)\n```", "in a ```python code block"),
        ("I cannot help with that request.", "a refusal"),
        ("Sure, here you go", "preamble"),
    ],
)
def test_f_a_reply_with_no_phrasing_is_an_error_and_leaves_the_corpus(content, why, tmp_path):
    from conftest import tiny_corpus

    corpus = tmp_path / "lander.json"
    corpus.write_text(json.dumps(tiny_corpus()))
    before = corpus.read_bytes()
    with FakeLLM([(200, chat(content), 0)]) as server:  # one request: --max-retries 0
        argv = ("--backend", "openai", "--base-url", server.url, "--model", "m", "--intents", "left")
        argv += ("--messages-dir", tmp_path, "--embeddings-dir", tmp_path, "--no-check-sizes", "--max-retries", "0")
        proc = run_here("gen_messages.py", *argv, cwd=tmp_path)
    assert proc.returncode == 1 and proc.stderr.startswith("error: ") and "has no phrasing" in proc.stderr
    assert "rejected " in proc.stdout and why in proc.stdout, "the rejected items are listed"
    assert corpus.read_bytes() == before and not (tmp_path / "lander.npz").exists()


def test_f_replies_are_vetted_item_by_item():
    from gen_messages import vet_reply

    reply = '```json\n["keep right", "x = 3", "python", "I\'m sorry, I can\'t assist with that", "' + "a" * 301 + '"]\n```'
    accepted, rejected = vet_reply(reply)
    assert accepted == ["keep right"]
    assert [why for _, why in rejected] == [
        "code, not a message",
        "a code-fence tag",
        "a refusal, not a message",
        "longer than 300 characters",
    ]
    assert vet_reply("I can't see the left side, keep right")[0] == ["I can't see the left side, keep right"]


# row G: gen_messages.py --backend openai without --base-url / --model: no "error:" prefix, exit 1
def test_g_gen_messages_usage_errors_take_the_common_error_path(tmp_path):
    proc = run_here("gen_messages.py", "--backend", "openai", cwd=tmp_path)
    assert_one_line_error(proc, "--base-url and --model")


# row G: small rows
@pytest.mark.parametrize("module", ["lander_scripted", "merge_scripted", "overcooked_scripted"])
def test_g_module_entry_points_show_how_they_are_run(module, tmp_path):
    proc = run_here(f"envs/{module}.py", "--help", cwd=tmp_path)
    assert proc.returncode == 0 and proc.stdout.startswith(f"usage: python -m envs.{module} "), proc.stdout[:200]


def test_g_table1_shows_the_episodes_it_evaluated(tmp_path):
    from conftest import make_agent

    run = tmp_path / "runs" / "DangerZoneLander-v0__table1_none__none__1__100"
    make_agent("lander", "none", 1, run / "agent.pt", exp_name="table1_none")
    argv = ("--eval-only", "--checkpoint", run / "agent.pt", "--eval-episodes", "3", "--exp-name", "table1_none")
    run_here("ppo_comm_lander.py", *argv, "--eval-dir", run, cwd=tmp_path)
    (run / f"{run.name}__test.json").rename(run / "eval.json")  # as a finished run of 3 evaluation episodes
    argv = ("--from-runs", "--episodes", "20", "--domains", "lander", "--conditions", "none", "--eval-actions", "greedy")
    argv += ("--runs-dir", tmp_path / "runs", "--no-plots", "--jobs", "1")
    proc = run_here("table1.py", *argv, cwd=REPO)  # it reads seeds/, results/
    assert proc.returncode == 0, proc.stderr
    (out,) = (tmp_path / "runs").glob("table1__*")
    assert "episodes_20" not in out.name, "the folder does not say 20 of a table of 3-episode evaluations"
    assert json.loads((out / "table1.json").read_text())["episodes_per_agent"] == 3
    assert "| 1 x 3 |" in (out / "table1.md").read_text()
    assert "evaluated on 3 episodes, not --episodes 20" in proc.stdout


def test_g_an_overcooked_block_is_not_titled_with_the_papers_settings():
    assert report.block_title("lander", "paper") == "lander, the paper's PPO settings (CleanRL's defaults)"
    title = report.block_title("overcooked", "paper")
    assert "the paper's PPO settings" not in title and "the paper has no Overcooked runs" in title


def test_g_a_quick_robustness_run_does_not_write_the_tracked_results():
    import robustness

    parse = lambda *argv: robustness.default_out_dir(tyro.cli(robustness.Args, args=list(argv)))  # noqa: E731
    assert parse() == "results", "the full run writes the tracked results"
    assert parse("--sections", "timing", "--timing-repeats", "5") == str(
        Path("runs") / "robustness__sections_timing__timing_repeats_5"
    )
    assert parse("--domains", "merge").startswith("runs")


def test_g_capture_video_says_nothing_of_xdg_runtime_dir(tmp_path):
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items() if k not in ("XDG_RUNTIME_DIR", "SDL_VIDEODRIVER")}
    agent = REPO / "data" / "agents" / "merge" / "none_seed1.pt"
    argv = ("--eval-only", "--checkpoint", agent, "--eval-episodes", "1", "--capture-video", "--eval-dir", tmp_path)
    command = [sys.executable, str(REPO / "ppo_comm_merge.py"), *map(str, argv)]
    proc = subprocess.run(command, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stderr.strip() == "", proc.stderr
    assert (tmp_path / "merge_none_seed1__test.gif").read_bytes()[:6] == b"GIF89a"


# row: a 50 MB messages file (604k phrasings): nothing printed for 400 s, 1 GB, killed; no limit
def test_h_a_messages_file_over_the_limit_is_refused_before_it_is_read(tmp_path, capsys):
    from test_bad_input import MINE, one_line, write

    from envs.messages import MAX_FILE_BYTES, MAX_FILE_PHRASINGS

    big = write(tmp_path / "big.json", {**MINE, "left": ["keep right " * 30] * (MAX_FILE_BYTES // 300)})
    line = one_line(capsys, big)
    assert f"{MAX_FILE_BYTES:,} bytes" in line and str(big) in line
    many = write(tmp_path / "many.json", {**MINE, "left": [f"keep right {k}" for k in range(MAX_FILE_PHRASINGS)]})
    assert f"{MAX_FILE_PHRASINGS + 3:,} phrasings" in one_line(capsys, many)


# row: duplicate phrasings within an intent and across two intents were accepted silently
def test_h_duplicates_dropped_within_an_intent_refused_across(tmp_path, capsys):
    from test_bad_input import MINE, one_line, write

    from envs.comm import MessageSource

    path = write(tmp_path / "twice.json", {**MINE, "left": ["the left is lava", "the left is lava", "lava, left"]})
    with pytest.warns(UserWarning, match="1 repeated phrasing"):
        source = MessageSource.from_file(path, "lander")
    assert source.phrasings["left"] == ["the left is lava", "lava, left"]
    both = write(tmp_path / "both.json", {**MINE, "right": ["the left is lava"]})
    assert "is a phrasing of both left and right" in one_line(capsys, both)


# row 7: encoding more than a few hundred phrasings says so, before and after; the vectors are the same
def test_encoding_hundreds_of_phrasings_reports_progress(capsys):
    import numpy as np

    from envs.sbert import PROGRESS_ABOVE, embed, load_sbert

    texts = [f"keep {'left' if k % 2 else 'right'}, hazard number {k}" for k in range(PROGRESS_ABOVE + 1)]
    loud = embed(texts)
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"encoding {PROGRESS_ABOVE + 1} phrasings with Sentence-BERT ..."
    assert out[1].startswith(f"encoded {PROGRESS_ABOVE + 1} phrasings in ")
    embed(texts[:PROGRESS_ABOVE])
    assert capsys.readouterr().out == ""
    silent = load_sbert().encode(texts, batch_size=64, normalize_embeddings=True, show_progress_bar=False)
    np.testing.assert_array_equal(loud, silent)  # the same batches: the same numbers


# row 6: a full disk when the evaluation JSON or its GIF is written: one line naming the file, nothing half written
@pytest.mark.parametrize("target", ["eval.json", "eval.gif"])
def test_a_full_disk_at_the_evaluation_is_one_line(target, tmp_path, monkeypatch):
    import envs.files

    real_replace = envs.files.os.replace

    def full_disk(src, dst):  # the temporary file is written; the disk is full when it would land
        if str(dst).endswith(target):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr(envs.files.os, "replace", full_disk)
    runs = tmp_path / "runs"
    argv = ("--comm-mode", "none", "--num-envs", "2", "--num-steps", "64", "--total-timesteps", "128")
    proc = run_script("ppo_comm_lander.py", *argv, "--eval-episodes", "1", "--capture-video", "--runs-dir", runs, check=False)
    run = next(runs.iterdir())
    err = proc.stderr.strip().splitlines()[-1]
    assert proc.returncode == 2 and err.startswith(f"error: {run / target}: no space left on the device"), proc.stderr
    assert "free some space; " in err and ("--eval-only --checkpoint" in err) == (target == "eval.json")
    assert (run / "agent.pt").exists() and not list(run.glob(".tmp-*")), "the agent is saved, no half-written file"
    assert (run / "eval.json").exists() == (target == "eval.gif")
