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
