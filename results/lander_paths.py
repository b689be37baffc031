"""Where the shipped lander agents fly: their flight paths per true zone, told the zone, told a wrong one, and
with no message, drawn over the zones; and, per condition and zone, the share of episodes that enter the zone
and the mean x at the zones' altitudes. The episodes are Table 1's (greedy, unseen wording, episode k with
seed eval_seed + k and zone k mod 4; the wrong message as table1.py's WrongIntentPartner names it), so the
entry rates are the ones of `python table1.py`'s by-zone table.

    python results/lander_paths.py                       # rlzoo agents -> results/lander_paths.{png,md}
    python results/lander_paths.py --preset paper --out results/lander_paths_paper
"""

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import gymnasium as gym
import numpy as np
import torch
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from envs import experiments  # noqa: E402
from envs.comm import MessageSource  # noqa: E402
from envs.evaluation import evaluate_policy  # noqa: E402
from envs.files import git_commit  # noqa: E402
from envs.lander import ZONES  # noqa: E402
from envs.messages import INTENTS  # noqa: E402
from envs.partners import WrongIntentPartner, derangement  # noqa: E402

ZONE_ALTITUDES = (0.30, 1.00)  # every zone spans these y (envs/lander.py)
Setting = Literal["none", "comm", "comm_wrong", "oracle"]
SETTINGS = {  # setting -> (condition, wrong message?, colour, label)
    "none": ("none", False, "tab:gray", "w/o comm (`none`)"),
    "comm": ("comm", False, "tab:blue", "`comm`, told the zone"),
    "comm_wrong": ("comm", True, "tab:red", "`comm`, told the next zone"),  # table1's wrong message
    "oracle": ("oracle", False, "tab:green", "oracle, told the zone"),
}


@dataclass
class Args:
    agents_dir: str = "data/agents"
    """the shipped agents (table1.py's layout)"""
    preset: experiments.Preset = "rlzoo"
    """the agents of which training preset (rlzoo: data/agents/lander/rlzoo/, paper: data/agents/lander/)"""
    episodes: int = 100
    """episodes per agent and setting (Table 1: 100)"""
    drawn: int = 8
    """paths drawn per agent, zone and setting (all episodes are counted in the table)"""
    settings: tuple[Setting, ...] = tuple(SETTINGS)
    """which settings to draw and count (comm_wrong: comm agents told the next zone, as Table 1's wrong message)"""
    out: str = "results/lander_paths"
    """writes <out>.png and <out>.md"""


class RecordPath(gym.Wrapper):
    """Keeps the lander's (x, y) at every step of the current episode (the first two observation entries)."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.path = [obs[:2].copy()]
        return obs, info

    def step(self, action):
        obs, *rest = self.env.step(action)
        self.path.append(obs[:2].copy())
        return obs, *rest


def flights(path, episodes, wrong):
    """[(zone, the (x, y) path, entered the zone)] of one agent's Table 1 episodes."""
    script, args, agent = experiments.load_agent("lander", path)
    env = RecordPath(
        script.make_env(
            args.env_id,
            comm_mode=args.comm_mode,
            source=MessageSource.resolve("test", "lander"),
            encoder=experiments.message_encoder(script, args),
            message_every=args.message_every,
            message_dim=args.message_dim,
            env_kwargs=script.env_kwargs(args),
            partner=WrongIntentPartner() if wrong else None,
        )()
    )
    paths = []

    def facts(info):
        paths.append(np.array(env.path))
        return script.episode_facts(info)

    with torch.no_grad():
        recorded, _ = evaluate_policy(env, agent, list(INTENTS["lander"]), episodes, args.eval_seed, "zone", facts)
    return [(e["intent"], p, bool(e.get("entered_zone", False))) for e, p in zip(recorded, paths)]


def main(args):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    torch.set_num_threads(1)
    folder = experiments.agents_path(args, "lander", args.preset)
    zones = INTENTS["lander"]
    agents = {name: sorted(folder.glob(f"{SETTINGS[name][0]}_seed*.pt")) for name in args.settings}
    for name in [name for name in agents if not agents[name]]:
        print(f"{SETTINGS[name][3]}: no agents in {folder}, left out")
        del agents[name]
    if not agents:
        raise SystemExit(f"error: {folder}: no agents of {sorted({SETTINGS[n][0] for n in args.settings})}")
    fig, grid = plt.subplots(len(agents), len(zones), figsize=(3.6 * len(zones), 3.2 * len(agents)), sharex=True, sharey=True)
    grid = np.atleast_2d(grid)
    rows = []
    for axes, name in zip(grid, agents):
        condition, wrong, colour, label = SETTINGS[name]
        entered, mean_x = {z: [] for z in zones}, {z: [] for z in zones}
        for path in agents[name]:
            drawn = {z: 0 for z in zones}
            for zone, xy, in_zone in flights(path, args.episodes, wrong):
                entered[zone].append(in_zone)
                band = xy[(xy[:, 1] >= ZONE_ALTITUDES[0]) & (xy[:, 1] <= ZONE_ALTITUDES[1])]
                if len(band):
                    mean_x[zone].append(band[:, 0].mean())
                if drawn[zone] < args.drawn:
                    ax = axes[zones.index(zone)]
                    ax.plot(xy[:, 0], xy[:, 1], color=colour, alpha=0.5, lw=0.8)
                    if in_zone:  # the episode ended there
                        ax.plot(*xy[-1], "x", color="black", ms=4)
                    drawn[zone] += 1
        rows.append((label, len(agents[name]), entered, mean_x))
        print(f"{label}: {len(agents[name])} agents")
    wrong_of = derangement(zones)
    for axes, name in zip(grid, agents):
        axes[0].set_ylabel(f"{SETTINGS[name][3].replace('`', '')}\ny (above the pad)")
        for ax, zone in zip(axes, zones):
            if zone in ZONES:
                x0, x1, y0, y1 = ZONES[zone]
                ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, color="tab:orange", alpha=0.25, lw=0))
            ax.plot([-0.2, 0.2], [0, 0], color="gold", lw=4)  # the pad
            ax.set(xlim=(-1.05, 1.05), ylim=(-0.1, 1.6))
    for ax, zone in zip(grid[0], zones):
        ax.set_title(f"zone: {zone} (the next: {wrong_of[zone]})")
    for ax in grid[-1]:
        ax.set_xlabel("x")
    fig.suptitle(
        f"Lander flight paths, {experiments.PRESETS[args.preset]['title']}: zone shaded, x where an episode ended in it"
    )
    fig.tight_layout()
    out = Path(args.out)
    fig.savefig(out.with_suffix(".png"), dpi=110)
    lines = [
        f"# Where the lander agents fly ({experiments.PRESETS[args.preset]['title']})",
        "",
        f"`python {' '.join(sys.argv)}` at commit {git_commit()[:12]}; agents in `{folder}`; {args.episodes} "
        "greedy episodes per agent and setting on unseen wording (Table 1's). Per true zone: the share of "
        f"episodes that enter it, and the mean x while at the zones' altitudes ({ZONE_ALTITUDES[0]} <= y <= "
        f"{ZONE_ALTITUDES[1]}; the pad is at x = 0), with its spread over the episodes (sd; all agents pooled): "
        "a lander that holds a side has a small one. The paths: "
        f"[{out.with_suffix('.png').name}]"
        f"({out.with_suffix('.png').name}).",
        "",
        "| setting | agents | " + " | ".join(f"{z}: entered, mean x (sd)" for z in zones) + " |",
        "|---|---|" + "---|" * len(zones),
    ]
    for name, n, entered, mean_x in rows:
        cells = [
            (f"{np.mean(entered[z]):.2f}, " if z in ZONES else "-, ")
            + (f"{np.mean(mean_x[z]):+.2f} ({np.std(mean_x[z]):.2f})" if mean_x[z] else "-")
            for z in zones
        ]
        lines.append(f"| {name} | {n} | " + " | ".join(cells) + " |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main(tyro.cli(Args))
