"""KitchenOrders-v0 (envs/overcooked.py): the kitchen, the waiter, and what the order is worth to scripted cooks."""

import gymnasium as gym
import numpy as np
import pytest
from overcooked.mdp.actions import Action, Direction

import envs  # noqa: F401
from envs.overcooked import ACTIONS, ORDERS, SOUP_REWARD, KitchenOrdersEnv
from envs.overcooked_scripted import PLANS, cook_action, play, value_of_information


def test_registered_with_400_step_cap_and_passes_the_checkers():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("KitchenOrders-v0")
    assert env.spec.max_episode_steps == 400
    assert env.observation_space.shape == (29,) and env.action_space.n == 6
    check_env(env.unwrapped)
    sb3_check_env(KitchenOrdersEnv())


def test_orders_are_drawn_per_episode_and_never_observed():
    env = KitchenOrdersEnv()
    seen = {env.reset(seed=s)[1]["order"] for s in range(30)}
    assert seen == set(ORDERS)
    observations = {}
    for order in ORDERS:  # same seed, same start cells: the observation cannot tell the orders apart
        observations[order] = env.reset(seed=4, options={"order": order})[0]
    assert all(np.array_equal(observations["onion"], o) for o in observations.values())
    with pytest.raises(ValueError, match="unknown order"):
        env.reset(options={"order": "pizza"})
    with pytest.raises(ValueError, match="subset"):
        KitchenOrdersEnv(orders=("onion", "pizza"))


def test_only_the_ordered_soup_pays():
    env = KitchenOrdersEnv()
    for order in ORDERS:
        results = {plan: play(plan, order, seed=3, env=env) for plan in (("onion", "onion"), (order, order))}
        informed = results[(order, order)]
        assert informed["right_soups"] == informed["soups"] > 10  # the waiter serves every soup the cook makes
        if order != "onion":
            wrong = results[("onion", "onion")]
            assert wrong["soups"] > 10 and wrong["right_soups"] == 0
            assert wrong["return"] < informed["return"] - SOUP_REWARD * 10


def test_the_cook_cannot_put_things_down_on_the_counters():
    env = KitchenOrdersEnv()
    env.reset(seed=0, options={"order": "onion"})
    while not env.state.players[0].has_object():  # the scripted cook fetches an onion at (1, 1), facing west
        env.step(cook_action(env, ("onion", "onion")))
    assert env.state.players[0].position == (1, 1)
    env.step(ACTIONS.index(Direction.NORTH))  # turns to face the counter above
    assert env.facing_terrain(0) == "X"
    env.step(ACTIONS.index(Action.INTERACT))
    assert env.state.players[0].get_object().name == "onion", "the onion stays in hand"
    assert not any(env.state.has_object(c) for c in env.mdp.get_counter_locations())


def test_the_message_is_worth_far_more_than_its_error():
    # a smaller version of python -m envs.overcooked_scripted: every plan, 3 tuning and 6 evaluation seeds
    r = value_of_information(PLANS, range(3), range(500, 506))
    assert r["value"] - 3 * r["value_se"] >= 150, r
    assert r["informed_right_soups"] > 2 * r["blind_right_soups"], r
    assert r["blind_plan"] != ["onion", "onion"] or r["blind"] > 0
