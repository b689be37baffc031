"""Unreliable partners, unseen scenarios, the keyword baseline, and robustness.py on a tiny fixture of agents."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import REPO, make_agent, run_script

import envs  # noqa: F401
from envs import experiments
from envs.comm import CommWrapper, MessageSource
from envs.keywords import KeywordIntentClassifier
from envs.lander import DangerZoneLander
from envs.messages import INTENTS, validate_message
from envs.partners import CHATTER, UnreliablePartner, add_chatter, add_typos, noisy_source


@pytest.fixture(scope="module")
def lander_test():
    return MessageSource.from_corpus("lander", "test")


def test_typos_and_chatter():
    rng = np.random.default_rng(0)
    text = "Danger zone on the left side, keep well to the right of it."
    assert add_typos(text, 0.0, rng) == text and add_chatter(text, 0.0, rng) == text
    noisy = add_typos(text, 0.3, np.random.default_rng(1))
    assert noisy != text and noisy == add_typos(text, 0.3, np.random.default_rng(1))
    changed = sum(a != b for a, b in zip(noisy, text))
    assert changed > 5, "30% of the letters should be hit"
    assert add_typos("x", 1.0, np.random.default_rng(3)).strip(), "never left without letters"
    chatty = add_chatter(text, 1.0, rng)
    assert text in chatty and any(c in chatty for c in CHATTER)
    with pytest.raises(ValueError, match="typo rate"):
        add_typos(text, 1.5, rng)


@pytest.mark.parametrize("domain", ["lander", "merge"])
def test_noisy_sources_are_valid_and_reproducible(domain):
    test = MessageSource.from_corpus(domain, "test")
    noisy = noisy_source(test, typo_rate=0.3, chatter_rate=1.0, seed=7)  # MessageSource validates every phrasing
    assert all(validate_message(t) is None for ts in noisy.phrasings.values() for t in ts)
    assert noisy.phrasings == noisy_source(test, typo_rate=0.3, chatter_rate=1.0, seed=7).phrasings
    differs = np.mean([a != b for i in test.phrasings for a, b in zip(test.phrasings[i], noisy.phrasings[i])])
    assert differs > 0.95 and {len(v) for v in noisy.phrasings.values()} == {len(v) for v in test.phrasings.values()}


def test_noisy_training_copies_use_training_sentences_only(lander_test):
    """The training partner of --train-noise-copies: the phrasings it was given first, then noisy copies of
    them, reproducible from the seed, with no sentence of an evaluation's chatter, misleading or negating sets."""
    import re

    from envs.domains import DOMAINS
    from envs.partners import with_noisy_copies

    small = MessageSource("lander", {i: texts[:20] for i, texts in lander_test.phrasings.items()}, "small")
    noisy = with_noisy_copies(small, 3, seed=4)  # MessageSource validates every phrasing
    assert noisy.phrasings == with_noisy_copies(small, 3, seed=4).phrasings
    assert noisy.phrasings != with_noisy_copies(small, 3, seed=5).phrasings
    assert with_noisy_copies(small, 0, seed=4).phrasings == small.phrasings
    templates = DOMAINS["lander"].misleading + DOMAINS["lander"].negations
    evaluation = [re.escape(s) for s in CHATTER] + [re.escape(t).replace(r"\{wrong\}", r"\w+") for t in templates]
    for intent, texts in small.phrasings.items():
        assert noisy.phrasings[intent][: len(texts)] == texts and len(noisy.phrasings[intent]) == 4 * len(texts)
        pairs = list(zip(noisy.phrasings[intent][len(texts) :], texts * 3))
        assert np.mean([copy != text for copy, text in pairs]) > 0.9
        for copy, text in pairs:
            assert not any(re.search(e, copy) and not re.search(e, text) for e in evaluation), copy
    with pytest.raises(ValueError, match="copies"):
        with_noisy_copies(small, -1, seed=4)


@pytest.mark.parametrize("domain", ["lander", "merge", "overcooked"])
def test_harder_noise_names_only_wrong_intents(domain):
    """Misleading chatter and negations add one clause that names a place of another intent of the domain
    (never the true one, never a place the domain lacks), reproducibly; rates of 0 leave the older
    corruptions exactly as they were (their latents are cached under the same names)."""
    import re

    from envs.domains import DOMAINS

    test = MessageSource.from_corpus(domain, "test")
    places = DOMAINS[domain].place_words
    every = {w for spec in DOMAINS.values() for words in spec.place_words.values() for w in words}
    place = re.compile(r"\b(" + "|".join(sorted(every)) + r")\b")
    for rate, templates in (("misleading_rate", DOMAINS[domain].misleading), ("negation_rate", DOMAINS[domain].negations)):
        noisy = noisy_source(test, seed=7, **{rate: 1.0})  # MessageSource validates every phrasing
        assert noisy.phrasings == noisy_source(test, seed=7, **{rate: 1.0}).phrasings
        added = 0
        for intent in test.phrasings:
            for clean, text in zip(test.phrasings[intent], noisy.phrasings[intent]):
                if text == clean:
                    continue  # only where any clause would make the message too long
                added += 1
                clause = text[: -len(clean)].strip() if text.endswith(clean) else text[len(clean) :].strip()
                assert any(re.fullmatch(re.escape(tp).replace(r"\{wrong\}", r"\w+"), clause) for tp in templates)
                named = set(place.findall(clause))
                assert len(named) == 1 and not named & set(places.get(intent, ()))
                assert all(any(w in places.get(i, ()) for i in INTENTS[domain]) for w in named)
        assert added >= 0.99 * sum(len(v) for v in test.phrasings.values())
    old = noisy_source(test, typo_rate=0.2, chatter_rate=0.5, seed=7)
    assert old.name == noisy_source(test, 0.2, 0.5, 7, misleading_rate=0, negation_rate=0).name
    rng = np.random.default_rng([7, 104729])  # the older corruption, spelt out
    assert old.phrasings == {
        i: [add_chatter(add_typos(x, 0.2, rng), 0.5, rng) for x in texts] for i, texts in test.phrasings.items()
    }


def wrapped(mode, source, partner, message_every=1):
    return CommWrapper(
        gym.make("DangerZoneLander-v0"),
        mode,
        source,
        message_every=message_every,
        intent_key="zone",
        message_dim=2,
        partner=partner,
    )


def test_truthful_partner_changes_nothing(lander_test):
    a, b = wrapped("oracle", lander_test, None), wrapped("oracle", lander_test, UnreliablePartner())
    for seed in range(5):
        (obs_a, info_a), (obs_b, info_b) = a.reset(seed=seed), b.reset(seed=seed)
        np.testing.assert_array_equal(obs_a, obs_b)
        assert info_a["message"] == info_b["message"]
        for _ in range(5):
            np.testing.assert_array_equal(a.step(0)[0], b.step(0)[0])


def test_deceptive_partner(lander_test):
    env = wrapped("oracle", lander_test, UnreliablePartner(deception=1.0))
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        assert info["intent"] != info["zone"] and info["message"] in lander_test.phrasings[info["intent"]]
        assert obs[8:].argmax() == ["left", "right", "center", "none"].index(info["intent"]), "the oracle is lied to"
        for _ in range(3):
            assert env.step(0)[4]["intent"] == info["intent"], "one lie per episode"
    half = wrapped("none", lander_test, UnreliablePartner(deception=0.5))
    lies = np.mean([info["intent"] != info["zone"] for info in (half.reset(seed=s)[1] for s in range(400))])
    assert 0.42 < lies < 0.58
    population = wrapped("none", lander_test, UnreliablePartner(deception=(0.0, 0.5)))
    lies = np.mean([info["intent"] != info["zone"] for info in (population.reset(seed=s)[1] for s in range(400))])
    assert 0.18 < lies < 0.32, "a rate drawn per episode from [0, 0.5] lies a quarter of the time"
    with pytest.raises(ValueError, match="deception"):
        UnreliablePartner(deception=(0.6, 0.2))


def test_silent_partner(lander_test):
    env = wrapped("oracle", lander_test, UnreliablePartner(silence=1.0))
    obs, info = env.reset(seed=0)
    assert not obs[8:].any() and info["message"] == "" and info["intent"] == ""
    half = wrapped("oracle", lander_test, UnreliablePartner(silence=0.5))
    half.reset(seed=1)
    silent = [not half.step(0)[0][8:].any() for _ in range(200)]
    assert 0.38 < np.mean(silent) < 0.62


def test_unseen_zone_geometry():
    trained, moved = DangerZoneLander(), DangerZoneLander(zone_geometry={"left": (-1.0, 0.08, 0.1, 0.8)})
    for env in (trained, moved):
        env.reset(seed=0, options={"zone": "left"})
    assert moved.zone_boxes["left"] == (-1.0, 0.08, 0.1, 0.8) and moved.zone_boxes["right"] == trained.zone_boxes["right"]
    first_inside = []  # the whole width, at two altitudes: falling, the lower box is entered later
    wide_high = DangerZoneLander(zone_geometry={"left": (-1.0, 1.0, 0.3, 1.0)})
    wide_low = DangerZoneLander(zone_geometry={"left": (-1.0, 1.0, 0.1, 0.8)})
    for env in (wide_high, wide_low):
        env.reset(seed=0, options={"zone": "left"})
        inside, terminated = [], False
        while not terminated and len(inside) < 300:
            _, _, terminated, _, info = env.step(0)
            inside.append(info["in_zone"])
        assert True in inside
        first_inside.append(inside.index(True))
    assert first_inside[1] > first_inside[0]
    with pytest.raises(ValueError, match="unknown zone"):
        DangerZoneLander(zone_geometry={"top": (0, 1, 0, 1)})
    with pytest.raises(ValueError, match="min < max"):
        DangerZoneLander(zone_geometry={"left": (0.5, 0.1, 0, 1)})


def test_keyword_rules():
    lander, merge = KeywordIntentClassifier("lander"), KeywordIntentClassifier("merge")
    assert lander.predict(["Danger on the LEFT!", "all clear, come down", "cloud over the pad", "hmm"]) == [
        "left",
        "none",
        "center",
        "none",
    ]
    assert lander.predict(["The safe lane is on the right."]) == ["right"], "rigid: no reading of meaning"
    assert merge.predict(["car merging from the right", "left cut-in", "someone at three o'clock"]) == [
        "right",
        "left",
        "left",
    ]
    cooks = KeywordIntentClassifier("overcooked").predict(["ONION SOUP", "two onions and a tomato", "all red", "hm"])
    assert cooks == ["onion", "mixed", "onion", "onion"], "rigid: all red is tomato soup, unread"
    with pytest.raises(TypeError):
        lander.predict("left")
    with pytest.raises(ValueError, match="no keyword rules"):
        KeywordIntentClassifier("atari")


def test_baseline_encoders():
    from envs.encoder import KeywordEncoder, SbertEncoder, load_encoder
    from envs.sbert import embed

    messages = ["Danger on the LEFT!", "all clear, come down", "cloud over the pad", "hmm"]
    keywords = load_encoder("keywords", "lander", latent_dim=4)
    assert isinstance(keywords, KeywordEncoder) and keywords.latent_dim == 4
    np.testing.assert_array_equal(keywords.encode(messages), np.eye(4, dtype=np.float32)[[0, 3, 2, 3]])
    assert keywords.classifier.intents == ["left", "right", "center", "none"]
    sbert = load_encoder("sbert", "merge")
    assert isinstance(sbert, SbertEncoder) and sbert.latent_dim == 384
    vectors = sbert.encode(messages)
    np.testing.assert_allclose(vectors, embed(messages) * np.sqrt(384), rtol=1e-5, atol=1e-5)
    assert 0.5 < vectors.std() < 1.5 and np.abs(vectors).max() < 10  # VAE-latent-like spread, inside the slot bound
    np.testing.assert_array_equal(sbert.encode_one(messages[0]), vectors[0])
    with pytest.raises(ValueError, match="pass --message-dim 384"):
        load_encoder("sbert", "merge", latent_dim=32)
    with pytest.raises(ValueError, match="empty"):
        keywords.encode(["  "])
    with pytest.raises(TypeError):
        sbert.encode("left")


def test_scripts_train_with_baseline_encoders(tmp_path):
    from conftest import find_run

    run_script(
        REPO / "ppo_comm_merge.py",
        "--vae-checkpoint",
        "keywords",
        "--message-dim",
        "2",
        "--total-timesteps",
        "256",
        "--num-envs",
        "2",
        "--no-async-envs",
        "--eval-episodes",
        "2",
        cwd=tmp_path,
    )
    run = find_run(tmp_path, "SideMerge-v0__ppo_comm_merge", "comm")
    saved = torch.load(run / "agent.pt", weights_only=True)
    assert saved["obs_dim"] == 25 + 2 and saved["args"]["vae_checkpoint"] == "keywords"
    assert experiments.condition_of(saved["args"]) == "comm_keywords"
    bad = run_script(
        REPO / "ppo_comm_merge.py", "--vae-checkpoint", "keywords", "--total-timesteps", "512", cwd=tmp_path, check=False
    )
    assert bad.returncode != 0 and "pass --message-dim 2" in bad.stderr


def test_the_command_line_refuses_an_unknown_preset():
    # the real command line (a fresh interpreter): tyro's choices, exit code 2, no traceback
    proc = run_script(REPO / "robustness.py", "--preset", "sb3", check=False, subprocess_=True)
    assert proc.returncode == 2 and "sb3" in proc.stderr and "Traceback" not in proc.stderr


@pytest.fixture(scope="module")
def robustness_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("robust")
    for domain in ("lander", "merge"):
        (root / "agents" / domain).mkdir(parents=True)
        for condition, mode in (("none", "none"), ("comm_plain", "comm"), ("oracle", "oracle")):
            make_agent(domain, mode, 1, root / "agents" / domain / f"{condition}_seed1.pt")
        make_agent(domain, "comm", 1, root / "agents" / domain / "comm_population_seed1.pt", partner_deception=(0.0, 0.5))
    make_agent(
        "merge", "comm", 1, root / "agents" / "merge" / "comm_keywords_seed1.pt", vae_checkpoint="keywords", message_dim=2
    )
    proc = run_script(
        REPO / "robustness.py",
        "--agents-dir",
        root / "agents",
        "--out-dir",
        root / "out",
        "--episodes",
        "4",
        "--jobs",
        "2",
        "--phrasings-per-intent",
        "4",
        "--timing-repeats",
        "3",
    )
    return root, proc, json.loads((root / "out" / "robustness.json").read_text())


def test_robustness_tables_and_plots(robustness_run):
    root, proc, result = robustness_run
    assert "# Robustness" in proc.stdout and (root / "out" / "robustness.md").exists()
    for name in ("robustness_partners.png", "robustness_encoders.png"):
        assert (root / "out" / name).read_bytes()[:4] == b"\x89PNG"
    assert "lander/comm" in result["runs"]["scenarios"]["lander"]["missing"]
    assert result["runs"]["partners"]["merge"]["agents"]["oracle"] == ["oracle_seed1.pt"]
    assert result["runs"]["partners"]["merge"]["preset"] == "paper"
    for domain in ("lander", "merge"):
        scenarios = result["scenarios"][domain]
        assert list(scenarios) == list(result["scenarios_defined"][domain])
        curves = result["partners"][domain]
        assert set(curves) == {"typos", "chatter", "deception", "silence"}
        for kind, levels in curves.items():
            assert [float(x) for x in levels] == result["partner_levels"][kind]
            # what the none agent sees never depends on the partner; the oracle never reads the wording
            assert len({row["none"]["mean"] for row in levels.values()}) == 1
            if kind in ("typos", "chatter"):
                assert len({row["oracle"]["mean"] for row in levels.values()}) == 1
            for row in levels.values():
                assert row["comm_plain"]["episodes"] == 4 and "vs_none" in row["comm_plain"]
        encoders = result["encoders"][domain]["encoders"]
        assert {
            "keyword rules (templated baseline)",
            "intent-aware (LoRA SBERT + VAE), " + ("2-d" if domain == "lander" else "32-d"),
        } <= set(encoders)
        assert all(0.0 <= acc <= 1.0 for row in encoders.values() for acc in row.values())
        assert result["timing"][domain]["policy only"]["median_ms"] > 0
    assert "not measured" in result["timing"]["llm"]
    # the keyword-encoder agent: evaluated with the partners, tabled with the encoders, not with the partners
    markdown = (root / "out" / "robustness.md").read_text()
    assert "- partners / merge: commit" in markdown and "agents of the paper preset" in markdown
    assert "comm_keywords" in result["partners"]["merge"]["typos"]["0.1"]
    assert "comm_keywords" not in result["scenarios"]["merge"]["early merge (120-180 m)"]
    assert "## Encoders: merge, RL evaluation return" in markdown
    assert "## Encoders: lander, RL evaluation return" not in markdown  # no agent of another encoder there
    assert "keyword rules (templated baseline) (`comm_keywords`) | 1 |" in markdown
    assert "lander/comm_plain_z2" not in result["runs"]["partners"]["lander"]["missing"]
    assert "lander/comm_sbert" in result["runs"]["partners"]["lander"]["missing"]


def test_robustness_evaluates_a_cook_that_speaks(tmp_path):
    # the Overcooked two-way cook keeps its voice under every partner; untrained, it still tells the waiter a pot
    # two times in three, and the waiter cooks: the silent untrained cook makes nothing
    (tmp_path / "agents" / "overcooked").mkdir(parents=True)
    make_agent("overcooked", "none", 1, tmp_path / "agents" / "overcooked" / "none_seed1.pt")
    make_agent("overcooked", "comm", 1, tmp_path / "agents" / "overcooked" / "two_way_seed1.pt", speak_every=1)
    argv = ("--sections", "partners", "--domains", "overcooked", "--conditions", "none", "two_way", "--jobs", "1")
    run_script(
        REPO / "robustness.py",
        *argv,
        *("--agents-dir", tmp_path / "agents", "--out-dir", tmp_path / "out", "--episodes", "3"),
        *("--phrasings-per-intent", "3", "--no-keep-previous"),
    )
    curves = json.loads((tmp_path / "out" / "robustness.json").read_text())["partners"]["overcooked"]
    clean = curves["typos"]["0"]
    assert clean["none"]["mean"] == 0.0 and clean["two_way"]["mean"] > 0.0
    assert "| partner | level | none | two_way |" in (tmp_path / "out" / "robustness.md").read_text()


def test_robustness_silence_equals_no_message(robustness_run):
    # a comm agent whose partner never speaks sees exactly what the same weights see in mode none
    import robustness
    from envs.comm import PrecomputedLatents
    from envs.encoder import MessageEncoder

    root, _, result = robustness_run
    path = str(root / "agents" / "merge" / "comm_plain_seed1.pt")
    test = robustness.corpus_source("merge", "test", 4)  # the phrasings of robustness_run: its latents are cached
    latents = PrecomputedLatents(MessageEncoder(torch.load(path, weights_only=True)["args"]["vae_checkpoint"]), test)
    silent = robustness.evaluate_setting(("merge", path, test, latents, {}, UnreliablePartner(silence=1.0), 4, 200_000))
    saved = torch.load(path, weights_only=True)
    saved["args"]["comm_mode"] = "none"
    torch.save(saved, root / "as_none.pt")
    none = robustness.evaluate_setting(("merge", str(root / "as_none.pt"), test, None, {}, None, 4, 200_000))
    assert [r["return"] for r in silent] == [r["return"] for r in none]
    assert np.mean([r["return"] for r in silent]) == pytest.approx(
        result["partners"]["merge"]["silence"]["1"]["comm_plain"]["mean"]
    )


def test_robustness_keeps_what_it_does_not_recompute(robustness_run):
    root, _, before = robustness_run
    run_script(
        REPO / "robustness.py",
        "--sections",
        "timing",
        "--domains",
        "merge",
        "--out-dir",
        root / "out",
        "--timing-repeats",
        "2",
    )
    after = json.loads((root / "out" / "robustness.json").read_text())
    assert after["partners"] == before["partners"] and after["encoders"] == before["encoders"]
    assert after["timing"]["lander"] == before["timing"]["lander"]
    assert after["timing"]["merge"]["policy only"]["repeats"] == 2 != before["timing"]["merge"]["policy only"]["repeats"]
    assert "## Unreliable partners: merge" in (root / "out" / "robustness.md").read_text()
    fresh = root / "fresh"
    run_script(
        REPO / "robustness.py",
        "--sections",
        "timing",
        "--domains",
        "merge",
        "--out-dir",
        fresh,
        "--timing-repeats",
        "2",
        "--no-keep-previous",
    )
    assert set(json.loads((fresh / "robustness.json").read_text())) >= {"timing"}
    assert "partners" not in json.loads((fresh / "robustness.json").read_text())


def test_llm_call_is_timed_against_a_loopback_endpoint(tmp_path):
    from conftest import FakeLLM, chat

    with FakeLLM([(200, chat("left"), 0)] * 4) as server:  # a warm-up call, then 3 timed ones (a 5th gets a 500)
        run_script(
            REPO / "robustness.py",
            *("--sections", "timing", "--domains", "merge", "--timing-repeats", "3", "--out-dir", tmp_path),
            *("--llm-base-url", server.url, "--llm-model", "fake"),
        )
    asked = [request["body"] for request in server.requests]
    timing = json.loads((tmp_path / "robustness.json").read_text())["timing"]
    assert timing["merge"]["LLM chat completion alone (the intent of the message)"]["repeats"] == 3
    assert "llm" not in timing and len(asked) == 4  # a warm-up call, then 3 timed ones
    assert asked[0]["model"] == "fake" and "Which of left, right" in asked[0]["messages"][0]["content"]


def test_robustness_train_trains_and_ships_what_is_missing(tmp_path):
    proc = run_script(
        REPO / "robustness.py",
        "--train",
        "--domains",
        "merge",
        "--total-timesteps",
        "512",
        "--seeds",
        "1",
        "--encoder-seeds",
        "1",
        "--jobs",
        "2",
        "--runs-dir",
        tmp_path / "runs",
        "--agents-dir",
        tmp_path / "agents",
        "--out-dir",
        tmp_path / "out",
        "--sections",
        "partners",
        "--episodes",
        "2",
        "--phrasings-per-intent",
        "4",
    )
    shipped = sorted(p.name for p in (tmp_path / "agents" / "merge").glob("*.pt"))
    assert shipped == [
        "comm_keywords_seed1.pt",
        "comm_plain_z2_seed1.pt",
        "comm_plain_z8_seed1.pt",
        "comm_population_seed1.pt",
        "comm_sbert_seed1.pt",
    ], proc.stdout
    saved = torch.load(tmp_path / "agents" / "merge" / "comm_sbert_seed1.pt", weights_only=True)
    assert saved["args"]["message_dim"] == 384 and saved["args"]["total_timesteps"] == 512
    assert "5 runs to train" in proc.stdout
    result = json.loads((tmp_path / "out" / "robustness.json").read_text())
    assert result["partners"]["merge"]["typos"]["0.3"]["comm_sbert"]["episodes"] == 2
    assert "## Encoders: merge, RL evaluation return" in (tmp_path / "out" / "robustness.md").read_text()
