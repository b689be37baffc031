"""MessageEncoder: shapes, cache, clear errors for bad input, and the shipped checkpoints' held-out accuracy."""

import json
import warnings

import numpy as np
import pytest
import torch
from conftest import REPO

from envs.checkpoint import CheckpointError
from envs.comm import MessageSource, PrecomputedLatents
from envs.domains import CORPORA
from envs.encoder import MessageEncoder, checkpoint_path
from envs.latent_cache import encode_cached
from envs.messages import INTENTS, load_corpus
from envs.vae import save_checkpoint


@pytest.fixture(scope="module")
def tiny_checkpoint(tiny_vae):
    return tiny_vae[0]


@pytest.fixture(scope="module")
def encoder(tiny_checkpoint):
    return MessageEncoder(tiny_checkpoint)


def test_encode_shape_dtype_and_determinism(encoder):
    messages = ["keep right", "ALL CLEAR", "keep right"]
    latents = encoder.encode(messages)
    assert latents.shape == (3, 2) and latents.dtype == np.float32 and np.isfinite(latents).all()
    np.testing.assert_array_equal(latents[0], latents[2])
    np.testing.assert_array_equal(encoder.encode_one("ALL CLEAR"), latents[1])
    assert encoder.encode([]).shape == (0, 2)


def test_encoder_matches_vae_on_precomputed_embeddings(encoder, tiny_workspace):
    from envs.embeddings import load_embeddings

    data = load_embeddings(tiny_workspace["embeddings"] / "lander.npz")
    texts = [str(t) for t in data["texts"][:6]]
    np.testing.assert_allclose(encoder.encode(texts), encoder.encode_embeddings(data["embeddings"][:6]), atol=1e-5)


def test_repeated_messages_hit_the_cache(encoder, monkeypatch):
    encoder.encode(["stay off the left"])

    def no_sbert(*args, **kwargs):
        raise AssertionError("SBERT called for a cached message")

    monkeypatch.setattr(encoder.sbert, "encode", no_sbert)
    assert encoder.encode(["stay off the left", "stay off the left"]).shape == (2, 2)


def test_cache_is_bounded(tiny_checkpoint):
    small = MessageEncoder(tiny_checkpoint, cache_size=2)
    out = small.encode(["one left", "two right", "three centre"])
    assert len(small._cache) == 2 and out.shape == (3, 2)


@pytest.mark.parametrize(
    "bad, error, match",
    [
        ("keep right", TypeError, "not a single str"),
        (None, TypeError, "list of strings"),
        (["fine", 3], TypeError, "message 1 is a int"),
        (["fine", b"bytes"], TypeError, "bytes"),
        ([""], ValueError, "empty"),
        (["ok", " \n\t "], ValueError, "message 1 is empty or whitespace-only"),
    ],
)
def test_bad_input_is_a_clear_error(encoder, bad, error, match):
    with pytest.raises(error, match=match):
        encoder.encode(bad)


def test_non_ascii_and_very_long_messages(encoder, tiny_checkpoint):
    latents = encoder.encode(["\u00a1Cuidado! peligro a la izquierda \u26a0\ufe0f", "d\u00e9j\u00e0 vu \u00e0 gauche"])
    assert np.isfinite(latents).all()
    with pytest.raises(ValueError, match="4 of its 4 word pieces are unknown"):  # English only: Chinese is [UNK]
        encoder.encode(["\u5de6\u8fb9\u5371\u9669"])
    assert np.isfinite(MessageEncoder(tiny_checkpoint, on_unknown="ignore").encode_one("\u5de6\u8fb9\u5371\u9669")).all()
    long_message = "the hazard is on the left " * 200
    with pytest.warns(UserWarning, match="longer than SBERT's limit of 256"):
        long_latent = encoder.encode_one(long_message)
    # past the token limit only the beginning counts
    np.testing.assert_allclose(long_latent, encoder.encode_one("the hazard is on the left " * 120), atol=1e-4)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        encoder.encode_one(long_message)  # cached: no second warning


def test_mismatched_checkpoints_are_refused(tiny_checkpoint, tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="trained on embeddings of SBERT model"):
        MessageEncoder(tiny_checkpoint, sbert_model="some-other-model")
    with pytest.raises(ValueError, match="has a 2-d latent, but 32"):
        MessageEncoder(tiny_checkpoint, latent_dim=32)
    MessageEncoder(tiny_checkpoint, sbert_model="sentence-transformers/all-MiniLM-L6-v2", latent_dim=2)
    from envs.vae import MessageVAE

    config = dict(torch.load(tiny_checkpoint, weights_only=True)["config"], embedding_dim=768)
    model = MessageVAE(768, 2, tuple(config["hidden_sizes"]))
    wrong = tmp_path / "wrong_dim.pt"
    save_checkpoint(wrong, model, torch.zeros(768), torch.ones(768), config)
    with pytest.raises(ValueError, match="gives 384-d embeddings"):
        MessageEncoder(wrong)  # read from SBERT's files, without loading it
    import envs.encoder

    monkeypatch.setattr(envs.encoder, "sbert_dimension_from_files", lambda *args: None)  # files that do not say
    with pytest.raises(ValueError, match="gives 384-d embeddings"):
        MessageEncoder(wrong)  # then SBERT is loaded to ask it
    with pytest.raises(CheckpointError, match="no such file.*vae_train.py"):
        MessageEncoder(tmp_path / "missing.pt")
    torch.save({"something": "else"}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="not a message-VAE checkpoint"):
        MessageEncoder(tmp_path / "foreign.pt")


def nearest_centroid_accuracy(encoder, domain):
    """Held-out accuracy recomputed through the public API: centroids of train latents, test phrasings. The
    phrasings are encoded as the PPO scripts encode them (the train split in one table, the test split intent
    by intent), so the scripts that tests start later find them in the session's latent cache (which starts
    empty: the latents are computed here)."""
    corpus = load_corpus(domain)
    intents = list(corpus["intents"])
    train = PrecomputedLatents(encoder, MessageSource.from_corpus(domain, "train")).table
    centroids = np.stack([np.stack([train[t] for t in corpus["intents"][i]["train"]]).mean(0) for i in intents])
    correct = total = 0
    for k, intent in enumerate(intents):
        latents = encode_cached(encoder, corpus["intents"][intent]["test"])
        predicted = np.argmin(((latents[:, None, :] - centroids[None]) ** 2).sum(-1), axis=1)
        correct += int((predicted == k).sum())
        total += len(latents)
    return correct / total


@pytest.mark.parametrize("domain", sorted(INTENTS))
def test_shipped_encoder_understands_unseen_wording(domain, session_encoder):
    encoder = session_encoder(domain)
    assert encoder.latent_dim == CORPORA[domain].latent_dim
    accuracy = nearest_centroid_accuracy(encoder, domain)
    # the shipped encoders' measured accuracies are 0.950, 0.988, 0.944 and 0.956 (docs/encoders.md,
    # docs/overcooked.md: the waiter's order and the cook's pot); a tutorial domain's is its metrics file's
    if not CORPORA[domain].tutorial:
        assert accuracy >= {"lander": 0.95, "merge": 0.95, "overcooked": 0.93, "overcooked_cook": 0.94}[domain]
    metrics = json.loads(checkpoint_path(domain).with_name(f"{domain}_metrics.json").read_text())
    assert abs(metrics["held_out_intent_accuracy_centroid"] - accuracy) < 0.01, "metrics file is stale"


@pytest.mark.parametrize("domain", sorted(INTENTS))
def test_shipped_plain_vae_metrics_are_what_it_measures(domain, session_encoder):
    path = REPO / "data" / "vae" / f"{domain}_plain.pt"
    encoder = session_encoder(path)
    assert encoder.config["variant"] == "plain" and encoder.config["intent_weight"] == 0
    metrics = json.loads(path.with_name(f"{domain}_plain_metrics.json").read_text())
    assert abs(metrics["held_out_intent_accuracy_centroid"] - nearest_centroid_accuracy(encoder, domain)) < 0.01


@pytest.mark.parametrize("path", sorted((REPO / "data" / "vae").glob("*_robust.pt")), ids=lambda p: p.stem)
def test_shipped_robust_encoders_read_misspelt_unseen_wording(path, session_encoder):
    # beyond the paper (vae_train.py --augment-copies): trained on noisy copies of train phrasings only, it reads
    # the test split at 30% letter typos (as robustness.py corrupts it, same noise seed) far better than the
    # domain's intent-aware encoder, and clean test wording about as well. Measured (docs/encoders.md): merge
    # 0.913 against 0.698, lander 0.872 against 0.531 (issue 17's goal, 0.90, is met by merge only); clean
    # 0.980 / 0.988 and 0.950 / 0.950
    from envs.partners import noisy_source
    from robustness import NOISE_SEED
    from robustness import nearest_centroid_accuracy as centroid_accuracy

    robust = session_encoder(path)
    domain = robust.config["domain"]
    assert robust.config["variant"] == "robust" and robust.config["augment_copies"] > 0
    encoders = {"robust": robust, "intent-aware": session_encoder(domain)}
    clean = {name: nearest_centroid_accuracy(encoder, domain) for name, encoder in encoders.items()}
    metrics = json.loads(path.with_name(f"{path.stem}_metrics.json").read_text())
    assert abs(metrics["held_out_intent_accuracy_centroid"] - clean["robust"]) < 0.01

    def flat(source):
        pairs = [(text, intent) for intent, texts in source.phrasings.items() for text in texts]
        return [text for text, _ in pairs], [intent for _, intent in pairs]

    train_texts, train_y = flat(MessageSource.from_corpus(domain, "train"))
    noisy_texts, noisy_y = flat(noisy_source(MessageSource.from_corpus(domain, "test"), typo_rate=0.3, seed=NOISE_SEED))
    typos = {
        name: centroid_accuracy(encoder.encode(train_texts), train_y, encoder.encode(noisy_texts), noisy_y)
        for name, encoder in encoders.items()
    }
    assert typos["robust"] >= typos["intent-aware"] + 0.15, typos  # at 30% typos
    assert clean["robust"] >= clean["intent-aware"] - 0.01, clean
