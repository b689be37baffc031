"""The side-merge highway env, its fast highway-env equivalents (envs/highway_fast.py), and ppo_comm_merge.py end
to end."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import REPO, find_run, observation_size, run_script
from highway_env.envs.common.observation import KinematicObservation
from highway_env.road.lane import SineLane, StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.controller import ControlledVehicle, MDPVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Obstacle, RoadObject

import envs  # noqa: F401
from envs.comm import CommWrapper, MessageSource, PrecomputedLatents
from envs.highway_fast import (
    NumpyKinematicObservation,
    ParallelLanesMDPVehicle,
    ParallelLanesNetwork,
    ParallelLanesRoad,
    ParallelLanesVehicle,
    clip,
)
from envs.merge import MIDDLE_LANE, SIDES, MergingVehicle, ParallelLanesMergingVehicle, SideMergeEnv
from envs.merge_scripted import drive_to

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
    env = SideMergeEnv(
        {
            "observation": {
                "type": "Kinematics",
                "features": ["presence", "x", "y", "cos_h", "long_off"],
                "vehicles_count": 4,
                "absolute": True,
            }
        }
    )
    env.reset(seed=0)
    config = {k: v for k, v in env.config["observation"].items() if k != "type"}
    np.testing.assert_array_equal(
        NumpyKinematicObservation(env, **config).observe(), KinematicObservation(env, **config).observe()
    )
    assert env.observation_space.shape == (4, 5)


def test_parallel_lanes_network_matches_the_generic_closest_lane():
    env = SideMergeEnv()
    env.reset(seed=0)
    network, rng = env.road.network, np.random.default_rng(1)
    assert isinstance(network, ParallelLanesNetwork)
    for _ in range(6000):
        line = rng.integers(-3, 10) * 2.0  # lane centres and the lines between lanes, exactly and within a hair
        y = rng.choice([rng.uniform(-10, 26), line, np.nextafter(line, 30), np.nextafter(line, -30), line + 1e-14])
        position = np.array([rng.choice([rng.uniform(-50, 800), rng.uniform(0, 700)]), y])
        heading = rng.choice([None, 0.0, rng.uniform(-1, 1), rng.uniform(-4, 4)])
        assert network.get_closest_lane_index(position, heading) == RoadNetwork.get_closest_lane_index(
            network, position, heading
        )


def test_parallel_lanes_network_refuses_other_layouts():
    network = ParallelLanesNetwork()
    network.add_lane("a", "b", StraightLane([0.0, 0.0], [100.0, 0.0]))
    for lane in (
        StraightLane([0.0, 8.0], [100.0, 8.0]),
        StraightLane([1.0, 4.0], [100.0, 4.0]),
        StraightLane([0.0, 4.0], [100.0, 5.0]),
        StraightLane([0.0, 4.0], [90.0, 4.0]),
        StraightLane([0.0, 4.0], [100.0, 4.0], width=3.5),
        SineLane([0.0, 4.0], [100.0, 4.0], 1.0, 0.1, 0.0),
    ):
        with pytest.raises(ValueError, match="must be a StraightLane"):
            network.add_lane("a", "b", lane)
    with pytest.raises(ValueError, match="single edge"):
        network.add_lane("b", "c", StraightLane([0.0, 0.0], [100.0, 0.0]))
    network.add_lane("a", "b", StraightLane([0.0, 4.0], [100.0, 4.0]))


STOCK = {"fast_simulation": False, "numpy_observation": False}  # highway-env's own classes throughout


def vehicle_state(vehicle) -> tuple:
    """Everything a vehicle carries from frame to frame, with types (repr tells 0.0 from -0.0, int from np.int64)."""
    return (
        vehicle.position.tobytes(),
        repr(vehicle.heading),
        repr(vehicle.speed),
        repr(vehicle.lane_index),
        repr(getattr(vehicle, "target_lane_index", None)),
        repr(getattr(vehicle, "target_speed", None)),
        vehicle.crashed,
        repr(vehicle.impact),
    )


def assert_same(ours, stock):
    """Equal bit for bit: arrays in dtype, shape and bytes, everything else in type and repr."""
    if isinstance(stock, np.ndarray):
        assert ours.dtype == stock.dtype and ours.shape == stock.shape and ours.tobytes() == stock.tobytes()
    else:
        assert type(ours) is type(stock) and repr(ours) == repr(stock)


@pytest.mark.parametrize("numpy_observation", [True, False])
def test_fast_simulation_reproduces_highway_env_bit_for_bit(numpy_observation):
    """Whole episodes, seeded random actions: envs/highway_fast.py's road, vehicles and observation against
    highway-env's RoadNetwork, Road, MDPVehicle, ControlledVehicle and pandas KinematicObservation."""
    fast, stock = SideMergeEnv({"numpy_observation": numpy_observation}), SideMergeEnv(STOCK)
    stock.reset(seed=0)
    assert type(stock.road) is Road and type(stock.road.network) is RoadNetwork
    assert type(stock.vehicle) is MDPVehicle and type(stock.road.vehicles[1]) is MergingVehicle
    assert type(stock.observation_type) is KinematicObservation
    steps, crashes, lane_changes = 0, 0, 0
    for seed in range(30):
        rng = np.random.default_rng(seed)
        (obs, info), (stock_obs, stock_info) = (
            env.reset(seed=seed, options={"side": SIDES[seed % 2]}) for env in (fast, stock)
        )
        assert_same(obs, stock_obs)
        assert_same({**info, "action": None}, {**stock_info, "action": None})  # reset's "action" is a random sample
        done = False
        while not done:
            action = int(rng.integers(5))
            ours, theirs = fast.step(action), stock.step(action)
            for value, stock_value in zip(ours, theirs):
                assert_same(value, stock_value)
            assert [vehicle_state(v) for v in fast.road.vehicles] == [vehicle_state(v) for v in stock.road.vehicles]
            steps, done = steps + 1, ours[2] or ours[3]
            lane_changes += ours[4]["rewards"]["lane_change_reward"]
        crashes += ours[4]["crashed"]
    assert steps > 300 and 10 <= crashes <= 25 and lane_changes > 50  # crashes (impacts) and finishes, lane changes


def random_vehicle_pair(rng, stock_class, fast_class, roads):
    """The same random state (position on and off the lanes, any heading, speeds near 0 and beyond the
    limits, target lane, crashed, a pending impact) in a stock and a fast vehicle."""
    position = [rng.uniform(-10, 710), rng.choice([rng.uniform(-3, 19), rng.integers(5) * 4.0])]
    heading = rng.choice([0, 0.0, rng.normal(0, 0.05), rng.uniform(-3.5, 3.5)])
    speed = rng.choice([25.0, rng.uniform(-45, 45), rng.uniform(-0.02, 0.02)])
    target = ("a", "b", int(rng.integers(5)))
    crashed, impact = rng.random() < 0.1, rng.normal(size=2) if rng.random() < 0.1 else None
    pair = []
    for cls, road in zip((stock_class, fast_class), roads):
        vehicle = cls(road, position, heading, speed, target_lane_index=target)
        vehicle.crashed, vehicle.impact = crashed, None if impact is None else impact.copy()
        pair.append(vehicle)
    return pair


@pytest.fixture(scope="module")
def paired_roads():
    roads = []
    for config in (STOCK, {}):
        env = SideMergeEnv(config)
        env.reset(seed=0)
        roads.append(env.road)
    assert [type(road) for road in roads] == [Road, ParallelLanesRoad]
    return roads


@pytest.mark.parametrize(
    "stock_class, fast_class", [(MDPVehicle, ParallelLanesMDPVehicle), (ControlledVehicle, ParallelLanesVehicle)]
)
def test_parallel_lanes_vehicle_acts_and_steps_as_highway_env(stock_class, fast_class, paired_roads):
    """act (meta-action, controllers) and step (kinematics, impact) from random states, three frames each."""
    rng = np.random.default_rng(2)
    actions = [None, "IDLE", "FASTER", "SLOWER", "LANE_LEFT", "LANE_RIGHT"]
    for _ in range(1500):
        stock, fast = random_vehicle_pair(rng, stock_class, fast_class, paired_roads)
        assert vehicle_state(fast) == vehicle_state(stock)
        for frame in range(3):
            action = actions[rng.integers(len(actions))] if frame == 0 else None
            stock.act(action)
            fast.act(action)
            assert {k: repr(float(v)) for k, v in fast.action.items()} == {k: repr(float(v)) for k, v in stock.action.items()}
            stock.step(1 / 15)
            fast.step(1 / 15)
            assert vehicle_state(fast) == vehicle_state(stock)


def test_merging_vehicle_acts_as_on_highway_env():
    fast, stock = SideMergeEnv(), SideMergeEnv(STOCK)
    for env in (fast, stock):
        env.reset(seed=5, options={"side": "left"})
    assert type(fast.candidates["left"]) is ParallelLanesMergingVehicle
    for _ in range(15 * 12):  # frames through the release and the cut-in
        for env in (fast, stock):
            env.road.act()
            env.road.step(1 / 15)
        assert [vehicle_state(v) for v in fast.road.vehicles] == [vehicle_state(v) for v in stock.road.vehicles]
    assert fast.candidates["left"].merging


def test_collision_shortcuts_agree_with_highway_env(paired_roads):
    """handle_collisions on random pairs, far, side by side and overlapping: the same impacts and crashes."""
    rng = np.random.default_rng(3)
    outcomes = {"far": 0, "apart": 0, "touching": 0, "crashed": 0, "impact": 0}
    for _ in range(6000):
        stock_a, fast_a = random_vehicle_pair(rng, ControlledVehicle, ParallelLanesVehicle, paired_roads)
        offset = np.array(
            [
                rng.choice([rng.uniform(-12, 12), rng.uniform(-6, 6)]),
                rng.choice([rng.uniform(-10, 10), rng.choice([-4.0, 4.0]) + rng.normal(0, 0.3)]),
            ]
        )
        stock_b, fast_b = random_vehicle_pair(rng, ControlledVehicle, ParallelLanesVehicle, paired_roads)
        for vehicle, other in ((stock_b, stock_a), (fast_b, fast_a)):
            vehicle.position, vehicle.crashed, vehicle.impact = other.position + offset, False, None
        for pair in ((stock_a, stock_b), (fast_a, fast_b)):
            pair[0].crashed, pair[0].impact = False, None
        dt = rng.choice([1 / 15, 0.0, 0.5])
        intersecting, will_intersect, _ = RoadObject._is_colliding(stock_a, stock_b, dt)
        stock_a.handle_collisions(stock_b, dt)
        fast_a.handle_collisions(fast_b, dt)
        assert [vehicle_state(v) for v in (fast_a, fast_b)] == [vehicle_state(v) for v in (stock_a, stock_b)]
        pre_check_far = np.linalg.norm(offset) > stock_a.diagonal + stock_a.speed * dt
        outcomes["far" if pre_check_far else "touching" if intersecting or will_intersect else "apart"] += 1
        outcomes["crashed"] += stock_a.crashed
        outcomes["impact"] += stock_a.impact is not None
    assert min(outcomes.values()) > 100, outcomes


def test_close_objects_to_agrees_with_highway_env():
    """The observation's vehicle query, around the perception distance too, with obstacles and every option."""
    env = SideMergeEnv()
    env.reset(seed=0)
    road, distance = env.road, env.PERCEPTION_DISTANCE
    rng = np.random.default_rng(4)
    for _ in range(1000):
        observer = Vehicle(road, [rng.uniform(-10, 710), rng.uniform(-2, 18)], 0.0, 20.0)
        others = []
        for _ in range(int(rng.integers(0, 6))):
            angle = rng.uniform(0, 2 * np.pi)
            radius = rng.choice([rng.uniform(0, 250), distance * (1 + rng.normal(0, 1e-12)), distance])
            position = observer.position + radius * np.array([np.cos(angle), np.sin(angle)])
            others.append((Obstacle if rng.random() < 0.2 else Vehicle)(road, position, 0.0, 20.0))
        road.vehicles = [observer] + [o for o in others if isinstance(o, Vehicle)]
        road.objects = [o for o in others if isinstance(o, Obstacle)]
        options = dict(
            count=int(rng.integers(0, 5)) or None,
            see_behind=bool(rng.random() < 0.5),
            sort=bool(rng.random() < 0.8),
            vehicles_only=bool(rng.random() < 0.3),
        )
        expected = Road.close_objects_to(road, observer, distance, **options)
        assert road.close_objects_to(observer, distance, **options) == expected  # same objects, same order


@pytest.mark.parametrize("low, high", [(-1.0, 1.0), (0.0, 1.0), (-0.0, 0.0), (10.0, 40.0), (-np.pi / 3, np.pi / 3)])
def test_clip_is_np_clip(low, high):
    rng = np.random.default_rng(5)
    values = [
        0.0,
        -0.0,
        low,
        high,
        -low,
        -high,
        np.nextafter(low, -9),
        np.nextafter(high, 99),
        np.inf,
        -np.inf,
        np.nan,
        *rng.normal(0, 2, 200),
        *rng.uniform(-50, 50, 200),
    ]
    for x in values:
        assert np.float64(clip(x, low, high)).tobytes() == np.clip(x, low, high).tobytes(), x


def test_render_rgb_array():
    kitchen = gym.make("KitchenOrders-v0", render_mode="rgb_array")  # a kitchen drawn first in the process: the
    kitchen.reset(seed=0)  # road must still be drawn (SDL's video driver is chosen once per process)
    kitchen.render()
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
    env = CommWrapper(
        gym.wrappers.FlattenObservation(gym.make("SideMerge-v0")),
        mode,
        source,
        encoder=encoder,
        message_every=1,
        intent_key="side",
        message_dim=32,
    )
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
    proc = run_script(
        REPO / "ppo_comm_merge.py",
        "--total-timesteps",
        "512",
        "--num-envs",
        "2",
        "--num-steps",
        "128",
        "--eval-episodes",
        "4",
        "--save-every",
        "1",
        "--vae-checkpoint",
        PLAIN_VAE,
        cwd=root,
    )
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
    proc = run_script(
        REPO / "ppo_comm_merge.py",
        "--eval-only",
        "--checkpoint",
        run / "agent.pt",
        "--eval-messages",
        mine,
        "--eval-episodes",
        "2",
        "--capture-video",
        cwd=root,
    )
    out = root / "runs" / "evals" / f"{run.name}__mine.json"  # named after the agent (its run) and the messages
    result = json.loads(out.read_text())
    assert [e["message"] for e in result["episodes"]] == ["a car cuts in from the left", "a car cuts in from the right"]
    assert out.with_suffix(".gif").read_bytes()[:6] == b"GIF89a" and f"{run.name}__mine.gif" in proc.stdout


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


def test_none_and_oracle_observations():
    # none: 32 zeros in the message slots; oracle: a one-hot of the 2 sides (the loop reads obs_dim off the env;
    # the --no-async-envs loop itself: test_ppo_loop)
    import ppo_comm_merge

    source = MessageSource.from_corpus("merge", "test")
    assert observation_size(ppo_comm_merge, "none", source) == 25 + 32
    assert observation_size(ppo_comm_merge, "oracle", source) == 25 + 2
