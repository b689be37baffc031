"""The Overcooked kitchen (envs/overcooked.py, ppo_comm_overcooked.py; beyond the paper, which proposes it as future
work): the waiter knows the order and tells the cook. ``COOK`` is the corpus of what the cook may tell the waiter
back (envs/overcooked_speech.py), a message domain without an environment of its own."""

from envs.domains.base import Domain


def read_scripted(data: dict, designs: set) -> dict:
    """results/scripted_overcooked.json's blind and informed cooks, and the informed cook that also tells the waiter
    which pot it fills (one design: ``designs`` is not read)."""

    def role(name, figures, key):
        soups = figures[key + "_right_soups"]
        return {"name": name, "mean": figures[key], "se": figures[key + "_se"], "right_soups": soups}

    told = ", ".join(f"{order}: {said}" for order, said in data["speaking"]["adaptive_said"].items())
    return {
        "best_blind": role(f"{' + '.join(data['blind_plan'])} soups", data, "blind"),
        "informed": role("the order's soup", data, "informed"),
        "informed_speaking": role(f"telling the waiter which pot it fills: {told}", data["speaking"], "adaptive"),
    }


OVERCOOKED = Domain(
    name="overcooked",
    # the soup the customers ordered: three onions, three tomatoes, or two onions and a tomato
    intents=("onion", "tomato", "mixed"),
    latent_dim=8,  # ours (the paper has no Overcooked runs)
    brief=(
        "Two cooks share a restaurant kitchen. The cook fills two pots with onions and tomatoes; a waiter, who has "
        "taken the customers' order, plates and serves the soups. Only the waiter knows which soup the customers "
        "ordered, and tells the cook. A soup that is not the order earns nothing."
    ),
    intent_briefs={
        "onion": "the customers ordered ONION SOUP: three onions in the pot, no tomato",
        "tomato": "the customers ordered TOMATO SOUP: three tomatoes in the pot, no onion",
        "mixed": "the customers ordered the MIXED SOUP: two onions and one tomato in the pot",
    },
    keyword_default="onion",
    keyword_rules=(
        ("mixed", ("mixed", "mix", "combo", "combination", "blend", "two onions", "one tomato", "a tomato")),
        ("tomato", ("tomato", "tomatoes")),
        ("onion", ("onion", "onions")),
    ),
    place_words={"onion": ("onion",), "tomato": ("tomato",), "mixed": ("mixed",)},  # soups, not places
    misleading=(
        "The {wrong} soup sold out at lunch, anyway.",
        "Yesterday's special was the {wrong} soup, nothing to do with now.",
        "Someone asked about {wrong} soup last week, ignore that.",
        "The {wrong} soup recipe card fell off the wall.",
    ),
    negations=("Not the {wrong} soup.", "Nobody wants {wrong} soup.", "No {wrong} soup today."),
    train_misleading=(
        "The {wrong} soup was popular last week.",
        "My cousin makes a great {wrong} soup.",
        "The {wrong} soup pot got scrubbed this morning, whatever.",
    ),
    train_negations=("No one ordered {wrong} soup.", "Skip the {wrong} soup.", "Forget the {wrong} soup."),
    script="ppo_comm_overcooked.py",
    env_id="KitchenOrders-v0",
    entry_point="envs.overcooked:KitchenOrdersEnv",
    max_episode_steps=400,
    total_timesteps=3_000_000,  # ours: a one-seed pilot at 1M and 3M chose it (results/overcooked_pilot/)
    facts=("right_soups", "wrong_soups"),
    intent_name="order",
    intent_facts=("right_soups",),
    # per episode of a cook that speaks: the share of its messages of each of its intents, and the share the waiter
    # read as meant (envs.overcooked_speech.CookSpeech)
    speech_facts=("said_top", "said_bottom", "said_both", "understood"),
    scripted="results/scripted_overcooked.json",
    read_scripted=read_scripted,
    scenarios={"training kitchen": {}},  # no variations of the kitchen yet
)

COOK = Domain(
    name="overcooked_cook",
    # which pot the cook fills, so the waiter fills the other one ("both": the cook fills both, the waiter only
    # plates and serves)
    intents=("top", "bottom", "both"),
    latent_dim=8,  # ours
    brief=(
        "Two cooks share a restaurant kitchen with two pots, a top one and a bottom one. The cook fetches onions and "
        "tomatoes and fills the pots; the waiter plates and serves the soups and can also fill a pot from its own "
        "side. The cook tells the waiter which pot the cook is filling, so the waiter fills the other one, or that "
        "the cook is filling both and the waiter should only plate and serve. The message is about the pots, never "
        "about which soup to make."
    ),
    intent_briefs={
        "top": "the cook is filling the TOP pot, so the waiter should fill the BOTTOM pot (and keep serving)",
        "bottom": "the cook is filling the BOTTOM pot, so the waiter should fill the TOP pot (and keep serving)",
        "both": "the cook is filling BOTH pots, so the waiter should not fill any pot: only plate and serve",
    },
)
