"""Evaluation helpers: the PPO scripts' evaluation of an agent (``evaluate_policy``, ``summarise``,
``write_eval``, ``save_gif``: handed the env and the agent, they import nothing from the scripts) and the
statistics the tables compute over seeds (``pool_seeds``, ``returns_by_intent``, ``compare``,
``compare_with_baseline``)."""

from __future__ import annotations

import io
import json
import math
import shutil
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from envs.files import atomic_path, disk_space_checked, write_json_atomic

ACTIONS = ("greedy", "sampled")  # how evaluate_policy picks an action from the actor's logits


@torch.no_grad()
def evaluate_policy(
    env,
    agent,
    intents,
    n_episodes: int,
    seed: int,
    intent_option: str,
    episode_facts=None,
    device="cpu",
    record_first: bool = False,
    actions: Literal["greedy", "sampled"] = "greedy",
):
    """Run ``n_episodes`` episodes, balanced over ``intents`` (episode k has intent k mod n and seed
    ``seed + k``), on one (Comm-wrapped) env. ``actions``: ``greedy`` takes the actor's argmax (on the observation as
    the agent's ``obs_norm`` normalises it, as in training); ``sampled``
    draws from its softmax (as CleanRL's ``ppo_eval.py``) with a ``torch.Generator`` seeded with the
    episode's seed, so an agent's episode k is the same whatever else is evaluated before it or how many
    episodes there are. An agent with several action heads (``agent.nvec``: the actor's logits split per head,
    as the Overcooked cook that speaks) gets one choice per head. ``episode_facts(final_info) -> dict`` adds
    what else an episode is judged by (zone entered, crashed, ...). Returns one dict per episode and, if asked,
    the first episode's frames with the message the agent heard at each (and what it said, if it speaks)."""
    if actions not in ACTIONS:
        raise ValueError(f"actions must be one of {ACTIONS}, got {actions!r}")
    episodes, frames = [], []
    heads = getattr(agent, "nvec", None)  # an agent with several action heads: one choice per head
    for k in range(n_episodes):
        intent = intents[k % len(intents)]
        obs, info = env.reset(seed=seed + k, options={intent_option: intent})
        generator = torch.Generator(device=device).manual_seed(seed + k) if actions == "sampled" else None
        total, length, done = 0.0, 0, False
        while not done:
            if record_first and k == 0:
                said = f"\ncook: {info['cook_message']}" if info.get("cook_message") else ""
                frames.append((env.render(), info.get("message", "") + said))
            x = torch.as_tensor(obs, dtype=torch.float32, device=device)[None]
            logits = agent.actor(agent.obs_norm(x))  # as in training: normalised with its statistics (--norm-obs)
            chosen = []
            for part in torch.split(logits, heads, dim=1) if heads else (logits,):
                if generator is None:
                    chosen.append(int(part.argmax(1).item()))
                else:
                    chosen.append(int(torch.multinomial(torch.softmax(part, dim=1), 1, generator=generator).item()))
            obs, reward, terminated, truncated, info = env.step(np.array(chosen) if heads else chosen[0])
            total += float(reward)
            length += 1
            done = terminated or truncated
        episode = {
            "episode": k,
            "seed": seed + k,
            "intent": intent,
            "return": total,
            "length": length,
            "message": info.get("message", ""),
        }
        if episode_facts is not None:
            episode.update({key: _plain(value) for key, value in episode_facts(info).items()})
        episodes.append(episode)
    return episodes, frames


def _plain(value):
    return value.item() if isinstance(value, np.generic) else value


def info_at(infos: dict, i: int) -> dict:
    """The ``i``-th environment's entries of a vector env's info dict (nested dicts too; masks dropped)."""
    return {
        key: info_at(value, i) if isinstance(value, dict) else value[i]
        for key, value in infos.items()
        if not key.startswith("_")
    }


def summarise(episodes, flags=()) -> dict:
    """One run's evaluation, as its ``eval.json`` keeps it: ``pool_seeds`` of its episodes, overall and per
    intent, under the keys of that file (``n``, ``mean_return``, ``se_return``, ``mean_<flag>``)."""

    def stats(rows):
        pooled, _ = pool_seeds([rows], flags)
        return {
            "n": pooled["episodes"],
            "mean_return": pooled["mean"],
            "se_return": pooled["se"],
            **{f"mean_{flag}": pooled[flag] for flag in flags},
        }

    summary = stats(episodes)
    summary["per_intent"] = {
        i: stats([r for r in episodes if r["intent"] == i]) for i in dict.fromkeys(r["intent"] for r in episodes)
    }
    return summary


def pool_seeds(episodes_per_seed, facts=(), fact_intents=None) -> tuple[dict, np.ndarray]:
    """The episodes of several seeds of one condition, pooled: the number of seeds and episodes, mean and
    standard error of the return over all episodes, each seed's mean and the mean of each fact, over all
    episodes or, for a fact in ``fact_intents`` ({fact: intents}), over the episodes of those intents (a lander
    zone can be entered only where there is one). Returns (that summary, the pooled returns for ``compare``)."""
    returns = np.array([e["return"] for episodes in episodes_per_seed for e in episodes], dtype=np.float64)
    pooled = {
        "seeds": len(episodes_per_seed),
        "episodes": len(returns),
        "mean": float(returns.mean()),
        "se": float(returns.std(ddof=1) / math.sqrt(len(returns))) if len(returns) > 1 else float("nan"),
        "seed_means": [float(np.mean([e["return"] for e in episodes])) for episodes in episodes_per_seed],
    }
    for fact in facts:
        intents = (fact_intents or {}).get(fact)
        values = [
            float(e[fact]) for episodes in episodes_per_seed for e in episodes if intents is None or e["intent"] in intents
        ]
        pooled[fact] = float(np.mean(values))
    return pooled, returns


def returns_by_intent(episodes_per_seed) -> dict[str, list[np.ndarray]]:
    """``{intent: [the returns of that intent's episodes, one array per seed]}``: the layout of
    ``envs.rl_statistics``, where intents are the strata (rliable's tasks) and seeds the runs."""
    intents = dict.fromkeys(e["intent"] for episodes in episodes_per_seed for e in episodes)
    return {
        intent: [
            np.array([e["return"] for e in episodes if e["intent"] == intent], dtype=np.float64)
            for episodes in episodes_per_seed
        ]
        for intent in intents
    }


def compare(a, b) -> dict:
    """``a`` against ``b`` (e.g. returns with and without communication): Welch's t-test (scipy) and
    Cohen's d with the pooled standard deviation, ``(mean(a) - mean(b)) / s_pooled``."""
    from scipy import stats

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    test = stats.ttest_ind(a, b, equal_var=False)
    pooled = math.sqrt(((len(a) - 1) * a.var(ddof=1) + (len(b) - 1) * b.var(ddof=1)) / (len(a) + len(b) - 2))
    return {
        "n_a": len(a),
        "n_b": len(b),
        "mean_difference": float(a.mean() - b.mean()),
        "welch_t": float(test.statistic),
        "welch_df": float(test.df),
        "p_value": float(test.pvalue),
        "cohens_d": float((a.mean() - b.mean()) / pooled) if pooled > 0 else float("nan"),
    }


def compare_with_baseline(rows: dict, returns: dict, baseline: str = "none", conditions=None, key: str = "") -> None:
    """Give every other condition's row (of ``conditions``, if given) ``compare`` of its pooled returns with the
    baseline's, as ``rows[condition][key]`` (default ``vs_<baseline>``); nothing if the baseline is absent.
    ``rows`` and ``returns`` are ``{condition: ...}`` as ``pool_seeds`` gives them."""
    if baseline not in returns:
        return
    for condition in rows:
        if condition != baseline and (conditions is None or condition in conditions):
            rows[condition][key or f"vs_{baseline}"] = compare(returns[condition], returns[baseline])


def write_eval(path, episodes, summary, meta: dict) -> None:
    """The evaluation JSON, written atomically; a full disk is an ``InputError`` naming the file (nothing half
    written: an earlier evaluation there stays as it was)."""
    record = {**meta, "summary": summary, "episodes": episodes}
    with disk_space_checked(path, lambda: len(json.dumps(record, indent=1, ensure_ascii=False)), then=evaluate_again(meta)):
        write_json_atomic(path, record)


def evaluate_again(meta: dict) -> str:
    checkpoint = meta.get("checkpoint")
    again = f": --eval-only --checkpoint {checkpoint} evaluates it again" if checkpoint else ""
    return f"free some space; the agent is saved{again}"


def evaluated_step(path) -> int | None:
    """The env step of the agent a run's eval.json evaluated (its Args: num_iterations x batch_size, the step a
    run ends at), or None where there is no such file or record."""
    try:
        run_args = json.loads(Path(path).read_text())["args"]
        return int(run_args["num_iterations"]) * int(run_args["batch_size"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def keep_earlier_eval(path, step: int) -> Path | None:
    """Copy ``path`` (a run's eval.json) to eval_step<N>.json beside it if it evaluated an earlier step N than
    ``step``; returns the copy. The original is not touched: the new evaluation replaces it in one rename."""
    earlier = evaluated_step(path)
    if earlier is None or earlier >= step:
        return None
    kept = Path(path).with_name(f"eval_step{earlier}.json")
    with atomic_path(kept) as tmp:
        shutil.copyfile(path, tmp)
    return kept


def save_gif(frames, path, fps: int = 25, caption_prefix: str = "partner: ") -> None:
    """Frames ``[(rgb array, message)]`` -> an animated GIF with the message written under each frame (a message
    with a newline on two lines: the partner's, then the agent's own)."""
    from PIL import Image, ImageDraw

    images = []
    lines = max((len(message.split("\n")) for _, message in frames), default=1)  # a second: the agent's own
    for frame, message in frames[::2]:  # every second frame keeps files small at 25 fps
        image = Image.fromarray(frame)
        canvas = Image.new("RGB", (image.width, image.height + 16 + 12 * lines), (0, 0, 0))
        canvas.paste(image, (0, 0))
        for row, text in enumerate((caption_prefix + message).split("\n")):
            ImageDraw.Draw(canvas).text((6, image.height + 8 + 12 * row), text[:95], fill=(255, 255, 255))
        images.append(canvas)
    if not images:
        raise ValueError("no frames to write")

    def write(target):
        images[0].save(target, format="GIF", save_all=True, append_images=images[1:], duration=int(2000 / fps), loop=0)

    def size() -> int:  # asked only on a full disk
        buffer = io.BytesIO()
        write(buffer)
        return buffer.tell()

    with disk_space_checked(path, size, then="free some space; the evaluation JSON beside it is written"):
        with atomic_path(path) as tmp:
            write(tmp)
