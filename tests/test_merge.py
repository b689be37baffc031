"""The side-merge highway env, its numpy Kinematics observation, and ppo_comm_merge.py end to end."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import REPO, find_run, run_script
from highway_env.envs.common.observation import KinematicObservation
from highway_env.road.road import RoadNetwork

import envs  # noqa: F401
from envs.comm import CommWrapper, MessageSource, PrecomputedLatents
from envs.merge import MIDDLE_LANE, SIDES, NumpyKinematicObservation, SideMergeEnv, drive_to

LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = range(5)
PLAIN_VAE = REPO / "data" / "vae" / "merge_plain.pt"


def run_episode(env, seed, side, policy):
    obs, info = env.reset(seed=seed, options={"side": side})
    total, t, done, trace = 0.0, 0, False, [(obs, info)]
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(t))
        total, t, done = total + reward, t + 1, terminated or truncated
        trace.append((obs, info))
    return total, info, trace


def test_registered_with_256_step_cap_and_bounded_observation():
    env = gym.make("SideMerge-v0")
    assert env.spec.max_episode_steps == 256
    assert env.observation_space.shape == (5, 5) and env.action_space.n == 5
    assert env.observation_space.low.min() == -1 and env.observation_space.high.max() == 1


def test_sides_sampled_fixed_and_validated():
    env = SideMergeEnv()
    assert {env.reset(seed=s)[1]["side"] for s in range(20)} == set(SIDES)
    assert env.reset(seed=3)[1]["side"] == env.reset(seed=3)[1]["side"], "the side is seeded"
    for side in SIDES:
        assert env.reset(seed=0, options={"side": side})[1]["side"] == side
    with pytest.raises(ValueError, match="side must be one of"):
        env.reset(options={"side": "up"})


def test_the_side_is_not_observable_before_the_merge_starts():
    """Same seed and actions, either side: observations are identical until the cut-in begins, then differ."""
    env = SideMergeEnv()
    policy = lambda t: FASTER if t == 0 else IDLE  # noqa: E731
    _, _, left = run_episode(env, 11, "left", policy)
    _, _, right = run_episode(env, 11, "right", policy)
    before = [i for i, (_, info) in enumerate(left) if not info["merge_started"]]
    assert len(before) >= 5, "the merge should start several steps into the episode"
    for i in before:
        np.testing.assert_array_equal(left[i][0], right[i][0])
    first = len(before)
    assert any(not np.array_equal(left[i][0], right[i][0]) for i in range(first, min(len(left), len(right))))


def test_only_the_lane_opposite_the_merge_is_safe():
    """Scripted policies show the geometry: knowing the side avoids every crash, staying in the middle or
    guessing the side does not (the oracle condition's advantage, before any learning)."""
    env = SideMergeEnv()
    safe_lane = {"left": 3, "right": 1}
    crashes = {"opposite": 0, "middle": 0, "lane 1": 0, "lane 3": 0}
    returns = {name: [] for name in crashes}
    starts = set()
    for seed in range(30):
        side = SIDES[seed % 2]
        for name, lane in (("opposite", safe_lane[side]), ("middle", MIDDLE_LANE), ("lane 1", 1), ("lane 3", 3)):
            policy = drive_to(env, lane)
            total, info, trace = run_episode(env, seed, side, lambda t: policy())
            crashes[name] += info["crashed"]
            returns[name].append(total)
        starts.add(env.ego_lane)
        merger = env.candidates[side]
        assert merger.merging and merger.target_lane_index[2] == MIDDLE_LANE
    assert starts == {1, 2, 3}, "the ego starts in each highway lane"
    assert crashes["opposite"] == 0 and crashes["middle"] == 30
    assert 5 <= crashes["lane 1"] <= 25 and 5 <= crashes["lane 3"] <= 25, "a fixed guess is right about half the time"
    assert np.mean(returns["opposite"]) > max(np.mean(returns["lane 1"]), np.mean(returns["lane 3"])) + 2


def test_reward_terms_sum_to_the_reward():
    env = SideMergeEnv({"ego_lanes": [2]})
    env.reset(seed=2, options={"side": "left"})
    actions = [LANE_LEFT, LANE_LEFT, FASTER, IDLE, LANE_RIGHT, IDLE, IDLE, IDLE, IDLE, IDLE, IDLE, IDLE, IDLE, IDLE]
    total, changes = 0.0, []
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        weighted = sum(env.config[name] * value for name, value in info["rewards"].items())
        assert reward == pytest.approx(weighted)
        changes.append(info["rewards"]["lane_change_reward"])
        total += reward
        if terminated or truncated:
            break
    # the ego starts in lane 2: the first LANE_LEFT moves it to lane 1, the second hits the merge lane (no move)
    assert changes[:2] == [1.0, 0.0] and changes[4] == 1.0
    assert sum(info["episode_rewards"].values()) == pytest.approx(total)
    assert info["distance"] > 0 and info["side"] == "left"


@pytest.mark.parametrize("env_id", ["SideMerge-v0", "merge-v0"])
def test_numpy_observation_equals_highway_env_kinematics(env_id):
    """Bit for bit, on every state of random episodes (stock merge-v0 has IDM traffic and an obstacle)."""
    env = gym.make(env_id).unwrapped
    rng = np.random.default_rng(0)
    checked = 0
    for episode in range(6):
        env.reset(seed=episode)
        done = False
        while not done:
            config = {k: v for k, v in env.config["observation"].items() if k != "type"}
            expected = KinematicObservation(env, **config).observe()
            ours = NumpyKinematicObservation(env, **config).observe()
            assert ours.dtype == expected.dtype and ours.shape == expected.shape
            np.testing.assert_array_equal(ours, expected)
            checked += 1
            _, _, terminated, truncated, _ = env.step(int(rng.integers(5)))
            done = terminated or truncated or checked > 200
    assert checked > 30


def test_numpy_observation_with_other_features_and_shuffled_order():
    env = SideMergeEnv({"observation": {"type": "Kinematics", "features": ["presence", "x", "y", "cos_h", "long_off"],
                                        "vehicles_count": 4, "absolute": True}})
    env.reset(seed=0)
    config = {k: v for k, v in env.config["observation"].items() if k != "type"}
    np.testing.assert_array_equal(NumpyKinematicObservation(env, **config).observe(),
                                  KinematicObservation(env, **config).observe())
    assert env.observation_space.shape == (4, 5)


def test_parallel_lanes_network_matches_the_generic_closest_lane():
    env = SideMergeEnv()
    env.reset(seed=0)
    network, rng = env.road.network, np.random.default_rng(1)
    for _ in range(3000):
        y = rng.choice([rng.uniform(-10, 26), rng.integers(-3, 10) * 2.0])  # lane centres and exact midpoints too
        position, heading = np.array([rng.uniform(-50, 800), y]), rng.uniform(-1, 1)
        assert network.get_closest_lane_index(position, heading) == RoadNetwork.get_closest_lane_index(
            network, position, heading)


def test_render_rgb_array():
    env = gym.make("SideMerge-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (150, 600, 3) and frame.std() > 10


@pytest.fixture(scope="module")
def merge_encoder():
    from envs.encoder import MessageEncoder

    return MessageEncoder(PLAIN_VAE)


@pytest.mark.parametrize("mode", ["comm", "none", "oracle"])
def test_wrapped_env_passes_both_checkers(mode, merge_encoder):
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    source = MessageSource.from_corpus("merge", "test")
    encoder = PrecomputedLatents(merge_encoder, source) if mode == "comm" else None
    env = CommWrapper(gym.wrappers.FlattenObservation(gym.make("SideMerge-v0")), mode, source, encoder, 1, "side",
                      message_dim=32)
    gym_check_env(env.unwrapped, skip_render_check=True)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)
    obs, info = env.reset(seed=0, options={"side": "right"})
    assert obs.shape == (25 + (2 if mode == "oracle" else 32),)
    if mode == "oracle":
        np.testing.assert_array_equal(obs[-2:], [0.0, 1.0])
    if mode == "comm":
        assert info["message"] in source.phrasings["right"]


def test_precomputed_latents_equal_the_encoder(merge_encoder):
    source = MessageSource.from_corpus("merge", "test")
    table = PrecomputedLatents(merge_encoder, source)
    texts = source.phrasings["left"][:3] + source.phrasings["right"][-2:]
    np.testing.assert_allclose(table.encode(texts), merge_encoder.encode(texts), atol=1e-6)
    with pytest.raises(KeyError, match="not precomputed"):
        table.encode(["a message nobody wrote"])


def latest_run(root, mode):
    return find_run(root, "SideMerge-v0__ppo_comm_merge", mode)


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("ppo_merge")
    proc = run_script(REPO / "ppo_comm_merge.py", "--total-timesteps", "512", "--num-envs", "2",
                      "--num-steps", "128", "--eval-episodes", "4", "--save-every", "1",
                      "--vae-checkpoint", PLAIN_VAE, cwd=root)
    return root, proc


def test_smoke_run_trains_logs_saves_and_evaluates(smoke_run):
    root, proc = smoke_run
    run = latest_run(root, "comm")
    assert "SPS" in proc.stdout and "eval on corpus:test" in proc.stdout
    saved = torch.load(run / "agent.pt", weights_only=True)
    assert saved["iteration"] == 2 and saved["global_step"] == 512 and saved["obs_dim"] == 25 + 32
    assert saved["args"]["comm_mode"] == "comm" and saved["args"]["async_envs"] is True
    result = json.loads((run / "eval.json").read_text())
    assert [e["intent"] for e in result["episodes"]] == ["left", "right", "left", "right"]
    assert {"return", "crashed", "distance", "return_collision_reward", "message"} <= set(result["episodes"][0])
    assert "mean_crashed" in result["summary"]

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags = set(EventAccumulator(str(run)).Reload().Tags()["scalars"])
    assert {"charts/SPS", "charts/episodic_return", "charts/crashed", "charts/return_high_speed_reward"} <= tags


def test_eval_only_with_my_messages_and_video(smoke_run, tmp_path):
    root, _ = smoke_run
    run = latest_run(root, "comm")
    mine = tmp_path / "mine.json"
    mine.write_text(json.dumps({"left": ["a car cuts in from the left"], "right": ["a car cuts in from the right"]}))
    proc = run_script(REPO / "ppo_comm_merge.py", "--eval-only", "--checkpoint", run / "agent.pt",
                      "--eval-messages", mine, "--eval-episodes", "2", "--capture-video", cwd=root)
    result = json.loads((run / "eval_mine.json").read_text())
    assert [e["message"] for e in result["episodes"]] == ["a car cuts in from the left", "a car cuts in from the right"]
    assert (run / "eval_mine.gif").read_bytes()[:6] == b"GIF89a" and "eval_mine.gif" in proc.stdout


def test_resume_continues_the_run(smoke_run):
    root, _ = smoke_run
    run = latest_run(root, "comm")
    saved = torch.load(run / "agent.pt", weights_only=True)
    args = dict(saved["args"], total_timesteps=768)
    torch.save(dict(saved, args=args, iteration=1, global_step=256), run / "half.pt")
    proc = run_script(REPO / "ppo_comm_merge.py", "--resume", run / "half.pt", "--eval-episodes", "0", cwd=root)
    assert "resuming" in proc.stdout
    resumed = torch.load(run / "agent.pt", weights_only=True)
    assert resumed["iteration"] == 3 and resumed["global_step"] == 768


def test_none_and_oracle_runs_sync(tmp_path):
    for mode in ("none", "oracle"):
        run_script(REPO / "ppo_comm_merge.py", "--comm-mode", mode, "--total-timesteps", "256", "--num-envs", "2",
                   "--no-async-envs", "--eval-episodes", "2", cwd=tmp_path)
        saved = torch.load(latest_run(tmp_path, mode) / "agent.pt", weights_only=True)
        assert saved["obs_dim"] == 25 + (32 if mode == "none" else 2)
