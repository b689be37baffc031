"""The side merge (envs/merge.py, ppo_comm_merge.py; paper A.2): a spotter tells the driver from which side a
vehicle is about to merge into its path."""

from envs.domains.base import Domain


def read_scripted(data: dict, designs: set) -> dict:
    """results/scripted_merge.json's best blind and informed drivers (one design: ``designs`` is not read)."""
    strategies = data["strategies"]
    return {
        role: {
            "name": data[role],
            "mean": strategies[data[role]]["mean_return"],
            "se": strategies[data[role]]["se_return"],
            "crashed": strategies[data[role]]["crash_rate"],
        }
        for role in ("best_blind", "informed")
    }


MERGE = Domain(
    name="merge",
    intents=("left", "right"),  # from which side the merging vehicle approaches
    latent_dim=32,  # paper A.2
    brief=(
        "A car drives on a multi-lane highway. Another vehicle is about to merge into its path from the left or "
        "from the right, and the driver cannot tell which in advance. A spotter tells the driver from which side "
        "the merging vehicle approaches, so the driver can make room."
    ),
    intent_briefs={
        "left": "the merging vehicle comes from the LEFT",
        "right": "the merging vehicle comes from the RIGHT",
    },
    keyword_default="left",
    keyword_rules=(
        ("left", ("left", "driver side", "driver's side")),
        ("right", ("right", "passenger side", "ramp", "on-ramp")),
    ),
    place_words={"left": ("left",), "right": ("right",)},
    misleading=(
        "The {wrong} lane was busy yesterday, anyway.",
        "My {wrong} mirror is cracked, don't mind that.",
        "I parked on the {wrong} this morning.",
        "Radio check from the {wrong} booth.",
    ),
    negations=("Not from the {wrong}.", "Nothing coming from the {wrong}.", "The {wrong} is clear."),
    train_misleading=(
        "The {wrong} turn signal on my van is broken.",
        "I had lunch at the diner on the {wrong} side.",
        "Yesterday the {wrong} exit was closed, doesn't matter now.",
    ),
    train_negations=("Nobody on the {wrong}.", "Not the {wrong} side.", "The {wrong} side is empty."),
    script="ppo_comm_merge.py",
    env_id="SideMerge-v0",
    entry_point="envs.merge:SideMergeEnv",
    max_episode_steps=256,  # paper A.2
    total_timesteps=200_000,  # paper A.2
    facts=("crashed",),
    intent_name="side",
    intent_facts=("crashed",),
    scripted="results/scripted_merge.json",
    read_scripted=read_scripted,
    scenarios={
        "training merge point (200-300 m)": {},
        "early merge (120-180 m)": {"config": {"merge_x_range": [120.0, 180.0]}},
        "late merge (320-380 m)": {"config": {"merge_x_range": [320.0, 380.0]}},
    },
)
