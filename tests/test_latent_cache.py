"""envs.latent_cache: the latents of message sources on disk, keyed by encoder and phrasings; hits never load
SBERT, anything changed misses, anything damaged warns and is recomputed."""

import json
import warnings

import numpy as np
import pytest
import torch
from conftest import REPO, run_script

from envs import latent_cache
from envs.comm import MessageSource, PrecomputedLatents
from envs.encoder import CachedEncoder, MessageEncoder, SbertEncoder
from envs.latent_cache import cache_dir, cache_key, encode_cached

PLAIN_VAE = REPO / "data" / "vae" / "lander_plain.pt"
TEXTS = ["keep right", "the left side is hot", "all clear", "cloud over the pad"]
ENCODERS = {"vae": (MessageEncoder, PLAIN_VAE), "sbert": (SbertEncoder, "all-MiniLM-L6-v2")}


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty cache directory of this test's own."""
    monkeypatch.setenv(latent_cache.CACHE_DIR_ENV, str(tmp_path / "cache"))
    return tmp_path / "cache" / "latents"


def entry(encoder, texts):
    return cache_dir() / f"{cache_key(encoder.cache_identity(), texts)}.npz"


def counted(encoder):
    """The lists of messages whose latents ``encoder`` had to compute (not found in the disk cache)."""
    calls, compute = [], encoder.compute_latents
    encoder.compute_latents = lambda messages: calls.append(list(messages)) or compute(messages)
    return calls


def no_sbert(monkeypatch):
    """From here on, any encoder that touches its SBERT model fails the test."""
    monkeypatch.setattr(CachedEncoder, "sbert", property(lambda self: pytest.fail("SBERT used on a cache hit")))


@pytest.mark.parametrize("kind", sorted(ENCODERS))
def test_hit_returns_identical_latents_without_loading_sbert(kind, cache, monkeypatch):
    encoder_class, spec = ENCODERS[kind]
    encoder = encoder_class(spec)
    cold = encode_cached(encoder, TEXTS)
    assert entry(encoder, TEXTS).is_file()
    np.testing.assert_array_equal(cold, encoder_class(spec).encode(TEXTS))  # what the encoder itself gives
    no_sbert(monkeypatch)
    fresh = encoder_class(spec)  # as in a new run: construction and the config checks need no SBERT either
    calls = counted(fresh)
    warm = encode_cached(fresh, TEXTS)
    np.testing.assert_array_equal(warm, cold)
    assert warm.dtype == np.float32 and calls == [] and fresh._sbert is None
    np.testing.assert_array_equal(fresh.encode_one(TEXTS[2]), cold[2])  # the in-memory cache learned them


def test_sources_and_the_comm_wrapper_read_the_cache(cache, monkeypatch):
    import gymnasium as gym

    import envs  # noqa: F401
    from envs.comm import CommWrapper

    source = MessageSource(
        "lander", {"left": TEXTS[:2], "right": ["keep left"], "center": TEXTS[3:], "none": TEXTS[2:3]}, "mine"
    )
    table = PrecomputedLatents(MessageEncoder(PLAIN_VAE), source).table
    wrapper = CommWrapper(gym.make("DangerZoneLander-v0"), "comm", source, encoder=MessageEncoder(PLAIN_VAE))
    no_sbert(monkeypatch)
    again = PrecomputedLatents(MessageEncoder(PLAIN_VAE), source).table
    assert list(again) == list(table) and all(np.array_equal(again[t], table[t]) for t in table)
    again = CommWrapper(gym.make("DangerZoneLander-v0"), "comm", source, encoder=MessageEncoder(PLAIN_VAE))
    for intent in source.phrasings:  # encoded one intent at a time, as before the cache (SBERT's batches differ
        np.testing.assert_array_equal(again.latents[intent], wrapper.latents[intent])  # in the last bits)


def test_encoders_of_frozen_sbert_share_its_embeddings(cache, monkeypatch):
    # a new plain VAE, or frozen SBERT itself, on phrasings another frozen-SBERT encoder has read: no SBERT pass
    expected = {
        "plain": MessageEncoder(PLAIN_VAE).encode(TEXTS),
        "sbert": SbertEncoder().encode(TEXTS),
        "intent-aware": MessageEncoder("lander").encode(TEXTS),
    }
    encode_cached(MessageEncoder(REPO / "data" / "vae" / "lander_plain_z8.pt"), TEXTS)
    with monkeypatch.context() as m:
        no_sbert(m)
        np.testing.assert_array_equal(encode_cached(MessageEncoder(PLAIN_VAE), TEXTS), expected["plain"])
        np.testing.assert_array_equal(encode_cached(SbertEncoder(), TEXTS), expected["sbert"])
    # an intent-aware encoder reads with its own fine-tuned SBERT, never with the frozen one's embeddings
    np.testing.assert_array_equal(encode_cached(MessageEncoder("lander"), TEXTS), expected["intent-aware"])


def misses(checkpoint, texts) -> bool:
    """Whether a new encoder of ``checkpoint`` (as in a new run) must compute the latents of ``texts``."""
    encoder = MessageEncoder(checkpoint)
    calls = counted(encoder)
    encode_cached(encoder, texts)
    return calls == [texts]


def test_other_phrasings_or_another_checkpoint_miss(cache, tmp_path):
    from envs.vae import load_checkpoint, save_checkpoint

    assert misses(PLAIN_VAE, TEXTS) and not misses(PLAIN_VAE, TEXTS)
    assert misses(PLAIN_VAE, TEXTS[:3] + ["cloud above the pad"])  # one phrasing changed
    assert misses(PLAIN_VAE, TEXTS[::-1])  # the same phrasings in another order: another table
    assert misses(PLAIN_VAE, TEXTS[:3])
    copy = tmp_path / "copy.pt"
    copy.write_bytes(PLAIN_VAE.read_bytes())
    assert not misses(copy, TEXTS), "the identity is the checkpoint's content, not its path"

    model, checkpoint = load_checkpoint(PLAIN_VAE)
    with torch.no_grad():
        model.mu.bias += 0.5  # retrained, in effect
    retrained = tmp_path / "retrained.pt"
    save_checkpoint(retrained, model, checkpoint["embedding_mean"], checkpoint["embedding_std"], checkpoint["config"])
    assert misses(retrained, TEXTS)
    np.testing.assert_allclose(
        encode_cached(MessageEncoder(retrained), TEXTS), encode_cached(MessageEncoder(PLAIN_VAE), TEXTS) + 0.5, atol=1e-5
    )


def test_a_format_bump_or_other_sbert_model_misses(monkeypatch):
    encoder = MessageEncoder(PLAIN_VAE)
    key = cache_key(encoder.cache_identity(), TEXTS)
    monkeypatch.setattr(latent_cache, "FORMAT", latent_cache.FORMAT + 1)
    assert cache_key(encoder.cache_identity(), TEXTS) != key
    monkeypatch.undo()
    assert cache_key(encoder.cache_identity(), TEXTS) == key
    other = dict(encoder.cache_identity(), sbert="/models/another-sbert")
    assert cache_key(other, TEXTS) != key
    assert SbertEncoder().cache_identity() != encoder.cache_identity()


def truncate(path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def garbage(path):
    path.write_bytes(b"not an npz at all")


def other_latents(path):  # an intact file whose latents do not match the digest stored beside them
    with np.load(path) as data:
        arrays = dict(data)
    arrays["latents"] = arrays["latents"] + 1
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def other_key(path):  # a file that is consistent in itself but was made for other phrasings
    with np.load(path) as data:
        arrays = dict(data)
    arrays["key"] = np.array("0" * 64)
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def wrong_shape(path):
    with np.load(path) as data:
        arrays = dict(data)
    arrays["latents"] = arrays["latents"][:2]
    arrays["digest"] = np.array(latent_cache.digest(arrays["latents"]))
    with open(path, "wb") as f:
        np.savez(f, **arrays)


@pytest.mark.parametrize(
    "damage, match",
    [
        (truncate, "cannot be read"),
        (garbage, "cannot be read"),
        (other_latents, "do not match their digest"),
        (other_key, "latents of another key"),
        (wrong_shape, "shape"),
    ],
)
def test_a_damaged_entry_warns_and_is_recomputed(damage, match, cache):
    encoder = MessageEncoder(PLAIN_VAE)
    cold = encode_cached(encoder, TEXTS)
    path = entry(encoder, TEXTS)
    damage(path)
    fresh = MessageEncoder(PLAIN_VAE)
    calls = counted(fresh)
    with pytest.warns(UserWarning, match=match):
        again = encode_cached(fresh, TEXTS)
    assert calls == [TEXTS], "the damaged entry was used"
    np.testing.assert_allclose(again, cold, atol=1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        third = MessageEncoder(PLAIN_VAE)
        calls = counted(third)
        np.testing.assert_array_equal(encode_cached(third, TEXTS), again)  # rewritten, and good again
    assert calls == []


def test_an_entry_is_written_atomically(cache, monkeypatch):
    encoder = MessageEncoder(PLAIN_VAE)
    good = encode_cached(encoder, TEXTS)
    path = entry(encoder, TEXTS)
    files = lambda: sorted(p for p in cache.iterdir() if p.suffix != ".lock")  # noqa: E731 (a miss leaves its lock)
    before, entries = path.read_bytes(), files()

    def crash(f, **arrays):  # dies half-way through writing the file
        f.write(b"PK\x03\x04 half an entry")
        raise KeyboardInterrupt

    monkeypatch.setattr(latent_cache.np, "savez", crash)
    key = cache_key(encoder.cache_identity(), TEXTS)
    with pytest.raises(KeyboardInterrupt):
        latent_cache.write_entry(path, key, encoder.cache_identity(), good + 1)
    assert path.read_bytes() == before and files() == entries, "no partial file, no temporary left"
    with pytest.raises(KeyboardInterrupt):
        encode_cached(MessageEncoder(PLAIN_VAE), TEXTS[:2])
    assert files() == entries


def test_the_environment_variable_moves_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv(latent_cache.CACHE_DIR_ENV, str(tmp_path / "elsewhere"))
    assert cache_dir() == tmp_path / "elsewhere" / "latents"
    encode_cached(MessageEncoder(PLAIN_VAE), TEXTS)
    assert entry(MessageEncoder(PLAIN_VAE), TEXTS).parent == tmp_path / "elsewhere" / "latents"
    assert entry(MessageEncoder(PLAIN_VAE), TEXTS).is_file()
    monkeypatch.delenv(latent_cache.CACHE_DIR_ENV)
    assert cache_dir() == REPO / ".cache" / "latents"
    assert ".cache/" in (REPO / ".gitignore").read_text().splitlines(), "the default cache must be git-ignored"
    unwritable = tmp_path / "a_file"
    unwritable.write_text("")
    monkeypatch.setenv(latent_cache.CACHE_DIR_ENV, str(unwritable))
    with pytest.warns(UserWarning, match="could not write"):
        latents = encode_cached(MessageEncoder(PLAIN_VAE), TEXTS)  # the run goes on without the cache
    assert latents.shape == (4, 2)


def test_keyword_rules_and_latent_tables_are_not_cached(cache):
    from envs.encoder import KeywordEncoder

    np.testing.assert_array_equal(encode_cached(KeywordEncoder("lander"), TEXTS), KeywordEncoder("lander").encode(TEXTS))
    source = MessageSource("lander", {"left": TEXTS[:1], "right": TEXTS[1:2], "center": TEXTS[2:3], "none": TEXTS[3:]}, "mine")
    table = PrecomputedLatents(KeywordEncoder("lander"), source)
    encode_cached(table, TEXTS)
    assert not cache.exists()
    with pytest.raises(TypeError, match="not a single str"):
        encode_cached(MessageEncoder(PLAIN_VAE), "keep right")


def test_sbert_dimension_from_files(tmp_path):
    from envs.sbert import load_sbert, sbert_dimension, sbert_dimension_from_files

    assert sbert_dimension_from_files() == sbert_dimension(load_sbert()) == 384
    model = tmp_path / "model"
    (model / "1_Pooling").mkdir(parents=True)
    (model / "2_Dense").mkdir()
    modules = [
        {"path": "", "type": "sentence_transformers.models.Transformer"},
        {"path": "1_Pooling", "type": "sentence_transformers.models.Pooling"},
        {"path": "2_Dense", "type": "sentence_transformers.models.Dense"},
        {"path": "3_Normalize", "type": "sentence_transformers.models.Normalize"},
    ]
    (model / "modules.json").write_text(json.dumps(modules))
    (model / "1_Pooling" / "config.json").write_text(
        json.dumps({"word_embedding_dimension": 768, "pooling_mode_mean_tokens": True, "pooling_mode_max_tokens": True})
    )
    (model / "2_Dense" / "config.json").write_text(json.dumps({"in_features": 1536, "out_features": 256}))
    assert sbert_dimension_from_files(str(model)) == 256
    (model / "modules.json").write_text(json.dumps(modules[:2]))
    assert sbert_dimension_from_files(str(model)) == 2 * 768
    (model / "1_Pooling" / "config.json").write_text(json.dumps({"embedding_dimension": 512, "pooling_mode": "cls"}))
    assert sbert_dimension_from_files(str(model)) == 512
    (model / "modules.json").write_text(json.dumps([{"path": "x", "type": "my_package.MyPooling"}]))
    assert sbert_dimension_from_files(str(model)) is None  # unknown: the model is loaded to ask it
    assert sbert_dimension_from_files(str(tmp_path / "missing")) is None


def test_a_run_with_cached_latents_never_loads_sbert(cache, tmp_path):
    # the PPO script end to end, as a user starts it, after its phrasings were encoded here: training builds its
    # latent table of the training phrasings, evaluation encodes the evaluation ones intent by intent
    mine = tmp_path / "mine.json"
    mine.write_text(
        json.dumps(
            {
                "left": ["the left is lava"],
                "right": ["the right is lava"],
                "center": ["lava over the pad"],
                "none": ["no lava anywhere"],
            }
        )
    )
    source = MessageSource.from_file(mine, "lander")
    PrecomputedLatents(MessageEncoder(PLAIN_VAE), source)
    for phrasings in source.phrasings.values():
        encode_cached(MessageEncoder(PLAIN_VAE), phrasings)
    entries = sorted(cache.iterdir())
    watch = (
        "import os, runpy, sys; sys.argv = sys.argv[1:]; sys.path.insert(0, os.path.dirname(sys.argv[0])); "
        "runpy.run_path(sys.argv[0], run_name='__main__'); "
        "print('SBERT loaded' if 'sentence_transformers' in sys.modules else 'SBERT not loaded')"
    )
    proc = run_script(
        "-c",
        watch,
        REPO / "ppo_comm_lander.py",
        "--vae-checkpoint",
        PLAIN_VAE,
        "--train-messages",
        mine,
        "--eval-messages",
        mine,
        "--total-timesteps",
        "128",
        "--num-envs",
        "1",
        "--num-steps",
        "128",
        "--eval-episodes",
        "1",
        cwd=tmp_path,
        env={latent_cache.CACHE_DIR_ENV: str(cache.parent)},
    )
    assert proc.stdout.splitlines()[-1] == "SBERT not loaded", proc.stdout
    assert "eval on" in proc.stdout and sorted(cache.iterdir()) == entries, "no other entry was needed"


def test_a_second_process_waits_for_an_entry_being_computed_and_reads_it(cache):
    # two runs of a sweep started together on one corpus: the second waits for the first's entry, then reads it
    # (a thread opens the lock file anew, so its flock waits as another process's would)
    import threading

    from envs.encoder import SbertEncoder

    encoder = SbertEncoder()
    key = cache_key(encoder.cache_identity(), TEXTS)
    path = cache_dir() / f"{key}.npz"
    computed = []
    encoder.compute_latents = lambda texts: computed.append(texts) or np.ones((len(texts), encoder.latent_dim), np.float32)
    read = {}
    with latent_cache.entry_lock(path):  # "the first process" holds the lock while it computes
        other = threading.Thread(target=lambda: read.update(latents=encode_cached(encoder, TEXTS)))
        other.start()
        other.join(timeout=1.0)
        assert other.is_alive(), "the second one waits for the lock"
        written = np.full((len(TEXTS), encoder.latent_dim), 2.0, np.float32)
        latent_cache.write_entry(path, key, encoder.cache_identity(), written)
    other.join(timeout=30)
    assert not computed, "it read the entry instead of computing it again"
    np.testing.assert_array_equal(read["latents"], written)
