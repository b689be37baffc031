"""The danger-zone Lunar Lander, the partner and CommWrapper, GAE, and ppo_comm_lander.py end to end."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import REPO, assert_one_line_error, find_run, observation_size, run_script

import envs  # noqa: F401
from envs import experiments
from envs.comm import CommWrapper, MessageSource
from envs.lander import ZONE_CONFIGS, ZONES, DangerZoneLander, in_zone

PLAIN_VAE = REPO / "data" / "vae" / "lander_plain.pt"


def test_registered_with_600_step_cap():
    env = gym.make("DangerZoneLander-v0")
    assert env.spec.max_episode_steps == 600
    assert env.observation_space.shape == (8,) and env.action_space.n == 4


def test_zone_geometry():
    assert in_zone("left", -0.5, 0.6) and not in_zone("left", 0.3, 0.6) and not in_zone("left", -0.5, 0.2)
    assert in_zone("right", 0.5, 0.6) and not in_zone("right", -0.3, 0.6)
    assert in_zone("center", 0.0, 0.6) and not in_zone("center", 0.5, 0.6) and not in_zone("center", -0.5, 0.6)
    assert not any(in_zone("none", x, y) for x in np.linspace(-1, 1, 9) for y in np.linspace(0, 1.4, 9))
    # a straight descent (x = 0) crosses every zone; each zone can be passed on some side; no x avoids all
    assert all(in_zone(z, 0.0, 0.6) for z in ZONES)
    for x in np.linspace(-0.95, 0.95, 39):
        assert any(in_zone(z, x, 0.6) for z in ZONES), f"x={x} avoids every zone"


def test_options_sampling_and_info():
    env = DangerZoneLander()
    seen = {env.reset(seed=s)[1]["zone"] for s in range(40)}
    assert seen == set(ZONE_CONFIGS)
    assert env.reset(seed=0)[1]["zone"] == env.reset(seed=0)[1]["zone"], "zone is seeded"
    obs, info = env.reset(seed=1, options={"zone": "center"})
    assert info["zone"] == "center" and info["steps_in_zone"] == 0 and not info["landed"]
    with pytest.raises(ValueError, match="unknown zone"):
        env.reset(options={"zone": "up"})
    with pytest.raises(ValueError, match="subset"):
        DangerZoneLander(zones=("left", "sideways"))


def test_penalty_per_step_inside_the_zone():
    penalties = {}
    for zone in ("center", "none"):
        env = gym.make("DangerZoneLander-v0", zone_penalty=3.0, zone_ends_episode=False)
        obs, info = env.reset(seed=3, options={"zone": zone})
        total_zone, inside_steps, done = 0.0, 0, False
        while not done:  # do nothing: fall straight down through the middle
            obs, reward, terminated, truncated, info = env.step(0)
            assert reward == pytest.approx(info["rewards"]["lander"] + info["rewards"]["zone"])
            assert info["rewards"]["zone"] == (-3.0 if info["in_zone"] else 0.0)
            total_zone += info["rewards"]["zone"]
            inside_steps += info["in_zone"]
            done = terminated or truncated
        assert info["steps_in_zone"] == inside_steps
        penalties[zone] = total_zone
    assert penalties["center"] < -3.0 * 5 and penalties["none"] == 0.0


def test_entering_the_zone_can_end_the_episode():
    from gymnasium.envs.box2d.lunar_lander import heuristic

    for zone in ("center", "none"):
        env = gym.make("DangerZoneLander-v0")  # the default design: entering ends the episode, -100
        obs, info = env.reset(seed=5, options={"zone": zone})
        steps, done = 0, False
        while not done:  # the heuristic lands straight down the middle: through every zone
            obs, reward, terminated, truncated, info = env.step(heuristic(env.unwrapped, obs))
            steps, done = steps + 1, terminated or truncated
        if zone == "none":
            assert info["landed"] and info["rewards"]["zone"] == 0.0
        else:  # ended by the first step inside, which costs the penalty once; not a landing
            assert terminated and info["in_zone"] and info["steps_in_zone"] == 1 and not info["landed"]
            assert info["rewards"]["zone"] == -100.0 and reward == pytest.approx(info["rewards"]["lander"] - 100.0)
            assert obs[1] >= ZONES["center"][2] and steps < 200


def test_heuristic_lands_and_straight_descent_crosses_zones():
    from gymnasium.envs.box2d.lunar_lander import heuristic

    env = gym.make("DangerZoneLander-v0", zone_ends_episode=False)
    results = {}
    for zone in ZONE_CONFIGS:
        obs, info = env.reset(seed=5, options={"zone": zone})
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(heuristic(env.unwrapped, obs))
            done = terminated or truncated
        results[zone] = info
    assert all(r["landed"] for r in results.values())
    assert results["none"]["steps_in_zone"] == 0
    assert all(results[z]["steps_in_zone"] > 0 for z in ("left", "right", "center"))


def test_render_draws_the_zone():
    env = DangerZoneLander(render_mode="rgb_array")
    env.reset(seed=0, options={"zone": "left"})
    left = env.render()
    env.reset(seed=0, options={"zone": "none"})
    none = env.render()
    assert left.shape == none.shape == (400, 600, 3)
    reddish = lambda f: ((f[..., 0].astype(int) - f[..., 1]) > 60).mean()  # noqa: E731
    assert reddish(left) > 0.05 > reddish(none)
    row = 150  # y ~ 0.6 above the pad
    assert reddish(left[row, :200]) > 0.9 and reddish(left[row, 450:]) < 0.1, "left zone on the left"


def make_wrapped(mode, source, encoder=None, message_every=0):
    return CommWrapper(
        gym.make("DangerZoneLander-v0"), mode, source, encoder=encoder, message_every=message_every, message_dim=2
    )


@pytest.fixture(scope="module")
def test_source():
    return MessageSource.from_corpus("lander", "test")


@pytest.fixture(scope="module")
def plain_encoder(session_encoder):
    return session_encoder(PLAIN_VAE)


def test_message_sources(tmp_path, test_source):
    from envs.messages import load_corpus

    assert test_source.phrasings["left"] == load_corpus("lander")["intents"]["left"]["test"]
    path = tmp_path / "mine.json"
    path.write_text(json.dumps({"left": ["go right"], "right": ["go left"], "center": ["not the middle"], "none": ["free"]}))
    assert MessageSource.resolve(str(path), "lander").phrasings["none"] == ["free"]
    path.write_text(json.dumps({"left": ["go right"]}))
    with pytest.raises(ValueError, match="no phrasings for right, center, none"):
        MessageSource.from_file(path, "lander")
    path.write_text(json.dumps({"left": ["go right"], "right": ["x"], "center": ["y"], "none": [""]}))
    with pytest.raises(ValueError, match="empty"):
        MessageSource.from_file(path, "lander")


def test_comm_wrapper_conditions(test_source, plain_encoder):
    comm = make_wrapped("comm", test_source, plain_encoder, message_every=5)
    obs, info = comm.reset(seed=2, options={"zone": "right"})
    assert obs.shape == (10,) and info["intent"] == "right" and info["message"] in test_source.phrasings["right"]
    np.testing.assert_allclose(obs[8:], plain_encoder.encode_one(info["message"]), atol=1e-6)
    messages = [info["message"]]
    for _ in range(20):
        obs, _, _, _, info = comm.step(0)
        np.testing.assert_allclose(obs[8:], plain_encoder.encode_one(info["message"]), atol=1e-6)
        messages.append(info["message"])
    assert len(set(messages)) > 1 and all(m in test_source.phrasings["right"] for m in messages)
    assert all(messages[k] == messages[k - 1] for k in range(1, 21) if k % 5), "speaks only every 5 steps"

    none = make_wrapped("none", test_source)
    obs, info = none.reset(seed=2, options={"zone": "right"})
    assert obs.shape == (10,) and not obs[8:].any()
    oracle = make_wrapped("oracle", test_source)
    obs, info = oracle.reset(seed=2, options={"zone": "right"})
    np.testing.assert_array_equal(obs[8:], [0, 1, 0, 0])
    assert obs[:8] == pytest.approx(none.reset(seed=2, options={"zone": "right"})[0][:8]), "same env underneath"


def test_comm_latents_are_computed_once(test_source, plain_encoder, monkeypatch):
    env = make_wrapped("comm", test_source, plain_encoder, message_every=1)
    monkeypatch.setattr(plain_encoder, "encode", lambda *a, **k: pytest.fail("SBERT/VAE called per step"))
    env.reset(seed=0)
    for _ in range(30):
        env.step(env.action_space.sample())


def test_wrapper_refuses_bad_configurations(test_source, plain_encoder):
    with pytest.raises(ValueError, match="mode must be"):
        make_wrapped("telepathy", test_source)
    with pytest.raises(ValueError, match="needs a MessageEncoder"):
        make_wrapped("comm", test_source)
    with pytest.raises(ValueError, match="needs message_dim"):
        CommWrapper(gym.make("DangerZoneLander-v0"), "none", test_source)
    with pytest.raises(ValueError, match="message_dim 32"):
        CommWrapper(gym.make("DangerZoneLander-v0"), "comm", test_source, encoder=plain_encoder, message_dim=32)


@pytest.mark.parametrize("mode", ["comm", "none", "oracle"])
def test_env_checkers(mode, test_source, plain_encoder):
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make_wrapped(mode, test_source, plain_encoder if mode == "comm" else None, message_every=3)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)


def test_gae_matches_a_hand_computation():
    from ppo_comm_lander import compute_gae

    gamma, lam = 0.9, 0.8
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.tensor([[0.5], [1.0], [1.5]])
    dones = torch.tensor([[0.0], [0.0], [1.0]])  # obs[2] starts a new episode: no bootstrap from step 1 into 2
    next_value, next_done = torch.tensor([[2.0]]), torch.tensor([0.0])
    advantages, returns = compute_gae(rewards, values, dones, next_value, next_done, gamma, lam)
    d2 = 3.0 + gamma * 2.0 - 1.5
    d1 = 2.0 - 1.0
    d0 = 1.0 + gamma * 1.0 - 0.5
    expected = torch.tensor([[d0 + gamma * lam * d1], [d1], [d2]])
    torch.testing.assert_close(advantages, expected)
    torch.testing.assert_close(returns, expected + values)


def latest_run(root, mode):
    return find_run(root, "DangerZoneLander-v0__ppo_comm_lander", mode)


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("ppo_lander")
    proc = run_script(
        REPO / "ppo_comm_lander.py",
        "--total-timesteps",
        "1024",
        "--num-envs",
        "2",
        "--num-steps",
        "128",
        "--eval-episodes",
        "4",
        "--save-every",
        "2",
        "--vae-checkpoint",
        PLAIN_VAE,
        cwd=root,
    )
    return root, proc


def test_smoke_run_trains_logs_saves_and_evaluates(smoke_run):
    root, proc = smoke_run
    run = latest_run(root, "comm")
    assert "SPS" in proc.stdout and "eval on corpus:test" in proc.stdout
    saved = torch.load(run / "agent.pt", weights_only=True)
    assert saved["iteration"] == 4 and saved["global_step"] == 1024 and saved["obs_dim"] == 10
    assert saved["args"]["comm_mode"] == "comm" and saved["args"]["message_dim"] == 2
    result = json.loads((run / "eval.json").read_text())
    assert result["eval_messages"] == "corpus:test" and len(result["episodes"]) == 4
    assert [e["intent"] for e in result["episodes"]] == ["left", "right", "center", "none"]
    assert {"return", "steps_in_zone", "landed", "entered_zone", "message"} <= set(result["episodes"][0])
    assert result["summary"]["n"] == 4 and "se_return" in result["summary"]

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run)).Reload()
    tags = set(events.Tags()["scalars"])
    assert {"charts/SPS", "losses/value_loss", "charts/episodic_return", "charts/entered_zone"} <= tags


def test_eval_only_with_my_messages_and_video(smoke_run, tmp_path):
    root, _ = smoke_run
    run = latest_run(root, "comm")
    mine = tmp_path / "mine.json"
    mine.write_text(
        json.dumps(
            {
                "left": ["the left is lava"],
                "right": ["the right is lava"],
                "center": ["lava over the pad"],
                "none": ["no lava anywhere"],
            }
        )
    )
    proc = run_script(
        REPO / "ppo_comm_lander.py",
        "--eval-only",
        "--checkpoint",
        run / "agent.pt",
        "--eval-messages",
        mine,
        "--eval-episodes",
        "4",
        "--capture-video",
        cwd=root,
    )
    out = root / "runs" / "evals" / f"{run.name}__mine.json"  # named after the agent (its run) and the messages
    result = json.loads(out.read_text())
    assert result["eval_messages"] == str(mine)
    assert json.loads((run / "eval.json").read_text())["eval_messages"] == "corpus:test", "training eval kept"
    assert {e["message"] for e in result["episodes"]} <= {
        "the left is lava",
        "the right is lava",
        "lava over the pad",
        "no lava anywhere",
    }
    assert out.with_suffix(".gif").read_bytes()[:6] == b"GIF89a" and f"{run.name}__mine.gif" in proc.stdout


def test_none_and_oracle_observations(test_source, smoke_run):
    import ppo_comm_lander

    # none: the message slots are zeros; oracle: a one-hot of the 4 intents (the loop reads obs_dim off the env)
    assert observation_size(ppo_comm_lander, "none", test_source) == 10
    assert observation_size(ppo_comm_lander, "oracle", test_source) == 12
    assert tuple(
        torch.load(latest_run(smoke_run[0], "comm") / "agent.pt", weights_only=True)["args"]["partner_deception"]
    ) == (
        0.0,
        0.0,
    )


def test_an_oracle_run_with_a_population_of_partners_records_it(tmp_path):
    run_script(
        REPO / "ppo_comm_lander.py",
        *("--comm-mode", "oracle", "--total-timesteps", "256", "--num-envs", "2", "--eval-episodes", "2"),
        *("--partner-deception", "0", "0.5"),
        cwd=tmp_path,
    )
    saved = torch.load(latest_run(tmp_path, "oracle") / "agent.pt", weights_only=True)
    assert saved["obs_dim"] == 12 and tuple(saved["args"]["partner_deception"]) == (0.0, 0.5)


def test_a_noisy_training_partner_speaks_noisy_copies_and_is_recorded(tmp_path):
    # --train-noise-copies: the training partner's phrasings with their noisy copies (comm_robust_noisy), in the
    # checkpoint's Args; a negative count is refused with one line before anything is written
    mine = tmp_path / "mine.json"
    mine.write_text(json.dumps({i: [f"the danger is {i}, mind it"] for i in ("left", "right", "center", "none")}))
    common = ["--train-messages", mine, "--eval-messages", mine, "--num-envs", "1", "--num-steps", "128"]
    proc = run_script(
        REPO / "ppo_comm_lander.py", *common, "--train-noise-copies", "2", "--total-timesteps", "128",
        "--eval-episodes", "1", cwd=tmp_path,
    )  # fmt: skip
    assert "training partner: 12 phrasings, " in proc.stdout and "+2noisy" in proc.stdout, proc.stdout
    saved = torch.load(latest_run(tmp_path, "comm") / "agent.pt", weights_only=True)
    assert saved["args"]["train_noise_copies"] == 2
    refused = run_script(REPO / "ppo_comm_lander.py", *common, "--train-noise-copies", "-1", cwd=tmp_path, check=False)
    assert_one_line_error(refused, "--train-noise-copies -1")


def test_summarise_on_known_values():
    from envs.evaluation import summarise

    episodes = [
        {"intent": "left", "return": 1.0, "landed": True},
        {"intent": "left", "return": 3.0, "landed": False},
        {"intent": "none", "return": 8.0, "landed": True},
    ]
    summary = summarise(episodes, ("landed",))
    assert summary["n"] == 3 and summary["mean_return"] == pytest.approx(4.0)
    assert summary["se_return"] == pytest.approx(np.std([1, 3, 8], ddof=1) / np.sqrt(3))
    assert summary["mean_landed"] == pytest.approx(2 / 3)
    assert summary["per_intent"]["left"]["mean_return"] == pytest.approx(2.0)
    assert summary["per_intent"]["left"]["se_return"] == pytest.approx(1.0)
    assert np.isnan(summary["per_intent"]["none"]["se_return"])


def test_compare_on_known_values():
    from envs.evaluation import compare

    # equal variances 2.5, means 4 and 3: Welch t = 1 / sqrt(2.5/5 + 2.5/5) = 1 on 8 df, p = 0.3466 (t table)
    result = compare([2, 3, 4, 5, 6], [1, 2, 3, 4, 5])
    assert result["welch_t"] == pytest.approx(1.0) and result["welch_df"] == pytest.approx(8.0)
    assert result["p_value"] == pytest.approx(0.34659, abs=1e-5)
    assert result["cohens_d"] == pytest.approx(1 / np.sqrt(2.5))
    # unequal sizes and variances: Welch's df from the Welch-Satterthwaite formula
    a, b = np.array([10.0, 12, 14, 16]), np.array([1.0, 2, 3])
    va, vb = a.var(ddof=1) / 4, b.var(ddof=1) / 3
    result = compare(a, b)
    assert result["welch_df"] == pytest.approx((va + vb) ** 2 / (va**2 / 3 + vb**2 / 2))
    assert result["welch_t"] == pytest.approx((13 - 2) / np.sqrt(va + vb))
    pooled = np.sqrt((3 * a.var(ddof=1) + 2 * b.var(ddof=1)) / 5)
    assert result["cohens_d"] == pytest.approx(11 / pooled)


def test_an_agent_of_the_per_step_design_is_evaluated_in_it():
    # shipped before zone_ends_episode existed: its checkpoint lacks the key, and its env must not get the new default
    path = REPO / "data" / "agents" / "legacy" / "lander_zone_penalty8" / "rlzoo" / "comm_seed1.pt"
    assert "zone_ends_episode" not in torch.load(path, weights_only=True)["args"]
    _, args, _ = experiments.load_agent("lander", path)
    assert args.zone_penalty == 8.0 and args.zone_ends_episode is False
    import ppo_comm_lander

    assert ppo_comm_lander.SCRIPT.env_kwargs(args) == {"zone_penalty": 8.0, "zone_ends_episode": False}
