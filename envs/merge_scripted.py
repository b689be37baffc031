"""Scripted drivers for SideMerge, and what the partner's message is worth to them.

A scripted driver picks a lane once and holds it (``drive_to``): one that knows the side the merging vehicle
comes from moves to the opposite lane; a blind one must pick the same lane whatever the side. The informed
driver's lead over the best blind one is the value of the message before any learning
(``python -m envs.merge_scripted``; ``table1.py`` shows ``results/scripted_merge.json`` beside the agents).
"""

from __future__ import annotations

import numpy as np

from envs.merge import MIDDLE_LANE, SIDES, SideMergeEnv


def drive_to(env: SideMergeEnv, lane: int):
    """A scripted policy: change lanes until the ego's target lane is ``lane``, then accelerate."""

    def policy(obs=None):
        current = env.vehicle.target_lane_index[2]
        return 2 if current < lane else 0 if current > lane else 3  # LANE_RIGHT / LANE_LEFT / FASTER

    return policy


def scripted_returns(episodes: int = 300) -> dict:
    """Return and crash rate of fixed strategies, on alternating sides with seeds 0..episodes-1: what the
    message is worth before any learning (``python -m envs.merge_scripted``)."""
    env = SideMergeEnv()
    strategies = {
        "opposite lane (knows the side)": lambda side: 3 if side == "left" else 1,
        "always lane 1": lambda side: 1,
        "always lane 3": lambda side: 3,
        "same-side lane (wrong)": lambda side: 1 if side == "left" else 3,
        "middle lane": lambda side: MIDDLE_LANE,
        "start lane": None,
    }
    table = {}
    for name, target in strategies.items():
        returns, crashes = [], []
        for k in range(episodes):
            side = SIDES[k % len(SIDES)]
            env.reset(seed=k, options={"side": side})
            policy = drive_to(env, target(side) if target else env.ego_lane)
            total, done = 0.0, False
            while not done:
                _, reward, terminated, truncated, info = env.step(policy())
                total, done = total + reward, terminated or truncated or env.time >= 256
            returns.append(total)
            crashes.append(info["crashed"])
        table[name] = {
            "mean_return": float(np.mean(returns)),
            "se_return": float(np.std(returns, ddof=1) / np.sqrt(episodes)),
            "crash_rate": float(np.mean(crashes)),
        }
    return table


INFORMED_STRATEGY = "opposite lane (knows the side)"  # the best use of the message
BLIND_STRATEGIES = ("always lane 1", "always lane 3", "middle lane", "start lane")  # ignore the message


def main(episodes: int = 300, out: str = "") -> None:
    """Print the return and crash rate of fixed strategies (about 15 s on one core).

    Args:
        episodes: episodes per strategy, alternating sides, seeds 0..episodes-1
        out: also write them, with the commit, to this JSON file (table1.py shows results/scripted_merge.json
            beside the agents)
    """
    table = scripted_returns(episodes)
    for name, row in table.items():
        print(f"{name:32s} return {row['mean_return']:6.2f} +- {row['se_return']:.2f}  crashed {row['crash_rate']:.2f}")
    if out:
        from envs.files import git_commit, write_json_atomic

        best_blind = max(BLIND_STRATEGIES, key=lambda name: table[name]["mean_return"])
        write_json_atomic(
            out,
            {
                "command": f"python -m envs.merge_scripted --episodes {episodes} --out {out}",
                "commit": git_commit(),
                "episodes": episodes,
                "strategies": table,
                "informed": INFORMED_STRATEGY,
                "best_blind": best_blind,
            },
        )
        print(f"wrote {out}")


if __name__ == "__main__":
    import tyro

    tyro.cli(main, prog="python -m envs.merge_scripted")  # not the file path: it is run as a module
