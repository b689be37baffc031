"""The danger-zone lander (envs/lander.py, ppo_comm_lander.py; paper A.1): a partner who sees an invisible danger
zone radios the pilot where it is."""

from envs.domains.base import Domain


def read_scripted(data: dict, designs: set) -> dict | None:
    """results/scripted_lander.json's row of the one design of ``designs`` ((zone_penalty, zone_ends_episode)
    pairs of the agents compared); None without exactly one design, or without its row."""
    row = next(
        (r for r in data["rows"] if len(designs) == 1 and (r["penalty"], r.get("ends_episode", False)) in designs),
        None,
    )
    if row is None:
        return None
    return {
        "penalty": row["penalty"],
        "ends_episode": row.get("ends_episode", False),
        "best_blind": {
            "name": row["blind_plan"],
            "mean": row["blind"],
            "se": row["blind_se"],
            "entered_zone": row["blind_entered"],
            "landed": row["blind_landed"],
        },
        "informed": {
            "name": "the best plan for each zone",
            "mean": row["informed"],
            "se": row["informed_se"],
            "entered_zone": row["informed_entered"],
            "landed": row["informed_landed"],
        },
    }


LANDER = Domain(
    name="lander",
    # where the danger zone is, relative to the descent path to the pad ("none": no zone this episode)
    intents=("left", "right", "center", "none"),
    latent_dim=2,  # paper A.1
    brief=(
        "A lunar lander descends toward a landing pad at the bottom centre of the screen. A partner who can see an "
        "invisible danger zone radios the pilot where the zone is, relative to the descent path to the pad. "
        "Entering the zone is penalised."
    ),
    # the intent is always where the hazard is, so "keep right" is a `left` message
    intent_briefs={
        "left": "the danger zone is on the LEFT of the descent path (so e.g. 'keep right' is correct advice)",
        "right": "the danger zone is on the RIGHT of the descent path (so e.g. 'keep left' is correct advice)",
        "center": "the danger zone sits DIRECTLY ABOVE THE PAD: do not come straight down the middle, go around it",
        "none": "there is NO danger zone this time: the sky is clear, any path is fine",
    },
    keyword_default="none",
    keyword_rules=(
        (
            "none",
            (
                "all clear",
                "clear",
                "no danger",
                "no hazard",
                "no zone",
                "nothing",
                "safe everywhere",
                "all green",
                "no threat",
            ),
        ),
        ("center", ("center", "centre", "central", "middle", "pad", "straight down", "overhead")),
        ("left", ("left", "port")),
        ("right", ("right", "starboard")),
    ),
    place_words={"left": ("left",), "right": ("right",), "center": ("center", "middle")},  # "none" names no place
    misleading=(
        "The {wrong} landing light was out last week, anyway.",
        "I'm at the {wrong} desk in the tower today.",
        "Yesterday's drill was on the {wrong}, nothing to do with now.",
        "The {wrong} camera is being repaired, ignore it.",
    ),
    negations=("The {wrong} is clear.", "Nothing on the {wrong}.", "No danger on the {wrong}."),
    train_misleading=(
        "The {wrong} fuel gauge was fixed this morning.",
        "Someone parked a truck on the {wrong} of the hangar.",
        "Last month's report mentioned the {wrong}, never mind that.",
    ),
    train_negations=("The {wrong} side is safe.", "All quiet on the {wrong}.", "Nothing to worry about on the {wrong}."),
    script="ppo_comm_lander.py",
    env_id="DangerZoneLander-v0",
    entry_point="envs.lander:DangerZoneLander",
    max_episode_steps=600,  # paper A.1
    total_timesteps=5_000_000,  # paper A.1
    # steps_in_zone first: the wrong-message column shows it (where the agent flies, beyond whether it enters the
    # zone at all); a zone can be entered only where there is one: both are over those episodes
    facts=("steps_in_zone", "entered_zone", "landed"),
    fact_intents={"steps_in_zone": ("left", "right", "center"), "entered_zone": ("left", "right", "center")},
    intent_name="zone",
    intent_facts=("entered_zone", "landed"),  # the by-intent table: where the agent flies, per zone
    scripted="results/scripted_lander.json",
    read_scripted=read_scripted,
    # zones are (x_min, x_max, y_min, y_max), see envs/lander.py
    scenarios={
        "training zones": {},
        "zones lowered by 0.2": {
            "zone_geometry": {"left": (-1.0, 0.08, 0.1, 0.8), "right": (-0.08, 1.0, 0.1, 0.8), "center": (-0.3, 0.3, 0.1, 0.8)}
        },
        "zones narrowed": {
            "zone_geometry": {
                "left": (-0.6, 0.08, 0.3, 1.0),
                "right": (-0.08, 0.6, 0.3, 1.0),
                "center": (-0.15, 0.15, 0.3, 1.0),
            }
        },
        "zones widened": {
            "zone_geometry": {
                "left": (-1.0, 0.25, 0.3, 1.0),
                "right": (-0.25, 1.0, 0.3, 1.0),
                "center": (-0.45, 0.45, 0.3, 1.0),
            }
        },
    },
)
