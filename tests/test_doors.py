"""ThreeDoors-v0, the tutorial domain (docs/new_domain.md): both env checkers, the room's rules, the scripted
reference, and a PPO script whose algorithm is ppo_comm_merge.py's line for line."""

import ast
import json

import gymnasium as gym
import numpy as np
import pytest
from conftest import REPO

import envs  # noqa: F401
from envs.comm import CommWrapper, MessageSource, PrecomputedLatents
from envs.doors import DOWN, LEFT, RIGHT, UP, ThreeDoorsEnv
from envs.doors_scripted import scripted_returns
from envs.encoder import load_encoder


def test_env_passes_both_checkers():
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    for kwargs in ({}, {"width": 7}, {"height": 6}):  # the training room and robustness.py's scenarios
        env = gym.make("ThreeDoors-v0", **kwargs)
        gym_check_env(env.unwrapped)
        sb3_check_env(env.unwrapped, warn=True)
    frame = gym.make("ThreeDoors-v0", render_mode="rgb_array")
    frame.reset(seed=0)
    assert frame.render().shape == (4 * 48, 5 * 48, 3)


@pytest.mark.parametrize("mode", ["comm", "none", "oracle"])
def test_wrapped_env_passes_both_checkers(mode):
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    source = MessageSource.from_corpus("doors", "test")
    # the keyword rules as the encoder: what CommWrapper does with a latent, without loading SBERT
    encoder = PrecomputedLatents(load_encoder("keywords", "doors"), source) if mode == "comm" else None
    env = gym.make("ThreeDoors-v0")
    env = CommWrapper(env, mode, source, encoder=encoder, message_every=1, intent_key="door", message_dim=3)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)
    obs, info = env.reset(seed=0, options={"door": "right"})
    assert obs.shape == (2 + 3,) and info["door"] == "right"
    if mode == "oracle":
        np.testing.assert_array_equal(obs[-3:], [0.0, 0.0, 1.0])


def walk(env, actions):
    total = 0.0
    for action in actions:
        _, reward, terminated, truncated, info = env.step(action)
        total += reward
    return total, terminated, info


def test_the_room_its_wall_and_its_doors():
    env = ThreeDoorsEnv()
    obs, info = env.reset(seed=3, options={"door": "left"})
    np.testing.assert_array_equal(obs, [0.0, 1.0])  # the middle of the bottom row
    assert info["door"] == "left" and not info["found_exit"]
    total, terminated, info = walk(env, [UP, UP, RIGHT, UP])  # the wall between the doors stops the agent
    assert (env.x, env.y, terminated) == (3, 1, False)
    total, terminated, info = walk(env, [RIGHT, UP])  # the right door: locked
    assert terminated and info["locked_door"] and not info["found_exit"] and info["steps"] == 6
    assert total == pytest.approx(-0.02) and info["rewards"] == {"exit_reward": 0.0, "locked_reward": 1.0, "step_reward": 1.0}
    env.reset(seed=3, options={"door": "left"})
    total, terminated, info = walk(env, [DOWN, LEFT, LEFT, LEFT, UP, UP, UP])  # into the walls, then the exit
    assert terminated and info["found_exit"] and (env.x, env.y) == (0, 0) and total == pytest.approx(1 - 0.07)
    with pytest.raises(ValueError, match="door must be one of"):
        env.reset(options={"door": "back"})
    drawn = [ThreeDoorsEnv().reset(seed=s)[1]["door"] for s in range(60)]
    assert set(drawn) == {"left", "middle", "right"} and drawn == [ThreeDoorsEnv().reset(seed=s)[1]["door"] for s in range(60)]


def test_the_shipped_scripted_reference_is_what_the_walkers_score():
    shipped = json.loads((REPO / "results" / "scripted_doors.json").read_text())
    table = scripted_returns(30)  # the room is deterministic given the door: 30 episodes score as the 300 did
    for name, row in table.items():
        assert row["mean_return"] == pytest.approx(shipped["strategies"][name]["mean_return"]), name
    assert shipped["best_blind"] == "always the middle door" and table[shipped["informed"]]["found_exit"] == 1.0


def test_the_script_is_ppo_comm_merge_with_another_domain():
    # a copy of the nearest script (docs/new_domain.md): the network, GAE, the loss and the training loop are
    # merge's, character for character; what differs is the domain (its constants, facts, Args defaults, make_env)
    def parts(script):
        tree = ast.parse(source := (REPO / script).read_text())
        named = {node.name: ast.get_source_segment(source, node) for node in tree.body if hasattr(node, "name")}
        main = next(node for node in tree.body if isinstance(node, ast.If))
        return named, ast.get_source_segment(source, main)

    (doors, doors_main), (merge, merge_main) = parts("ppo_comm_doors.py"), parts("ppo_comm_merge.py")
    for name in ("layer_init", "Agent", "compute_gae", "ppo_loss"):
        assert doors[name] == merge[name], name
    assert doors_main == merge_main
