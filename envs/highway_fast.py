"""Faster equivalents of highway-env routines for a road of straight, parallel lanes.

highway-env's routines serve any road: curved lanes, junctions, dozens of vehicles. ``SideMerge-v0``
(``envs/merge.py``) drives three vehicles on one edge of straight lanes along x, and at 15 simulation
frames per step the generic routines cost it most of its time: lane projections (``local_coordinates``,
two numpy dot products) where the answer is ``(x, y - y0)``, ``np.clip`` on scalars (5 us a call, a dozen
calls per vehicle and frame), collision checks of vehicles far apart, a closest-lane search over every
lane. Each class here overrides those methods of a highway-env class and nothing else:

- ``ParallelLanesNetwork`` (``RoadNetwork``): the closest lane from y alone;
- ``ParallelLanesRoad`` (``Road``): ``close_objects_to`` without lane projections;
- ``ParallelLanesVehicle`` (``ControlledVehicle``), and ``ParallelLanesMDPVehicle`` (``MDPVehicle``) made
  by ``ParallelLanesMetaAction`` (``DiscreteMetaAction``): ``act`` and the lateral controller, the
  kinematic step and the collision checks, on Python floats;
- ``NumpyKinematicObservation`` (``KinematicObservation``): the observation without pandas;
- ``clip``: ``np.clip`` of a scalar.

Each is equivalent bit for bit, not approximately: the same IEEE operations in the same order, only on
Python floats instead of numpy scalars and 2-vectors (``+ - * / %`` give the same results in both), with
numpy's own ``np.tan`` / ``np.arctan`` / ``np.arcsin`` / ``np.sin`` / ``np.cos`` (``math``'s differ from
them in the last bit on CPUs where numpy uses SVML), and ``clip`` with ``np.clip``'s results down to the
sign of zero. Where a shortcut rests on an inequality (collisions, the perception distance, the closest
lane) it takes a margin far beyond any rounding, and leaves the cases within it to the original.
``tests/test_merge.py`` runs whole episodes with these classes and with highway-env's own, and compares
each routine with its original on random states.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from gymnasium import spaces
from highway_env import utils
from highway_env.envs.common.action import DiscreteMetaAction
from highway_env.envs.common.observation import KinematicObservation
from highway_env.road.lane import AbstractLane, StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.controller import ControlledVehicle, MDPVehicle
from highway_env.vehicle.kinematics import Vehicle

LANE_WIDTH = StraightLane.DEFAULT_WIDTH  # 4 m


def clip(x: float, low: float, high: float) -> float:
    """``np.clip(x, low, high)`` of a float, for bounds low <= high, without the 5 us of a ufunc call: x is kept
    unless strictly beyond a bound, so a NaN passes through and ``clip(-0.0, 0.0, 1.0)`` is -0.0, as numpy's."""
    return low if x < low else high if x > high else x


class ParallelLanesNetwork(RoadNetwork):
    """A road network of one edge of straight, parallel lanes: lane i runs along +x from (0, i W) to
    (length, i W), W = ``LANE_WIDTH`` (``add_lane`` refuses any other lane, so the shortcuts here hold).

    ``get_closest_lane_index`` runs for every vehicle at every simulation frame; the generic version
    measures the distance to every lane. For this layout the closest lane follows from y alone, with the
    same tie-break (the lower index) as the generic argmin. Within a hair of the line between two lanes
    the generic sums (lateral distance + heading difference + distance beyond the lane ends) can round to a
    tie the exact distances do not have; there the generic version answers."""

    def add_lane(self, _from: str, _to: str, lane: AbstractLane) -> None:
        edges = [(f, t) for f, to_dict in self.graph.items() for t in to_dict]
        if edges not in ([], [(_from, _to)]):
            raise ValueError("a ParallelLanesNetwork has a single edge")
        lanes = self.graph.get(_from, {}).get(_to, [])
        y = len(lanes) * LANE_WIDTH
        if not (
            type(lane) is StraightLane
            and lane.start.tolist() == [0.0, y]
            and lane.direction.tolist() == [1.0, 0.0]
            and lane.width == LANE_WIDTH
            and all(lane.length == other.length for other in lanes)
        ):
            raise ValueError(
                f"lane {len(lanes)} must be a StraightLane from (0, {y}) along +x, {LANE_WIDTH} m wide, as long as the others"
            )
        super().add_lane(_from, _to, lane)
        self.edge, self.lanes_count = (_from, _to), len(self.graph[_from][_to])

    def get_closest_lane_index(self, position, heading=None):
        x, y = float(position[0]), float(position[1])
        lanes_from_first_line = (y - LANE_WIDTH / 2) / LANE_WIDTH  # an integer on a line between two lanes
        if abs(lanes_from_first_line - round(lanes_from_first_line)) < 1e-9 * (abs(x) + abs(y) + 1e3):
            return super().get_closest_lane_index(position, heading)  # where the generic sums may tie
        index = math.ceil(lanes_from_first_line)
        return *self.edge, min(max(index, 0), self.lanes_count - 1)


class ParallelLanesRoad(Road):
    """A ``Road`` on a ``ParallelLanesNetwork``, whose ``close_objects_to`` (the observation's vehicle
    query) measures the distance along every lane as a difference of x: each lane starts at x = 0 along
    +x, so ``lane.local_coordinates(p)[0]`` is ``p[0]``, whichever lane the observer is on."""

    def close_objects_to(self, vehicle, distance, count=None, see_behind=True, sort=True, vehicles_only=False):
        x, y = vehicle.position.tolist()

        def within(o) -> bool:  # np.linalg.norm(o.position - vehicle.position) < distance, the norm at the border only
            dx, dy = o.position[0] - x, o.position[1] - y
            squared = dx * dx + dy * dy
            if abs(squared - distance * distance) > 1e-6 * distance * distance:
                return squared < distance * distance
            return np.linalg.norm(o.position - vehicle.position) < distance

        vehicles = [
            v
            for v in self.vehicles
            if within(v) and v is not vehicle and (see_behind or -2 * vehicle.LENGTH < float(v.position[0]) - x)
        ]
        obstacles = [o for o in self.objects if within(o) and -2 * vehicle.LENGTH < float(o.position[0]) - x]
        objects_ = vehicles if vehicles_only else vehicles + obstacles
        if sort:
            objects_ = sorted(objects_, key=lambda o: abs(float(o.position[0]) - x))
        if count:
            objects_ = objects_[:count]
        return objects_


class ParallelLanesVehicle(ControlledVehicle):
    """A ``ControlledVehicle`` on a ``ParallelLanesNetwork``: the same controllers and kinematics, on floats.

    On such a lane the local coordinates of (x, y) are (x, y - y0) and the heading is constant, and the
    network has no next edge (``follow_road`` never changes the target lane). ``MDPVehicle`` and
    ``MergingVehicle`` (``envs/merge.py``) take this class as a base below their own ``act``."""

    def act(self, action: dict | str = None) -> None:
        """``ControlledVehicle.act`` without ``follow_road`` (``next_lane`` finds no next edge and returns
        the current lane), with scalar clips."""
        if action == "FASTER":
            self.target_speed += self.DELTA_SPEED
        elif action == "SLOWER":
            self.target_speed -= self.DELTA_SPEED
        elif action in ("LANE_RIGHT", "LANE_LEFT"):  # once per policy step: highway-env's own code, np.int64 index
            _from, _to, _id = self.target_lane_index
            _id += 1 if action == "LANE_RIGHT" else -1
            target_lane_index = (_from, _to, np.clip(_id, 0, len(self.road.network.graph[_from][_to]) - 1))
            if self.road.network.get_lane(target_lane_index).is_reachable_from(self.position):
                self.target_lane_index = target_lane_index
        # highway-env clips the steering a second time here, which changes nothing
        self.action = {
            "steering": self.steering_control(self.target_lane_index),
            "acceleration": self.speed_control(self.target_speed),
        }

    def steering_control(self, target_lane_index) -> float:
        """``ControlledVehicle.steering_control`` with the lateral offset ``y - y0`` of the straight lane."""
        lane = self.road.network.get_lane(target_lane_index)
        lateral = float(self.position[1]) - float(lane.start[1])
        # a zero offset may have either sign in the original's dot product; adding the lane heading (+0.0) erases it
        lateral_speed_command = -self.KP_LATERAL * lateral
        heading_command = np.arcsin(clip(lateral_speed_command / utils.not_zero(self.speed), -1.0, 1.0))
        heading_ref = float(lane.heading) + clip(heading_command, -np.pi / 4, np.pi / 4)
        heading_rate_command = self.KP_HEADING * utils.wrap_to_pi(heading_ref - self.heading)
        slip_angle = np.arcsin(clip(self.LENGTH / 2 / utils.not_zero(self.speed) * heading_rate_command, -1.0, 1.0))
        steering_angle = np.arctan(2 * np.tan(slip_angle))
        return float(clip(steering_angle, -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))

    def step(self, dt: float) -> None:
        """``Vehicle.step`` with the position as two floats: x += speed cos(heading + beta) dt, and so on."""
        self.clip_actions()
        beta = np.arctan(1 / 2 * np.tan(self.action["steering"]))
        x, y = self.position.tolist()
        x += self.speed * np.cos(self.heading + beta) * dt
        y += self.speed * np.sin(self.heading + beta) * dt
        if self.impact is not None:
            x, y = x + self.impact[0], y + self.impact[1]
            self.crashed = True
            self.impact = None
        self.position[0], self.position[1] = x, y
        self.heading += self.speed * np.sin(beta) / (self.LENGTH / 2) * dt
        self.speed += self.action["acceleration"] * dt
        self.on_state_update()

    def _is_colliding(self, other, dt):
        """``RoadObject._is_colliding``: (intersecting, will intersect within dt, translation). Two shortcuts
        answer (False, False, 0) where the original would, and far beyond its rounding errors:

        - the centres are further apart along x or y than its pre-check's ``(diagonal + other.diagonal) / 2
          + speed dt``, plus 1 m: most pairs, answered without the norm;
        - side by side, the bodies keep a lateral gap: along self's lateral axis (-sin h, cos h), one of the
          axes of its polygon test, the gap is at least ``|dy| cos h - |dx| |sin h|`` less both half-widths
          (other's projected: ``W/2 |cos d| + L/2 |sin d|``, d the heading difference) and less what the
          velocities close in dt (self's moves along its heading, other's ``speed |sin d|`` across it);
          with |sin x| <= |x| and cos x >= 1 - x^2 / 2 that is at least ``gap`` below. A vehicle passing
          another in the next lane is answered without the polygons.

        The rest go to the original (its norm, then the polygons)."""
        dx, dy = float(other.position[0] - self.position[0]), float(other.position[1] - self.position[1])
        reach = (self.diagonal + other.diagonal) / 2 + abs(self.speed) * dt + 1.0
        if abs(dx) > reach or abs(dy) > reach:
            return False, False, np.zeros(2)
        h, d = float(self.heading), float(other.heading - self.heading)
        gap = (
            abs(dy) * (1 - h * h / 2)
            - abs(dx) * abs(h)
            - self.WIDTH / 2
            - other.WIDTH / 2
            - other.LENGTH / 2 * abs(d)
            - abs(other.speed) * abs(d) * dt
        )
        if gap > 0.01:  # 1 cm: far beyond any rounding
            return False, False, np.zeros(2)
        return super()._is_colliding(other, dt)


class ParallelLanesMDPVehicle(MDPVehicle, ParallelLanesVehicle):
    """highway-env's ``MDPVehicle`` (discrete target speeds) over ``ParallelLanesVehicle``'s control."""


class ParallelLanesMetaAction(DiscreteMetaAction):
    """``DiscreteMetaAction`` whose ego is a ``ParallelLanesMDPVehicle``."""

    @property
    def vehicle_class(self):
        return functools.partial(ParallelLanesMDPVehicle, target_speeds=self.target_speeds)


class NumpyKinematicObservation(KinematicObservation):
    """highway-env's ``KinematicObservation`` without pandas: the same vehicles (``Road.close_objects_to``),
    features, normalisation (``utils.lmap`` to [-1, 1] over the same ranges), clipping, zero padding and
    ordering, computed on Python floats and cast to float32 once. Features beyond presence/x/y/vx/vy/heading/
    cos_h/sin_h fall back to ``Vehicle.to_dict``."""

    FAST_FEATURES = ("presence", "x", "y", "vx", "vy", "heading", "cos_h", "sin_h")
    DEFAULT_RANGED = ("x", "y", "vx", "vy")  # normalised with default ranges when features_range is not given

    def space(self):
        """highway-env declares the table unbounded; normalised and clipped it lies in [-1, 1], and a
        bounded space lets the env checkers and agents rely on that."""
        ranged = set(self.features_range or self.DEFAULT_RANGED) | {"presence", "cos_h", "sin_h"}
        if self.normalize and self.clip and set(self.features) <= ranged:
            return spaces.Box(low=-1.0, high=1.0, shape=(self.vehicles_count, len(self.features)), dtype=np.float32)
        return super().space()

    def _row(self, vehicle, origin=None) -> list[float]:
        if not all(f in self.FAST_FEATURES for f in self.features) or not isinstance(vehicle, Vehicle):
            d = vehicle.to_dict(origin, observe_intentions=self.observe_intentions)
            return [d.get(f, np.nan) for f in self.features]
        x, y = vehicle.position.tolist()
        cos_h, sin_h = np.cos(vehicle.heading), np.sin(vehicle.heading)
        vx, vy = vehicle.speed * cos_h, vehicle.speed * sin_h  # Vehicle.velocity, speed * (cos h, sin h)
        if origin is not None:
            ox, oy = origin.position.tolist()
            ovx, ovy = origin.speed * np.cos(origin.heading), origin.speed * np.sin(origin.heading)
            x, y, vx, vy = x - ox, y - oy, vx - ovx, vy - ovy
        values = {
            "presence": 1.0,
            "x": x,
            "y": y,
            "vx": vx,
            "vy": vy,
            "heading": vehicle.heading,
            "cos_h": cos_h,
            "sin_h": sin_h,
        }
        return [values[f] for f in self.features]

    def observe(self) -> np.ndarray:
        if not self.env.road:
            return np.zeros(self.space().shape)
        ego = self.observer_vehicle
        rows = [self._row(ego)]
        close = self.env.road.close_objects_to(
            ego,
            self.env.PERCEPTION_DISTANCE,
            count=self.vehicles_count - 1,
            see_behind=self.see_behind,
            sort=self.order == "sorted",
            vehicles_only=not self.include_obstacles,
        )
        origin = ego if not self.absolute else None
        rows += [self._row(v, origin) for v in close[-self.vehicles_count + 1 :]]
        if self.normalize:
            if not self.features_range:  # as KinematicObservation.normalize_obs: fixed at the first observation
                side_lanes = self.env.road.network.all_side_lanes(ego.lane_index)
                self.features_range = {
                    "x": [-5.0 * Vehicle.MAX_SPEED, 5.0 * Vehicle.MAX_SPEED],
                    "y": [-AbstractLane.DEFAULT_WIDTH * len(side_lanes), AbstractLane.DEFAULT_WIDTH * len(side_lanes)],
                    "vx": [-2 * Vehicle.MAX_SPEED, 2 * Vehicle.MAX_SPEED],
                    "vy": [-2 * Vehicle.MAX_SPEED, 2 * Vehicle.MAX_SPEED],
                }
            ranges = [self.features_range.get(f) for f in self.features]
            rows = [[v if r is None else self._normalize(v, r) for v, r in zip(row, ranges)] for row in rows]
        rows += [[0.0] * len(self.features)] * (self.vehicles_count - len(rows))  # padding, after normalisation
        obs = np.array(rows, dtype=np.float32)  # the dtype of space(); float64 -> float32 rounds as astype does
        if self.order == "shuffled":
            self.env.np_random.shuffle(obs[1:])
        return obs

    def _normalize(self, value: float, f_range) -> float:
        """``utils.lmap`` to [-1, 1] and ``np.clip``, as ``normalize_obs`` does to each column."""
        value = utils.lmap(value, [f_range[0], f_range[1]], [-1, 1])
        return clip(value, -1.0, 1.0) if self.clip else value
