"""Where and how fast the rlzoo lander agents of the per-step design (8 per step in the zone; since moved to
data/agents/legacy/lander_zone_penalty8/rlzoo/) come down: per condition and true zone, the steps spent at
the zones' altitudes (0.3 <= y <= 1.0) and the mean x there, over the Table 1 evaluation episodes (greedy, test
wording, seeds 100000+k, zone k mod 4). Written to answer "does the agent fly around the zone?" (issue 13).

    python results/lander_rlzoo/descent.py > results/lander_rlzoo/descent.md
"""

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from envs import experiments  # noqa: E402
from envs.comm import MessageSource  # noqa: E402

ZONES = ("left", "right", "center", "none")


def descent(path, episodes=100):
    script, args, agent = experiments.load_agent("lander", path)
    encoder = script.load_message_encoder(args)
    source = MessageSource.resolve("test", "lander")
    env = script.make_env(
        args.env_id,
        comm_mode=args.comm_mode,
        source=source,
        encoder=encoder,
        message_every=args.message_every,
        message_dim=args.message_dim,
        env_kwargs=script.env_kwargs(args),
    )()
    steps, xs = {z: [] for z in ZONES}, {z: [] for z in ZONES}
    for k in range(episodes):
        zone = ZONES[k % 4]
        obs, _ = env.reset(seed=args.eval_seed + k, options={"zone": zone})
        band, done = [], False
        while not done:
            with torch.no_grad():
                action = int(agent.actor(agent.obs_norm(torch.as_tensor(obs, dtype=torch.float32)[None])).argmax(1))
            obs, _, terminated, truncated, _ = env.step(action)
            if 0.3 <= obs[1] <= 1.0:
                band.append(obs[0])
            done = terminated or truncated
        steps[zone].append(len(band))
        xs[zone].extend(band)
    return steps, xs


if __name__ == "__main__":
    torch.set_num_threads(1)
    from envs.files import git_commit

    print(f"# Descent of the rlzoo lander agents (`python results/lander_rlzoo/descent.py`, commit {git_commit()})\n")
    print("Per true zone: steps at the zones' altitudes (0.3 <= y <= 1.0) per episode, and the mean x there.\n")
    print("| condition | seeds | " + " | ".join(f"{z}: steps at zone altitudes, mean x" for z in ZONES) + " |")
    print("|---|---|" + "---|" * len(ZONES))
    for condition in ("none", "comm_plain", "comm", "oracle"):
        paths = sorted(Path("data/agents/legacy/lander_zone_penalty8/rlzoo").glob(f"{condition}_seed*.pt"))
        pooled_steps, pooled_x = {z: [] for z in ZONES}, {z: [] for z in ZONES}
        for path in paths:
            steps, xs = descent(path)
            for z in ZONES:
                pooled_steps[z] += steps[z]
                pooled_x[z] += xs[z]
        cells = [f"{np.mean(pooled_steps[z]):.1f}, {np.mean(pooled_x[z]):+.2f}" for z in ZONES]
        print(f"| `{condition}` | {len(paths)} | " + " | ".join(cells) + " |")
