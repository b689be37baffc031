"""The domain registry (envs/domains): each domain's module agrees with its corpus, its environment and its script."""

import importlib

import gymnasium as gym
import pytest
from conftest import REPO

from envs.domains import CORPORA, DOMAINS
from envs.messages import load_corpus


@pytest.mark.parametrize("name", list(CORPORA))
def test_a_corpus_has_its_domains_intents(name):
    domain = CORPORA[name]
    assert domain.name == name and tuple(load_corpus(name)["intents"]) == domain.intents
    assert set(domain.intent_briefs) == set(domain.intents) and domain.brief and domain.latent_dim > 0
    assert {intent for intent, _ in domain.keyword_rules} <= set(domain.intents)
    assert not domain.keyword_rules or domain.keyword_default in domain.intents
    assert set(domain.place_words) <= set(domain.intents)
    for template in (*domain.misleading, *domain.negations, *domain.train_misleading, *domain.train_negations):
        assert "{wrong}" in template
    assert not set(domain.misleading + domain.negations) & set(domain.train_misleading + domain.train_negations)


@pytest.mark.parametrize("name", list(DOMAINS))
def test_an_rl_domain_agrees_with_its_script(name):
    # the script's defaults are the domain's: its env, its paper budget, the paper VAE's latent as the message slot
    domain = DOMAINS[name]
    script = importlib.import_module(domain.script.removesuffix(".py"))
    args = script.Args()
    assert (script.DOMAIN, args.env_id, args.total_timesteps) == (name, domain.env_id, domain.total_timesteps)
    assert args.message_dim == domain.latent_dim and args.vae_checkpoint == name
    assert (REPO / domain.scripted).exists() and domain.read_scripted is not None
    spec = gym.spec(domain.env_id)  # registered from the domain (envs/__init__.py)
    assert (spec.entry_point, spec.max_episode_steps) == (domain.entry_point, domain.max_episode_steps)
    assert next(iter(domain.scenarios.values())) == {}, "the first scenario is the training one"
    assert set(domain.intent_facts) | set(domain.fact_intents) <= set(domain.facts)
    assert all(set(intents) <= set(domain.intents) for intents in domain.fact_intents.values())
