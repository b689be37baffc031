"""Scripted walkers in the room of three doors, and what the partner's message is worth to them.

A scripted walker heads for one door on the shortest path (``walk_to``): one that knows the exit walks to it; a
blind one must pick the same door whatever the exit, or wait. The informed walker's lead over the best blind one is
the value of the message before any learning (``python -m envs.doors_scripted``; ``table1.py`` shows
``results/scripted_doors.json`` beside the agents).
"""

from __future__ import annotations

import numpy as np

from envs.doors import DOORS, DOWN, LEFT, RIGHT, UP, ThreeDoorsEnv


def walk_to(env: ThreeDoorsEnv, door: str | None):
    """A scripted policy: along the row to the door's column, then up through it; ``None`` waits (walks into the
    bottom wall) until the episode is truncated."""

    def policy():
        if door is None:
            return DOWN
        column = env.door_columns[door]
        return RIGHT if env.x < column else LEFT if env.x > column else UP

    return policy


def scripted_returns(episodes: int = 300) -> dict:
    """Return, exits found and locked doors tried of fixed strategies, on the doors in turn with seeds
    0..episodes-1: what the message is worth before any learning (``python -m envs.doors_scripted``)."""
    env = ThreeDoorsEnv()
    max_steps = 20  # the registration's episode cap
    strategies = {
        "the exit (knows the door)": lambda door: door,
        "always the left door": lambda door: "left",
        "always the middle door": lambda door: "middle",
        "always the right door": lambda door: "right",
        "wait": lambda door: None,
    }
    table = {}
    for name, target in strategies.items():
        returns, exits, locked = [], [], []
        for k in range(episodes):
            door = DOORS[k % len(DOORS)]
            env.reset(seed=k, options={"door": door})
            policy = walk_to(env, target(door))
            total, done = 0.0, False
            while not done:
                _, reward, terminated, _, info = env.step(policy())
                total, done = total + reward, terminated or info["steps"] >= max_steps
            returns.append(total)
            exits.append(info["found_exit"])
            locked.append(info["locked_door"])
        table[name] = {
            "mean_return": float(np.mean(returns)),
            "se_return": float(np.std(returns, ddof=1) / np.sqrt(episodes)),
            "found_exit": float(np.mean(exits)),
            "locked_door": float(np.mean(locked)),
        }
    return table


INFORMED_STRATEGY = "the exit (knows the door)"  # the best use of the message
BLIND_STRATEGIES = ("always the left door", "always the middle door", "always the right door", "wait")


def main(episodes: int = 300, out: str = "") -> None:
    """Print the return, exits found and locked doors tried of fixed strategies (under a second).

    Args:
        episodes: episodes per strategy, the doors in turn, seeds 0..episodes-1
        out: also write them, with the commit, to this JSON file (table1.py shows results/scripted_doors.json
            beside the agents)
    """
    table = scripted_returns(episodes)
    for name, row in table.items():
        print(
            f"{name:28s} return {row['mean_return']:6.2f} +- {row['se_return']:.2f}  found the exit "
            f"{row['found_exit']:.2f}  tried a locked door {row['locked_door']:.2f}"
        )
    if out:
        from envs.files import git_commit, write_json_atomic

        best_blind = max(BLIND_STRATEGIES, key=lambda name: table[name]["mean_return"])
        write_json_atomic(
            out,
            {
                "command": f"python -m envs.doors_scripted --episodes {episodes} --out {out}",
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

    tyro.cli(main, prog="python -m envs.doors_scripted")  # not the file path: it is run as a module
