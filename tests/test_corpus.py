"""The shipped corpora: schema, sizes, no leakage of wording between train and test; and the validator."""

import copy

import pytest
from conftest import tiny_corpus

from envs.embeddings import embedding_hash, embeddings_path, load_embeddings
from envs.messages import INTENTS, CorpusError, flatten, load_corpus, min_phrasings, normalise, validate_corpus


@pytest.mark.parametrize("domain", sorted(INTENTS))
def test_shipped_corpus_schema_and_sizes(domain):
    corpus = load_corpus(domain)  # validates, raising on any problem
    assert corpus["domain"] == domain
    assert list(corpus["intents"]) == list(INTENTS[domain])
    assert corpus["provenance"]["history"], "the corpus must say how it was made"
    for intent, splits in corpus["intents"].items():
        n_train, n_test = len(splits["train"]), len(splits["test"])
        assert n_train + n_test >= min_phrasings(domain), intent  # 150, or 30 in a tutorial domain
        assert n_test * 3 >= n_train + n_test, f"{intent}: less than a third held out"
        assert all(isinstance(t, str) and t.strip() for t in splits["train"] + splits["test"])


@pytest.mark.parametrize("domain", sorted(INTENTS))
def test_shipped_corpus_has_no_leakage_after_normalisation(domain):
    corpus = load_corpus(domain)
    train = {normalise(t) for s in corpus["intents"].values() for t in s["train"]}
    test = {normalise(t) for s in corpus["intents"].values() for t in s["test"]}
    assert not train & test
    texts = flatten(corpus)[0]
    assert len({normalise(t) for t in texts}) == len(texts), "a phrasing appears twice"


@pytest.mark.parametrize("domain", sorted(INTENTS))
def test_shipped_corpus_is_diverse(domain):
    texts = flatten(load_corpus(domain))[0]
    words = [len(t.split()) for t in texts]
    assert min(words) <= 3 and max(words) >= 25, "terse and long messages"
    assert sum(t.isupper() for t in texts) >= 10, "shouted messages"
    assert sum(". " in t.rstrip(". ") for t in texts) >= 30, "multi-sentence messages"
    assert sum("don't" in t.lower() or "do not" in t.lower() or "not " in t.lower() for t in texts) >= 20, "negations"


@pytest.mark.parametrize("domain", sorted(INTENTS))
def test_shipped_embeddings_match_corpus(domain):
    corpus = load_corpus(domain)
    data = load_embeddings(embeddings_path(domain))
    texts, intents, splits = flatten(corpus)
    assert data["content_hash"] == embedding_hash(corpus, data["sbert_model"]), "run gen_messages.py"
    assert data["embeddings"].shape == (len(texts), data["dim"]) == (len(texts), 384)
    assert list(data["texts"]) == texts and list(data["intents"]) == intents and list(data["split"]) == splits


def test_normalise_folds_case_whitespace_and_punctuation():
    assert normalise("  Keep   RIGHT!! ") == normalise("keep right") == "keep right"
    assert normalise("don\u2019t drift left\u2026") == normalise("don't drift left...")
    assert normalise("hazard, left") != normalise("hazard right")


def _mutated(change):
    corpus = tiny_corpus()
    change(corpus["intents"])
    return corpus


@pytest.mark.parametrize(
    "change, expected",
    [
        (lambda c: c["left"]["test"].append("Keep RIGHT!"), "leaks across splits"),
        (lambda c: c["left"]["train"].append("keep right"), "duplicate"),
        (lambda c: c["right"]["train"].append("Danger zone on the LEFT."), "two intents"),
        (lambda c: c["left"]["train"].append("   "), "empty"),
        (lambda c: c["left"]["train"].append(42), "not a string"),
        (lambda c: c["left"]["train"].append("x" * 400), "longer than"),
        (lambda c: c["left"]["train"].append("two\nlines"), "line break"),
        (lambda c: c.pop("none"), "expected"),
        (lambda c: c["left"].pop("test"), "splits"),
    ],
)
def test_validator_rejects_bad_corpora(change, expected):
    with pytest.raises(CorpusError, match=expected):
        validate_corpus(_mutated(change), "lander", check_sizes=False)


def test_validator_enforces_sizes_and_provenance():
    validate_corpus(tiny_corpus(), "lander", check_sizes=False)
    with pytest.raises(CorpusError, match="need at least 150"):
        validate_corpus(tiny_corpus(), "lander")
    corpus = copy.deepcopy(tiny_corpus())
    del corpus["provenance"]
    with pytest.raises(CorpusError, match="provenance"):
        validate_corpus(corpus, "lander", check_sizes=False)


@pytest.mark.parametrize(
    "text, mirrored",
    [
        ("Keep RIGHT, the left is hot", "Keep LEFT, the right is hot"),
        ("Port side is bad, go starboard", "Starboard side is bad, go port"),
        ("Bogey at your nine, drift east", "Bogey at your three, drift west"),
        ("Left-hand approach only", "Right-hand approach only"),
        ("airport shuttle merging from the left", "airport shuttle merging from the right"),
        ("all right, the left is bad", None),  # "right" that is not a side: left alone
        ("coming up the on-ramp", None),  # no side named
    ],
)
def test_mirror_phrasing(text, mirrored):
    from envs.messages import mirror_phrasing

    assert mirror_phrasing(text) == mirrored
