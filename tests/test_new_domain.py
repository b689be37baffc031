"""The tutorial of docs/new_domain.md, end to end at a tiny scale on its domain (doors): a corpus from a file of
phrasings, its embeddings, a tiny VAE, tiny PPO runs and a Table 1 block from them, each made by the command the
tutorial gives, in a temporary folder (nothing shipped is touched)."""

import json

import pytest
from conftest import REPO, run_script

CONDITIONS = ("none", "comm", "oracle")


@pytest.fixture(scope="module")
def tutorial(tmp_path_factory):
    """The tutorial's steps 3-6 on every fifth phrasing of the shipped draft: {name: path or process}."""
    root = tmp_path_factory.mktemp("tutorial")
    shipped = json.loads((REPO / "data" / "messages" / "drafts" / "doors_handwritten.json").read_text())
    draft = root / "doors_draft.json"
    draft.write_text(json.dumps({intent: items[::5] for intent, items in shipped.items()}))
    dirs = ["--messages-dir", root / "messages", "--embeddings-dir", root / "embeddings"]
    steps = {"root": root, "draft": draft}
    # 3. the corpus from a file of phrasings, split by style, and its embeddings
    steps["corpus"] = run_script(
        REPO / "gen_messages.py", "--domain", "doors", "--backend", "file", "--input", draft, "--split", "auto",
        "--no-check-sizes", *dirs, cwd=root,
    )  # fmt: skip
    # 4. the encoder: an intent-aware VAE (without the tutorial's SBERT fine-tuning, which takes minutes)
    vae = root / "vae" / "doors.pt"
    steps["vae"] = run_script(
        REPO / "vae_train.py", "--domain", "doors", "--intent-weight", "5", "--hidden-sizes", "16", "--epochs", "30",
        "--log-every", "10", "--out", vae, *dirs, cwd=root,
    )  # fmt: skip
    # 5. one tiny run per condition, named as table1.py --train names them
    for condition in CONDITIONS:
        mode = "comm" if condition == "comm" else condition
        run_script(
            REPO / "ppo_comm_doors.py", "--comm-mode", mode, "--vae-checkpoint", vae, "--total-timesteps", "1024",
            "--eval-episodes", "6", "--exp-name", f"table1_{condition}", "--runs-dir", root / "runs",
        )  # fmt: skip
    # 6. the Table 1 block from those runs
    steps["out"] = root / "out"
    steps["table1"] = run_script(
        REPO / "table1.py", "--from-runs", "--runs-dir", root / "runs", "--domains", "doors", "--conditions",
        *CONDITIONS, "--eval-actions", "greedy", "--out-dir", steps["out"], "--no-plots", "--jobs", "1",
    )  # fmt: skip
    return steps


def test_the_corpus_comes_from_a_file_of_phrasings(tutorial):
    corpus = json.loads((tutorial["root"] / "messages" / "doors.json").read_text())
    draft = json.loads(tutorial["draft"].read_text())
    for intent, items in draft.items():
        splits = corpus["intents"][intent]
        assert sorted(splits["train"] + splits["test"]) == sorted(item["text"] for item in items)
        assert len(splits["test"]) >= len(items) / 3  # a third of every style held out
    assert corpus["provenance"]["history"][0]["input"] == str(tutorial["draft"])
    assert (tutorial["root"] / "embeddings" / "doors.npz").exists() and "wrote" in tutorial["corpus"].stdout


def test_the_tiny_encoder_reads_the_domain(tutorial):
    from envs.encoder import MessageEncoder

    encoder = MessageEncoder(tutorial["root"] / "vae" / "doors.pt")
    metrics = json.loads((tutorial["root"] / "vae" / "doors_metrics.json").read_text())
    assert encoder.latent_dim == 2 and encoder.config["domain"] == "doors" and encoder.config["intent_weight"] == 5
    assert metrics["intent_order"] == ["left", "middle", "right"] and "held-out intent accuracy" in tutorial["vae"].stdout


def test_the_runs_make_a_table1_block(tutorial):
    result = json.loads((tutorial["out"] / "table1.json").read_text())
    block = result["domains"]["doors"]
    assert (block["domain"], block["preset"], set(block["rows"])) == ("doors", "paper", set(CONDITIONS))
    assert block["rows"]["none"]["total_timesteps"] == [1024] and block["rows"]["comm"]["episodes"] == 6
    assert "wrong_message" in block["rows"]["comm"] and "vs_none" in block["rows"]["oracle"]
    assert block["scripted"]["best_blind"]["name"] == "always the middle door"  # results/scripted_doors.json
    text = (tutorial["out"] / "table1.md").read_text()
    assert "## doors, CleanRL's default PPO settings (a tutorial domain, not the paper's" in text
    assert "Paper: not a domain of the paper (a tutorial domain" in text and "By the episode's true door" in text
    assert not result["missing"] and "wrote" in tutorial["table1"].stdout
