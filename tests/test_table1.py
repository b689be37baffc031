"""table1.py on a tiny fixture of agents (random weights, saved by the scripts' own save_agent)."""

import json

import numpy as np
import pytest
import torch
from conftest import REPO, run_script

PLAIN = {"lander": str(REPO / "data" / "vae" / "lander_plain.pt"), "merge": str(REPO / "data" / "vae" / "merge_plain.pt")}


def make_agent(domain, comm_mode, seed, path, **overrides):
    """A checkpoint exactly as a training run writes it, with untrained weights."""
    import importlib

    script = importlib.import_module(f"ppo_comm_{domain}")
    base_dim = {"lander": 8, "merge": 25}[domain]
    message_dim = overrides.get("message_dim", {"lander": 2, "merge": 32}[domain])
    obs_dim = base_dim + ({"lander": 4, "merge": 2}[domain] if comm_mode == "oracle" else message_dim)
    torch.manual_seed(seed)
    agent = script.Agent(obs_dim, 4 if domain == "lander" else 5)
    optimizer = torch.optim.Adam(agent.parameters())
    args = script.Args(comm_mode=comm_mode, seed=seed, **{"vae_checkpoint": PLAIN[domain], **overrides})
    script.save_agent(path, agent, optimizer, args, 1, 0, obs_dim, 4 if domain == "lander" else 5)


@pytest.fixture(scope="module")
def fixture_agents(tmp_path_factory):
    root = tmp_path_factory.mktemp("agents")
    for domain in ("lander", "merge"):
        (root / domain).mkdir()
        for condition, mode in (("none", "none"), ("comm_plain", "comm"), ("oracle", "oracle")):
            for seed in (1, 2):
                make_agent(domain, mode, seed, root / domain / f"{condition}_seed{seed}.pt")
    return root


def test_table1_on_fixture_agents(fixture_agents, tmp_path):
    out = tmp_path / "results"
    proc = run_script(REPO / "table1.py", "--agents-dir", fixture_agents, "--episodes", "4", "--out-dir", out,
                      "--no-plots")
    result = json.loads((out / "table1.json").read_text())
    assert "# Table 1" in proc.stdout and (out / "table1.md").read_text().startswith("# Table 1")
    for domain in ("lander", "merge"):
        rows = result["domains"][domain]["rows"]
        assert set(rows) == {"none", "comm_plain", "oracle"}
        assert f"{domain}/comm" in result["missing"]
        for condition in rows:
            evals = [json.loads((out / "evals" / f"{domain}_{condition}_seed{s}.json").read_text()) for s in (1, 2)]
            returns = [e["return"] for r in evals for e in r["episodes"]]
            assert all(r["eval_messages"] == "corpus:test" for r in evals)
            assert rows[condition]["seeds"] == 2 and rows[condition]["episodes"] == 8
            assert rows[condition]["mean"] == pytest.approx(np.mean(returns))
            assert rows[condition]["se"] == pytest.approx(np.std(returns, ddof=1) / np.sqrt(8))
        from envs.evaluation import compare

        none = [e["return"] for s in (1, 2) for e in json.loads(
            (out / "evals" / f"{domain}_none_seed{s}.json").read_text())["episodes"]]
        plain = [e["return"] for s in (1, 2) for e in json.loads(
            (out / "evals" / f"{domain}_comm_plain_seed{s}.json").read_text())["episodes"]]
        assert rows["comm_plain"]["vs_none"]["p_value"] == pytest.approx(compare(plain, none)["p_value"])
        assert result["domains"][domain]["paper"]["cohens_d"] in (0.466, 0.312)
    assert "Paper: w/ comm -3.36" in (out / "table1.md").read_text()


def test_my_messages_and_bad_input(fixture_agents, tmp_path):
    mine = tmp_path / "mine.json"
    mine.write_text(json.dumps({"left": ["car from the left"], "right": ["car from the right"]}))
    out = tmp_path / "results"
    run_script(REPO / "table1.py", "--agents-dir", fixture_agents, "--domains", "merge", "--conditions",
               "comm_plain", "--messages", mine, "--episodes", "2", "--out-dir", out, "--no-plots")
    evals = json.loads((out / "evals" / "merge_comm_plain_seed1.json").read_text())
    assert {e["message"] for e in evals["episodes"]} == {"car from the left", "car from the right"}
    proc = run_script(REPO / "table1.py", "--agents-dir", tmp_path / "nothing", "--out-dir", out, check=False)
    assert proc.returncode != 0 and "no agents found" in proc.stderr
    proc = run_script(REPO / "table1.py", "--domains", "atari", check=False)
    assert proc.returncode != 0 and "unknown" in proc.stderr


def test_print_commands_skips_finished_runs(tmp_path):
    run = tmp_path / "runs" / "SideMerge-v0__table1_none__none__1__100"
    run.mkdir(parents=True)
    (run / "eval.json").write_text(json.dumps({"args": {"exp_name": "table1_none", "comm_mode": "none", "seed": 1,
                                                        "vae_checkpoint": "merge"}, "episodes": []}))
    proc = run_script(REPO / "table1.py", "--print-commands", "--runs-dir", tmp_path / "runs", "--seeds", "2",
                      "--domains", "merge", "--agents-dir", tmp_path / "no_agents")
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 4 * 2 - 1, lines
    assert not any("--comm-mode none" in line and "--seed 1 " in line for line in lines)
    assert any("--vae-checkpoint merge_plain" in line for line in lines)
    assert all("--total-timesteps 200000" in line for line in lines)
    # seeds with a shipped agent are finished too
    agents = tmp_path / "agents" / "merge"
    agents.mkdir(parents=True)
    for name in ("none_seed2", "comm_seed1", "comm_plain_z8_seed2"):  # the last is another condition's
        (agents / f"{name}.pt").write_bytes(b"")
    proc = run_script(REPO / "table1.py", "--print-commands", "--runs-dir", tmp_path / "runs", "--seeds", "2",
                      "--domains", "merge", "--agents-dir", agents.parent)
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 4 * 2 - 3, lines
    assert not any("--comm-mode none" in line for line in lines)
    assert sum("--vae-checkpoint merge_plain " in line for line in lines) == 2


def test_shipped_agents_reproduce_their_evaluation(tmp_path):
    # `python table1.py` on a fresh clone: every shipped agent loads, and its first evaluation episodes give
    # the returns recorded at the end of its training (same seeds, greedy policy, unseen wording)
    shipped = sorted((REPO / "data" / "agents").glob("*/*_seed*.pt"))
    assert shipped, "no agents in data/agents (python table1.py --ship)"
    conditions = sorted({path.stem.rsplit("_seed", 1)[0] for path in shipped})  # Table 1's and robustness.py's
    run_script(REPO / "table1.py", "--episodes", "2", "--out-dir", tmp_path, "--no-plots", "--conditions", *conditions)
    result = json.loads((tmp_path / "table1.json").read_text())
    table1_rows = ("none", "comm_plain", "comm", "oracle")
    assert not [m for m in result["missing"] if m.split("/")[-1] in table1_rows], result["missing"]
    for path in shipped:
        domain = path.parent.name
        saved = torch.load(path, weights_only=True)
        assert "optimizer" not in saved and len(saved["commit"]) == 40 and saved["domain"] == domain
        assert saved["args"]["total_timesteps"] == {"lander": 5_000_000, "merge": 200_000}[domain]
        curve = json.loads(path.with_name(path.stem + "_curve.json").read_text())
        assert len(curve["steps"]) == len(curve["episodic_return"]) > 10
        recorded = json.loads(path.with_name(path.stem + "_eval.json").read_text())["episodes"][:2]
        again = json.loads((tmp_path / "evals" / f"{domain}_{path.stem}.json").read_text())["episodes"]
        assert [e["return"] for e in again] == pytest.approx([e["return"] for e in recorded], rel=1e-5), path.name
