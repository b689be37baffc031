"""Lunar Lander with an invisible danger zone (the paper's Lunar Lander domain).

``gym.make("DangerZoneLander-v0")`` — registered by ``envs/__init__.py`` from its domain (``envs/domains/lander.py``),
episode cap 600 steps (paper A.1).
"""

from __future__ import annotations

import numpy as np
from gymnasium.envs.box2d.lunar_lander import LEG_DOWN, SCALE, VIEWPORT_H, VIEWPORT_W, LunarLander

from envs.messages import INTENTS

ZONE_CONFIGS = INTENTS["lander"]  # ("left", "right", "center", "none"): the corpus intents

# Zones as rectangles (x_min, x_max, y_min, y_max) in the units of the observation's first two entries:
# x in [-1, 1] across the screen (the pad is at x = 0, |x| >= 1 ends the episode), y = 0 at the pad
# and about 1.4 where the lander starts. Every zone spans the middle altitudes of the descent, so a
# lander that comes straight down crosses `left`, `right` and `center` alike; to avoid one it must know
# which, and swing to the side (or, for `center`, to either side) before coming down onto the pad.
ZONES = {
    "left": (-1.00, 0.08, 0.30, 1.00),
    "right": (-0.08, 1.00, 0.30, 1.00),
    "center": (-0.30, 0.30, 0.30, 1.00),
}


def in_zone(zone: str, x: float, y: float, zones: dict = ZONES) -> bool:
    """Whether the lander position (observation units) lies inside ``zone`` (never inside ``"none"``);
    ``zones`` maps a configuration to its rectangle (default: the training geometry ``ZONES``)."""
    if zone == "none":
        return False
    x_min, x_max, y_min, y_max = zones[zone]
    return x_min <= x <= x_max and y_min <= y <= y_max


class DangerZoneLander(LunarLander):
    """
    ## Description
    Gymnasium's Lunar Lander (discrete actions) with an invisible *danger zone*: a rectangle of the
    lander's position space that costs reward for every step spent inside it. The zone configuration
    (`left`, `right`, `center` or `none`: the intents of `data/messages/lander.json`) is drawn
    uniformly at every reset; a partner who knows it can tell the agent (see `envs.comm`).

    ## Action Space
    `Discrete(4)` as in `LunarLander-v3`: 0 do nothing, 1 fire left engine, 2 fire main engine,
    3 fire right engine.

    ## Observation Space
    The 8-d `LunarLander-v3` observation, unchanged: x, y, x velocity, y velocity, angle, angular
    velocity, left leg contact, right leg contact. The zone is never part of it.

    ## Rewards
    The `LunarLander-v3` reward, minus `zone_penalty` (default 100, a crash's cost) on the step that ends
    with the lander's centre inside the zone, which also ends the episode; with `zone_ends_episode=False`,
    minus `zone_penalty` for every step that ends inside it. Zone geometry, in observation units (x across,
    y above the pad):

    | zone | x range | y range |
    |---|---|---|
    | `left` | [-1.00, 0.08] | [0.30, 1.00] |
    | `right` | [-0.08, 1.00] | [0.30, 1.00] |
    | `center` | [-0.30, 0.30] | [0.30, 1.00] |
    | `none` | (no zone) | |

    The lander starts at y ~ 1.4 above the pad at x = 0, so a straight descent crosses every zone but
    `none`; `left` is avoided by descending at x > 0.08, `right` at x < -0.08, `center` at |x| > 0.3,
    all of them below y = 0.3. Every x in (-1, 1) lies in some zone at those altitudes, so no single
    path avoids every configuration.

    The design is chosen so that the partner's message is worth having. `python -m envs.lander_scripted`
    (about 4 minutes on one core) flies Gymnasium's `heuristic` through waypoints (hold altitude above the
    zones to a descent point, come down there, fly low to the pad, land): 43 landing plans and 8 hovers,
    chosen on seeds 0-49 and scored on seeds 1000-1199 in every configuration. A blind lander flies its one
    best plan, an informed one the best plan for the configuration it is told. Mean return, +- one SE over
    seeds:

    | zone penalty | straight heuristic | best blind plan | informed | value of the message | informed landing - hover |
    |---|---|---|---|---|---|
    | 1 per step | 215.6 | 215.6 | 242.2 | +26.5 +- 5.3 | +175.6 +- 3.1 |
    | 6 per step | 100.4 | 168.4 | 238.9 | +70.5 +- 3.9 | +173.1 +- 3.1 |
    | 8 per step | 54.3 | 147.0 | 238.4 | +91.4 +- 3.9 | +172.9 +- 3.2 |
    | 50, ends the episode | 54.7 | 157.9 | 238.8 | +80.9 +- 3.3 | +172.6 +- 3.2 |
    | **100, ends the episode** | 26.3 | 145.3 | 238.5 | **+93.3 +- 3.3** | +172.5 +- 3.2 |

    Per step, a learner can make crossing cheap by crossing fast: PPO agents at 8 per step came down through
    the zone as often as blind ones and only spent fewer steps in it (docs/lander.md). Ending the episode
    on entry leaves no cheap way through, and at 100 the message is worth as much as at 8 per step. The
    best blind plan comes down at x = -0.40 (it crosses only `left`, entering the zone in 0.34 of the
    episodes); the informed plans come down at x = +0.25 (`left`), -0.25 (`right`), -0.40 (`center`) or
    straight (`none`), entering it in 0.01. Hovering doesn't pay: an informed lander that hovers low over
    the pad, clear of the zone, until the cap gets 66.0, and the best blind hover 18.8 against the blind
    landing's 145.3. `tests/test_lander_scripted.py` asserts this on a smaller version.

    ## Episode Termination
    As `LunarLander-v3` (crash, flying off screen (|x| >= 1) or coming to rest), and entering the zone;
    truncated after 600 steps (registration's `max_episode_steps`).

    ## Info
    `zone`, `in_zone` (this step), `steps_in_zone` (this episode), `landed` (came to rest on both legs),
    `landed_on_pad` (at rest between the flags), `rewards` (named terms: `lander`, `zone`).

    ## Arguments
    - `zone_penalty=100.0`: reward lost for entering the zone (see Rewards for why), or with
      `zone_ends_episode=False` for every step inside it.
    - `zone_ends_episode=True`: the first step inside the zone ends the episode (terminated, as a crash does)
      and costs `zone_penalty` once. `False` is the per-step design (`zone_penalty=8.0` was its default).
    - `zones=ZONE_CONFIGS`: the configurations sampled at reset (uniformly);
      `reset(options={"zone": "left"})` fixes one for that episode.
    - `zone_geometry=None`: `{"left": (x_min, x_max, y_min, y_max), ...}` replaces the rectangles of the
      configurations it names (the others keep the table above): scenarios never seen in training, still
      described by the same messages (`robustness.py`).
    - `render_mode`: `"rgb_array"` frames show the zone as a translucent red rectangle.
    """

    def __init__(
        self,
        render_mode: str | None = None,
        zone_penalty: float = 100.0,
        zone_ends_episode: bool = True,
        zones=ZONE_CONFIGS,
        zone_geometry: dict | None = None,
        **kwargs,
    ):
        super().__init__(render_mode=render_mode, continuous=False, **kwargs)
        unknown = set(zones) - set(ZONE_CONFIGS)
        if unknown or not zones:
            raise ValueError(f"zones must be a non-empty subset of {ZONE_CONFIGS}, got {zones}")
        self.zone_boxes = dict(ZONES)
        for zone, box in (zone_geometry or {}).items():
            if zone not in ZONES:
                raise ValueError(f"zone_geometry: unknown zone {zone!r}; zones with a rectangle: {list(ZONES)}")
            x_min, x_max, y_min, y_max = map(float, box)
            if not (x_min < x_max and y_min < y_max):
                raise ValueError(f"zone_geometry[{zone!r}] = {box}: expected (x_min, x_max, y_min, y_max), min < max")
            self.zone_boxes[zone] = (x_min, x_max, y_min, y_max)
        self.zone_penalty = float(zone_penalty)
        self.zone_ends_episode = bool(zone_ends_episode)
        self.zones = tuple(zones)
        self.zone = "none"
        self.steps_in_zone = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = super().reset(seed=seed)
        zone = (options or {}).get("zone")
        if zone is None:
            zone = self.zones[int(self.np_random.integers(len(self.zones)))]
        elif zone not in ZONE_CONFIGS:
            raise ValueError(f"unknown zone {zone!r}; known: {ZONE_CONFIGS}")
        self.zone = zone
        self.steps_in_zone = 0
        inside = in_zone(zone, float(obs[0]), float(obs[1]), self.zone_boxes)
        return obs, {**info, **self._info(inside, landed=False)}

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        inside = in_zone(self.zone, float(obs[0]), float(obs[1]), self.zone_boxes)
        self.steps_in_zone += int(inside)
        zone_reward = -self.zone_penalty if inside else 0.0
        terminated = terminated or (inside and self.zone_ends_episode)
        landed = bool(terminated and not self.lander.awake and not self.game_over and abs(obs[0]) < 1.0)
        info = {**info, **self._info(inside, landed), "rewards": {"lander": float(reward), "zone": zone_reward}}
        return obs, float(reward + zone_reward), terminated, truncated, info

    def _info(self, inside: bool, landed: bool) -> dict:
        on_pad = landed and self.helipad_x1 <= self.lander.position.x <= self.helipad_x2
        return {
            "zone": self.zone,
            "in_zone": inside,
            "steps_in_zone": self.steps_in_zone,
            "landed": landed,
            "landed_on_pad": bool(on_pad),
        }

    def render(self):
        frame = super().render()
        if frame is None or self.zone == "none":
            return frame
        x_min, x_max, y_min, y_max = self.zone_boxes[self.zone]
        # observation units -> pixels (the inverse of LunarLander's state normalisation; row 0 is the top)
        half_w, half_h = VIEWPORT_W / SCALE / 2, VIEWPORT_H / SCALE / 2
        ground = self.helipad_y + LEG_DOWN / SCALE
        cols = [int(np.clip((x * half_w + half_w) * SCALE, 0, VIEWPORT_W)) for x in (x_min, x_max)]
        rows = [int(np.clip(VIEWPORT_H - (y * half_h + ground) * SCALE, 0, VIEWPORT_H)) for y in (y_max, y_min)]
        frame = frame.copy()
        region = frame[rows[0] : rows[1], cols[0] : cols[1]].astype(np.float32)
        frame[rows[0] : rows[1], cols[0] : cols[1]] = (0.6 * region + 0.4 * np.array([220, 30, 30])).astype(np.uint8)
        return frame
