"""table1.py on a tiny fixture of agents (random weights, saved by the scripts' own save_agent)."""

import argparse
import dataclasses
import importlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import FULL_CHECKS, REPO, make_agent, run_script, sample_per

from envs import experiments, training
from envs.comm import MessageSource
from envs.domains import DOMAINS
from envs.messages import INTENTS


@pytest.fixture(scope="module")
def fixture_agents(tmp_path_factory):
    root = tmp_path_factory.mktemp("agents")
    for domain in ("lander", "merge"):
        (root / domain).mkdir()
        for condition, mode in (("none", "none"), ("comm_plain", "comm"), ("oracle", "oracle")):
            for seed in (1, 2):
                make_agent(domain, mode, seed, root / domain / f"{condition}_seed{seed}.pt")
    # the lander's second preset: one seed of two conditions, trained (here: saved) with its hyperparameters
    (root / "lander" / "rlzoo").mkdir()
    for condition, mode in (("none", "none"), ("oracle", "oracle")):
        make_agent(
            "lander",
            mode,
            1,
            root / "lander" / "rlzoo" / f"{condition}_seed1.pt",
            **experiments.hyperparameters("rlzoo", "lander"),
            total_timesteps=3_000_000,
        )
    return root


@pytest.fixture(scope="module")
def fixture_table(fixture_agents, tmp_path_factory):
    """``python table1.py`` (greedy and sampled actions) on the fixture agents: (its process, its out dir)."""
    out = tmp_path_factory.mktemp("table1") / "results"
    proc = run_script(REPO / "table1.py", "--agents-dir", fixture_agents, "--episodes", "4", "--out-dir", out, "--no-plots")
    return proc, out


def test_table1_on_fixture_agents(fixture_table):
    proc, out = fixture_table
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

        none = [
            e["return"]
            for s in (1, 2)
            for e in json.loads((out / "evals" / f"{domain}_none_seed{s}.json").read_text())["episodes"]
        ]
        plain = [
            e["return"]
            for s in (1, 2)
            for e in json.loads((out / "evals" / f"{domain}_comm_plain_seed{s}.json").read_text())["episodes"]
        ]
        assert rows["comm_plain"]["vs_none"]["p_value"] == pytest.approx(compare(plain, none)["p_value"])
        assert result["domains"][domain]["paper"]["cohens_d"] == {"lander": 0.466, "merge": 0.312}[domain]
    assert "Paper: w/ comm -3.36" in (out / "table1.md").read_text()


def episodes_of(out, domain, condition, setting=""):
    return [
        json.loads((out / "evals" / f"{domain}_{condition}_seed{s}{setting}.json").read_text())["episodes"] for s in (1, 2)
    ]


def test_table1_new_columns_on_fixture_agents(fixture_table):
    from envs.comm import MessageSource
    from envs.evaluation import compare, returns_by_intent
    from envs.partners import derangement
    from envs.rl_statistics import iqm, probability_of_improvement

    _, out = fixture_table
    result = json.loads((out / "table1.json").read_text())
    text = (out / "table1.md").read_text()
    assert result["headline_actions"] == "greedy" and result["eval_actions"] == ["greedy", "sampled"]
    for domain, fact in (("lander", "steps_in_zone"), ("merge", "crashed")):
        block = result["domains"][domain]
        wrong_intent = derangement(INTENTS[domain])
        test = MessageSource.from_corpus(domain, "test")
        for rows, mode in ((block["rows"], ""), (block["rows_sampled"], "_sampled")):
            none = episodes_of(out, domain, "none", mode)
            for condition, row in rows.items():
                true = episodes_of(out, domain, condition, mode)
                returns = [e["return"] for seed in true for e in seed]
                assert row["mean"] == pytest.approx(np.mean(returns))
                assert row["iqm"]["value"] == pytest.approx(iqm(returns))
                low, high = row["iqm"]["ci"]
                assert min(returns) <= low <= high <= max(returns)
                if condition == "none":
                    assert "wrong_message" not in row and "vs_none" not in row
                    continue
                improvement = row["vs_none"]["probability_of_improvement"]
                assert improvement["value"] == pytest.approx(
                    probability_of_improvement(returns_by_intent(true), returns_by_intent(none))
                )
                assert 0 <= improvement["ci"][0] <= improvement["ci"][1] <= 1
                # the wrong message: the same episodes, every one of them with a phrasing of the deranged intent
                wrong = episodes_of(out, domain, condition, f"{mode or '_greedy'}_wrong")
                for seed_true, seed_wrong in zip(true, wrong):
                    assert [(e["seed"], e["intent"]) for e in seed_wrong] == [(e["seed"], e["intent"]) for e in seed_true]
                    assert all(e["message"] in test.phrasings[wrong_intent[e["intent"]]] for e in seed_wrong)
                wrong_returns = [e["return"] for seed in wrong for e in seed]
                assert row["wrong_message"]["seeds"] == 2 and row["wrong_message"]["episodes"] == 8
                assert row["wrong_message"]["mean"] == pytest.approx(np.mean(wrong_returns))
                has_fact = [e for seed in wrong for e in seed if domain != "lander" or e["intent"] != "none"]
                assert row["wrong_message"][fact] == pytest.approx(np.mean([e[fact] for e in has_fact]))
                assert row["true_vs_wrong"]["mean_difference"] == pytest.approx(np.mean(returns) - np.mean(wrong_returns))
                expected = compare(returns, wrong_returns)["p_value"]
                assert row["true_vs_wrong"]["p_value"] == pytest.approx(expected, nan_ok=True)
        sampled = [json.loads((out / "evals" / f"{domain}_oracle_seed{s}_sampled.json").read_text()) for s in (1, 2)]
        assert all(r["args"]["eval_actions"] == "sampled" for r in sampled)
        greedy = episodes_of(out, domain, "oracle")
        assert [e["return"] for seed in greedy for e in seed] != [e["return"] for r in sampled for e in r["episodes"]]
        title = f"{domain}, the paper's PPO settings (CleanRL's defaults)"
        assert f"## {title}" in text and f"### {title}, sampled actions" in text and f"| wrong msg: {fact} |" in text
    assert "| w/o comm (`none`) |" in text and "| n/a |" in text and "IQM [95% CI]" in text
    assert "lander left -> right -> center -> none -> left; merge left <-> right" in text


def test_by_intent_rows_are_the_episodes_of_each_intent(fixture_table):
    _, out = fixture_table
    result = json.loads((out / "table1.json").read_text())
    text = (out / "table1.md").read_text()
    for domain, facts in (("lander", ("entered_zone", "landed")), ("merge", ("crashed",))):
        rows = result["domains"][domain]["rows"]
        for condition, row in rows.items():
            for name, setting in (("true", ""), ("wrong", "_greedy_wrong")):
                if name == "wrong" and condition == "none":
                    assert "wrong_message" not in row
                    continue
                per = (row if name == "true" else row["wrong_message"])["by_intent"]
                episodes = [e for seed in episodes_of(out, domain, condition, setting) for e in seed]
                assert set(per) == {e["intent"] for e in episodes}
                for intent, figures in per.items():
                    mine = [e for e in episodes if e["intent"] == intent]
                    assert figures["episodes"] == len(mine)
                    assert figures["mean"] == pytest.approx(np.mean([e["return"] for e in mine]))
                    for fact in facts:  # the lander's zone-free episodes have no zone to enter
                        if domain == "lander" and intent == "none" and fact == "entered_zone":
                            assert fact not in figures
                        else:
                            assert figures[fact] == pytest.approx(np.mean([e[fact] for e in mine]))
        intents = INTENTS[domain]
        assert f"| condition | message | {' | '.join(intents)} |" in text
    lander = result["domains"]["lander"]["rows"]["comm_plain"]["by_intent"]["left"]
    label = "w/ comm, plain VAE (the paper's method)"
    assert f"| {label} | true | {lander['mean']:.1f} (entered {lander['entered_zone']:.2f}" in text
    assert "By the episode's true zone (greedy actions; wrong: the partner names the next zone of left -> right" in text


def test_my_messages_and_bad_input(fixture_agents, tmp_path):
    mine = tmp_path / "mine.json"
    mine.write_text(json.dumps({"left": ["car from the left"], "right": ["car from the right"]}))
    out = tmp_path / "results"
    run_script(
        REPO / "table1.py",
        "--agents-dir",
        fixture_agents,
        "--domains",
        "merge",
        "--conditions",
        "comm_plain",
        "--messages",
        mine,
        "--episodes",
        "2",
        "--out-dir",
        out,
        "--no-plots",
        "--eval-actions",
        "greedy",
    )
    evals = json.loads((out / "evals" / "merge_comm_plain_seed1.json").read_text())
    assert {e["message"] for e in evals["episodes"]} == {"car from the left", "car from the right"}
    wrong = json.loads((out / "evals" / "merge_comm_plain_seed1_greedy_wrong.json").read_text())
    assert [e["message"] for e in wrong["episodes"]] == ["car from the right", "car from the left"]
    assert "rows_sampled" not in json.loads((out / "table1.json").read_text())["domains"]["merge"]
    assert not list((out / "evals").glob("*sampled*"))
    proc = run_script(REPO / "table1.py", "--eval-actions", "greedy", "greedy", "--out-dir", out, check=False)
    assert proc.returncode != 0 and "each once" in proc.stderr
    proc = run_script(REPO / "table1.py", "--agents-dir", tmp_path / "nothing", "--out-dir", out, check=False)
    assert proc.returncode != 0 and "no agents found" in proc.stderr


def test_from_runs_reuses_the_recorded_evaluation(tmp_path):
    # a finished run whose end-of-training evaluation sampled its actions (the scripts' --eval-actions)
    run = tmp_path / "runs" / "SideMerge-v0__table1_oracle__oracle__1__100"
    run.mkdir(parents=True)
    make_agent("merge", "oracle", 1, run / "agent.pt", exp_name="table1_oracle")
    run_script(
        REPO / "ppo_comm_merge.py",
        "--eval-only",
        "--checkpoint",
        run / "agent.pt",
        "--eval-episodes",
        "3",
        "--eval-actions",
        "sampled",
        "--exp-name",
        "table1_oracle",
        "--eval-dir",
        run,
    )  # records its own Args
    (run / f"{run.name}__test.json").rename(run / "eval.json")
    recorded = json.loads((run / "eval.json").read_text())
    assert recorded["args"]["eval_actions"] == "sampled"
    out = tmp_path / "results"
    run_script(
        REPO / "table1.py",
        "--from-runs",
        "--runs-dir",
        tmp_path / "runs",
        "--domains",
        "merge",
        "--conditions",
        "oracle",
        "--episodes",
        "5",
        "--out-dir",
        out,
        "--no-plots",
    )
    rows = json.loads((out / "table1.json").read_text())["domains"]["merge"]
    assert rows["rows_sampled"]["oracle"]["mean"] == pytest.approx(np.mean([e["return"] for e in recorded["episodes"]]))
    assert not (out / "evals" / "merge_oracle_seed1_sampled.json").exists(), "the recorded evaluation is reused"
    greedy = json.loads((out / "evals" / "merge_oracle_seed1.json").read_text())
    wrong = json.loads((out / "evals" / "merge_oracle_seed1_sampled_wrong.json").read_text())
    assert greedy["args"]["eval_actions"] == "greedy" and wrong["args"]["eval_actions"] == "sampled"
    # the other settings are the recorded episodes: as many, the same seeds, not --episodes
    assert (
        [e["seed"] for e in greedy["episodes"]]
        == [e["seed"] for e in wrong["episodes"]]
        == [e["seed"] for e in recorded["episodes"]]
    )
    assert rows["rows"]["oracle"]["episodes"] == rows["rows"]["oracle"]["wrong_message"]["episodes"] == 3


def test_print_commands_skips_finished_runs(tmp_path):
    run = tmp_path / "runs" / "SideMerge-v0__table1_none__none__1__100"
    run.mkdir(parents=True)
    (run / "eval.json").write_text(
        json.dumps(
            {
                "args": {"exp_name": "table1_none", "comm_mode": "none", "seed": 1, "vae_checkpoint": "merge"}
                | {"total_timesteps": 200_000},
                "episodes": [],
            }
        )
    )
    (run / "agent.pt").write_bytes(b"")  # a finished run has its checkpoint (table1.finished_runs)
    proc = run_script(
        REPO / "table1.py",
        "--print-commands",
        "--runs-dir",
        tmp_path / "runs",
        "--seeds",
        "2",
        "--domains",
        "merge",
        "--presets",
        "paper",
        "--agents-dir",
        tmp_path / "no_agents",
    )
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 4 * 2 - 1, lines
    assert not any("--comm-mode none" in line and "--seed 1 " in line for line in lines)
    assert any("--vae-checkpoint merge_plain" in line for line in lines)
    assert all("--total-timesteps 200000" in line for line in lines)
    # seeds with a shipped agent are finished too
    agents = tmp_path / "agents" / "merge"
    agents.mkdir(parents=True)
    for condition, seed in (("none", 2), ("comm", 1)):  # trained for the block's budget, the script's default
        make_agent("merge", condition, seed, agents / f"{condition}_seed{seed}.pt")
    (agents / "comm_plain_z8_seed2.pt").write_bytes(b"")  # another condition's: not read
    proc = run_script(
        REPO / "table1.py",
        "--print-commands",
        "--runs-dir",
        tmp_path / "runs",
        "--seeds",
        "2",
        "--domains",
        "merge",
        "--presets",
        "paper",
        "--agents-dir",
        agents.parent,
    )
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 4 * 2 - 3, lines
    assert not any("--comm-mode none" in line for line in lines)
    assert sum("--vae-checkpoint merge_plain " in line for line in lines) == 2


def test_shipped_files_come_in_seed_order_past_nine(tmp_path):
    # Table 1's per-seed column lists the seeds in this order: seed10 after seed9, not after seed1
    folder = tmp_path / "merge" / "tuned"
    folder.mkdir(parents=True)
    names = ["comm_seed2.pt", "none_seed10.pt", "none_seed1.pt", "none_seed9.pt", "comm_seed11.pt", "none_seed2.pt"]
    for name in names:
        (folder / name).write_bytes(b"")
    args = argparse.Namespace(agents_dir=str(tmp_path))
    assert [p.name for p in experiments.shipped_files(args, "merge", "tuned", "none")] == [
        "none_seed1.pt",
        "none_seed2.pt",
        "none_seed9.pt",
        "none_seed10.pt",
    ]
    assert [p.name for p in experiments.shipped_files(args, "merge", "tuned")][:2] == ["comm_seed2.pt", "comm_seed11.pt"]
    assert [experiments.seed_of(folder / n) for n in ("none_seed10.pt", "none_seed10_eval.json", "none_seedX.pt")] == [
        10,
        10,
        None,
    ]


def test_shipped_agents_reproduce_their_evaluation(tmp_path):
    # `python table1.py` on a fresh clone: every shipped agent is what its block says (commit, preset, budget,
    # learning curve), every row of Table 1 has agents, and a sample of them (2 per domain; every agent with
    # SEEDS_FULL_CHECKS=1) loads and gives in its first evaluation episodes the returns recorded at the end of
    # its training (same seeds, greedy policy, unseen wording). Their bytes: python -m envs.manifest --check
    import shutil

    import table1

    agents = REPO / "data" / "agents"
    shipped = sorted(p for p in agents.rglob("*_seed*.pt") if p.relative_to(agents).parts[0] in DOMAINS)
    assert shipped, "no agents in data/agents (python table1.py --ship)"
    defaults = table1.Args()
    for block, domain, preset in experiments.sections(defaults):  # every row of every block (a preset's own rows too)
        rows = experiments.block_conditions(defaults, domain, preset)
        found = {block: {c: True for c in rows if experiments.shipped_files(defaults, domain, preset, c)}}
        assert not experiments.missing_agents(found, [(block, domain)], rows), found
    for path in shipped:
        domain, *preset = path.relative_to(agents).parts[:-1]  # <domain>/ (paper) or <domain>/<preset>/
        preset = preset[0] if preset else "paper"
        saved = torch.load(path, weights_only=True)
        assert "optimizer" not in saved and len(saved["commit"]) == 40 and saved["domain"] == domain
        script = importlib.import_module(f"ppo_comm_{domain}")
        design = {key: script.SCRIPT.saved_args(saved)[key] for key in script.ENV_ARGS}
        if design == {key: getattr(script.Args(), key) for key in script.ENV_ARGS}:  # of the env's current design:
            assert saved["args"]["total_timesteps"] == experiments.PRESETS[preset]["total_timesteps"][domain]
        assert experiments.preset_of(saved["args"]) == preset, path
        curve = json.loads(path.with_name(path.stem + "_curve.json").read_text())
        assert len(curve["steps"]) == len(curve["episodic_return"]) > 10

    evaluated = shipped if FULL_CHECKS else sample_per(shipped, lambda p: p.relative_to(agents).parts[0], 2)
    copies = tmp_path / "data" / "agents"  # the sample with the manifest, as in the repository
    for path in evaluated:
        for part in (path, path.with_name(path.stem + "_eval.json")):
            (copies / part.relative_to(agents)).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(part, copies / part.relative_to(agents))
    shutil.copy(REPO / "data" / "MANIFEST.json", tmp_path / "data" / "MANIFEST.json")
    parts = [path.relative_to(agents).parts for path in evaluated]
    presets = sorted({p[1] if len(p) == 3 else "paper" for p in parts})
    conditions = sorted({p[-1].rsplit("_seed", 1)[0] for p in parts})
    run_script(
        REPO / "table1.py",
        *("--agents-dir", copies, "--episodes", "2", "--out-dir", tmp_path / "out", "--no-plots", "--eval-actions", "greedy"),
        *("--domains", *sorted({p[0] for p in parts}), "--presets", *presets, "--conditions", *conditions),
    )
    for path in evaluated:
        domain, *preset = path.relative_to(agents).parts[:-1]
        recorded = json.loads(path.with_name(path.stem + "_eval.json").read_text())["episodes"][:2]
        section = domain if not preset else f"{domain}_{preset[0]}"
        again = json.loads((tmp_path / "out" / "evals" / f"{section}_{path.stem}.json").read_text())["episodes"]
        assert [e["return"] for e in again] == pytest.approx([e["return"] for e in recorded], rel=1e-5), path.name


def test_a_preset_adds_its_own_rows_only_to_the_default_table():
    import table1

    defaults = table1.Args()
    assert experiments.block_conditions(defaults, "lander", "tuned") == (
        "none",
        "comm_plain",
        "comm_plain_z32",
        "comm",
        "oracle",
    )
    # Overcooked: the cook that speaks in both blocks; the paper-settings block was trained without comm_plain
    assert experiments.block_conditions(defaults, "overcooked", "tuned") == ("none", "comm_plain", "comm", "two_way", "oracle")
    assert experiments.block_conditions(defaults, "overcooked", "paper") == ("none", "comm", "two_way", "oracle")
    for domain, preset in (("lander", "rlzoo"), ("lander", "paper"), ("merge", "tuned"), ("merge", "paper")):
        assert experiments.block_conditions(defaults, domain, preset) == experiments.DEFAULT_CONDITIONS
    chosen = dataclasses.replace(defaults, conditions=("none", "comm"))  # asked for: exactly those, in every block
    assert experiments.block_conditions(chosen, "lander", "tuned") == ("none", "comm")


def test_presets_are_sections_of_their_own(fixture_table):
    _, out = fixture_table
    result = json.loads((out / "table1.json").read_text())
    text = (out / "table1.md").read_text()
    block = result["domains"]["lander_rlzoo"]
    assert (block["domain"], block["preset"], set(block["rows"])) == ("lander", "rlzoo", {"none", "oracle"})
    assert block["rows"]["none"]["total_timesteps"] == [3_000_000]
    assert result["domains"]["lander"]["rows"]["none"]["total_timesteps"] == [5_000_000]
    evaluated = json.loads((out / "evals" / "lander_rlzoo_none_seed1.json").read_text())
    assert evaluated["args"]["num_envs"] == 16 and evaluated["args"]["gamma"] == 0.999
    assert "## lander, RL Zoo's tuned LunarLander PPO" in text
    assert "lander_rlzoo/comm" in result["missing"]
    # entered_zone counts the episodes that have a zone; gap closed is measured from none towards the oracle
    rows = result["domains"]["lander"]["rows"]
    zone_episodes = [e for seed in episodes_of(out, "lander", "oracle") for e in seed if e["intent"] != "none"]
    for fact in ("entered_zone", "steps_in_zone"):
        assert rows["oracle"][fact] == pytest.approx(np.mean([e[fact] for e in zone_episodes]))
    rows = result["domains"]["merge"]["rows"]
    gap = rows["oracle"]["mean"] - rows["none"]["mean"]
    expected = (rows["comm_plain"]["mean"] - rows["none"]["mean"]) / gap if gap > 0 else None
    assert rows["comm_plain"]["gap_closed"] == (pytest.approx(expected) if expected is not None else None)


def test_scripted_references_are_the_shipped_analyses(fixture_table):
    _, out = fixture_table
    result = json.loads((out / "table1.json").read_text())
    lander = json.loads((REPO / "results" / "scripted_lander.json").read_text())
    # the fixture agents' design: the default, in which entering the zone costs 100 and ends the episode
    row = next(r for r in lander["rows"] if (r["penalty"], r.get("ends_episode")) == (100.0, True))
    ref = result["domains"]["lander"]["scripted"]
    assert (ref["best_blind"]["mean"], ref["informed"]["mean"]) == (row["blind"], row["informed"])
    assert ref["informed"]["mean"] - ref["best_blind"]["mean"] >= 60  # the redesign: the message is worth acting on
    merge = json.loads((REPO / "results" / "scripted_merge.json").read_text())
    ref = result["domains"]["merge"]["scripted"]
    assert ref["informed"]["mean"] == merge["strategies"]["opposite lane (knows the side)"]["mean_return"]
    assert ref["best_blind"]["mean"] == max(
        merge["strategies"][name]["mean_return"] for name in ("always lane 1", "always lane 3", "middle lane", "start lane")
    )
    assert len(ref["commit"]) >= 40
    assert "Scripted, no learning at zone_penalty 100, ending the episode" in (out / "table1.md").read_text()


def test_rlzoo_commands_parse_back_to_the_preset(tmp_path):
    import tyro

    import ppo_comm_lander
    import table1

    args = table1.Args(
        domains=("lander", "merge"),
        presets=("rlzoo",),
        seeds=2,
        runs_dir=str(tmp_path),
        agents_dir=str(tmp_path / "no_agents"),
    )
    todo = training.training_commands(args)  # merge has no rlzoo budget: lander only, seed by seed
    assert [(c, s) for _, _, c, s, _, _ in todo] == [(c, s) for s in (1, 2) for c in args.conditions]
    for name, domain, _, _, steps, argv in todo:
        assert (name, domain, steps) == ("lander_rlzoo", "lander", 6_000_000)
        run_args = tyro.cli(ppo_comm_lander.Args, args=argv[2:])
        assert experiments.preset_of(vars(run_args)) == "rlzoo"
        assert run_args.num_envs * run_args.num_steps // run_args.num_minibatches == 64  # RL Zoo's batch_size
    assert experiments.preset_of(vars(ppo_comm_lander.Args())) == "paper"
    assert experiments.preset_of(vars(ppo_comm_lander.Args(gamma=0.999))) == "other"
    rlzoo_wider = {**experiments.hyperparameters("rlzoo", "lander"), "hidden_width": 128}  # none of the presets
    assert experiments.preset_of(vars(ppo_comm_lander.Args(**rlzoo_wider))) == "other"
    assert experiments.preset_of(vars(ppo_comm_lander.Args(target_kl=0.01))) == "other"  # a setting no preset sets


def test_a_tuned_preset_trains_each_domain_with_its_own_settings(tmp_path):
    import tyro

    import ppo_comm_merge
    import table1

    args = table1.Args(
        domains=("lander", "merge", "overcooked", "doors"),
        presets=("tuned",),
        seeds=1,
        runs_dir=str(tmp_path),
        agents_dir=str(tmp_path / "x"),
    )
    todo = training.training_commands(args)
    tuned = experiments.PRESETS["tuned"]
    assert {domain for _, domain, *_ in todo} == set(tuned["total_timesteps"])  # a domain without a search: no block
    for name, domain, _, _, steps, argv in todo:
        assert (name, steps) == (f"{domain}_tuned", tuned["total_timesteps"][domain])
        assert Path(tuned["search"][domain]).name == "best.json" and (REPO / tuned["search"][domain]).exists()
        run_args = vars(tyro.cli(importlib.import_module(f"ppo_comm_{domain}").Args, args=argv[2:]))
        settings = experiments.hyperparameters("tuned", domain)
        assert {k: run_args[k] for k in settings} == settings
        assert experiments.preset_of(run_args) == "tuned"
    assert experiments.preset_of(vars(ppo_comm_merge.Args())) == "paper"


def test_a_partial_table_never_replaces_the_shipped_one(tmp_path):
    import table1

    shipped = (REPO / "results" / "table1.md").stat().st_mtime_ns
    run_script(
        REPO / "table1.py",
        "--domains",
        "merge",
        "--conditions",
        "none",
        "--episodes",
        "1",
        "--eval-actions",
        "greedy",
        "--no-plots",
        "--runs-dir",
        tmp_path,
        "--jobs",
        "1",
    )
    made = json.loads(
        (
            tmp_path / "table1__test__domains_merge__conditions_none__eval_actions_greedy__episodes_1" / "table1.json"
        ).read_text()
    )
    assert list(made["domains"]) == ["merge", "merge_tuned"]  # every default preset with a budget for merge
    for block, domain, preset in experiments.sections(table1.Args(domains=("merge",))):  # every shipped seed of each
        seeds = len(experiments.shipped_files(table1.Args(), domain, preset, "none"))
        assert made["domains"][block]["rows"]["none"]["seeds"] == seeds >= 5
    assert (REPO / "results" / "table1.md").stat().st_mtime_ns == shipped


def test_population_condition_in_table1():
    base = {"comm_mode": "comm", "vae_checkpoint": "merge"}
    assert experiments.condition_of(base) == "comm"
    assert (
        experiments.condition_of({**base, "partner_deception": [0.0, 0.5], "partner_silence": [0.0, 0.0]}) == "comm_population"
    )
    assert experiments.condition_of({**base, "partner_silence": [0.5, 0.5]}) == "other_partner"


def test_encoder_conditions_in_table1():
    # a run with another encoder must never be counted as Table 1's comm or comm_plain
    expected = {
        "keywords": "comm_keywords",
        "sbert": "comm_sbert",
        "sbert:/my/model": "comm_sbert",
        "merge_plain": "comm_plain",
        "merge_plain_z32": "comm_plain",
        "merge_plain_z8": "comm_plain_z8",
        "lander_plain_z2": "comm_plain",
        "lander_plain_z32": "comm_plain_z32",
        "data/vae/merge.pt": "comm",
        "runs/x/lander_plain_z8.pt": "comm_plain_z8",
        "merge_robust": "comm_robust",
        "runs/vae/lander_robust.pt": "comm_robust",
    }
    for encoder, condition in expected.items():
        assert experiments.condition_of({"comm_mode": "comm", "vae_checkpoint": encoder}) == condition, encoder
    assert experiments.condition_spec("comm_plain_z2", "lander") is None  # the 2-d plain VAE is lander's comm_plain
    assert experiments.condition_spec("comm_plain_z2", "merge")["vae_checkpoint"] == "merge_plain_z2"
    assert experiments.condition_spec("comm_keywords", "lander")["message_dim"] == "4"
    for condition in ("comm_keywords", "comm_sbert", "comm_plain_z8", "comm_robust", "comm_robust_noisy"):
        spec = experiments.condition_spec(condition, "merge")
        assert experiments.condition_of(spec) == condition  # trains what condition_of names


def test_noisy_training_partner_conditions():
    # a partner that also spoke noisy copies makes comm_robust_noisy with the robust encoder only: the same
    # training partner with another encoder, or with deception besides, is none of table1's conditions
    spec = experiments.condition_spec("comm_robust_noisy", "lander")
    assert spec["vae_checkpoint"] == "lander_robust" and int(spec["train_noise_copies"]) > 0
    assert experiments.condition_of({**spec, "train_noise_copies": 0}) == "comm_robust"
    for other in ({"vae_checkpoint": "lander"}, {"comm_mode": "none"}, {"partner_deception": [0.0, 0.5]}):
        assert experiments.condition_of({**spec, **other}) == "other_partner", other
    assert experiments.condition_spec("comm_robust_noisy", "overcooked") is None  # its script has no such partner


@pytest.mark.parametrize("domain", ["lander", "merge"])
def test_every_training_command_trains_the_condition_it_is_for(tmp_path, domain):
    # the command --train runs, read back by the script's own Args, is a run condition_of names as asked
    import shlex

    import tyro

    script = importlib.import_module(DOMAINS[domain].script.removesuffix(".py"))
    conditions = [c for c in experiments.CONDITIONS if experiments.condition_spec(c, domain) is not None]
    argv = ("--print-commands", "--domains", domain, "--presets", "paper", "--conditions", *conditions, "--seeds", "1")
    proc = run_script(REPO / "table1.py", *argv, "--runs-dir", tmp_path, "--agents-dir", tmp_path / "none")
    commands = proc.stdout.splitlines()
    assert len(commands) == len(conditions), proc.stdout
    for condition, command in zip(conditions, commands):
        words = shlex.split(command)
        run_args = tyro.cli(script.Args, args=words[words.index(DOMAINS[domain].script) + 1 :])
        assert experiments.condition_of(vars(run_args)) == condition, command


def test_two_way_condition_in_table1(tmp_path):
    # the Overcooked cook that speaks: a condition of that domain only, told apart from the cooks that do not
    assert experiments.condition_spec("two_way", "lander") is None and experiments.condition_spec("two_way", "merge") is None
    spec = experiments.condition_spec("two_way", "overcooked")
    assert experiments.condition_of(spec) == "two_way" and experiments.condition_of({**spec, "speak_every": 0}) == "comm"
    assert experiments.condition_of({**spec, "waiter_encoder": "exact"}) == "other_speaker"
    assert experiments.condition_of({**spec, "vae_checkpoint": "overcooked_plain"}) == "other_speaker"
    # only table1's own setting is two_way: speaking every step, the waiter reading with the shipped encoder
    assert experiments.condition_of({**spec, "waiter_encoder": "data/vae/overcooked_cook.pt"}) == "two_way"
    for other in ({"speak_every": 5}, {"waiter_encoder": "overcooked_cook_plain"}, {"partner_deception": [0.0, 0.5]}):
        assert experiments.condition_of({**spec, **other}) == "other_speaker", other
    argv = ("--print-commands", "--domains", "overcooked", "--presets", "paper", "--conditions", "comm", "two_way")
    argv = (*argv, "--seeds", "1")
    proc = run_script(REPO / "table1.py", *argv, "--runs-dir", tmp_path, "--agents-dir", tmp_path / "none")
    commands = proc.stdout.splitlines()
    assert len(commands) == 2 and all("ppo_comm_overcooked.py" in c and "--total-timesteps 3000000" in c for c in commands)
    assert ["--speak-every 1" in c for c in commands] == [False, True]


def test_an_overcooked_table_with_a_cook_that_speaks(tmp_path):
    # table1.py --domains overcooked end to end on untrained agents: the two-way cook is evaluated with its voice,
    # lied to like the others, and the block has the scripted cooks but no paper line
    from conftest import make_agent

    (tmp_path / "overcooked").mkdir()
    make_agent("overcooked", "none", 1, tmp_path / "overcooked" / "none_seed1.pt")
    make_agent("overcooked", "comm", 1, tmp_path / "overcooked" / "two_way_seed1.pt", speak_every=1)
    argv = ("--domains", "overcooked", "--conditions", "none", "two_way", "--episodes", "1", "--eval-actions", "greedy")
    run_script(REPO / "table1.py", *argv, "--agents-dir", tmp_path, "--out-dir", tmp_path / "out", "--no-plots", "--jobs", "1")
    result = json.loads((tmp_path / "out" / "table1.json").read_text())
    block = result["domains"]["overcooked"]
    assert set(block["rows"]) == {"none", "two_way"} and block["paper"] is None
    assert block["scripted"]["informed_speaking"]["mean"] > block["scripted"]["informed"]["mean"]
    true = json.loads((tmp_path / "out" / "evals" / "overcooked_two_way_seed1.json").read_text())
    wrong = json.loads((tmp_path / "out" / "evals" / "overcooked_two_way_seed1_greedy_wrong.json").read_text())
    # both speak unseen wording and hear the waiter; lied to, the waiter names the next order, the cook's voice stays
    assert true["cook_eval_messages"] == wrong["cook_eval_messages"] == "corpus:test"
    assert wrong["partner"] == "WrongIntentPartner()" and "partner" not in true
    waiter_test = MessageSource.from_corpus("overcooked", "test").phrasings
    lie = dict(zip(INTENTS["overcooked"], [*INTENTS["overcooked"][1:], INTENTS["overcooked"][0]]))
    assert wrong["episodes"][0]["message"] in waiter_test[lie[wrong["episodes"][0]["intent"]]]
    assert true["episodes"][0]["message"] in waiter_test[true["episodes"][0]["intent"]]
    # what the cook said: the shares of its episode's messages, and only for the cook that speaks
    episode = true["episodes"][0]
    speech = block["rows"]["two_way"]["speech"]
    assert set(speech) == {"all", episode["intent"]} and "speech" not in block["rows"]["none"]
    for fact in ("said_top", "said_bottom", "said_both", "understood"):
        assert speech["all"][fact] == speech[episode["intent"]][fact] == pytest.approx(episode[fact])
    assert sum(speech["all"][f"said_{i}"] for i in ("top", "bottom", "both")) == pytest.approx(1.0)
    text = (tmp_path / "out" / "table1.md").read_text()
    assert "two-way: hears (intent-aware) and speaks" in text and "not a domain of the paper" in text
    assert "What the agent said" in text and f"| {episode['intent']} | {episode['said_top']:.2f} |" in text


def test_choices_are_checked_by_the_command_line():
    """--domains, --presets and --conditions accept the names table1.py defines, and nothing else (tyro
    exits 2 before anything runs), in both table1.py and robustness.py, which share the choices."""
    import tyro

    import robustness
    import table1

    args = tyro.cli(table1.Args, args=["--conditions", "comm_population", "comm_plain_z8", "--presets", "rlzoo"])
    assert args.conditions == ("comm_population", "comm_plain_z8") and args.presets == ("rlzoo",)
    assert tyro.cli(robustness.Args, args=["--preset", "rlzoo"]).preset == "rlzoo"
    for script, argv in (
        (table1.Args, ["--conditions", "comm_typo"]),
        (table1.Args, ["--domains", "atari"]),
        (table1.Args, ["--presets", "sb3"]),
        (robustness.Args, ["--conditions", "comm_typo"]),
        (robustness.Args, ["--preset", "sb3"]),
    ):
        with pytest.raises(SystemExit) as exit_:
            tyro.cli(script, args=argv)
        assert exit_.value.code == 2, argv


def test_each_condition_has_its_own_line_in_every_panel():
    from envs.report import condition_style

    styles = {c: condition_style(c) for c in experiments.CONDITIONS}
    assert len(set(styles.values())) == len(styles), styles  # no two conditions alike
    assert [styles[c] for c in experiments.DEFAULT_CONDITIONS] == [("C0", "-"), ("C1", "-"), ("C2", "-"), ("C3", "-")]
