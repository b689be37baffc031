"""envs.profiling: a PPO script run under the phase timers reports every phase per env step, and the phases
add up to the loop's CPU time."""

import json
import re

from conftest import run_script

from envs.profiling import PHASES


def test_a_short_run_reports_where_its_time_went(tmp_path):
    steps = 1024  # two iterations of the lander's 4 envs x 128 steps
    proc = run_script(
        "-m", "envs.profiling", "ppo_comm_lander.py", "--comm-mode", "none", "--total-timesteps", steps,
        "--eval-episodes", "0", "--no-async-envs", "--runs-dir", tmp_path, subprocess_=True,  # it patches torch
    )  # fmt: skip
    assert "SPS" in proc.stdout  # the script itself ran, unchanged
    found = re.findall(r"^phases (\{.*\})$", proc.stderr, flags=re.M)
    assert len(found) == 1, proc.stderr
    report = json.loads(found[0])
    assert report["env_steps"] == steps
    us = report["us_per_env_step"]
    assert set(us) == {*PHASES, "rest", "total", "other_threads"} and us["other_threads"] >= 0
    assert all(us[phase] > 0 for phase in PHASES), us  # each phase was timed: its calls were wrapped
    assert us["rest"] >= 0 and abs(sum(us[k] for k in (*PHASES, "rest")) - us["total"]) < 0.5, us


def test_without_a_script_it_says_how_to_call_it():
    proc = run_script("-m", "envs.profiling", check=False, subprocess_=True)
    assert proc.returncode == 1 and proc.stderr.strip() == "usage: python -m envs.profiling <ppo script>.py [its options]"
