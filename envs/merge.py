"""Highway merge with a vehicle cutting in from a side the agent cannot observe (the paper's Merge domain).

``gym.make("SideMerge-v0")`` — registered by ``envs/__init__.py`` from its domain (``envs/domains/merge.py``),
episode cap 256 steps (paper A.2).

Stock ``merge-v0`` has one on-ramp on the right, so the side of the merge is never in doubt. Here
two merge lanes flank a three-lane highway and a vehicle rides on each, level with the ego; at a
random point one of them (the ``side`` the partner talks about) cuts across into the middle lane and
brakes, the other carries on. Until that moment both behave identically.

The road, the vehicles' control and the observation use the faster, bit-identical equivalents of
highway-env's routines in ``envs/highway_fast.py`` (config ``fast_simulation`` and ``numpy_observation``;
either ``False`` gives highway-env's own, which ``tests/test_merge.py`` compares them with).
"""

from __future__ import annotations

import os

from highway_env import utils
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.road.lane import LineType, StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.controller import ControlledVehicle

from envs.highway_fast import (
    LANE_WIDTH,
    NumpyKinematicObservation,
    ParallelLanesMetaAction,
    ParallelLanesNetwork,
    ParallelLanesRoad,
    ParallelLanesVehicle,
    clip,
)
from envs.messages import INTENTS

SIDES = INTENTS["merge"]  # ("left", "right"): the corpus intents

# Lanes of the single road edge ("a", "b"), left to right (y grows to the right of the driving direction):
LEFT_MERGE_LANE, MIDDLE_LANE, RIGHT_MERGE_LANE = 0, 2, 4  # 1-3 are the highway; 0 and 4 are merge lanes
MERGE_LANE = {"left": LEFT_MERGE_LANE, "right": RIGHT_MERGE_LANE}


class MergingVehicle(ControlledVehicle):
    """A vehicle on a merge lane that keeps level with the ego (``gap`` metres ahead of it) until the ego
    passes ``merge_x``; then, if ``merges``, it cuts into the middle lane and brakes by ``brake`` m/s,
    otherwise it holds its lane and speed. The two candidates of an episode differ only in ``merges``."""

    STATION_GAIN = 1.0  # [1/s] speed correction per metre off station

    def __init__(self, road, position, ego, gap: float, merge_x: float, merges: bool, brake: float, **kwargs):
        super().__init__(road, position, **kwargs)
        self.ego, self.gap, self.merge_x, self.merges, self.brake = ego, gap, merge_x, merges, brake
        self.merging = False  # has cut in
        self.released = False  # stopped keeping station (the merge point was passed)

    def act(self, action=None) -> None:
        if not self.released and self.ego.position[0] >= self.merge_x:
            self.released = True
            self.target_speed = self.speed
            if self.merges:
                self.merging = True
                self.target_lane_index = (*self.lane_index[:2], MIDDLE_LANE)
                self.target_speed = max(self.ego.speed - self.brake, 10.0)
        if not self.released:
            station = self.ego.position[0] + self.gap - self.position[0]
            self.target_speed = float(clip(self.ego.speed + self.STATION_GAIN * station, 10.0, 40.0))
        super().act(None)


class ParallelLanesMergingVehicle(MergingVehicle, ParallelLanesVehicle):
    """``MergingVehicle`` over ``ParallelLanesVehicle``'s control (config ``fast_simulation``)."""


class SideMergeEnv(AbstractEnv):
    """
    ## Description
    The ego drives on a three-lane highway flanked by two merge lanes (lanes 0 and 4 of the road; the
    ego may not enter them), starting in a lane drawn from `ego_lanes` (1, 2 or 3). A vehicle rides on
    each merge lane, `gap` metres ahead of the ego (drawn per vehicle from `gap_range`), matching the
    ego's speed. When the ego passes `merge_x` (drawn from `merge_x_range`), the vehicle on the `side`
    of the episode (`left` or `right`: the intents of `data/messages/merge.json`) cuts across the
    adjacent highway lane into the middle lane and brakes by `merge_brake` m/s; the other holds its lane.
    The episode ends when the ego reaches `end_x` or crashes.

    Road (y grows to the ego's right; each lane is 4 m wide):

        lane 0  y= 0   left merge lane    ==> vehicle L (cuts into lane 2 if side == "left")
        lane 1  y= 4   highway
        lane 2  y= 8   highway (middle)   ==> the ego starts in lane 1, 2 or 3 at x = 50 m, 25 m/s
        lane 3  y=12   highway
        lane 4  y=16   right merge lane   ==> vehicle R (cuts into lane 2 if side == "right")

    A merging vehicle crosses lane 1 (or 3) on its way to lane 2, so the only lane it never enters is
    the highway lane on the other side: an agent that knows the side moves there (or stays there)
    before `merge_x`; one that does not can only guess a side, or react once it sees the cut-in begin.
    Random start lanes matter for learning: from a fixed middle start, PPO settles on always moving to
    one side (a guess that is right half the time) and the move that would undo that guess takes two lane changes
    through the middle lane, which it never explores (we saw `oracle` stuck at that guess for 140k
    steps); starting in a side lane, staying put is already the right action for one side.

    ## Action Space
    highway-env's `DiscreteMetaAction`: 0 LANE_LEFT, 1 IDLE, 2 LANE_RIGHT, 3 FASTER, 4 SLOWER (target
    speeds 20, 25, 30 m/s).

    ## Observation Space
    highway-env's `Kinematics` observation (5 vehicles x presence, x, y, vx, vy, relative to the ego,
    normalised and clipped as highway-env does), computed by `NumpyKinematicObservation`. The side is
    not in it: both candidates keep station identically until the merge starts.

    ## Rewards
    Named terms (in `info["rewards"]`), weighted by the config: `collision_reward` (-5) x crashed,
    `high_speed_reward` (1) x speed mapped from `reward_speed_range` [20, 30] m/s to [0, 1] (clipped),
    `lane_change_reward` (-0.2) x changed lane. Unlike stock `merge-v0` the sum is not shifted into
    [0, 1]: there, a slower ego earns more by taking more steps to reach the end.

    ## Episode Termination
    Crash, or the ego passing `end_x`; truncated after 256 steps (registration's `max_episode_steps`).

    ## Info
    `side`, `crashed`, `distance` (metres travelled by the ego), `merge_started`, `speed`, `rewards` (this
    step's unweighted terms), `episode_rewards` (weighted terms summed over the episode so far).

    ## Arguments
    `config` keys above; `reset(options={"side": "left"})` fixes the side for that episode.
    """

    @classmethod
    def default_config(cls) -> dict:
        cfg = super().default_config()
        cfg.update(
            {
                "observation": {"type": "Kinematics"},  # computed by NumpyKinematicObservation
                "action": {"type": "DiscreteMetaAction"},
                "collision_reward": -5.0,
                "high_speed_reward": 1.0,
                "lane_change_reward": -0.2,
                "reward_speed_range": [20, 30],
                "sides": list(SIDES),  # sampled uniformly at reset
                "road_length": 700.0,
                "ego_lanes": [1, 2, 3],  # the ego's start lane, drawn uniformly
                "ego_start_x": 50.0,
                "ego_speed": 25.0,
                "merge_x_range": [200.0, 300.0],  # where the cut-in starts (the ego's x)
                "gap_range": [4.0, 12.0],  # the candidates' lead over the ego [m]
                "merge_brake": 8.0,  # the merging vehicle's target speed drop [m/s]
                "end_x": 450.0,
                "numpy_observation": True,  # False: highway-env's pandas KinematicObservation
                "fast_simulation": True,  # False: highway-env's RoadNetwork, Road and vehicle control (envs/highway_fast.py)
            }
        )
        return cfg

    def define_spaces(self) -> None:
        super().define_spaces()
        obs_config, action_config = self.config["observation"], self.config["action"]
        if self.config["numpy_observation"] and obs_config["type"] == "Kinematics":
            self.observation_type = NumpyKinematicObservation(self, **{k: v for k, v in obs_config.items() if k != "type"})
            self.observation_space = self.observation_type.space()
        if self.config["fast_simulation"] and action_config["type"] == "DiscreteMetaAction":
            self.action_type = ParallelLanesMetaAction(self, **{k: v for k, v in action_config.items() if k != "type"})

    def reset(self, *, seed=None, options=None):
        options = dict(options or {})
        side = options.pop("side", None)
        if side is not None and side not in SIDES:
            raise ValueError(f"side must be one of {SIDES}, got {side!r}")
        self._requested_side = side
        return super().reset(seed=seed, options=options)

    def render(self):
        if self.render_mode == "rgb_array":  # frames without a window: SDL's default video driver looks for a
            os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")  # display and says XDG_RUNTIME_DIR is invalid
        return super().render()

    def _reset(self) -> None:
        sides = self.config["sides"]
        drawn = sides[int(self.np_random.integers(len(sides)))]  # drawn even when fixed: same scene per seed
        self.side = self._requested_side or drawn
        self.merge_x = float(self.np_random.uniform(*self.config["merge_x_range"]))
        self._lane_changed, self._last_rewards = False, None
        self.episode_rewards = {name: 0.0 for name in ("collision_reward", "high_speed_reward", "lane_change_reward")}
        self._make_road()
        self._make_vehicles()

    def _make_road(self) -> None:
        """One straight edge ("a", "b") of five lanes: merge lane, three highway lanes, merge lane."""
        fast = self.config["fast_simulation"]
        net = ParallelLanesNetwork() if fast else RoadNetwork()
        c, s, n = LineType.CONTINUOUS_LINE, LineType.STRIPED, LineType.NONE
        line_types = [[c, s], [n, s], [n, s], [n, s], [n, c]]
        for lane in range(5):
            y = lane * LANE_WIDTH
            net.add_lane(
                "a",
                "b",
                StraightLane(
                    [0.0, y],
                    [self.config["road_length"], y],
                    line_types=line_types[lane],
                    forbidden=lane in (LEFT_MERGE_LANE, RIGHT_MERGE_LANE),
                    speed_limit=40,
                ),
            )
        self.road = (ParallelLanesRoad if fast else Road)(
            network=net, np_random=self.np_random, record_history=self.config["show_trajectories"]
        )

    def _make_vehicles(self) -> None:
        road = self.road
        ego_lanes = self.config["ego_lanes"]
        self.ego_lane = int(ego_lanes[int(self.np_random.integers(len(ego_lanes)))])
        ego = self.action_type.vehicle_class(
            road,
            road.network.get_lane(("a", "b", self.ego_lane)).position(self.config["ego_start_x"], 0.0),
            speed=self.config["ego_speed"],
        )
        road.vehicles.append(ego)
        self.vehicle = ego
        self.candidates = {}
        merging_class = ParallelLanesMergingVehicle if self.config["fast_simulation"] else MergingVehicle
        for side in SIDES:
            gap = float(self.np_random.uniform(*self.config["gap_range"]))
            lane = road.network.get_lane(("a", "b", MERGE_LANE[side]))
            vehicle = merging_class(
                road,
                lane.position(self.config["ego_start_x"] + gap, 0.0),
                ego,
                gap,
                self.merge_x,
                merges=side == self.side,
                brake=self.config["merge_brake"],
                speed=self.config["ego_speed"],
            )
            road.vehicles.append(vehicle)
            self.candidates[side] = vehicle

    def _rewards(self, action) -> dict[str, float]:
        scaled_speed = utils.lmap(self.vehicle.speed, self.config["reward_speed_range"], [0, 1])
        return {
            "collision_reward": float(self.vehicle.crashed),
            "high_speed_reward": float(clip(scaled_speed, 0.0, 1.0)),
            "lane_change_reward": float(self._lane_changed),
        }

    def _reward(self, action) -> float:
        self._last_rewards = self._rewards(action)
        weighted = {name: self.config.get(name, 0) * value for name, value in self._last_rewards.items()}
        for name, value in weighted.items():
            self.episode_rewards[name] += value
        return sum(weighted.values())

    def _simulate(self, action=None) -> None:
        before = self.vehicle.target_lane_index
        super()._simulate(action)
        # a lane change is an action that moved the target lane (LANE_LEFT from lane 1 does nothing)
        self._lane_changed = self.vehicle.target_lane_index != before

    def _info(self, obs, action=None) -> dict:
        rewards, self._last_rewards = self._last_rewards, None
        return {
            "speed": self.vehicle.speed,
            "crashed": self.vehicle.crashed,
            "action": action,
            "rewards": rewards if rewards is not None else self._rewards(action),
            "side": self.side,
            "distance": float(self.vehicle.position[0] - self.config["ego_start_x"]),
            "merge_started": bool(self.candidates[self.side].released),
            "episode_rewards": dict(self.episode_rewards),  # weighted terms summed over the episode so far
        }

    def _is_terminated(self) -> bool:
        return bool(self.vehicle.crashed or self.vehicle.position[0] > self.config["end_x"])

    def _is_truncated(self) -> bool:
        return False
