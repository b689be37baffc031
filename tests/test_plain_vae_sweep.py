"""plain_vae_sweep.py: a point per setting, scores in range, no intent label in the plain VAE's training, and a
quick run that never writes into results/."""

import json
import shutil

import numpy as np
import pytest
import torch
from conftest import REPO, TINY_LANDER, run_script

import plain_vae_sweep as sweep
from envs.cli import InputError
from envs.embeddings import embeddings_path, load_embeddings
from envs.messages import INTENTS
from envs.vae import MessageVAE, fit_vae

STYLES = ("terse", "long", "caps")  # tiny drafts: the train phrasings of each intent cycle through three styles


@pytest.fixture(scope="module")
def styled(tiny_workspace, tmp_path_factory):
    """The tiny corpus with a drafts/ folder that tags every phrasing with a style, and its embeddings."""
    messages = tmp_path_factory.mktemp("styled")
    shutil.copy(tiny_workspace["messages"] / "lander.json", messages / "lander.json")
    drafts = {
        intent: [{"text": t, "style": STYLES[n % 3]} for n, t in enumerate(split["train"] + split["test"])]
        for intent, split in TINY_LANDER.items()
    }
    (messages / "drafts").mkdir()
    (messages / "drafts" / "lander_batch1.json").write_text(json.dumps(drafts))
    return {"messages": messages, "embeddings": tiny_workspace["embeddings"], "root": messages.parent}


def tiny_data(styled):
    data = load_embeddings(embeddings_path("lander", styled["embeddings"]))
    texts, labels = [str(t) for t in data["texts"]], [str(i) for i in data["intents"]]
    intents = list(INTENTS["lander"])
    styles = sweep.style_tags("lander", styled["messages"], texts, labels)
    return data["embeddings"], np.array([intents.index(i) for i in labels]), data["split"] == "train", styles, intents


def test_defaults_are_vae_train_s():
    """The sweep's 'today's values' are vae_train.py's defaults, so that its default point is the shipped recipe."""
    import vae_train

    ours, theirs = sweep.Args(), vae_train.Args()
    for name in ("epochs", "batch_size", "learning_rate", "beta", "hidden_sizes"):
        assert getattr(ours, name) == getattr(theirs, name), name


def test_default_point_is_vae_train_plain_vae(styled, tiny_vae):
    """The sweep's default setting trains the very VAE vae_train.py --intent-weight 0 trains (same seed and epochs)."""
    raw, intent_ids, train_mask, styles, intents = tiny_data(styled)
    args = sweep.Args(epochs=30)
    setting = sweep.plan(args, "lander", ["all-MiniLM-L6-v2"])[0][2] | {"latent_dim": 2, "_style_phrasings": 24}
    point = sweep.run_point(setting, 3, args, raw, intent_ids, train_mask, styles, intents, "lander")
    metrics = json.loads(tiny_vae[0].with_name("a_metrics.json").read_text())
    assert point["latent"]["confusion"] == metrics["latent_confusion_centroid"]
    assert point["latent"]["accuracy"] == pytest.approx(metrics["held_out_intent_accuracy_centroid"])
    assert point["recon_cosine_test"] == pytest.approx(metrics["recon_cosine_test"], abs=1e-6)


def test_labels_never_reach_the_plain_vae(styled, monkeypatch):
    """Shuffled intent labels give bit-identical plain VAEs on every axis (subsets drawn without labels too), while
    the same check on the intent-aware loss does tell them apart (so the check can fail)."""
    raw, intent_ids, train_mask, styles, intents = tiny_data(styled)
    shuffled = np.random.default_rng(0).permutation(intent_ids)
    assert (shuffled != intent_ids).any()
    args = sweep.Args(epochs=5, style_phrasings=2, style_counts=(1, 3), latent_dims=(2, 4), betas=(0.0, 1.0))
    trained = []
    original = sweep.train_plain_vae
    monkeypatch.setattr(sweep, "train_plain_vae", lambda *a: trained.append(original(*a)) or trained[-1])
    for _, _, setting in sweep.plan(args, "lander", ["all-MiniLM-L6-v2"]):
        setting = {**setting, "_style_phrasings": args.style_phrasings}
        points = [
            sweep.run_point(setting, 1, args, raw, ids, train_mask, styles, intents, "lander")
            for ids in (intent_ids, shuffled)
        ]
        assert points[0]["n_fit"] == points[1]["n_fit"] and points[0]["kl_per_latent_dim"] == points[1]["kl_per_latent_dim"]
        first, second = (model.state_dict() for model in trained[-2:])
        assert all(torch.equal(first[k], second[k]) for k in first), setting

    def intent_aware(ids):
        torch.manual_seed(1)
        model, head = MessageVAE(raw.shape[1], 2), torch.nn.Linear(2, 4)
        x = torch.as_tensor(raw[train_mask])
        common = dict(epochs=3, batch_size=8, learning_rate=1e-3, beta=1.0, generator=torch.Generator().manual_seed(1))
        fit_vae(model, x, intent_head=head, labels=torch.as_tensor(ids[train_mask]), intent_weight=1.0, **common)
        return model.state_dict()

    first, second = intent_aware(intent_ids), intent_aware(shuffled)
    assert not all(torch.equal(first[k], second[k]) for k in first)


def test_score_confusion_and_coarse_questions():
    """Nearest centroid by hand: left/right features swapped on the test split, the rest right."""
    intents = ["left", "right", "center", "none"]
    centres = np.eye(4) * 10
    fit_ids, test_ids = np.repeat(np.arange(4), 2), np.array([0, 1, 2, 3])
    features = np.concatenate([centres[fit_ids], centres[[1, 0, 2, 3]]])
    ids = np.concatenate([fit_ids, test_ids])
    fit_mask = np.arange(len(ids)) < len(fit_ids)
    out = sweep.score(features, ids, fit_mask, ~fit_mask, intents, "lander")
    assert out["accuracy"] == 0.5
    assert out["confusion"] == [[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    assert out["coarse"] == {"zone vs none": 1.0, "center vs side": 1.0, "left vs right": 0.0}


def test_output_dir_protects_the_shipped_sweep():
    assert sweep.output_dir(sweep.Args()) == sweep.DEFAULT_OUT
    assert str(sweep.output_dir(sweep.Args(seeds=(1,)))).startswith("runs/plain_vae_sweep__")
    with pytest.raises(InputError, match="every default"):
        sweep.output_dir(sweep.Args(seeds=(1,), out="results/plain_vae"))


def test_quick_run_writes_a_point_per_setting_under_runs(styled):
    shipped = {p.name: p.stat().st_mtime_ns for p in (REPO / "results").rglob("*") if p.is_file()}
    argv = ["--domains", "lander", "--seeds", "1", "2", "--epochs", "3", "--latent-dims", "2", "4", "--betas", "0", "1"]
    argv += ["--style-counts", "1", "2", "--style-phrasings", "2", "--train-fractions", "0.5", "1.0"]
    argv += ["--axes", "latent_dim", "beta", "styles", "train_fraction"]
    argv += ["--messages-dir", styled["messages"], "--embeddings-dir", styled["embeddings"]]
    proc = run_script(REPO / "plain_vae_sweep.py", *argv, cwd=styled["root"])
    assert "[lander 8/16]" in proc.stdout
    assert not (styled["root"] / "results").exists()
    (out_dir,) = (styled["root"] / "runs").glob("plain_vae_sweep__*")
    report = json.loads((out_dir / "sweep.json").read_text())
    result = report["domains"]["lander"]
    assert len(result["points"]) == 16 and report["args"]["seeds"] == [1, 2] and report["git_commit"]
    for p in result["points"]:
        for part in ("latent", "sbert"):
            assert 0 <= p[part]["accuracy"] <= 1 and all(0 <= v <= 1 for v in p[part]["coarse"].values())
            assert sum(map(sum, p[part]["confusion"])) == result["n_test"] == 12
        if p["axis"] == "styles":
            assert p["n_fit"] == 8 and len(p["styles_used"]) == p["value"]
    assert set(result["summary"]) == {"latent_dim", "beta", "styles", "train_fraction"}
    assert all((out_dir / f"{axis}.png").stat().st_size > 1000 for axis in result["summary"])
    assert {p.name: p.stat().st_mtime_ns for p in (REPO / "results").rglob("*") if p.is_file()} == shipped
