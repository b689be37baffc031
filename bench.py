"""Benchmarks (not part of the test suite). Prints a table and writes results/bench.json.

    python bench.py                 # every section
    python bench.py --sections encoder

Sections so far: `encoder` (latency of MessageEncoder per message, cached and uncached, and batch
throughput, on the shipped checkpoints); `envs` (env steps/s with random actions, ours against the stock
env, or for the Overcooked kitchen against the overcooked package's own transition (`fast_kitchen=False`),
measured in alternating rounds so that both see the same machine load, and the Kinematics
observation alone, pandas against numpy, on the same states). Each figure is measured in this run, on
this machine; `load_average` says how busy the machine was. `ppo`: training throughput (env steps/s
including updates) of `ppo_comm_<domain>.py` in `comm` against `none` mode, two runs side by side with
one thread each (the communication overhead), and of `none` against stable-baselines3 PPO with matched
hyperparameters on the same wrapped env, also side by side; then one `comm` run alone with its envs
stepped in-process (sync) and in worker processes (async), and its share of the env's own steps/s (both on
one core); and `none` with the update eager against compiled (`--compile-update`), side by side. Overcooked
has no SB3 row (SB3 has no speaking head). `budget`: the training SPS of every condition of each domain's
reproduction block (lander `rlzoo`, merge and overcooked `paper`, overcooked with `two_way`; not the `tuned`
headline blocks, whose training wall times data/agents/README.md records), two runs
side by side as a 2-CPU sweep runs them, each a whole run (start-up, training, the 100-episode evaluation), and
from them the wall time of retraining every block (`--budget-seeds` seeds x its conditions at its budget,
`--budget-cpus` runs at a time). `phases`: where one `comm` run's time goes (alone, in-process envs,
`--ppo-steps` steps per domain), in CPU microseconds per env step: the env, the rollout's forward, the update's
loss, backward and Adam, and the loop's own bookkeeping (`envs/profiling.py`).
"""

from __future__ import annotations

import json
import os
import platform
import time
from dataclasses import dataclass
from typing import Literal

import torch
import tyro

from envs.domains import DOMAINS
from envs.experiments import PRESETS, condition_spec, preset_flags
from envs.files import write_json_atomic
from envs.messages import INTENTS, load_corpus


@dataclass
class Args:
    sections: tuple[Literal["encoder", "envs", "ppo", "budget", "phases"], ...] = (
        "encoder",
        "envs",
        "ppo",
        "budget",
        "phases",
    )
    """which benchmarks to run"""
    repeats: int = 200
    """timed calls per latency figure"""
    batch: int = 256
    """messages per call for the batch-throughput figure"""
    env_steps: int = 3000
    """random-action steps per env in the env benchmark (split into alternating rounds)"""
    ppo_steps: tuple[int, ...] = (200_000, 20_000, 40_960)
    """training steps per run in the ppo section: lander, merge, overcooked"""
    budget_steps: tuple[int, ...] = (163_840, 20_480, 40_960)
    """training steps per run in the budget section: lander, merge, overcooked (SPS extrapolated to each block's
    budget; lander's rlzoo batch is 16,384 steps)"""
    budget_seeds: int = 5
    """seeds per condition of the full retrain the budget section prices"""
    budget_cpus: int = 2
    """runs at a time in that retrain (one CPU each)"""
    out: str = "results/bench.json"
    """where the results go (merged with what is there)"""


def bench_encoder(args: Args) -> dict:
    from envs.encoder import MessageEncoder

    results = {}
    for domain in INTENTS:
        encoder = MessageEncoder(domain)
        texts = [t for s in load_corpus(domain)["intents"].values() for t in s["test"]]
        encoder.encode_one(texts[0])  # warm-up: first call pays lazy initialisation
        start = time.perf_counter()
        for k in range(args.repeats):  # a new message every call: SBERT + VAE
            encoder.encode_one(f"{texts[k % len(texts)]} ({k})")
        uncached = (time.perf_counter() - start) / args.repeats
        start = time.perf_counter()
        for k in range(args.repeats * 10):  # messages already seen: a dictionary lookup
            encoder.encode_one(texts[0])
        cached = (time.perf_counter() - start) / (args.repeats * 10)
        batch = [f"{texts[k % len(texts)]} [{k}]" for k in range(args.batch)]
        start = time.perf_counter()
        encoder.encode(batch)
        throughput = args.batch / (time.perf_counter() - start)
        results[domain] = {
            "checkpoint": os.path.relpath(encoder.path),
            "uncached_ms_per_message": round(uncached * 1e3, 3),
            "cached_us_per_message": round(cached * 1e6, 2),
            "batch_messages_per_s": round(throughput, 1),
            "batch_size": args.batch,
        }
    return results


def _steps_per_s(env_ids_kwargs: dict, total_steps: int, rounds: int = 6) -> dict:
    """Steps/s of each named ``(env_id, kwargs)`` with seeded random actions, interleaved round by round."""
    import gymnasium as gym
    import numpy as np

    import envs  # noqa: F401

    elapsed, steps, live = {}, {}, {}
    for name, (env_id, kwargs) in env_ids_kwargs.items():
        env = gym.make(env_id, **kwargs)
        env.reset(seed=0)
        live[name] = (env, np.random.default_rng(0))
        elapsed[name], steps[name] = 0.0, 0
    for _ in range(rounds):
        for name, (env, rng) in live.items():
            start = time.perf_counter()
            for _ in range(total_steps // rounds):
                _, _, terminated, truncated, _ = env.step(int(rng.integers(env.action_space.n)))
                if terminated or truncated:
                    env.reset()
            elapsed[name] += time.perf_counter() - start
            steps[name] += total_steps // rounds
    return {name: steps[name] / elapsed[name] for name in live}


def bench_envs(args: Args) -> dict:
    import gymnasium as gym
    import numpy as np
    from highway_env.envs.common.observation import KinematicObservation

    from envs.highway_fast import NumpyKinematicObservation

    lander = _steps_per_s({"ours": ("DangerZoneLander-v0", {}), "stock": ("LunarLander-v3", {})}, args.env_steps * 10)
    merge = _steps_per_s(
        {
            "ours": ("SideMerge-v0", {}),
            "ours_pandas_obs": ("SideMerge-v0", {"config": {"numpy_observation": False}}),
            "ours_highway_env_sim": ("SideMerge-v0", {"config": {"fast_simulation": False}}),
            "stock": ("merge-v0", {}),
        },
        args.env_steps,
    )
    kitchen = _steps_per_s(
        {"ours": ("KitchenOrders-v0", {}), "package_transition": ("KitchenOrders-v0", {"fast_kitchen": False})},
        args.env_steps * 4,
    )
    # the observation alone, on the same states of stock merge-v0 (its traffic and obstacle)
    env = gym.make("merge-v0").unwrapped
    env.reset(seed=0)
    rng, pandas_s, numpy_s, n = np.random.default_rng(0), 0.0, 0.0, 0
    config = {k: v for k, v in env.config["observation"].items() if k != "type"}
    for _ in range(300):
        for cls in (KinematicObservation, NumpyKinematicObservation):
            observation = cls(env, **config)
            start = time.perf_counter()
            observation.observe()
            took = time.perf_counter() - start
            pandas_s, numpy_s = (pandas_s + took, numpy_s) if cls is KinematicObservation else (pandas_s, numpy_s + took)
        n += 1
        _, _, terminated, truncated, _ = env.step(int(rng.integers(5)))
        if terminated or truncated:
            env.reset()
    return {
        "lander": {
            "ours_steps_per_s": round(lander["ours"]),
            "stock_LunarLander-v3_steps_per_s": round(lander["stock"]),
            "ratio": round(lander["ours"] / lander["stock"], 3),
        },
        "merge": {
            "ours_steps_per_s": round(merge["ours"]),
            "ours_with_pandas_obs_steps_per_s": round(merge["ours_pandas_obs"]),
            "ours_with_highway_env_simulation_steps_per_s": round(merge["ours_highway_env_sim"]),
            "stock_merge-v0_steps_per_s": round(merge["stock"]),
            "ratio": round(merge["ours"] / merge["stock"], 2),
        },
        "overcooked": {
            "ours_steps_per_s": round(kitchen["ours"]),
            "with_the_overcooked_package_transition_steps_per_s": round(kitchen["package_transition"]),
            "ratio": round(kitchen["ours"] / kitchen["package_transition"], 2),
        },
        "kinematics_observation": {
            "pandas_us": round(1e6 * pandas_s / n),
            "numpy_us": round(1e6 * numpy_s / n),
            "speedup": round(pandas_s / numpy_s, 1),
        },
        "load_average": {"1min": round(os.getloadavg()[0], 2)},
    }


SB3_PPO = """
import sys, time, numpy as np, torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv
import ppo_comm_{domain} as script
from envs.comm import MessageSource
steps = int(sys.argv[1])
source = MessageSource.resolve("train", script.DOMAIN)
a = script.Args(comm_mode="none")
vec = DummyVecEnv([script.make_env(a.env_id, comm_mode="none", source=source, encoder=None, message_every=a.message_every,
                                   message_dim=a.message_dim, env_kwargs=script.SCRIPT.env_kwargs(a), training=True)
                   for _ in range(a.num_envs)])
model = PPO("MlpPolicy", vec, learning_rate=lambda f: f * a.learning_rate, n_steps=a.num_steps,
            batch_size=a.num_envs * a.num_steps // a.num_minibatches, n_epochs=a.update_epochs, gamma=a.gamma,
            gae_lambda=a.gae_lambda, clip_range=a.clip_coef, ent_coef=a.ent_coef, vf_coef=a.vf_coef,
            max_grad_norm=a.max_grad_norm, policy_kwargs=dict(net_arch=[64, 64], activation_fn=torch.nn.Tanh),
            seed=1, device="cpu", verbose=0)
start = time.time()
model.learn(total_timesteps=steps)
print(f"SPS {{int(steps / (time.time() - start))}}")
"""


def _side_by_side(commands: dict, cwd, walls: dict | None = None, phases: dict | None = None) -> dict:
    """Start every command at once (one thread each) and read the last "SPS N" each prints; ``walls`` (if
    given) receives each command's wall time in seconds, ``phases`` (if given) each command's last
    ``phases {...}`` line (``python -m envs.profiling``)."""
    import re
    import subprocess
    import sys
    import tempfile

    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "PYTHONUNBUFFERED": "1",
        "PYTHONPATH": os.path.dirname(os.path.abspath(__file__)),
    }
    outputs = {name: tempfile.TemporaryFile("w+") for name in commands}
    start = time.time()
    processes = {
        name: subprocess.Popen(
            [sys.executable, *argv], cwd=cwd, env=env, stdout=outputs[name], stderr=subprocess.STDOUT, text=True
        )
        for name, argv in commands.items()
    }
    ended = {}
    while len(ended) < len(processes):
        for name, process in processes.items():
            if name not in ended and process.poll() is not None:
                ended[name] = time.time() - start
        time.sleep(0.05)
    sps = {}
    for name, process in processes.items():
        outputs[name].seek(0)
        out = outputs[name].read()
        found = re.findall(r"SPS (\d+)", out)
        if process.returncode != 0 or not found:
            raise RuntimeError(f"{name} failed:\n{out[-2000:]}")
        sps[name] = int(found[-1])
        if phases is not None:
            timed = re.findall(r"^phases (\{.*\})$", out, flags=re.M)
            if not timed or not json.loads(timed[-1]):
                raise RuntimeError(f"{name} printed no phases:\n{out[-2000:]}")
            phases[name] = json.loads(timed[-1])
    if walls is not None:
        walls.update(ended)
    return sps


def bench_ppo(args: Args) -> dict:
    import tempfile

    here = os.path.dirname(os.path.abspath(__file__))
    results = {}
    for domain, steps in zip(("lander", "merge", "overcooked"), args.ppo_steps):
        script = os.path.join(here, f"ppo_comm_{domain}.py")
        common = ["--total-timesteps", str(steps), "--eval-episodes", "0", "--exp-name", "bench", "--no-async-envs"]
        none = [script, "--comm-mode", "none", *common]
        env_steps = args.env_steps * (10 if domain == "lander" else 1)  # lander steps are ~20x cheaper
        env_sps = _steps_per_s({"env": (DOMAINS[domain].env_id, {})}, env_steps)["env"]
        with tempfile.TemporaryDirectory() as tmp:
            overhead = _side_by_side({"comm": [script, "--comm-mode", "comm", *common], "none": none}, tmp)
            # its own name: two runs of one seed and mode started in the same second would claim one folder
            compiled_none = [*none, "--compile-update", "--exp-name", "bench_compiled"]
            compiled = _side_by_side({"eager": [*none, "--no-compile-update"], "compiled": compiled_none}, tmp)
            # stable-baselines3 has no speaking head: Overcooked is ours alone
            versus = (
                _side_by_side({"ours": none, "sb3": ["-c", SB3_PPO.format(domain=domain), str(steps)]}, tmp)
                if domain != "overcooked"
                else {}
            )
            # one run alone, its 4 envs stepped in this process or in worker processes (uses the second core)
            alone = {
                mode: _side_by_side({mode: [script, "--comm-mode", "comm", *common[:-1], f"--{mode}-envs"]}, tmp)[mode]
                for mode in ("no-async", "async")
            }
        row = {
            "steps": steps,
            "env_steps_per_s": round(env_sps),
            "comm_sps": overhead["comm"],
            "none_sps": overhead["none"],
            "comm_overhead": round(1 - overhead["comm"] / overhead["none"], 3),
            "eager_none_sps": compiled["eager"],
            "compiled_none_sps": compiled["compiled"],
            "compiled_vs_eager": round(compiled["compiled"] / compiled["eager"], 2),
            "alone_sync_sps": alone["no-async"],
            "alone_async_sps": alone["async"],
            # training SPS over the env's own steps/s, both on one core of this run: what the learner leaves
            "share_of_env_speed": round(alone["no-async"] / env_sps, 3),
        }
        if versus:
            row.update(
                ours_none_sps=versus["ours"], sb3_none_sps=versus["sb3"], ours_vs_sb3=round(versus["ours"] / versus["sb3"], 2)
            )
        results[domain] = row
    results["load_average"] = {"1min": round(os.getloadavg()[0], 2)}
    return results


def bench_phases(args: Args) -> dict:
    """One comm run per domain alone (envs in-process), under envs.profiling's phase timers."""
    import tempfile

    here = os.path.dirname(os.path.abspath(__file__))
    results = {}
    for domain, steps in zip(("lander", "merge", "overcooked"), args.ppo_steps):
        script = os.path.join(here, DOMAINS[domain].script)
        command = ["-m", "envs.profiling", script, "--comm-mode", "comm", "--total-timesteps", str(steps)]
        command += ["--eval-episodes", "0", "--exp-name", "bench", "--no-async-envs"]
        phases = {}
        with tempfile.TemporaryDirectory() as tmp:
            sps = _side_by_side({domain: command}, tmp, phases=phases)[domain]
        results[domain] = {"steps": steps, "sps": sps, **phases[domain]["us_per_env_step"]}
    results["load_average"] = {"1min": round(os.getloadavg()[0], 2)}
    return results


# the block of each domain whose retrain the budget section times: (preset, conditions)
REPRODUCTION_BLOCKS = {
    "lander": ("rlzoo", ("none", "comm_plain", "comm", "oracle")),
    "merge": ("paper", ("none", "comm_plain", "comm", "oracle")),
    "overcooked": ("paper", ("none", "comm_plain", "comm", "oracle", "two_way")),
}


def bench_budget(args: Args) -> dict:
    """Whole short runs of every condition of each REPRODUCTION_BLOCKS block, two at a time as a 2-CPU sweep runs them;
    from their SPS and start-up + evaluation time, the wall time of the block's full retrain."""
    import tempfile

    here = os.path.dirname(os.path.abspath(__file__))
    results, full_retrain_s = {}, 0.0
    for (domain, (preset, conditions)), steps in zip(REPRODUCTION_BLOCKS.items(), args.budget_steps):
        budget = PRESETS[preset]["total_timesteps"][domain]
        script = os.path.join(here, DOMAINS[domain].script)
        rows, block_s = {}, 0.0
        for pair in (conditions[i : i + 2] for i in range(0, len(conditions), 2)):
            commands = {}
            for condition in pair:
                spec = condition_spec(condition, domain)
                spec_flags = [a for key, value in spec.items() for a in (f"--{key.replace('_', '-')}", *str(value).split())]
                commands[condition] = [
                    script,
                    *spec_flags,
                    *preset_flags(preset, domain),
                    "--total-timesteps",
                    str(steps),
                    "--exp-name",
                    "bench",
                    "--no-async-envs",
                ]
            walls = {}
            with tempfile.TemporaryDirectory() as tmp:
                sps = _side_by_side(commands, tmp, walls)
            for condition in pair:
                overhead_s = walls[condition] - steps / sps[condition]  # start-up and the 100-episode evaluation
                run_s = overhead_s + budget / sps[condition]
                rows[condition] = {
                    "sps": sps[condition],
                    "start_and_eval_s": round(overhead_s, 1),
                    "run_min": round(run_s / 60, 1),
                }
                block_s += args.budget_seeds * run_s / args.budget_cpus
        results[domain] = {
            "preset": preset,
            "steps": steps,
            "budget": budget,
            **rows,
            "block_retrain_h": round(block_s / 3600, 2),
        }
        full_retrain_s += block_s
    results["full_retrain"] = {
        "seeds": args.budget_seeds,
        "blocks": {d: f"{p}: {', '.join(c)}" for d, (p, c) in REPRODUCTION_BLOCKS.items()},
        "cpus": args.budget_cpus,
        "wall_h": round(full_retrain_s / 3600, 2),
    }
    results["load_average"] = {"1min": round(os.getloadavg()[0], 2)}
    return results


if __name__ == "__main__":
    args = tyro.cli(Args, description=__doc__)
    sections = {"encoder": bench_encoder, "envs": bench_envs, "ppo": bench_ppo, "budget": bench_budget, "phases": bench_phases}
    report = json.load(open(args.out)) if os.path.exists(args.out) else {}
    report["machine"] = {
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
    }
    for name in args.sections:
        print(f"== {name}", flush=True)
        report[name] = sections[name](args)
        for key, row in report[name].items():
            print(f"  {key:8s} " + "  ".join(f"{k}={v}" for k, v in row.items()))
    write_json_atomic(args.out, report)
    print(f"wrote {args.out}")
