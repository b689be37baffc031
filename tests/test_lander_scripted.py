"""The scripted-lander analysis of DangerZoneLander (envs/lander_scripted.py): what the message is worth.

A small version of ``python -m envs.lander_scripted``: 7 landing plans and 2 hovers, chosen on 20 seeds and
scored on 60 others that the full analysis never saw, every zone on every seed (about 20 s on one core).
"""

import numpy as np
import pytest

from envs.lander import ZONE_CONFIGS, DangerZoneLander
from envs.lander_scripted import Plan, fly, fly_all, returns, steer, steps_in_zones, value_of_information

# the plans the full analysis picks (blind: x=-0.35 from 1.35; informed: +0.25, -0.25, -0.40, straight) and
# their mirror images, so that the small library does not hand the blind lander its answer
PLANS = [
    Plan(),
    Plan(0.25, 1.15),
    Plan(-0.25, 1.15),
    Plan(0.35, 1.35),
    Plan(-0.35, 1.35),
    Plan(0.4, 1.35),
    Plan(-0.4, 1.35),
    Plan(0.4, hover=True),
    Plan(-0.4, hover=True),
]
DESIGN = {"penalty": DangerZoneLander().zone_penalty, "ends_episode": DangerZoneLander().zone_ends_episode}  # the default


@pytest.fixture(scope="module")
def analysis():
    tune, evaluate = fly_all(PLANS, range(20)), fly_all(PLANS, range(2000, 2060))
    rows = value_of_information((1.0, 8.0), tune, evaluate)  # per step: the first design, and the one before
    rows += value_of_information((DESIGN["penalty"],), tune, evaluate, ends_episode=DESIGN["ends_episode"])
    return {(r["penalty"], r["ends_episode"]): r for r in rows}


def test_steer_is_the_gymnasium_heuristic():
    from gymnasium.envs.box2d.lunar_lander import heuristic

    env, rng = DangerZoneLander(), np.random.default_rng(0)
    for _ in range(2000):
        s = rng.normal(size=8) * [0.5, 0.7, 0.5, 0.5, 0.3, 0.3, 0, 0]
        s[6:] = rng.random(2) < 0.1
        assert steer(s, 0.0, 0.55 * abs(s[0])) == heuristic(env, s)


def test_scoring_from_records_equals_stepping_the_env():
    for plan, seed in [(Plan(), 3), (Plan(0.35, 1.35), 4), (Plan(-0.4, hover=True), 5)]:
        record = fly(plan, seed)
        counts = steps_in_zones(record)
        for zone in ZONE_CONFIGS:
            direct = fly(plan, seed, DangerZoneLander(zone_penalty=8.0, zone_ends_episode=False), zone)
            np.testing.assert_array_equal(direct["x"], record["x"])  # the zone never changes the flight
            assert direct["steps_in_zone"] == counts[zone]
            assert direct["rewards"].sum() == pytest.approx(record["rewards"].sum() - 8.0 * counts[zone])
        assert sum(counts.values()) > 0, "each of these flights crosses some zone"


def test_scoring_an_episode_that_ends_in_the_zone_equals_stepping_the_env():
    for plan, seed in [(Plan(), 3), (Plan(0.35, 1.35), 4)]:
        flights = fly_all([plan], [seed])
        for zone in ZONE_CONFIGS:
            direct = fly(plan, seed, DangerZoneLander(zone_penalty=100.0, zone_ends_episode=True), zone)
            entered = flights[plan]["inside"][zone][0] > 0
            assert direct["steps_in_zone"] == int(entered)  # the first step inside is the last
            assert not (entered and direct["landed"])
            expected = returns(flights, plan, zone, 100.0, ends_episode=True)[0]
            assert direct["rewards"].sum() == pytest.approx(expected)
            if not entered:
                assert direct["rewards"].sum() == pytest.approx(flights[plan]["lander"][0])


@pytest.mark.parametrize("design", [(8.0, False), tuple(DESIGN.values())], ids=["8 per step", "the default"])
def test_the_message_is_worth_60(analysis, design):
    row = analysis[design]
    assert row["value"] - row["value_se"] >= 60, row
    # the informed lander avoids every zone by the side the message names
    assert row["informed_plans"]["none"] == "straight heuristic"
    assert row["informed_plans"]["left"].startswith("descend at x=+")
    assert row["informed_plans"]["right"].startswith("descend at x=-")


def test_informed_landing_beats_hovering(analysis):
    row = analysis[tuple(DESIGN.values())]
    assert row["land_gain"] - row["land_gain_se"] >= 100, row
    assert row["informed_landed"] > 0.9
    assert row["blind"] > row["blind_hover"] + 100, "a blind lander too is better off landing than hovering"


def test_the_old_penalty_makes_the_message_worth_little(analysis):
    row = analysis[(1.0, False)]
    assert row["value"] < 60 and row["value"] + 2 * row["value_se"] < 60, row
