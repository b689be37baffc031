"""Where a PPO run's time goes, phase by phase, without a profiler's overhead on every call:

    python -m envs.profiling ppo_comm_lander.py --comm-mode none --total-timesteps 61440 --eval-episodes 0 --no-async-envs

runs the script unchanged (as ``__main__``) with timers around a few calls, and at exit prints one line,
``phases {...}``, to stderr: the main thread's CPU time (``time.thread_time``: robust to a busy machine) per env
step, in microseconds, from the first env step on (start-up excluded), of

- ``env_step``: the vector env's ``step`` (the envs, their wrappers, the autoreset; in-process envs only,
  ``--no-async-envs``),
- ``rollout_forward``: the networks' forward outside the update (without autograd): the actor while acting,
  the critic's values of the rollout (and, without ``--eval-episodes 0``, the final evaluation),
- ``update_loss``: the minibatch loss (``envs.compile.CompiledLoss``: the update's forward and the loss terms),
- ``backward`` and ``adam_step``,
- ``rest``: everything else, the loop's own bookkeeping (sampling, tensors from numpy, storage, GAE, logging);
- ``total``; and ``other_threads``, the CPU time of the process' other threads (TensorBoard's writer), beside it.

bench.py's ``phases`` section runs it per domain. A cProfile run taxes many small Python calls most, which
overstates the envs' share; these timers cost one clock read per timed call.
"""

import atexit
import json
import runpy
import sys
import time

import gymnasium as gym
import torch

from envs.compile import CompiledLoss

PHASES = ("env_step", "rollout_forward", "update_loss", "backward", "adam_step")


class PhaseTimer:
    """Wraps the calls of each phase with a CPU-time accumulator; counts env steps from the first one."""

    def __init__(self):
        self.spent = dict.fromkeys(PHASES, 0.0)
        self.env_steps, self.start, self.start_process = 0, None, None

    def wrap(self, owner, name, phase, counts_steps=False):
        original = getattr(owner, name)

        def timed(obj, *args, **kwargs):
            if counts_steps and self.start is None:
                self.start, self.start_process = time.thread_time(), time.process_time()
            if self.start is None:  # start-up
                return original(obj, *args, **kwargs)
            key = phase(obj) if callable(phase) else phase
            if key is None:
                return original(obj, *args, **kwargs)
            began = time.thread_time()
            out = original(obj, *args, **kwargs)
            self.spent[key] += time.thread_time() - began
            if counts_steps:
                self.env_steps += obj.num_envs
            return out

        setattr(owner, name, timed)

    def install(self):
        self.wrap(gym.vector.SyncVectorEnv, "step", "env_step", counts_steps=True)
        # the actor's and critic's nn.Sequential outside autograd (the update's calls are in its loss)
        self.wrap(torch.nn.Sequential, "__call__", lambda _: None if torch.is_grad_enabled() else "rollout_forward")
        self.wrap(CompiledLoss, "__call__", "update_loss")
        self.wrap(torch.Tensor, "backward", "backward")
        self.wrap(torch.optim.Adam, "step", "adam_step")

    def per_env_step_us(self) -> dict:
        """Each phase, ``rest``, ``total`` and ``other_threads`` in CPU microseconds per env step; empty before any
        env step."""
        if not self.env_steps:
            return {}
        total, process = time.thread_time() - self.start, time.process_time() - self.start_process
        us = {k: round(1e6 * v / self.env_steps, 1) for k, v in self.spent.items()}
        us["rest"] = round(1e6 * (total - sum(self.spent.values())) / self.env_steps, 1)
        us["total"] = round(1e6 * total / self.env_steps, 1)
        us["other_threads"] = round(1e6 * (process - total) / self.env_steps, 1)
        return {"env_steps": self.env_steps, "us_per_env_step": us}


def main(argv: list[str]) -> None:
    if not argv or not argv[0].endswith(".py"):
        sys.exit("usage: python -m envs.profiling <ppo script>.py [its options]")
    timer = PhaseTimer()
    timer.install()
    atexit.register(lambda: print("phases", json.dumps(timer.per_env_step_us()), file=sys.stderr, flush=True))
    sys.argv = argv
    runpy.run_path(argv[0], run_name="__main__")


if __name__ == "__main__":
    main(sys.argv[1:])
