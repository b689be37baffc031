"""Scripted landers for DangerZoneLander, and what the partner's message is worth to them.

A *plan* is Gymnasium's own ``heuristic`` lander flown through waypoints: hold ``cruise_y`` (above every zone)
while flying to ``x = descend_x``, come straight down there to below the zones, fly low to the pad, and land
there with the unmodified heuristic (or hover over the pad until the 600-step cap). A blind lander must fly
one plan whatever the zone; an informed one (told the zone) flies the best plan for that zone. Plans are
chosen on tuning seeds and scored on other seeds, every zone on every seed; the informed lander's lead is
the value of the message before any learning (``python -m envs.lander_scripted``, the figures in
``DangerZoneLander``'s docstring).

A plan's flight never depends on the zone or the penalty, so each plan is flown once per seed and its
positions and Lunar Lander rewards are kept (``fly``); every zone x penalty is then scored from that record
(``steps_in_zones``), which equals stepping ``DangerZoneLander`` itself (``tests/test_lander_scripted.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers DangerZoneLander-v0)
from envs.lander import ZONE_CONFIGS, ZONES, DangerZoneLander

MAX_STEPS = gym.spec("DangerZoneLander-v0").max_episode_steps
ZONE_FLOOR = min(box[2] for box in ZONES.values())  # no zone reaches below this altitude (y = 0.3)
LOW_Y = ZONE_FLOOR - 0.05  # altitude set point under the zones; the heuristic's hover sags ~0.1 below it
# Waypoint gains. The heuristic tilts by 0.5 x its offset (plus its x speed) and fires a side engine only when
# the tilt is 0.1 rad off, so from a standstill it stalls up to 0.2 short of a waypoint; twice the offset gain
# and twice the attitude gain cut that to 0.05, and a speed cap keeps the lander from overshooting.
WAYPOINT_GAIN, WAYPOINT_SPEED, WAYPOINT_ATTITUDE = 1.0, 0.4, 2.0
ARRIVED_X, ARRIVED_VX = 0.1, 0.2  # at a waypoint: within 0.1 of its x, moving slower than 0.2


@dataclass(frozen=True)
class Plan:
    """Fly to ``descend_x`` at ``cruise_y``, descend there under the zones, fly low to the pad and land with
    the plain heuristic; with ``hover``, hold low over the pad until the cap instead of landing.
    ``descend_x=None`` is the plain heuristic from the start, or with ``hover``, holding x = 0 at ``cruise_y``."""

    descend_x: float | None = None
    cruise_y: float = 1.25
    hover: bool = False

    @property
    def name(self) -> str:
        if self.descend_x is None:
            return f"hover at y={self.cruise_y:.2f}" if self.hover else "straight heuristic"
        return f"descend at x={self.descend_x:+.2f} from y={self.cruise_y:.2f}" + (", hover" if self.hover else "")


def steer(s, target_x: float, target_y: float, gain: float = 0.5, max_speed: float = np.inf, attitude: float = 1.0) -> int:
    """Gymnasium's ``heuristic`` (discrete) with its set points freed: aim for ``target_x`` at up to
    ``max_speed`` and hold ``target_y``. With the defaults, ``target_x=0`` and ``target_y=0.55 |x|`` it is the
    heuristic, action for action."""
    speed_targ = np.clip(gain * (target_x - s[0]), -max_speed, max_speed)
    angle_targ = np.clip(s[2] - speed_targ, -0.4, 0.4)  # tilt against the speed error (more than 0.4 is bad)
    angle_todo = ((angle_targ - s[4]) * 0.5 - s[5] * 1.0) * attitude
    hover_todo = (target_y - s[1]) * 0.5 - s[3] * 0.5
    if s[6] or s[7]:  # legs have contact: only slow the fall
        angle_todo, hover_todo = 0.0, -s[3] * 0.5
    if hover_todo > abs(angle_todo) and hover_todo > 0.05:
        return 2
    return 3 if angle_todo < -0.05 else 1 if angle_todo > 0.05 else 0


def fly(plan: Plan, seed: int, env: DangerZoneLander | None = None, zone: str = "none") -> dict:
    """Fly ``plan`` on ``seed`` in ``env`` (default: a zone-free one) until it ends or the 600-step cap: the
    position after each step (float64), the env's rewards, and the final info's landing and zone counts."""
    env = env or DangerZoneLander(zone_penalty=0.0, zone_ends_episode=False)
    s, info = env.reset(seed=seed, options={"zone": zone})
    if plan.descend_x is None:
        phase = "cruise" if plan.hover else "land"
    else:
        phase = "to descent"
    xs, ys, rewards = [], [], []
    for _ in range(MAX_STEPS):
        if phase == "to descent" and abs(s[0] - plan.descend_x) < ARRIVED_X and abs(s[2]) < ARRIVED_VX:
            phase = "descend"
        elif phase == "descend" and s[1] < LOW_Y:
            phase = "to pad"
        elif phase == "to pad" and abs(s[0]) < ARRIVED_X and abs(s[2]) < ARRIVED_VX and not plan.hover:
            phase = "land"
        waypoint = {
            "cruise": (0.0, plan.cruise_y),
            "to descent": (plan.descend_x, plan.cruise_y),
            "descend": (plan.descend_x, 0.0),
            "to pad": (0.0, LOW_Y),
        }.get(phase)
        if waypoint is None:
            action = steer(s, 0.0, 0.55 * abs(s[0]))  # land: the heuristic itself
        else:
            action = steer(s, *waypoint, WAYPOINT_GAIN, WAYPOINT_SPEED, WAYPOINT_ATTITUDE)
        s, reward, terminated, _, info = env.step(action)
        xs.append(s[0])
        ys.append(s[1])
        rewards.append(reward)
        if terminated:
            break
    return {
        "x": np.array(xs, np.float64),
        "y": np.array(ys, np.float64),
        "rewards": np.array(rewards),
        "landed": info["landed"],
        "steps_in_zone": info["steps_in_zone"],
    }


def inside_zones(record: dict, zones: dict = ZONES) -> dict:
    """For each zone, which steps of a flight end inside it, by the test of ``envs.lander.in_zone`` (bounds
    included)."""
    x, y = record["x"], record["y"]
    return {zone: (x0 <= x) & (x <= x1) & (y0 <= y) & (y <= y1) for zone, (x0, x1, y0, y1) in zones.items()}


def steps_in_zones(record: dict, zones: dict = ZONES) -> dict:
    """Steps of a flight that end inside each zone."""
    return {"none": 0, **{zone: int(inside.sum()) for zone, inside in inside_zones(record, zones).items()}}


def lander_until_entry(record: dict, zones: dict = ZONES) -> dict:
    """The Lunar Lander return of a flight up to and including its first step inside each zone (all of it for a
    zone it never enters): what it earns when entering the zone ends the episode (``zone_ends_episode``)."""
    cumulative = np.cumsum(record["rewards"])
    until = {"none": float(cumulative[-1])}
    for zone, inside in inside_zones(record, zones).items():
        steps = np.flatnonzero(inside)
        until[zone] = float(cumulative[steps[0]] if len(steps) else cumulative[-1])
    return until


def fly_all(plans, seeds) -> dict:
    """``{plan: {"lander": return per seed, "inside": {zone: steps in it per seed}, "until_entry": {zone: return
    up to the first step in it per seed}, "landed": per seed}}``."""
    env = DangerZoneLander(zone_penalty=0.0, zone_ends_episode=False)
    flights = {}
    for plan in plans:
        records = [fly(plan, seed, env) for seed in seeds]
        counts = [steps_in_zones(r) for r in records]
        until = [lander_until_entry(r) for r in records]
        flights[plan] = {
            "lander": np.array([r["rewards"].sum() for r in records]),
            "inside": {z: np.array([c[z] for c in counts]) for z in ZONE_CONFIGS},
            "until_entry": {z: np.array([u[z] for u in until]) for z in ZONE_CONFIGS},
            "landed": np.array([r["landed"] for r in records]),
        }
    return flights


def returns(flights: dict, plan: Plan, zone: str, penalty: float, ends_episode: bool = False) -> np.ndarray:
    """Per-seed ``DangerZoneLander`` return of ``plan`` in ``zone`` at ``penalty`` per step inside it, or with
    ``ends_episode``, at ``penalty`` once for the step that enters it and ends the episode."""
    flight = flights[plan]
    if ends_episode:
        return flight["until_entry"][zone] - penalty * (flight["inside"][zone] > 0)
    return flight["lander"] - penalty * flight["inside"][zone]


def zone_mean(flights: dict, plan_of: dict, penalty: float, ends_episode: bool = False) -> np.ndarray:
    """Per-seed return averaged over the zones of ``plan_of``, flying ``plan_of[zone]`` in each."""
    return np.mean([returns(flights, plan, zone, penalty, ends_episode) for zone, plan in plan_of.items()], axis=0)


def best_plan(flights: dict, candidates, zones, penalty: float, ends_episode: bool = False) -> Plan:
    """The candidate with the highest mean return over ``zones`` (one plan for all of them)."""
    return max(candidates, key=lambda plan: zone_mean(flights, dict.fromkeys(zones, plan), penalty, ends_episode).mean())


def mean_and_se(per_seed: np.ndarray) -> tuple[float, float]:
    return float(per_seed.mean()), float(per_seed.std(ddof=1) / np.sqrt(len(per_seed)))


def entry_rate(flights: dict, plan_of: dict) -> float:
    """The share of flights that enter the zone, over the configurations of ``plan_of`` that have one."""
    return float(np.mean([flights[plan]["inside"][zone] > 0 for zone, plan in plan_of.items() if zone != "none"]))


def landing_rate(flights: dict, plan_of: dict, ends_episode: bool = False) -> float:
    """The share of flights that land; with ``ends_episode``, a flight that enters its zone never does."""
    landed = [
        flights[plan]["landed"] & ~(ends_episode & (flights[plan]["inside"][zone] > 0)) for zone, plan in plan_of.items()
    ]
    return float(np.mean(landed))


def value_of_information(penalties, tune: dict, evaluate: dict, ends_episode: bool = False) -> list[dict]:
    """For each per-step penalty (with ``ends_episode``: each penalty for the step that enters the zone and
    ends the episode), from the same plans' flights on tuning and on evaluation seeds (``fly_all``):
    the straight heuristic, the best blind plan (one plan for every zone), the informed lander (the best plan
    for each zone), and the best blind and informed hovers. Plans are chosen by mean return on the tuning
    seeds, then scored on the evaluation seeds in every zone. The value of the message and the informed
    lander's gain from landing rather than hovering are paired differences; each seed flies every zone, so
    their SE is over seeds (of each seed's mean over the zones)."""
    landing = [p for p in evaluate if not p.hover]
    hovering = [p for p in evaluate if p.hover]
    rows = []
    for penalty in penalties:
        score = dict(penalty=penalty, ends_episode=ends_episode)
        blind = dict.fromkeys(ZONE_CONFIGS, best_plan(tune, landing, ZONE_CONFIGS, **score))
        blind_hover = dict.fromkeys(ZONE_CONFIGS, best_plan(tune, hovering, ZONE_CONFIGS, **score))
        informed = {z: best_plan(tune, landing, [z], **score) for z in ZONE_CONFIGS}
        informed_hover = {z: best_plan(tune, hovering, [z], **score) for z in ZONE_CONFIGS}
        blind_r, informed_r = zone_mean(evaluate, blind, **score), zone_mean(evaluate, informed, **score)
        hover_r = zone_mean(evaluate, informed_hover, **score)
        value, value_se = mean_and_se(informed_r - blind_r)
        land_gain, land_gain_se = mean_and_se(informed_r - hover_r)
        rows.append(
            {
                "penalty": penalty,
                "ends_episode": ends_episode,
                "straight": zone_mean(evaluate, dict.fromkeys(ZONE_CONFIGS, Plan()), **score).mean(),
                "blind": blind_r.mean(),
                "blind_se": mean_and_se(blind_r)[1],
                "blind_plan": blind["none"].name,
                "blind_entered": entry_rate(evaluate, blind),
                "blind_landed": landing_rate(evaluate, blind, ends_episode),
                "informed": informed_r.mean(),
                "informed_se": mean_and_se(informed_r)[1],
                "informed_plans": {z: p.name for z, p in informed.items()},
                "informed_entered": entry_rate(evaluate, informed),
                "value": value,
                "value_se": value_se,
                "blind_hover": zone_mean(evaluate, blind_hover, **score).mean(),
                "blind_hover_plan": blind_hover["none"].name,
                "informed_hover": hover_r.mean(),
                "informed_hover_plans": {z: p.name for z, p in informed_hover.items()},
                "land_gain": land_gain,
                "land_gain_se": land_gain_se,
                "informed_landed": landing_rate(evaluate, informed, ends_episode),
            }
        )
    return rows


# The plan library: a descent at every x from -0.5 to 0.5 (beyond, the terrain rises above the zone floor)
# at two cruise heights, the straight heuristic, and hovers: over the pad after a descent an informed lander
# might pick, or above the zones (where no zone is ever entered).
PLANS = (
    [Plan()]
    + [Plan(round(x, 2), cruise_y) for x in np.arange(-0.5, 0.51, 0.05) for cruise_y in (1.15, 1.35)]
    + [Plan(x, hover=True) for x in (-0.4, -0.3, -0.2, 0.0, 0.2, 0.3, 0.4)]
    + [Plan(None, 1.25, hover=True)]
)
TUNE_SEEDS, EVAL_SEEDS = range(50), range(1000, 1200)
PENALTIES = (1, 3, 4, 5, 6, 7, 8, 10)  # per step inside the zone
ENDING_PENALTIES = (50, 100)  # once, for the step that enters the zone and ends the episode (a crash costs 100)


def design(row: dict) -> str:
    return f"{row['penalty']:g}, ends the episode" if row.get("ends_episode") else f"{row['penalty']:g} per step"


def main(out: str = "") -> None:
    """Print what the message is worth to scripted landers at each penalty, per step in the zone or once for
    entering it and ending the episode (about 4 min on one core).

    Args:
        out: also write the rows, with the seeds and the commit, to this JSON file (table1.py shows
            results/scripted_lander.json beside the agents)
    """
    tune, evaluate = fly_all(PLANS, TUNE_SEEDS), fly_all(PLANS, EVAL_SEEDS)
    rows = value_of_information(PENALTIES, tune, evaluate) + value_of_information(
        ENDING_PENALTIES, tune, evaluate, ends_episode=True
    )
    print(
        f"{len(PLANS)} plans, chosen on seeds {TUNE_SEEDS.start}-{TUNE_SEEDS.stop - 1}, scored on seeds "
        f"{EVAL_SEEDS.start}-{EVAL_SEEDS.stop - 1} x {len(ZONE_CONFIGS)} zones (mean return; +- is one SE)\n"
    )
    print(
        "| zone penalty | straight heuristic | best blind plan | informed | value of the message "
        "| blind hover | informed hover | informed: landing - hovering | informed landed | zone entered: blind, informed |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {design(r)} | {r['straight']:.1f} | {r['blind']:.1f} ({r['blind_plan']}) | {r['informed']:.1f} "
            f"| {r['value']:+.1f} +- {r['value_se']:.1f} | {r['blind_hover']:.1f} | {r['informed_hover']:.1f} "
            f"| {r['land_gain']:+.1f} +- {r['land_gain_se']:.1f} | {r['informed_landed']:.2f} "
            f"| {r['blind_entered']:.2f}, {r['informed_entered']:.2f} |"
        )
    print()
    for r in rows:
        print(f"{design(r)}: informed {r['informed_plans']}\n    hover {r['informed_hover_plans']}")
    if out:
        from envs.files import git_commit, write_json_atomic

        write_json_atomic(
            out,
            {
                "command": "python -m envs.lander_scripted --out " + out,
                "commit": git_commit(),
                "plans": [plan.name for plan in PLANS],
                "tune_seeds": [TUNE_SEEDS.start, TUNE_SEEDS.stop],
                "eval_seeds": [EVAL_SEEDS.start, EVAL_SEEDS.stop],
                "rows": rows,
            },
        )
        print(f"wrote {out}")


if __name__ == "__main__":
    import tyro

    tyro.cli(main, prog="python -m envs.lander_scripted")  # not the file path: it is run as a module
