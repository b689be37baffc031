"""The wrong-intent partner (table1.py's wrong-message columns) and greedy vs sampled evaluation actions."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from envs.comm import CommWrapper, MessageSource
from envs.evaluation import evaluate_policy, returns_by_intent
from envs.messages import INTENTS
from envs.partners import UnreliablePartner, WrongIntentPartner, derangement
from ppo_comm_lander import Agent

LANDER_INTENTS = list(INTENTS["lander"])


@pytest.fixture(scope="module")
def lander_test():
    return MessageSource.from_corpus("lander", "test")


def oracle_lander(source, partner=None, message_every=1):
    return CommWrapper(gym.make("DangerZoneLander-v0"), "oracle", source, message_every=message_every, partner=partner)


def test_derangement_is_the_documented_cycle():
    assert derangement(INTENTS["lander"]) == {"left": "right", "right": "center", "center": "none", "none": "left"}
    assert derangement(INTENTS["merge"]) == {"left": "right", "right": "left"}
    for intents in INTENTS.values():
        wrong = derangement(intents)
        assert sorted(wrong.values()) == sorted(intents), "a permutation: every wrong name is used once"
        assert all(wrong[i] != i for i in intents), "no intent is named truthfully"
    with pytest.raises(ValueError, match="two intents"):
        derangement(["left"])


def test_wrong_intent_partner_names_the_deranged_intent(lander_test):
    wrong = derangement(LANDER_INTENTS)
    liar, truthful = oracle_lander(lander_test, WrongIntentPartner()), oracle_lander(lander_test, UnreliablePartner())
    for seed in range(8):
        intent = LANDER_INTENTS[seed % 4]
        obs, info = liar.reset(seed=seed, options={"zone": intent})
        true_obs, true_info = truthful.reset(seed=seed, options={"zone": intent})
        assert info["zone"] == intent and info["intent"] == wrong[intent]
        assert obs[8:].argmax() == LANDER_INTENTS.index(wrong[intent]), "the oracle slot is lied to as well"
        np.testing.assert_array_equal(obs[:8], true_obs[:8])  # the same episode, only the message differs
        # no random draw of its own: the phrasing sits where the truthful partner's would
        index = lander_test.phrasings[intent].index(true_info["message"])
        assert info["message"] == lander_test.phrasings[wrong[intent]][index]
        for _ in range(5):  # every utterance, never silent
            step_info = liar.step(0)[4]
            assert step_info["intent"] == wrong[intent] and step_info["message"] in lander_test.phrasings[wrong[intent]]
    again = oracle_lander(lander_test, WrongIntentPartner())
    assert (
        again.reset(seed=3, options={"zone": "center"})[1]["message"]
        == liar.reset(seed=3, options={"zone": "center"})[1]["message"]
    ), "deterministic"


def untrained_agent(seed=0):
    torch.manual_seed(seed)
    return Agent(8 + 4, 4)


def run(env, agent, actions, n=4, seed=500):
    episodes, _ = evaluate_policy(env, agent, LANDER_INTENTS, n, seed, "zone", actions=actions)
    return episodes


def test_sampled_actions_are_reproducible_and_differ_from_greedy(lander_test):
    env, agent = oracle_lander(lander_test), untrained_agent()
    sampled = run(env, agent, "sampled")
    assert run(env, agent, "sampled") == sampled, "the same agent and seeds give the same episodes"
    assert run(env, agent, "sampled", n=2) == sampled[:2], "episode k does not depend on how many are run"
    rotated, _ = evaluate_policy(env, agent, LANDER_INTENTS[1:] + LANDER_INTENTS[:1], 3, 501, "zone", actions="sampled")
    later = [{**e, "episode": e["episode"] + 1} for e in rotated]  # seeds 501-503 with their intents of the first run
    assert later == sampled[1:], "nor on the episodes before it: its generator is seeded with its own seed"
    greedy = run(env, agent, "greedy")
    assert [e["seed"] for e in greedy] == [e["seed"] for e in sampled]
    assert [(e["return"], e["length"]) for e in greedy] != [(e["return"], e["length"]) for e in sampled]
    other_seeds = run(env, agent, "sampled", seed=600)
    assert [e["return"] for e in other_seeds] != [e["return"] for e in sampled]
    with pytest.raises(ValueError, match="actions"):
        run(env, agent, "argmax")


def test_sampled_actions_follow_the_policy(lander_test):
    # a policy that (almost) always fires the main engine: sampling it gives the greedy episodes
    agent = untrained_agent()
    with torch.no_grad():
        agent.actor[-1].bias.copy_(torch.tensor([0.0, 0.0, 30.0, 0.0]))
    env = oracle_lander(lander_test)
    assert run(env, agent, "sampled", n=2) == run(env, agent, "greedy", n=2)


def test_an_agent_with_observation_normalisation_is_evaluated_on_normalised_observations(lander_test):
    # the same policy twice: once normalising its input (--norm-obs, statistics as training leaves them), once
    # with the normalisation folded into its first layers; both must fly the same episodes
    torch.manual_seed(1)
    normed = Agent(8 + 4, 4, norm_obs=True)
    # scales that are powers of two (and mean 0), so that folding them into the weights is exact in floating point
    std = torch.tensor([0.5, 2.0, 4.0, 0.5, 2.0, 4.0, 0.5, 2.0, 4.0, 0.5, 2.0, 4.0], dtype=torch.float64)
    with torch.no_grad():
        normed.obs_norm.var.copy_(std**2 - normed.obs_norm.eps)
        normed.actor[-1].weight.mul_(300.0)  # a decisive policy, so that its input matters to its actions
    folded = Agent(8 + 4, 4)
    folded.load_state_dict({k: v for k, v in normed.state_dict().items() if not k.startswith("obs_norm")})
    with torch.no_grad():
        for net in (folded.actor, folded.critic):
            net[0].weight.div_(std.float())
    env = oracle_lander(lander_test)
    for actions in ("greedy", "sampled"):
        assert run(env, normed, actions) == run(env, folded, actions), actions
    raw = Agent(8 + 4, 4)  # the normalising agent's network fed raw observations: another policy
    raw.load_state_dict({k: v for k, v in normed.state_dict().items() if not k.startswith("obs_norm")})
    assert [e["return"] for e in run(env, raw, "greedy")] != [e["return"] for e in run(env, normed, "greedy")]


def test_returns_by_intent():
    seeds = [
        [{"intent": "left", "return": 1.0}, {"intent": "right", "return": 2.0}, {"intent": "left", "return": 3.0}],
        [{"intent": "left", "return": 5.0}, {"intent": "right", "return": 6.0}],
    ]
    scores = returns_by_intent(seeds)
    assert list(scores) == ["left", "right"]
    assert [list(run) for run in scores["left"]] == [[1.0, 3.0], [5.0]]
    assert [list(run) for run in scores["right"]] == [[2.0], [6.0]]
