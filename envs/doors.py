"""A room with three doors, one of them the exit: the tutorial domain (docs/new_domain.md).

``gym.make("ThreeDoors-v0")`` — registered by ``envs/__init__.py`` from its domain (``envs/domains/doors.py``),
episode cap 20 steps. Small on purpose: a step is a few microseconds of numpy, and PPO learns it in under a minute.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from envs.messages import INTENTS

DOORS = INTENTS["doors"]  # ("left", "middle", "right"): the corpus intents
UP, DOWN, LEFT, RIGHT = range(4)
MOVES = {UP: (0, -1), DOWN: (0, 1), LEFT: (-1, 0), RIGHT: (1, 0)}  # (dx, dy); row 0 is the wall with the doors
CELL = 48  # pixels per cell of a rendered frame


def door_column(door: str, width: int) -> int:
    """The column of a door in the top wall: the first, the middle and the last."""
    return {"left": 0, "middle": width // 2, "right": width - 1}[door]


class ThreeDoorsEnv(gym.Env):
    """
    ## Description
    A room of `width` x `height` cells. Its top row is a wall with three doors, `left` (column 0), `middle` (column
    `width // 2`) and `right` (the last column); one of them, the `door` of the episode (the intents of
    `data/messages/doors.json`), is the exit, drawn uniformly at every reset, and the other two are locked. The
    agent starts in the middle of the bottom row. Nothing in the room tells the doors apart: a partner who knows the
    exit can tell the agent (see `envs.comm`).

        row 0   L # M # R      the wall: doors at columns 0, 2 and 4 (width 5)
        row 1   . . . . .
        row 2   . . . . .
        row 3   . . A . .      the agent starts in the middle of the bottom row

    ## Action Space
    `Discrete(4)`: 0 up (toward the wall), 1 down, 2 left, 3 right. A move into the wall between the doors or out
    of the room leaves the agent where it is.

    ## Observation Space
    `Box(-1, 1, (2,), float32)`: the agent's column and row, scaled to [-1, 1] (column 0 and the wall's row are
    -1). The exit is never part of it.

    ## Rewards
    Named terms (in `info["rewards"]`), weighted by the arguments: `exit_reward` (+1) x went through the exit,
    `locked_reward` (0) x walked into a locked door, `step_reward` (-0.01) every step. A blind agent can only guess
    a door (right a third of the time: the middle one, 3 steps away, scores 0.30 on average) or wait (-0.2); one
    that knows the exit walks to it (0.96; `python -m envs.doors_scripted`). A locked door costs nothing but the
    episode: with -0.5 there, PPO's agents often learned to stay clear of every door for one of the messages.

    ## Episode Termination
    Reaching any door; truncated after 20 steps (registration's `max_episode_steps`).

    ## Info
    `door` (the exit), `found_exit`, `locked_door` (whether the agent went through the exit, or tried a locked
    door), `steps` (taken so far), `rewards` (this step's unweighted terms).

    ## Arguments
    `width` (odd, >= 3), `height` (>= 2), `exit_reward`, `locked_reward`, `step_reward`, `render_mode`
    (`rgb_array`); `reset(options={"door": "left"})` fixes the exit for that episode.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        width: int = 5,
        height: int = 4,
        exit_reward: float = 1.0,
        locked_reward: float = 0.0,
        step_reward: float = -0.01,
        render_mode: str | None = None,
    ):
        if width < 3 or width % 2 == 0 or height < 2:
            raise ValueError(f"the room needs an odd width >= 3 and a height >= 2, got {width} x {height}")
        self.width, self.height, self.render_mode = width, height, render_mode
        self.weights = {"exit_reward": exit_reward, "locked_reward": locked_reward, "step_reward": step_reward}
        self.action_space = gym.spaces.Discrete(4)
        # column, row of the agent, each scaled to [-1, 1]
        self.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.door_columns = {door: door_column(door, width) for door in DOORS}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        door = (options or {}).get("door")
        if door is not None and door not in DOORS:
            raise ValueError(f"door must be one of {DOORS}, got {door!r}")
        drawn = DOORS[int(self.np_random.integers(len(DOORS)))]  # drawn even when fixed, as SideMerge does
        self.door = door or drawn
        self.x, self.y = self.width // 2, self.height - 1
        self.steps, self.found_exit, self.locked_door = 0, False, False
        return self._obs(), self._info(dict.fromkeys(self.weights, 0.0))

    def step(self, action):
        dx, dy = MOVES[int(action)]
        x, y = min(max(self.x + dx, 0), self.width - 1), min(max(self.y + dy, 0), self.height - 1)
        if y > 0 or x in self.door_columns.values():  # the wall between the doors stops the agent
            self.x, self.y = x, y
        self.steps += 1
        at_door = self.y == 0
        self.found_exit = at_door and self.x == self.door_columns[self.door]
        self.locked_door = at_door and not self.found_exit
        rewards = {"exit_reward": float(self.found_exit), "locked_reward": float(self.locked_door), "step_reward": 1.0}
        reward = float(sum(self.weights[name] * value for name, value in rewards.items()))
        return self._obs(), reward, bool(at_door), False, self._info(rewards)

    def _obs(self) -> np.ndarray:
        return np.array([2 * self.x / (self.width - 1) - 1, 2 * self.y / (self.height - 1) - 1], dtype=np.float32)

    def _info(self, rewards) -> dict:
        return {
            "door": self.door,
            "found_exit": self.found_exit,
            "locked_door": self.locked_door,
            "steps": self.steps,
            "rewards": rewards,
        }

    def render(self):
        """An RGB frame: the wall grey, the exit green, the locked doors brown, the agent blue."""
        if self.render_mode != "rgb_array":
            return None
        frame = np.full((self.height * CELL, self.width * CELL, 3), 235, dtype=np.uint8)
        frame[:CELL] = 120
        for door, column in self.door_columns.items():
            colour = (60, 170, 80) if door == self.door else (140, 90, 50)
            frame[2 : CELL - 2, column * CELL + 2 : (column + 1) * CELL - 2] = colour
        top, left = self.y * CELL, self.x * CELL
        frame[top + 5 : top + CELL - 5, left + 5 : left + CELL - 5] = (40, 80, 200)
        return frame
