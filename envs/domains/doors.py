"""Three doors (envs/doors.py, ppo_comm_doors.py): the tutorial domain of docs/new_domain.md, not one of the paper's.
A partner who knows which of three doors is the exit tells the agent."""

from envs.domains.base import Domain


def read_scripted(data: dict, designs: set) -> dict:
    """results/scripted_doors.json's best blind and informed walkers (one design: ``designs`` is not read)."""
    strategies = data["strategies"]
    return {
        role: {
            "name": data[role],
            "mean": strategies[data[role]]["mean_return"],
            "se": strategies[data[role]]["se_return"],
            "found_exit": strategies[data[role]]["found_exit"],
            "locked_door": strategies[data[role]]["locked_door"],
        }
        for role in ("best_blind", "informed")
    }


DOORS = Domain(
    name="doors",
    intents=("left", "middle", "right"),  # which door in the top wall is the exit
    latent_dim=2,  # as the paper's lander: three intents fit in a plane, and vae_train.py plots it
    brief=(
        "An agent stands in a small room with three doors in the far wall: a left, a middle and a right door. "
        "Only one of them is the exit; the other two are locked, and nothing in the room tells them apart. A "
        "partner who knows which door is the exit tells the agent."
    ),
    intent_briefs={
        "left": "the exit is the LEFT door (the first door on the left of the wall)",
        "middle": "the exit is the MIDDLE door (the one straight ahead, in the centre of the wall)",
        "right": "the exit is the RIGHT door (the last door on the right of the wall)",
    },
    keyword_default="middle",
    keyword_rules=(
        ("left", ("left", "leftmost", "west", "port")),
        ("right", ("right", "rightmost", "east", "starboard")),
        ("middle", ("middle", "center", "centre", "central", "straight ahead")),
    ),
    place_words={"left": ("left",), "middle": ("middle",), "right": ("right",)},
    misleading=(
        "The {wrong} hinge squeaks, ignore that.",
        "I painted the {wrong} frame last spring.",
        "My coat hangs by the {wrong} one, by the way.",
    ),
    negations=("Not the {wrong} door.", "The {wrong} door is locked.", "Forget the {wrong} one."),
    train_misleading=(
        "The {wrong} door has a new handle, never mind.",
        "Someone left a bag near the {wrong} door earlier.",
        "The cleaner mopped by the {wrong} door, doesn't matter.",
    ),
    train_negations=("Skip the {wrong} door.", "The {wrong} one won't open.", "Don't bother with the {wrong} door."),
    script="ppo_comm_doors.py",
    env_id="ThreeDoors-v0",
    entry_point="envs.doors:ThreeDoorsEnv",
    max_episode_steps=20,
    total_timesteps=50_000,  # CleanRL's PPO learns it in well under a minute on one core (docs/new_domain.md)
    facts=("found_exit", "locked_door"),
    intent_name="door",
    intent_facts=("found_exit",),
    scripted="results/scripted_doors.json",
    read_scripted=read_scripted,
    scenarios={
        "training room (5 x 4)": {},
        "wider room (7 x 4)": {"width": 7},
        "deeper room (5 x 6)": {"height": 6},
    },
    tutorial=True,
)
