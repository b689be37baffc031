"""Shared fixtures: a tiny corpus in a temporary workspace, and helpers to run the scripts as a user would."""

import importlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path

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


def run_script(*argv, cwd=REPO, check=True, env=None, timeout=600):
    """Run a repo script with this interpreter; returns the CompletedProcess (stdout+stderr as text)."""
    full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
    proc = subprocess.run(
        [sys.executable, *map(str, argv)], cwd=cwd, env=full_env, capture_output=True, text=True, timeout=timeout
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"{argv} exited {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}")
    return proc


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


def find_run(root, run_prefix, mode):
    """The latest run directory ``<root>/runs/<run_prefix>__<mode>__*`` written by a PPO script."""
    runs = sorted((Path(root) / "runs").glob(f"{run_prefix}__{mode}__*"))
    assert runs, f"no run directory for {mode}"
    return runs[-1]


@pytest.fixture(scope="session", autouse=True)
def latent_cache_dir(tmp_path_factory):
    """One fresh latent cache (envs.latent_cache) for the session, shared by the scripts the tests start (they
    inherit the environment): what one test encodes, the next reads, and nothing is written into the repo."""
    from envs.latent_cache import CACHE_DIR_ENV

    previous = os.environ.get(CACHE_DIR_ENV)
    os.environ[CACHE_DIR_ENV] = str(tmp_path_factory.mktemp("cache"))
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


PLAIN = {domain: str(REPO / "data" / "vae" / f"{domain}_plain.pt") for domain in ("lander", "merge", "overcooked")}


def make_agent(domain, comm_mode, seed, path, **overrides):
    """A checkpoint exactly as a training run writes it, with untrained weights (the shipped plain VAE unless
    ``overrides`` say otherwise)."""
    import torch

    from envs.messages import INTENTS

    script = importlib.import_module(f"ppo_comm_{domain}")
    base_dim = {"lander": 8, "merge": 25, "overcooked": 29}[domain]
    message_dim = overrides.get("message_dim", {"lander": 2, "merge": 32, "overcooked": 8}[domain])
    obs_dim = base_dim + (len(INTENTS[domain]) if comm_mode == "oracle" else message_dim)
    n_actions = {"lander": 4, "merge": 5, "overcooked": 6}[domain]
    if overrides.get("speak_every"):  # the Overcooked cook that speaks: a second action head
        n_actions = [n_actions, len(INTENTS["overcooked_cook"])]
    torch.manual_seed(seed)
    agent = script.Agent(obs_dim, n_actions)
    optimizer = torch.optim.Adam(agent.parameters())
    args = script.Args(comm_mode=comm_mode, seed=seed, **{"vae_checkpoint": PLAIN[domain], **overrides})
    script.save_agent(path, agent, optimizer, args, 1, 0, obs_dim, n_actions)
