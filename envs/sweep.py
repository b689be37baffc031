"""Training sweeps on Ray: every run of a sweep (one script command line) as a Ray task with one CPU.

``run_sweep(runs, num_cpus=2)`` starts a local Ray with that many CPUs; ``ray_address="auto"`` (or
``"ray://host:port"``) joins a running cluster instead. Every run is submitted at once and Ray starts as many
as there are free CPUs; a progress line (finished / failed / running / queued, env steps done from the runs'
logs, ETA) comes every ``report_every`` seconds. A run that fails is reported with its log, and the others go
on; ``run_sweep`` returns the names of the failed runs.

Each task runs its command in a subprocess, with one torch thread, in the directory the sweep was started
from (a training script's ``__main__`` is the unit of work, as on the command line). On a cluster, a task
runs on whichever node Ray picks, so every node needs the repository (and its ``data/``) at the same path,
and what a run writes (its run directory under ``--runs-dir``, its log) must reach the machine that reads
the results: put the repository and ``--runs-dir`` on a shared filesystem, or copy the run directories back
(``rsync``) before ``table1.py --from-runs``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path


@dataclass
class Run:
    name: str  # shown in the progress output, e.g. "merge/comm/seed3"
    steps: int  # env steps the run trains to (for progress and ETA)
    argv: list[str]  # the command; argv[0] (the Python interpreter) is replaced by the worker's own
    log: Path  # stdout and stderr of the run
    lacks: Callable[[], str | None] | None = None  # what a run that exited 0 failed to write (None: nothing)
    # a resumed run's step at its checkpoint: steps trained before this sweep count neither in its progress nor its ETA
    resumed_at: int = 0


def problem_of(run: Run, code: int) -> str | None:
    """Why ``run``, which exited with ``code``, is not finished, or None: an exit code, or what it should have
    written and did not (``run.lacks``), so that a run without its checkpoint is never reported finished."""
    if code != 0:
        return f"exit {code}"
    return run.lacks() if run.lacks is not None else None


def last_step(log: Path) -> int:
    """The env step of the last "iteration i/n  step N ..." progress line a PPO script wrote to ``log``."""
    try:
        lines = Path(log).read_text().splitlines()
    except OSError:
        return 0
    for line in reversed(lines):
        if line.startswith("iteration ") and " step " in line:
            return int(line.split(" step ")[1].split()[0])
    return 0


def _train(argv: list[str], log: str, cwd: str) -> int:
    """One run, in a Ray worker: the command in a subprocess, output to ``log``; returns its exit code."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    Path(log).parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a" if "--resume" in argv else "w") as out:  # a resumed run's log goes on
        return subprocess.run([sys.executable, *argv[1:]], cwd=cwd, stdout=out, stderr=subprocess.STDOUT, env=env).returncode


def run_sweep(runs: list[Run], *, ray_address: str | None = None, num_cpus: int = 1, report_every: float = 30.0) -> list[str]:
    """Run ``runs`` as Ray tasks (``num_cpus=1`` each) on a local Ray with ``num_cpus`` CPUs, or on the cluster
    at ``ray_address``; print progress every ``report_every`` s. Returns the names of the runs that failed."""
    import ray

    from envs.cli import check_ray_address

    if not runs:
        return []
    check_ray_address(ray_address)  # an InputError now, not 35 s (ray://) or an endless wait (host:port) in ray.init
    started_here = not ray.is_initialized()
    if started_here:
        if ray_address:
            ray.init(address=ray_address, logging_level="ERROR", log_to_driver=False)
        else:
            ray.init(
                num_cpus=num_cpus,
                include_dashboard=False,
                logging_level="ERROR",
                log_to_driver=False,
                object_store_memory=100 * 1024**2,
            )  # tasks return an exit code: the store holds nothing
    cpus = int(ray.cluster_resources().get("CPU", num_cpus))
    where = f"the Ray cluster at {ray_address}" if ray_address else "a local Ray"
    total = sum(run.steps - run.resumed_at for run in runs)
    resumed = sum(run.resumed_at > 0 for run in runs)
    print(
        f"{len(runs)} runs to train ({total:,} steps{f', {resumed} of them resumed from a checkpoint' if resumed else ''}) "
        f"on {where} with {cpus} CPUs, one run per CPU; logs in {Path(runs[0].log).parent}/",
        flush=True,
    )
    task = ray.remote(num_cpus=1, max_retries=0)(_train)
    start, cwd = time.time(), os.getcwd()
    pending = {task.remote(run.argv, str(Path(run.log).absolute()), cwd): run for run in runs}
    failed, finished_steps, n_finished = [], 0, 0
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=len(pending), timeout=report_every)
            for ref in ready:
                run = pending.pop(ref)
                finished_steps += run.steps - run.resumed_at
                try:
                    problem = problem_of(run, ray.get(ref))
                except ray.exceptions.RayError as error:  # the worker or its node died
                    problem = f"{type(error).__name__}: {str(error).splitlines()[0]}"
                if problem:
                    failed.append(run.name)
                    print(f"FAILED {run.name} ({problem}); see {run.log}", flush=True)
                else:
                    n_finished += 1
                    print(f"finished {run.name}", flush=True)
            # a run has started once its log is (re)written during this sweep
            running = [run for run in pending.values() if _written_since(run.log, start)]
            done = finished_steps + sum(max(last_step(run.log) - run.resumed_at, 0) for run in running)
            elapsed = time.time() - start
            eta = (total - done) / (done / elapsed) if done else float("nan")
            print(
                f"progress {done:,}/{total:,} steps ({100 * done / max(total, 1):.1f}%): {n_finished} finished, "
                f"{len(failed)} failed, {len(running)} running, {len(pending) - len(running)} queued; "
                f"elapsed {elapsed / 60:.1f} min, ETA {eta / 60:.1f} min",
                flush=True,
            )
    finally:
        if started_here:
            ray.shutdown()
    return failed


def _written_since(path: Path, since: float) -> bool:
    try:
        return Path(path).stat().st_mtime >= since
    except OSError:
        return False
