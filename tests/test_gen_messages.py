"""gen_messages.py: embeddings (shape, determinism, content-hash skip) and the OpenAI-compatible backend,
tested against a real HTTP server on loopback."""

import json
import time

import numpy as np
import pytest
from conftest import REPO, FakeLLM, chat, run_script, tiny_corpus

from envs.embeddings import load_embeddings
from envs.messages import flatten, load_corpus, normalise
from envs.sbert import embed
from gen_messages import parse_reply


def test_embeddings_file_has_every_field(tiny_workspace):
    data = load_embeddings(tiny_workspace["embeddings"] / "lander.npz")
    texts, intents, splits = flatten(tiny_corpus())
    assert data["embeddings"].shape == (len(texts), 384) and data["embeddings"].dtype == np.float32
    assert np.allclose(np.linalg.norm(data["embeddings"], axis=1), 1, atol=1e-5)
    assert list(data["texts"]) == texts and list(data["intents"]) == intents and list(data["split"]) == splits
    assert data["sbert_model"] == "all-MiniLM-L6-v2" and data["dim"] == 384 and data["domain"] == "lander"


def test_rerun_is_skipped_and_force_is_deterministic(tiny_workspace):
    path = tiny_workspace["embeddings"] / "lander.npz"
    before, mtime = load_embeddings(path)["embeddings"], path.stat().st_mtime_ns
    args = (
        "--domain",
        "lander",
        "--messages-dir",
        tiny_workspace["messages"],
        "--embeddings-dir",
        tiny_workspace["embeddings"],
        "--no-check-sizes",
    )
    start = time.time()
    proc = run_script(REPO / "gen_messages.py", *args)
    assert "up to date" in proc.stdout and path.stat().st_mtime_ns == mtime
    assert time.time() - start < 5, "an up-to-date re-run must not load SBERT"
    run_script(REPO / "gen_messages.py", *args, "--force")
    assert path.stat().st_mtime_ns != mtime
    np.testing.assert_array_equal(load_embeddings(path)["embeddings"], before)


def test_embedding_is_deterministic_and_batch_independent():
    texts = ["keep right", "DANGER LEFT!!", "the zone is gone \u2014 land anywhere \U0001f44d"]
    first, second = embed(texts), embed(texts)
    np.testing.assert_array_equal(first, second)
    np.testing.assert_allclose(embed(texts[1:2])[0], first[1], atol=1e-5)


def test_invalid_corpus_is_a_clear_error(tmp_path):
    corpus = tiny_corpus()
    corpus["intents"]["left"]["test"].append("Keep right.")  # leaks: "keep right" is in train
    (tmp_path / "lander.json").write_text(json.dumps(corpus))
    proc = run_script(
        *(REPO / "gen_messages.py", "--messages-dir", tmp_path, "--embeddings-dir", tmp_path, "--no-check-sizes"),
        check=False,
        subprocess_=True,
    )  # the real command line
    assert proc.returncode == 2 and "leaks across splits" in proc.stderr
    assert not (tmp_path / "lander.npz").exists()


@pytest.mark.parametrize(
    "reply, expected",
    [
        ('["keep right", "left is hot"]', ["keep right", "left is hot"]),
        ('Sure! Here you go:\n```json\n["keep right",\n "left is hot"]\n```', ["keep right", "left is hot"]),
        ('{"messages": ["keep right"]}', ["keep right"]),
        ('[{"text": "keep right"}, 7]', ["keep right", 7]),
        (
            'Here are 3 messages:\n1. keep right\n2) "left is hot"\n- stay off the left\n\n',
            ["keep right", "left is hot", "stay off the left"],
        ),
    ],
)
def test_parse_reply_handles_json_and_lines(reply, expected):
    assert parse_reply(reply) == expected


def run_openai(tmp_path, server, *extra, check=True):
    return run_script(
        REPO / "gen_messages.py",
        "--domain",
        "lander",
        "--backend",
        "openai",
        "--base-url",
        server.url,
        "--model",
        "fake-model",
        "--messages-dir",
        tmp_path,
        "--embeddings-dir",
        tmp_path,
        "--no-check-sizes",
        "--retry-backoff",
        "0.01",
        "--timeout",
        "2",
        "--drafts-dir",
        tmp_path / "drafts",
        *extra,
        env={"TEST_LLM_KEY": "sk-test"},
        check=check,
    )


@pytest.fixture
def corpus_dir(tmp_path):
    (tmp_path / "lander.json").write_text(json.dumps(tiny_corpus()))
    return tmp_path


def only_draft(corpus_dir) -> dict:
    drafts = list((corpus_dir / "drafts").glob("lander_*.json"))
    assert len(drafts) == 1, drafts
    return json.loads(drafts[0].read_text())


def test_openai_backend_retries_parses_dedups_and_drafts_then_the_draft_merges(corpus_dir):
    server = FakeLLM(
        [
            (500, "overloaded", 0),  # retried
            (200, "this is not json", 0),  # malformed body: retried
            (
                200,
                chat(
                    "```json\n"
                    + json.dumps(
                        [
                            "Keep right!",  # duplicate of a train phrasing after normalisation
                            "LEFT IS DANGEROUS",  # duplicate of a test phrasing
                            "",  # invalid: empty
                            "x" * 400,  # invalid: too long
                            "the port side is cooking, veer starboard",
                            "stay right of the centre line",
                        ]
                    )
                    + "\n```"
                ),
                0,
            ),
            (200, chat("Here are two:\n1. Veer right, the left is a no-go\n2. left flank is a mess"), 0),
        ]
    )
    try:
        proc = run_openai(
            corpus_dir,
            server,
            "--intents",
            "left",
            "--n-per-intent",
            "4",
            "--max-rounds",
            "2",
            "--api-key-env",
            "TEST_LLM_KEY",
        )
    finally:
        server.close()
    new = [
        "the port side is cooking, veer starboard",
        "stay right of the centre line",
        "Veer right, the left is a no-go",
        "left flank is a mess",
    ]
    draft = only_draft(corpus_dir)
    assert draft["draft_of"] == "lander" and draft["intents"] == {"left": new}
    assert draft["provenance"]["model"] == "fake-model" and draft["provenance"]["base_url"] == server.url
    assert load_corpus("lander", corpus_dir, check_sizes=False) == tiny_corpus(), "the corpus is not touched"
    assert not (corpus_dir / "lander.npz").exists() and "the corpus is unchanged" in proc.stdout
    assert "HTTP 500" in proc.stdout and "malformed reply" in proc.stdout
    assert "dropped 2 duplicates, 2 invalid" in proc.stdout
    assert all(r["path"] == "/v1/chat/completions" and r["auth"] == "Bearer sk-test" for r in server.requests)
    assert server.requests[-1]["body"]["model"] == "fake-model"

    draft_file = next((corpus_dir / "drafts").glob("lander_*.json"))
    merged = run_script(
        REPO / "gen_messages.py",
        *("--domain", "lander", "--backend", "file", "--input", draft_file, "--split", "train"),
        *("--messages-dir", corpus_dir, "--embeddings-dir", corpus_dir, "--no-check-sizes"),
    )
    corpus = load_corpus("lander", corpus_dir, check_sizes=False)
    original = tiny_corpus()["intents"]
    assert corpus["intents"]["left"]["train"][len(original["left"]["train"]) :] == new
    assert corpus["intents"]["left"]["test"] == original["left"]["test"], "the other split is not touched"
    assert {k: v for k, v in corpus["intents"].items() if k != "left"} == {k: v for k, v in original.items() if k != "left"}
    history = corpus["provenance"]["history"][-1]
    assert history["draft"]["model"] == "fake-model" and history["added"]["left"] == {"train": 4, "test": 0}
    assert (corpus_dir / "lander.npz").exists(), "embeddings are refreshed after the merge"
    assert "MANIFEST" not in merged.stdout, "a corpus outside data/ has no manifest to re-record"


def test_openai_backend_recovers_from_a_timeout(corpus_dir):
    server = FakeLLM([(200, ["too slow"], 3), (200, ["Keep off the left edge, please"], 0)])
    try:
        proc = run_openai(corpus_dir, server, "--intents", "left", "--n-per-intent", "1", "--split", "test")
    finally:
        server.close()
    draft = only_draft(corpus_dir)
    assert draft["intents"]["left"] == ["Keep off the left edge, please"]
    assert "too slow" not in json.dumps(draft)
    assert "retry 1/" in proc.stdout


def test_openai_failure_keeps_what_was_already_written(corpus_dir):
    server = FakeLLM([(200, ["Swing wide right, the left is a minefield"], 0)])  # then: 500 for ever
    try:
        proc = run_openai(
            corpus_dir, server, "--intents", "left", "right", "--n-per-intent", "1", "--max-retries", "2", check=False
        )
    finally:
        server.close()
    assert proc.returncode == 1 and "gave up after 3 attempts" in proc.stderr
    draft = only_draft(corpus_dir)  # valid JSON, with the first answer in it
    assert draft["intents"] == {"left": ["Swing wide right, the left is a minefield"]}
    assert load_corpus("lander", corpus_dir, check_sizes=False) == tiny_corpus()
    assert not list(corpus_dir.rglob(".tmp-*")), "no temporary files left behind"


def test_openai_client_error_is_not_retried(corpus_dir):
    server = FakeLLM([(401, {"error": "invalid api key"}, 0)])
    try:
        proc = run_openai(corpus_dir, server, "--intents", "left", check=False)
    finally:
        server.close()
    assert proc.returncode == 1 and "HTTP 401" in proc.stderr and "invalid api key" in proc.stderr
    assert len(server.requests) == 1


def test_file_backend_splits_by_style(tmp_path):
    drafts = {
        intent: [{"text": f"{intent} message number {k}", "style": "terse" if k % 2 else "long"} for k in range(12)]
        for intent in ("left", "right", "center", "none")
    }
    (tmp_path / "drafts.json").write_text(json.dumps(drafts))
    run_script(
        REPO / "gen_messages.py",
        "--backend",
        "file",
        "--input",
        tmp_path / "drafts.json",
        "--split",
        "auto",
        "--messages-dir",
        tmp_path,
        "--embeddings-dir",
        tmp_path,
        "--no-check-sizes",
    )
    corpus = load_corpus("lander", tmp_path, check_sizes=False)
    for intent, splits in corpus["intents"].items():
        assert len(splits["train"]) == 8 and len(splits["test"]) == 4
        styles = {int(t.rsplit(" ", 1)[1]) % 2 for t in splits["test"]}
        assert styles == {0, 1}, "each style is held out"
    assert {normalise(t) for s in corpus["intents"].values() for t in s["train"]}.isdisjoint(
        {normalise(t) for s in corpus["intents"].values() for t in s["test"]}
    )


def test_unknown_flags_are_refused():
    assert run_script(REPO / "gen_messages.py", "--no-such-flag", check=False).returncode == 2


def test_other_sbert_models_load_by_path_and_missing_ones_fail_clearly():
    from envs.sbert import resolve_sbert

    texts = ["keep right", "all clear"]
    by_path = embed(texts, sbert_model=resolve_sbert("all-MiniLM-L6-v2"))  # a local folder, as a user's model would be
    np.testing.assert_allclose(by_path, embed(texts), atol=1e-6)
    with pytest.raises(OSError, match="could not load the Sentence-BERT model"):
        embed(texts, sbert_model="/no/such/sbert-model")


def test_a_draft_of_another_domain_is_refused(tmp_path):
    (tmp_path / "lander.json").write_text(json.dumps(tiny_corpus()))
    (tmp_path / "draft.json").write_text(json.dumps({"draft_of": "merge", "provenance": {}, "intents": {"left": ["x"]}}))
    proc = run_script(
        REPO / "gen_messages.py",
        *("--domain", "lander", "--backend", "file", "--input", tmp_path / "draft.json"),
        *("--messages-dir", tmp_path, "--embeddings-dir", tmp_path, "--no-check-sizes"),
        check=False,
    )
    assert proc.returncode == 2 and "a draft of the merge corpus, not of lander" in proc.stderr
    assert load_corpus("lander", tmp_path, check_sizes=False) == tiny_corpus()


def test_record_files_updates_only_the_files_given(tmp_path):
    from envs.manifest import read_manifest, record_files, write_manifest

    (tmp_path / "a.json").write_text("a")
    (tmp_path / "b.npz").write_bytes(b"b")
    write_manifest(tmp_path)
    before = read_manifest(tmp_path / "MANIFEST.json")
    (tmp_path / "a.json").write_text("changed")
    record_files([tmp_path / "a.json"], tmp_path)
    after = read_manifest(tmp_path / "MANIFEST.json")
    assert after["b.npz"] == before["b.npz"] and after["a.json"]["bytes"] == len("changed")
    assert after == read_manifest(write_manifest(tmp_path))  # what rewriting the whole manifest gives


def test_an_endpoint_waits_as_gen_messages_does():
    # robustness.py times an LLM call with envs.llm.Endpoint, gen_messages.py asks with its Args: the same patience
    import dataclasses

    import gen_messages
    from envs.llm import Endpoint

    for field in dataclasses.fields(Endpoint):
        if field.default is not dataclasses.MISSING:
            assert getattr(gen_messages.Args(), field.name) == field.default, field.name
