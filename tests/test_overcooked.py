"""KitchenOrders-v0 (envs/overcooked.py): the kitchen, the waiter, and what the order is worth to scripted cooks."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import REPO, find_run, run_script
from overcooked.mdp.actions import Action, Direction

import envs  # noqa: F401
from envs.comm import MessageSource
from envs.overcooked import ACTIONS, COOK_INTENTS, ORDERS, SOUP_REWARD, KitchenOrdersEnv
from envs.overcooked_scripted import PLANS, cook_action, play, value_of_information, value_of_speaking
from envs.overcooked_speech import SPEECH_DOMAIN, CookSpeech, WaiterReading

PLAIN_VAE = REPO / "data" / "vae" / "overcooked_plain.pt"
COOK_VAE = REPO / "data" / "vae" / "overcooked_cook.pt"


def test_registered_with_400_step_cap_and_passes_the_checkers():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("KitchenOrders-v0")
    assert env.spec.max_episode_steps == 400
    assert env.observation_space.shape == (29,) and env.action_space.n == 6
    check_env(env.unwrapped)
    sb3_check_env(KitchenOrdersEnv())


def test_orders_are_drawn_per_episode_and_never_observed():
    env = KitchenOrdersEnv()
    seen = {env.reset(seed=s)[1]["order"] for s in range(30)}
    assert seen == set(ORDERS)
    observations = {}
    for order in ORDERS:  # same seed, same start cells: the observation cannot tell the orders apart
        observations[order] = env.reset(seed=4, options={"order": order})[0]
    assert all(np.array_equal(observations["onion"], o) for o in observations.values())
    with pytest.raises(ValueError, match="unknown order"):
        env.reset(options={"order": "pizza"})
    with pytest.raises(ValueError, match="subset"):
        KitchenOrdersEnv(orders=("onion", "pizza"))


def test_only_the_ordered_soup_pays():
    env = KitchenOrdersEnv()
    for order in ORDERS:
        results = {plan: play(plan, order, seed=3, env=env) for plan in (("onion", "onion"), (order, order))}
        informed = results[(order, order)]
        assert informed["right_soups"] == informed["soups"] > 10  # the waiter serves every soup the cook makes
        if order != "onion":
            wrong = results[("onion", "onion")]
            assert wrong["soups"] > 10 and wrong["right_soups"] == 0
            assert wrong["return"] < informed["return"] - SOUP_REWARD * 10


def test_the_cook_cannot_put_things_down_on_the_counters():
    env = KitchenOrdersEnv()
    env.reset(seed=0, options={"order": "onion"})
    while not env.state.players[0].has_object():  # the scripted cook fetches an onion at (1, 1), facing west
        env.step(cook_action(env, ("onion", "onion")))
    assert env.state.players[0].position == (1, 1)
    env.step(ACTIONS.index(Direction.NORTH))  # turns to face the counter above
    assert env.facing_terrain(0) == "X"
    env.step(ACTIONS.index(Action.INTERACT))
    assert env.state.players[0].get_object().name == "onion", "the onion stays in hand"
    assert not any(env.state.has_object(c) for c in env.mdp.get_counter_locations())


def test_the_message_is_worth_far_more_than_its_error():
    # a smaller version of python -m envs.overcooked_scripted: every plan, 2 tuning and 3 evaluation seeds
    r = value_of_information(PLANS, range(2), range(500, 503))
    assert r["value"] - 3 * r["value_se"] >= 150, r
    assert r["informed_right_soups"] > 2 * r["blind_right_soups"], r
    assert r["blind_plan"] != ["onion", "onion"] or r["blind"] > 0


def test_the_waiter_fills_only_the_pot_the_cook_leaves_it():
    env = KitchenOrdersEnv()
    filled = {}
    for said in COOK_INTENTS:
        env.reset(seed=2, options={"order": "mixed"})
        env.tell_waiter(said)
        pots = set()
        for _ in range(120):
            waiter = env.state.players[1]
            holds = waiter.get_object().name if waiter.has_object() else None
            before = [env.pot_ingredients(p) for p in env.pots]
            _, _, _, _, info = env.step(ACTIONS.index(Action.STAY))  # the cook stands still
            if holds in ("onion", "tomato"):
                pots |= {k for k, p in enumerate(env.pots) if env.pot_ingredients(p) != before[k]}
        filled[said] = pots
        assert info["waiter_plan"] == said
        if said == "both":
            assert info["soups"] == 0
        else:  # the waiter alone cooks and serves the order's soup in its pot
            assert info["soups"] > 0 and info["right_soups"] == info["soups"]
    assert filled == {"top": {1}, "bottom": {0}, "both": set()}  # told "top", it fills the bottom pot
    with pytest.raises(ValueError, match="the cook can say"):
        env.tell_waiter("left")


def test_the_waiter_never_fills_the_cooks_pot_even_when_the_cook_fills_its_own():
    # a cook that says "bottom" and then fills either pot when it is free takes the waiter's top pot now and
    # then (for a mixed order): the waiter bins what its pot can no longer take instead of putting it into the
    # cook's (which it did 15 times in this episode before it was fixed)
    env, order = KitchenOrdersEnv(), "mixed"
    env.reset(seed=1, options={"order": order})
    env.tell_waiter("bottom")
    act, into_cooks_pot, binned = env.waiter.act, [], []

    def watched(state):
        waiter = state.players[1]
        held = waiter.get_object().name if waiter.has_object() else None
        action = act(state)
        if held in ("onion", "tomato"):
            facing = (waiter.position[0] + waiter.orientation[0], waiter.position[1] + waiter.orientation[1])
            if action == Action.INTERACT and facing == env.pots[1]:
                into_cooks_pot.append(env.t)
            if not waiter.has_object():
                binned.append(env.t)
        return action

    env.waiter.act = watched
    for _ in range(400):
        _, _, _, _, info = env.step(cook_action(env, (order, order)))
    assert into_cooks_pot == [] and info["right_soups"] > 10
    assert binned, "the cook never beat the waiter to its pot: the case is not exercised"


def test_two_ingredients_into_one_pot_in_one_step_are_judged_one_after_the_other():
    from overcooked.mdp.overcooked_mdp import ObjectState, OvercookedState, PlayerState, SoupState

    env = KitchenOrdersEnv()
    env.waiter.act = lambda state: Action.INTERACT
    top = env.pots[0]  # (3, 1): the cook reaches it from (2, 1) facing east, the waiter from (4, 1) facing west
    for inside, expected in (((1, 0), 3.0), ((1, 1), 3.0), ((0, 0), 6.0)):
        env.reset(seed=0, options={"order": "mixed"})  # two onions and a tomato
        players = [
            PlayerState((2, 1), Direction.EAST, ObjectState("onion", (2, 1))),
            PlayerState((4, 1), Direction.WEST, ObjectState("onion", (4, 1))),
        ]
        objects = {top: SoupState.get_soup(top, *inside)} if sum(inside) else {}
        env.state = OvercookedState(players, objects, all_orders=env.mdp.start_all_orders)
        _, reward, _, _, _ = env.step(ACTIONS.index(Action.INTERACT))
        # [onion] + onion + onion: the cook's makes two onions (+3), the waiter's a third the order lacks (0);
        # [onion, tomato] + onion fills the pot (+3) and the waiter's is refused (0); an empty pot takes both
        assert reward == expected, (inside, reward)
        assert len(env.pot_ingredients(top)) == min(sum(inside) + 2, 3)


def state_dump(x):
    """Everything a kitchen state holds, with its classes, in order (the dict order of the pots and counters
    too): players, held objects, soups and their ingredients, cooking ticks, orders, timestep. A soup's
    ``_recipe`` is left out: a cache the package fills when asked."""
    from overcooked.mdp.overcooked_mdp import ObjectState, OvercookedState, PlayerState, Recipe

    if isinstance(x, (OvercookedState, PlayerState, ObjectState)):
        return type(x).__name__, [(k, state_dump(v)) for k, v in vars(x).items() if k != "_recipe"]
    if isinstance(x, Recipe):
        return "Recipe", x.ingredients
    if isinstance(x, dict):
        return "dict", [(k, state_dump(v)) for k, v in x.items()]
    if isinstance(x, (list, tuple)):
        return type(x).__name__, [state_dump(v) for v in x]
    return type(x).__name__, repr(x)


def mutable_parts(state) -> set:
    """The ids of a state's mutable parts: players, objects, the objects dict, ingredient and order lists."""
    objects = [*state.objects.values(), *(p.held_object for p in state.players if p.held_object is not None)]
    soups = [o for o in objects if o.name == "soup"]
    objects += [ingredient for soup in soups for ingredient in soup._ingredients]
    lists = [state.objects, state._all_orders, state._bonus_orders, *(soup._ingredients for soup in soups)]
    return {id(part) for part in [*state.players, *objects, *lists]}


def assert_equal_steps(ours, theirs):
    """Two results of reset or step equal in values, dtypes and types."""
    assert len(ours) == len(theirs)
    for value, other in zip(ours, theirs):
        if isinstance(value, np.ndarray):
            assert value.dtype == other.dtype and value.shape == other.shape and value.tobytes() == other.tobytes()
        else:
            assert type(value) is type(other) and repr(value) == repr(other)


def test_the_fast_kitchen_plays_whole_episodes_as_the_overcooked_package():
    """envs/overcooked_fast.py against the package's get_state_transition: whole episodes of random and scripted
    cooks, silent and speaking (what they tell the waiter), every order, several seeds; the same states,
    observations, rewards, terminations and infos at every step."""
    from envs.overcooked_fast import KitchenDynamics

    fast, package = KitchenOrdersEnv(), KitchenOrdersEnv(fast_kitchen=False)
    assert isinstance(fast.kitchen, KitchenDynamics) and package.kitchen is None
    steps, soups, told = 0, 0, set()
    for seed in range(3):
        for order in ORDERS:
            for cook in ("random", "scripted", "scripted, speaking"):
                rng = np.random.default_rng([seed, len(cook)])
                plan = PLANS[(seed + len(cook)) % len(PLANS)]
                assert_equal_steps(*(env.reset(seed=seed, options={"order": order}) for env in (fast, package)))
                for t in range(400):
                    if cook == "random" or (cook.endswith("speaking") and t % 25 == 0):
                        said = COOK_INTENTS[int(rng.integers(len(COOK_INTENTS)))]
                        fast.tell_waiter(said)
                        package.tell_waiter(said)
                        told.add(said)
                    action = int(rng.integers(6)) if cook == "random" else cook_action(fast, plan)
                    previous = fast.state  # kept alive, so that no id of its parts is taken again
                    ours, theirs = fast.step(action), package.step(action)
                    assert_equal_steps(ours, theirs)
                    assert state_dump(fast.state) == state_dump(package.state), (seed, order, cook, t)
                    assert not mutable_parts(previous) & mutable_parts(fast.state), "the new state shares a part with the old"
                    steps += 1
                soups += ours[4]["soups"]
    assert steps == 3 * 3 * 3 * 400 and soups > 300 and told == set(COOK_INTENTS)


def random_kitchen_state(env, rng):
    """A state the package accepts that episodes rarely or never reach: both players anywhere on the floor (in
    one room, next to each other: collisions; often facing a pot, the window or a counter), holding anything,
    soups of any contents and tick in the pots (some with their own cook_time), objects and soups on the
    counters."""
    from overcooked.mdp.overcooked_mdp import ObjectState, OvercookedState, PlayerState, SoupState

    def soup(position, cook_time=None):
        onions = int(rng.integers(4))
        tomatoes = int(rng.integers(4 - onions))
        if onions + tomatoes == 0:
            return None
        ingredients = [ObjectState(name, position) for name in ["onion"] * onions + ["tomato"] * tomatoes]
        return SoupState(position, ingredients, int(rng.choice([-1, -1, 0, 5, 9, 10, 10, 12])), cook_time)

    def thing(position):
        name = rng.choice(["onion", "tomato", "dish", "dish", "soup", "soup", "nothing"])
        if name == "soup":
            return SoupState.get_soup(position, 2, 1, cooking_tick=10)  # a soup in hand is ready
        return None if name == "nothing" else ObjectState(str(name), position)

    floor = sorted(env.floor)
    cells = [floor[k] for k in rng.choice(len(floor), 2, replace=False)]
    if rng.random() < 0.5:  # the waiter next to the cook
        x, y = cells[0]
        near = [c for c in [(x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)] if c in env.floor]
        cells[1] = near[int(rng.integers(len(near)))]
    facing = [Direction.ALL_DIRECTIONS[int(rng.integers(4))] for _ in cells]
    for k, (x, y) in enumerate(cells):
        features = [d for d in Direction.ALL_DIRECTIONS if env.mdp.get_terrain_type_at_pos((x + d[0], y + d[1])) in "PSX"]
        if features and rng.random() < 0.5:
            facing[k] = features[int(rng.integers(len(features)))]
    players = [PlayerState(c, d, thing(c)) for c, d in zip(cells, facing)]
    objects = {}
    for pot in env.pots:
        if rng.random() < 0.7 and (inside := soup(pot, 15 if rng.random() < 0.2 else None)) is not None:
            objects[pot] = inside
    for counter in env.mdp.get_counter_locations():
        if rng.random() < 0.15 and (on_it := thing(counter)) is not None:
            objects[counter] = on_it
    return OvercookedState(players, objects, all_orders=env.mdp.start_all_orders, timestep=int(rng.integers(400)))


def test_the_fast_kitchen_steps_any_state_as_the_overcooked_package():
    """KitchenDynamics.step against get_state_transition from random states (counters, collisions, soups
    everywhere), random joint actions, three steps from each; neither changes the state it is given, both
    refuse an illegal action, and KitchenDynamics refuses a kitchen it was not written for."""
    import types

    from envs.overcooked_fast import KitchenDynamics

    env = KitchenOrdersEnv()
    kitchen, rng = KitchenDynamics(env.mdp), np.random.default_rng(0)
    seen = dict.fromkeys(("collision", "counter", "plated", "served", "potted", "cooked"), 0)
    for _ in range(1000):
        state = random_kitchen_state(env, rng)
        given = state_dump(state)
        for _ in range(3):
            joint = tuple(Action.ALL_ACTIONS[int(rng.choice(6, p=[0.15, 0.15, 0.15, 0.15, 0.1, 0.3]))] for _ in range(2))
            theirs, _ = env.mdp.get_state_transition(state, joint)
            ours = kitchen.step(state, joint)
            dumped = state_dump(ours)
            assert dumped == state_dump(theirs), (state, joint)
            assert state_dump(state) == given, "the state given was changed"
            targets = [
                (p.position[0] + a[0], p.position[1] + a[1]) if a in Direction.ALL_DIRECTIONS else p.position
                for p, a in zip(state.players, joint)
            ]
            targets = [t if t in env.floor else p.position for t, p in zip(targets, state.players)]
            seen["collision"] += targets[0] == targets[1] or targets == list(state.player_positions)[::-1]
            on_counters = [[p for p in s.objects if p not in env.pots] for s in (state, ours)]
            seen["counter"] += on_counters[0] != on_counters[1]
            held = [[p.held_object.name if p.held_object else None for p in s.players] for s in (state, ours)]
            faces = [env.mdp.get_terrain_type_at_pos(Action.move_in_direction(*p.pos_and_or)) for p in state.players]
            seen["plated"] += ["dish", "soup"] in [[held[0][k], held[1][k]] for k in range(2)]
            seen["served"] += ["soup", None, "S"] in [[held[0][k], held[1][k], faces[k]] for k in range(2)]
            pots = [[len(s.objects[p].ingredients) if p in s.objects else 0 for p in env.pots] for s in (state, ours)]
            seen["potted"] += any(after > before for before, after in zip(*pots))
            seen["cooked"] += any(o.name == "soup" and o._cooking_tick == 1 for o in ours.objects.values())
            state, given = ours, dumped
    assert all(count >= 10 for count in seen.values()), seen
    env.reset(seed=0)
    for step in (kitchen.step, env.mdp.get_state_transition):
        with pytest.raises(ValueError, match="Illegal action"):
            step(env.state, ("jump", Action.STAY))
    for players, old_dynamics in ((3, True), (2, False)):
        mdp = types.SimpleNamespace(num_players=players, old_dynamics=old_dynamics)
        with pytest.raises(ValueError, match="two-player kitchens with old_dynamics"):
            KitchenDynamics(mdp)


def test_telling_the_waiter_which_pot_is_worth_far_more_than_its_error():
    # a smaller version of python -m envs.overcooked_scripted: 2 tuning and 3 evaluation seeds
    r = value_of_speaking(range(2), range(500, 503))
    assert r["speaking"] - 3 * r["speaking_se"] >= 60, r
    assert r["fixed_said"] != "both" and r["adaptive"] >= r["fixed"] > r["silent"] > r["waiter_alone"] > 0, r
    silent = value_of_information(PLANS[:1], range(1), range(500, 503))  # the silent cook is the informed cook
    assert r["silent"] == pytest.approx(silent["informed"])


def test_the_cooks_words_reach_the_waiter_through_the_wrapper():
    source = MessageSource(SPEECH_DOMAIN, {"top": ["mine is the top"], "bottom": ["low one"], "both": ["both"]}, "mine")
    env = CookSpeech(KitchenOrdersEnv(), source, None, speak_every=3)
    assert env.action_space == gym.spaces.MultiDiscrete([6, 3])
    env.reset(seed=0)
    plans = []
    for t in range(6):  # says top, then bottom from step 1: heard at steps 0 and 3 only
        _, _, _, _, info = env.step(np.array([4, 0 if t == 0 else 1]))
        plans.append(info["waiter_plan"])
    assert plans == ["top"] * 3 + ["bottom"] * 3
    assert info["cook_message"] == "low one" and info["cook_intent"] == "bottom"
    assert info["said_top"] == info["said_bottom"] == 0.5 and info["understood"] == 1.0
    with pytest.raises(ValueError, match="overcooked_cook"):
        CookSpeech(KitchenOrdersEnv(), MessageSource.from_corpus("overcooked", "test"), None)


def test_the_waiter_acts_on_what_it_understands_not_on_what_was_meant():
    source = MessageSource(SPEECH_DOMAIN, {"top": ["mine is the top"], "bottom": ["low one"], "both": ["both"]}, "mine")

    class Misreads:  # takes "top" for "bottom"
        def understand(self, text):
            return {"mine is the top": "bottom", "low one": "bottom", "both": "both"}[text]

    env = CookSpeech(KitchenOrdersEnv(), source, Misreads(), speak_every=1)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([4, 0]))  # says top
    assert (info["cook_intent"], info["waiter_plan"], info["understood"]) == ("top", "bottom", 0.0)
    _, _, _, _, info = env.step(np.array([4, 1]))  # says bottom, understood
    assert (info["waiter_plan"], info["understood"]) == ("bottom", 0.5)


def test_the_waiter_understands_the_cooks_unseen_wording():
    # the shipped encoder of the cook's corpus, read as the waiter reads it: the nearest intent centroid
    from envs.encoder import MessageEncoder

    test = MessageSource.from_corpus(SPEECH_DOMAIN, "test")
    mine = {"top": ["I've got the top pot"], "bottom": ["the bottom pot is mine"], "both": ["just serve, I do both pots"]}
    mine = MessageSource(SPEECH_DOMAIN, mine, "mine")
    reading = WaiterReading(MessageEncoder(COOK_VAE), [test, mine])
    metrics = json.loads(COOK_VAE.with_name("overcooked_cook_metrics.json").read_text())
    assert reading.accuracy(test) == pytest.approx(metrics["held_out_intent_accuracy_centroid"], abs=1e-9)
    assert reading.accuracy(test) >= 0.90 and reading.accuracy(mine) == 1.0


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("ppo_overcooked")
    argv = ("--total-timesteps", "1024", "--num-envs", "2", "--num-steps", "256", "--eval-episodes", "3")
    speaks = ("--speak-every", "2", "--waiter-encoder", COOK_VAE)  # two-way: the cook speaks too
    proc = run_script(REPO / "ppo_comm_overcooked.py", *argv, "--vae-checkpoint", PLAIN_VAE, *speaks, cwd=root)
    return root, proc


def test_ppo_smoke_run_trains_saves_and_evaluates(smoke_run):
    root, proc = smoke_run
    run = find_run(root, "KitchenOrders-v0__ppo_comm_overcooked", "comm")
    assert "SPS" in proc.stdout and "eval on corpus:test" in proc.stdout
    saved = torch.load(run / "agent.pt", weights_only=True)
    assert saved["domain"] == "overcooked" and saved["obs_dim"] == 29 + 8 and saved["n_actions"] == [6, 3]
    result = json.loads((run / "eval.json").read_text())
    assert [e["intent"] for e in result["episodes"]] == list(ORDERS)
    assert {"return", "soups", "right_soups", "wrong_soups", "message", "understood"} <= set(result["episodes"][0])
    said = [sum(e[f"said_{i}"] for i in COOK_INTENTS) for e in result["episodes"]]
    assert said == pytest.approx([1.0] * 3) and result["cook_eval_messages"] == "corpus:test"


def test_eval_only_with_my_messages_and_video(smoke_run, tmp_path):
    root, _ = smoke_run
    run = find_run(root, "KitchenOrders-v0__ppo_comm_overcooked", "comm")
    mine = tmp_path / "mine.json"
    mine.write_text(json.dumps({"onion": ["onions, three"], "tomato": ["all red"], "mixed": ["a bit of both"]}))
    argv = ("--eval-only", "--checkpoint", run / "agent.pt", "--eval-messages", mine, "--eval-episodes", "1")
    run_script(REPO / "ppo_comm_overcooked.py", *argv, "--capture-video", cwd=root)
    out = root / "runs" / "evals" / f"{run.name}__mine.json"
    assert [e["message"] for e in json.loads(out.read_text())["episodes"]] == ["onions, three"]  # the first order
    assert out.with_suffix(".gif").read_bytes()[:6] == b"GIF89a"
    # the cook saying its train phrasings is another evaluation, written beside that one, not over it
    before = out.read_bytes()
    run_script(REPO / "ppo_comm_overcooked.py", *argv, "--cook-eval-messages", "train", cwd=root)
    other = out.with_name(f"{run.name}__mine__cook-train.json")
    assert json.loads(other.read_text())["cook_eval_messages"] == "corpus:train" and out.read_bytes() == before


def test_bad_speech_input_stops_with_one_line(smoke_run, tmp_path):
    from conftest import assert_one_line_error

    root, _ = smoke_run
    proc = run_script(REPO / "ppo_comm_overcooked.py", "--speak-every", "-1", cwd=tmp_path, check=False)
    assert_one_line_error(proc, "--speak-every -1", ">= 0")
    mine = tmp_path / "mine.json"
    mine.write_text(json.dumps({"top": ["mine is the top one"]}))
    run = find_run(root, "KitchenOrders-v0__ppo_comm_overcooked", "comm")
    argv = ("--eval-only", "--checkpoint", run / "agent.pt", "--cook-eval-messages", mine)
    proc = run_script(REPO / "ppo_comm_overcooked.py", *argv, cwd=tmp_path, check=False)
    assert_one_line_error(proc, "mine.json", "no phrasings for bottom, both")


def test_a_two_way_run_resumes_with_its_voice(smoke_run):
    root, _ = smoke_run
    run = find_run(root, "KitchenOrders-v0__ppo_comm_overcooked", "comm")
    argv = ("--resume", run / "agent.pt", "--total-timesteps", "1536", "--eval-episodes", "0")
    proc = run_script(REPO / "ppo_comm_overcooked.py", *argv, cwd=root)
    assert "resuming" in proc.stdout and (run / "eval_step1024.json").exists()
    resumed = torch.load(run / "agent.pt", weights_only=True)
    assert resumed["iteration"] == 3 and resumed["n_actions"] == [6, 3] and resumed["args"]["speak_every"] == 2


def test_a_lander_agent_is_refused_with_one_line(tmp_path):
    from conftest import assert_one_line_error, make_agent

    lander = tmp_path / "lander.pt"
    make_agent("lander", "none", 1, lander)
    proc = run_script(
        REPO / "ppo_comm_overcooked.py", "--eval-only", "--checkpoint", lander, cwd=tmp_path, check=False, subprocess_=True
    )  # the real command line
    assert_one_line_error(proc, "takes a overcooked agent", "python ppo_comm_lander.py --eval-only --checkpoint")
