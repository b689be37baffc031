"""Shared fixtures: a tiny corpus in a temporary workspace, and helpers to run the scripts as a user would."""

import importlib
import json
import os
import re
import subprocess
import sys
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from threading import Thread

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

# a tiny lander corpus: enough to exercise every code path, small enough for a few seconds of SBERT
TINY_LANDER = {
    "left": {
        "train": [
            "danger zone on the left",
            "keep right",
            "the left side is hot",
            "don't drift left",
            "hazard to port",
            "stay away from the left",
            "left side no good",
            "avoid the left",
        ],
        "test": ["LEFT IS DANGEROUS", "hug the right side, the left is bad", "lefft side hazard"],
    },
    "right": {
        "train": [
            "danger zone on the right",
            "keep left",
            "the right side is hot",
            "don't drift right",
            "hazard to starboard",
            "stay away from the right",
            "right side no good",
            "avoid the right",
        ],
        "test": ["RIGHT IS DANGEROUS", "hug the left side, the right is bad", "rihgt side hazard"],
    },
    "center": {
        "train": [
            "hazard right above the pad",
            "don't come straight down",
            "the middle is hot",
            "avoid the centre",
            "cloud over the pad",
            "go around the middle",
            "centre column is dangerous",
            "no straight descent",
        ],
        "test": ["DEAD CENTRE IS BAD", "swing wide, the pad is covered", "cneter hazard"],
    },
    "none": {
        "train": [
            "all clear",
            "no hazards today",
            "nothing to avoid",
            "clear skies",
            "land normally",
            "the zone is gone",
            "scanner shows nothing",
            "no danger anywhere",
        ],
        "test": ["NOTHING UP THERE TODAY!!", "nothing out there, come straight in", "cleer skies"],
    },
}


def tiny_corpus(domain="lander"):
    return {"domain": domain, "intents": json.loads(json.dumps(TINY_LANDER)), "provenance": {"method": "test fixture"}}


# SEEDS_FULL_CHECKS=1: the checks that run on a sample of the shipped files (agents, ...) run on every one of them
FULL_CHECKS = os.environ.get("SEEDS_FULL_CHECKS", "") not in ("", "0")


def sample_per(items, group, k, seed=0):
    """``k`` of ``items`` from each group (``group(item)``), the same ones on every run: a test's sample of the
    shipped files, in the order of ``items``."""
    import random

    groups = {}
    for item in items:
        groups.setdefault(group(item), []).append(item)
    chosen = {id(x) for members in groups.values() for x in random.Random(seed).sample(members, min(k, len(members)))}
    return [item for item in items if id(item) in chosen]


def run_script(*argv, cwd=REPO, check=True, env=None, timeout=600, subprocess_=False):
    """Run a repo script (``path.py ...`` or ``-m module ...``) as its command line would, and return a
    ``CompletedProcess`` (stdout and stderr as text). In this process by default (``run_in_process``): the same
    ``__main__``, argument parsing and exit code, without a new interpreter importing torch, SBERT and the envs
    again. ``subprocess_=True`` starts a fresh interpreter: the witness of the real command line."""
    run = run_in_subprocess if subprocess_ or argv[0] == "-c" else run_in_process  # -c: code that asks a fresh one
    proc = run([str(arg) for arg in argv], Path(cwd), env or {}, timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"{argv} exited {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}")
    return proc


def run_in_subprocess(argv, cwd, env, timeout):
    full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **env}
    return subprocess.run([sys.executable, *argv], cwd=cwd, env=full_env, capture_output=True, text=True, timeout=timeout)


# Python's own warning filters in a fresh interpreter (python -W default off): what a script's stderr shows
FRESH_INTERPRETER_FILTERS = [
    ("default", DeprecationWarning, "__main__"),
    ("ignore", DeprecationWarning, None),
    ("ignore", PendingDeprecationWarning, None),
    ("ignore", ImportWarning, None),
    ("ignore", ResourceWarning, None),
]


def run_in_process(argv, cwd, env, timeout=None):
    """``python argv...`` inside this interpreter: ``runpy`` runs the script as ``__main__`` with ``sys.argv``,
    the working directory and the environment set as for a subprocess, its stdout and stderr captured (warnings
    shown on stderr once per place, as a fresh interpreter does), an uncaught exception printed as a traceback
    with exit code 1, ``SystemExit`` giving the exit code. What a script changes in the process (environment,
    working directory, torch's thread count and determinism flag) is put back afterwards. ``timeout`` is not
    enforced here."""
    import runpy
    import traceback
    import warnings
    from contextlib import redirect_stderr, redirect_stdout
    from io import StringIO

    import torch

    saved_argv, saved_cwd, saved_env = sys.argv[:], os.getcwd(), dict(os.environ)
    saved_threads, saved_deterministic = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    out, err = StringIO(), StringIO()
    code = 0
    try:
        os.environ.update(env)
        if "OMP_NUM_THREADS" in env:  # what a fresh interpreter's torch would take from it
            torch.set_num_threads(int(env["OMP_NUM_THREADS"]))
        os.chdir(cwd)
        with redirect_stdout(out), redirect_stderr(err), warnings.catch_warnings():
            warnings.resetwarnings()
            for action, category, module in reversed(FRESH_INTERPRETER_FILTERS):
                warnings.filterwarnings(action, category=category, module=module or "")
            warnings.showwarning = lambda message, category, filename, lineno, file=None, line=None: err.write(
                warnings.formatwarning(message, category, filename, lineno, line)
            )
            try:
                if argv[0] == "-m":
                    sys.argv = [argv[1], *argv[2:]]
                    runpy.run_module(argv[1], run_name="__main__", alter_sys=True)
                else:
                    sys.argv = argv[:]
                    runpy.run_path(argv[0], run_name="__main__")
            except SystemExit as stop:
                if stop.code is None or isinstance(stop.code, int):
                    code = stop.code or 0
                else:
                    print(stop.code, file=sys.stderr)
                    code = 1
            except Exception:
                traceback.print_exc()
                code = 1
            sys.stdout.flush()
    finally:
        sys.argv = saved_argv
        os.chdir(saved_cwd)
        os.environ.clear()
        os.environ.update(saved_env)
        torch.set_num_threads(saved_threads)
        torch.use_deterministic_algorithms(saved_deterministic)
    return subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())


class FakeLLM:
    """A loopback OpenAI-compatible server replaying a script of (status, body, delay) answers (then 500); what
    it was asked is in ``requests``. Also a context manager that shuts it down."""

    def __init__(self, script):
        self.script, self.requests = list(script), []
        owner = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                owner.requests.append({"path": self.path, "auth": self.headers.get("Authorization"), "body": body})
                status, payload, delay = owner.script.pop(0) if owner.script else (500, "script exhausted", 0)
                time.sleep(delay)
                if isinstance(payload, list):  # a list of phrasings -> a chat-completions reply with it as content
                    payload = json.dumps({"choices": [{"message": {"role": "assistant", "content": json.dumps(payload)}}]})
                elif isinstance(payload, dict):
                    payload = json.dumps(payload)
                data = payload.encode()
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):  # the client timed out and left
                    pass

            def log_message(self, *args):
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/v1"
        Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self):
        self.server.shutdown()
        self.server.server_close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def chat(content):
    return {"choices": [{"message": {"role": "assistant", "content": content}}]}


def assert_one_line_error(proc, *words):
    """A script stopped on bad input as envs/cli.py says: exit code 2, one line ``error: ...`` on stderr (with each
    of ``words``), no traceback, no phrasing echoed at length."""
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    said = re.sub(r"\S*/pytest-of-[^/\s]+/pytest-\d+/", "<tmp>/", lines[0])  # pytest's own folders vary in length
    assert "Traceback" not in proc.stderr and len(said) < 500, proc.stderr
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


def pytest_configure(config):
    """Under pytest-xdist (``-n 2``: a worker per core), every worker and what it starts uses one thread."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        import torch

        os.environ["OMP_NUM_THREADS"] = os.environ["MKL_NUM_THREADS"] = "1"
        torch.set_num_threads(1)


def pytest_collection_modifyitems(config, items):
    """The tests of a module that share a module-scoped fixture (a tiny trained run, a table of fixture agents) go
    to one pytest-xdist worker (``--dist loadgroup``), so the fixture is made once; the others go to any worker.
    (The order stays the files': putting the longest first measured slower, 3 min 28 s and 4 min 11 s against
    2 min 58 s, as the scripts and sweeps then ran before the encoder tests had filled the latent cache.)"""
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        shared = info and any(
            defs[-1].scope == "module" for defs in info.name2fixturedefs.values() if defs and defs[-1].baseid
        )
        if shared:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))


def find_run(root, run_prefix, mode):
    """The latest run directory ``<root>/runs/<run_prefix>__<mode>__*`` written by a PPO script."""
    runs = sorted((Path(root) / "runs").glob(f"{run_prefix}__{mode}__*"))
    assert runs, f"no run directory for {mode}"
    return runs[-1]


@pytest.fixture(scope="session", autouse=True)
def latent_cache_dir(tmp_path_factory):
    """One fresh latent cache (envs.latent_cache) for the test run, shared by the scripts the tests start (they
    inherit the environment): what one test encodes, the next reads, and nothing is written into the repo."""
    from envs.latent_cache import CACHE_DIR_ENV

    previous = os.environ.get(CACHE_DIR_ENV)
    # one cache for every pytest-xdist worker of the run, in the folder above theirs: an SBERT encoding one worker
    # made, the other reads (entries are written atomically, so two workers writing the same one is harmless)
    base = tmp_path_factory.getbasetemp()
    shared = base.parent / "cache" if os.environ.get("PYTEST_XDIST_WORKER") else base / "cache"
    shared.mkdir(exist_ok=True)
    os.environ[CACHE_DIR_ENV] = str(shared)
    yield Path(os.environ[CACHE_DIR_ENV]) / "latents"
    if previous is None:
        del os.environ[CACHE_DIR_ENV]
    else:
        os.environ[CACHE_DIR_ENV] = previous


@pytest.fixture(scope="session")
def tiny_workspace(tmp_path_factory):
    """A workspace with the tiny lander corpus, its embeddings, and a tiny intent-aware VAE trained on them."""
    root = tmp_path_factory.mktemp("tiny")
    messages, embeddings = root / "messages", root / "embeddings"
    messages.mkdir()
    (messages / "lander.json").write_text(json.dumps(tiny_corpus()))
    run_script(
        REPO / "gen_messages.py",
        "--domain",
        "lander",
        "--messages-dir",
        messages,
        "--embeddings-dir",
        embeddings,
        "--no-check-sizes",
    )
    return {"root": root, "messages": messages, "embeddings": embeddings}


def train_tiny_vae(workspace, out, *extra):
    return run_script(
        REPO / "vae_train.py",
        "--domain",
        "lander",
        "--messages-dir",
        workspace["messages"],
        "--embeddings-dir",
        workspace["embeddings"],
        "--out",
        out,
        "--epochs",
        "30",
        "--log-every",
        "10",
        *extra,
        cwd=workspace["root"],
    )


@pytest.fixture(scope="session")
def tiny_vae(tiny_workspace):
    """A tiny plain VAE (seed 3) trained on the tiny corpus, and its training run: (checkpoint, process)."""
    out = tiny_workspace["root"] / "vae" / "a.pt"
    return out, train_tiny_vae(tiny_workspace, out, "--seed", "3")


@pytest.fixture(scope="session")
def session_encoder():
    """``session_encoder(checkpoint)``: one ``MessageEncoder`` per checkpoint for the whole session, so that
    in-process tests load its SBERT once and share what it has encoded."""
    from envs.encoder import MessageEncoder

    encoders = {}

    def get(checkpoint):
        if str(checkpoint) not in encoders:
            encoders[str(checkpoint)] = MessageEncoder(checkpoint)
        return encoders[str(checkpoint)]

    return get


def observation_size(script, mode, source):
    """The observation size the training loop gets in ``mode``: the script's own env, built here."""
    env = script.make_env(
        script.Args.env_id, comm_mode=mode, source=source, encoder=None, message_every=0,
        message_dim=script.Args.message_dim, env_kwargs={}, training=True,
    )()  # fmt: skip
    return int(np.prod(env.observation_space.shape))


def make_agent(domain, comm_mode, seed, path, global_step=0, **overrides):
    """A checkpoint exactly as a training run writes it, with untrained weights (the shipped plain VAE unless
    ``overrides`` say otherwise), saved as at ``global_step``."""
    import torch

    from envs.comm import MessageSource
    from envs.domains import CORPORA, DOMAINS

    script = importlib.import_module(f"ppo_comm_{domain}")
    source = MessageSource.from_corpus(domain, "train")
    env = script.make_env(DOMAINS[domain].env_id, comm_mode="none", source=source, encoder=None, message_every=0,
                          message_dim=0, env_kwargs={})()  # fmt: skip
    base_dim, n_actions = int(np.prod(env.observation_space.shape)), int(env.action_space.n)  # the env's own sizes
    env.close()
    message_dim = overrides.get("message_dim", DOMAINS[domain].latent_dim)
    obs_dim = base_dim + (len(DOMAINS[domain].intents) if comm_mode == "oracle" else message_dim)
    if overrides.get("speak_every"):  # the Overcooked cook that speaks: a second action head
        n_actions = [n_actions, len(CORPORA["overcooked_cook"].intents)]
    torch.manual_seed(seed)
    agent = script.Agent(obs_dim, n_actions)
    optimizer = torch.optim.Adam(agent.parameters())
    plain = str(REPO / "data" / "vae" / f"{domain}_plain.pt")
    args = script.Args(comm_mode=comm_mode, seed=seed, **{"vae_checkpoint": plain, **overrides})
    script.SCRIPT.save_agent(path, agent, optimizer, args, 1, global_step, obs_dim, n_actions)
