"""vae_train.py: a tiny run lowers its loss, is deterministic, writes a self-describing checkpoint."""

import json

import numpy as np
import torch
from conftest import REPO, assert_one_line_error, run_script, tiny_corpus, train_tiny_vae

from envs.embeddings import load_embeddings
from envs.spelling import vocabulary
from envs.vae import MessageVAE, load_checkpoint


def test_tiny_run_lowers_loss_and_writes_artifacts(tiny_vae):
    out, proc = tiny_vae
    assert "held-out intent accuracy" in proc.stdout and "ETA" in proc.stdout
    metrics = json.loads(out.with_name("a_metrics.json").read_text())
    history = metrics["loss_history"]
    assert history[-1]["epoch"] == 30
    assert history[-1]["loss"] < 0.8 * history[0]["loss"]
    for key in (
        "held_out_intent_accuracy_centroid",
        "held_out_intent_accuracy_logreg",
        "recon_cosine_train",
        "recon_cosine_test",
        "sbert_intent_accuracy_centroid",
    ):
        assert 0.0 <= metrics[key] <= 1.0, key
    assert np.array(metrics["latent_confusion_centroid"]).sum() == sum(
        len(s["test"]) for s in tiny_corpus()["intents"].values()
    )
    assert out.with_name("a_latent.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert list((out.parent.parent / "runs").glob("lander__vae_plain__3__*/events.out.tfevents.*"))


def test_checkpoint_is_plain_data_with_full_config(tiny_vae, tiny_workspace):
    out, _ = tiny_vae
    checkpoint = torch.load(out, weights_only=True)  # no pickled objects
    config = checkpoint["config"]
    assert config["sbert_model"] == "all-MiniLM-L6-v2" and config["embedding_dim"] == 384
    assert config["latent_dim"] == 2 and config["intents"] == ["left", "right", "center", "none"]
    assert config["seed"] == 3 and config["variant"] == "plain" and "normalisation" in config
    model, _ = load_checkpoint(out)
    data = load_embeddings(tiny_workspace["embeddings"] / "lander.npz")
    train = data["split"] == "train"
    assert torch.allclose(checkpoint["embedding_mean"], torch.as_tensor(data["embeddings"][train].mean(0)), atol=1e-6)
    assert isinstance(model, MessageVAE) and not model.training


def test_same_seed_same_weights_other_seed_other_weights(tiny_vae, tiny_workspace):
    out, _ = tiny_vae
    again, other = out.with_name("b.pt"), out.with_name("c.pt")
    train_tiny_vae(tiny_workspace, again, "--seed", "3")
    train_tiny_vae(tiny_workspace, other, "--seed", "4")
    a, b, c = (torch.load(p, weights_only=True)["state_dict"] for p in (out, again, other))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_stale_embeddings_are_refused(tiny_workspace, tmp_path):
    corpus = tiny_corpus()
    corpus["intents"]["left"]["train"].append("a brand new phrasing about the left")
    (tmp_path / "lander.json").write_text(json.dumps(corpus))
    proc = run_script(
        REPO / "vae_train.py",
        "--messages-dir",
        tmp_path,
        "--embeddings-dir",
        tiny_workspace["embeddings"],
        "--out",
        tmp_path / "x.pt",
        check=False,
        cwd=tmp_path,
    )
    assert proc.returncode != 0 and "stale" in proc.stderr and "gen_messages.py" in proc.stderr
    assert not (tmp_path / "x.pt").exists()


def test_unknown_flags_are_refused():
    # the real command line (a fresh interpreter): a mistyped option fails loudly (nanoGPT's rule)
    proc = run_script(REPO / "vae_train.py", "--epoch", "3", check=False, subprocess_=True)
    assert proc.returncode == 2 and "--epoch" in proc.stderr and "Traceback" not in proc.stderr


def test_lora_merge_equals_the_trained_adapter():
    from envs.adapter import add_lora, lora_state, merge_lora, unwrap_lora
    from envs.sbert import encode_texts, load_sbert

    texts = ["keep right", "the pad is covered", "all clear"]
    adapted = load_sbert(fresh=True)
    wrapped = add_lora(adapted, rank=4, alpha=8.0)
    torch.manual_seed(0)
    for lora in wrapped.values():
        torch.nn.init.normal_(lora.B, std=0.02)  # as if trained
    with_lora = encode_texts(adapted, texts)
    state, scale = lora_state(wrapped), next(iter(wrapped.values())).scale
    unwrap_lora(adapted, wrapped)
    np.testing.assert_allclose(encode_texts(adapted, texts), with_lora, atol=1e-5)
    fresh = load_sbert(fresh=True)
    merge_lora(fresh, state, scale)
    np.testing.assert_allclose(encode_texts(fresh, texts), with_lora, atol=1e-5)
    base = encode_texts(load_sbert(), texts)
    assert np.abs(base - with_lora).max() > 1e-3, "the shared base model must stay untouched"


def test_finetuned_checkpoint_round_trips_through_the_encoder(tiny_workspace):
    from envs.encoder import MessageEncoder

    out = tiny_workspace["root"] / "vae" / "ft.pt"
    proc = train_tiny_vae(tiny_workspace, out, "--finetune-epochs", "2", "--intent-weight", "1", "--lora-rank", "2")
    assert "finetune epoch 2/2" in proc.stdout
    checkpoint = torch.load(out, weights_only=True)
    assert checkpoint["config"]["variant"] == "intent-aware" and checkpoint["sbert_adapter"]["state"]
    metrics = json.loads(out.with_name("ft_metrics.json").read_text())
    encoder = MessageEncoder(out)
    corpus = tiny_corpus()
    intents = list(corpus["intents"])
    centroids = np.stack([encoder.encode(corpus["intents"][i]["train"]).mean(0) for i in intents])
    test = [(k, t) for k, i in enumerate(intents) for t in corpus["intents"][i]["test"]]
    latents = encoder.encode([t for _, t in test])
    predicted = np.argmin(((latents[:, None] - centroids[None]) ** 2).sum(-1), axis=1)
    assert np.isclose((predicted == np.array([k for k, _ in test])).mean(), metrics["held_out_intent_accuracy_centroid"])


def test_mirror_augmentation_never_adds_unseen_wording():
    from types import SimpleNamespace

    from vae_train import finetune_phrasings

    texts = ["keep right", "danger left", "keep left", "all clear"]  # "keep left" (right) is a held-out phrasing
    intents = ["left", "right", "center", "none"]
    intent_ids = np.array([0, 0, 1, 3])
    train_mask = np.array([True, True, False, True])
    pairs = finetune_phrasings(SimpleNamespace(finetune_mirror=True), texts, intent_ids, train_mask, intents)
    assert ("danger right", 1) in pairs
    assert all(text != "keep left" for text, _ in pairs), "the mirror of 'keep right' is a test phrasing"
    assert len(pairs) == 4
    assert finetune_phrasings(SimpleNamespace(finetune_mirror=False), texts, intent_ids, train_mask, intents) == [
        ("keep right", 0),
        ("danger left", 0),
        ("all clear", 3),
    ]


def test_noise_augmentation_copies_only_what_it_is_given():
    """noisy_copies makes --augment-copies corrupted copies of the (train) pairs it is handed, reproducibly per
    epoch seed, with sentences no evaluation uses; with every noise off they are the pairs themselves."""
    from types import SimpleNamespace

    from envs.domains import DOMAINS
    from envs.messages import normalise
    from envs.partners import CHATTER
    from vae_train import noisy_copies

    corpus = tiny_corpus()
    intents = list(corpus["intents"])
    pairs = [(t, k) for k, i in enumerate(intents) for t in corpus["intents"][i]["train"]]
    test = {normalise(t) for i in intents for t in corpus["intents"][i]["test"]}
    noise = dict(augment_max_typo_rate=0.35, augment_chatter=0.5, augment_misleading=0.25, augment_negation=0.25)
    args = SimpleNamespace(seed=1, domain="lander", augment_copies=2, **noise)
    copies = noisy_copies(args, pairs, intents, 1)
    assert [k for _, k in copies] == [k for _, k in pairs for _ in range(2)]
    assert copies == noisy_copies(args, pairs, intents, 1) and copies != noisy_copies(args, pairs, intents, 2)
    assert np.mean([text != source for (text, _), (source, _) in zip(copies, [p for p in pairs for _ in range(2)])]) > 0.8
    assert not {normalise(text) for text, _ in copies} & test
    templates = [s for d in DOMAINS.values() for s in (*d.misleading, *d.negations)]
    words = ("left", "right", "center", "middle", "onion", "tomato", "mixed")
    evaluation = [*CHATTER, *(s.format(wrong=w) for s in templates for w in words)]
    assert not any(sentence in text for text, _ in copies for sentence in evaluation)
    silent = SimpleNamespace(seed=1, domain="lander", augment_copies=1, **{k: 0.0 for k in noise})
    assert noisy_copies(silent, pairs, intents, 1) == pairs
    # --augment-consistency pulls each copy toward the phrasing it was made from: with no noise a copy is that
    # phrasing, so copy_sources must give back the copies themselves
    from vae_train import copy_sources

    unchanged = noisy_copies(SimpleNamespace(**{**vars(silent), "augment_copies": 3}), pairs, intents, 1)
    indices = list(range(len(pairs), len(pairs) + len(unchanged)))
    assert copy_sources(indices, pairs, 3) == [text for text, _ in unchanged]


def test_robust_encoder_trains_validates_and_loads(tiny_workspace):
    """--augment-copies trains the robust variant (runs/vae/<domain>_robust.pt by default); --validation-fraction
    holds train phrasings out of all training and reports their clean and noisy accuracy; MessageEncoder loads it."""
    from envs.encoder import MessageEncoder

    out = tiny_workspace["root"] / "vae" / "robust.pt"
    proc = train_tiny_vae(
        tiny_workspace,
        out,
        *("--finetune-epochs", "1", "--intent-weight", "1", "--lora-rank", "2"),
        *("--augment-copies", "2", "--validation-fraction", "0.25", "--augment-consistency", "0.5"),
        "--spelling-correction",
    )
    assert "+ 2 noisy copies of each" in proc.stdout and "validation (held-out train phrasings)" in proc.stdout
    assert "spelling correction: 4 of 44 corpus phrasings changed" in proc.stdout  # lefft, rihgt, cneter, cleer
    metrics = json.loads(out.with_name("robust_metrics.json").read_text())
    config = metrics["config"]
    n_train = sum(len(v["train"]) for v in tiny_corpus()["intents"].values())
    assert config["variant"] == "robust" and config["n_validation"] == 2 * 4  # a quarter of 8 per intent
    assert config["augment_consistency"] == 0.5
    assert config["n_train"] == n_train - 8 and config["n_noisy_copies_vae"] == 2 * config["n_train"]
    assert list(metrics["validation"]) == ["clean", "typos 0.1", "typos 0.2", "typos 0.3", "misleading"]
    assert all(0.0 <= v <= 1.0 for v in metrics["validation"].values())
    encoder = MessageEncoder(out)
    assert encoder.config["variant"] == "robust" and encoder.encode(["keep right"]).shape == (1, 2)
    # --spelling-correction: the words it corrects to are those of the fitted phrasings only (never validation's
    # or test's), and the encoder reads a misspelt message as the message it misspells
    fitted = set(vocabulary(t for v in tiny_corpus()["intents"].values() for t in v["train"]))
    assert config["spelling_words"] and set(config["spelling_words"]) <= fitted
    assert "hug" not in config["spelling_words"], "a test-only word"
    assert encoder.spelling.correct("Kep rigth!") == "keep right!"
    assert np.array_equal(encoder.encode(["kep rigth"]), MessageEncoder(out).encode(["keep right"]))
    assert not np.array_equal(encoder.encode(["keep left"]), encoder.encode(["keep right"]))
    # a VAE on that adapter must hold out the same phrasings, or its validation figures would be trained on
    again = tiny_workspace["root"] / "vae" / "robust_again.pt"
    train_tiny_vae(tiny_workspace, again, "--adapter-from", out, "--validation-fraction", "0.25")
    validation = json.loads(again.with_name("robust_again_metrics.json").read_text())["validation"]
    assert list(validation) == list(metrics["validation"])
    refused = run_script(
        REPO / "vae_train.py",
        *("--domain", "lander", "--messages-dir", tiny_workspace["messages"]),
        *("--embeddings-dir", tiny_workspace["embeddings"], "--epochs", "2", "--adapter-from", out),
        *("--out", again.with_name("refused.pt")),
        cwd=tiny_workspace["root"],
        check=False,
    )
    assert_one_line_error(refused, "--validation-fraction", str(out))
