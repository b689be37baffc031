"""Scripted cooks for KitchenOrders, and what the waiter's message and the cook's own are worth to them.

A *plan* names the soup the cook makes in each pot (top, bottom; None: a pot it leaves to the waiter): it
fetches the ingredients that pot still lacks, fills it, and while its pots are busy fetches the first ingredient
of the next soup and waits. A blind
cook must keep one plan whatever the order; an informed one (told the order) makes the order's soup in both
pots. Plans are chosen on tuning seeds and scored on other seeds, every order on every seed; the informed
cook's lead is the value of the message before any learning (``python -m envs.overcooked_scripted``). The
informed cook that also tells the waiter which pot it fills, and then fills only that one or either, whichever
scores more (``value_of_speaking``), gives the value of the cook's own message.
"""

from __future__ import annotations

import itertools

import numpy as np
from overcooked.mdp.actions import Action

from envs.overcooked import ACTIONS, COOK_INTENTS, ORDERS, KitchenOrdersEnv, missing_ingredients, path_to

PLANS = tuple(itertools.product(ORDERS, repeat=2))  # (top pot's soup, bottom pot's soup)
TUNE_SEEDS, EVAL_SEEDS = range(20), range(1000, 1100)


def cook_action(env: KitchenOrdersEnv, plan) -> int:
    """The scripted cook's action (an index into ``envs.overcooked.ACTIONS``) for ``plan``."""
    state = env.state
    cook = state.players[0]
    held = cook.get_object().name if cook.has_object() else None
    idle = [not state.has_object(p) or state.get_object(p).is_idle for p in env.pots]
    lacking = [
        missing_ingredients(env.pot_ingredients(p), soup) if free and soup is not None else None
        for p, soup, free in zip(env.pots, plan, idle)
    ]
    if held is not None:  # into a pot whose soup lacks it; else hold it until one does
        pots = [p for p, missing in zip(env.pots, lacking) if missing and held in missing]
        action = path_to(env, 0, pots[:1]) if pots else Action.STAY
    else:
        missing = next((m for m in lacking if m), None)
        if missing is None:  # its pots busy: fetch the first ingredient of its next soup (the top pot's first)
            missing = (ORDERS[next(soup for soup in plan if soup is not None)][0],)
        ingredient = missing[0]
        action = path_to(env, 0, env.dispensers(ingredient))
    return ACTIONS.index(action)


def play(plan, order: str, seed: int, env: KitchenOrdersEnv | None = None, said: str = "both") -> dict:
    """One episode of the scripted cook cooking ``plan`` (None: it stands still) with the waiter, who was told
    ``said`` at the start (``both``: what a silent cook leaves it with): return, soups of the order, all soups."""
    env = env or KitchenOrdersEnv()
    env.reset(seed=seed, options={"order": order})
    env.tell_waiter(said)
    total = 0.0
    for _ in range(400):
        _, reward, _, _, info = env.step(ACTIONS.index(Action.STAY) if plan is None else cook_action(env, plan))
        total += reward
    return {"return": total, "right_soups": info["right_soups"], "soups": info["soups"]}


def scores(plan_of: dict, seeds, said_of: dict | None = None) -> dict:
    """Per-seed return and soups of the order, averaged over the orders, cooking ``plan_of[order]`` in each and
    telling the waiter ``said_of[order]`` (default: nothing) (a seed plays every order)."""
    env, said_of = KitchenOrdersEnv(), said_of or dict.fromkeys(plan_of, "both")
    games = [[play(plan, order, seed, env, said_of[order]) for seed in seeds] for order, plan in plan_of.items()]
    return {key: np.mean([[g[key] for g in row] for row in games], axis=0) for key in ("return", "right_soups")}


def mean_and_se(per_seed: np.ndarray) -> tuple[float, float]:
    return float(per_seed.mean()), float(per_seed.std(ddof=1) / np.sqrt(len(per_seed)))


def value_of_information(plans=PLANS, tune_seeds=TUNE_SEEDS, eval_seeds=EVAL_SEEDS) -> dict:
    """The best blind plan (chosen on ``tune_seeds``), the informed cook and the value of the message (their
    paired difference, SE over seeds), scored on ``eval_seeds``."""
    blind_plan = max(plans, key=lambda plan: scores(dict.fromkeys(ORDERS, plan), tune_seeds)["return"].mean())
    blind_scores = scores(dict.fromkeys(ORDERS, blind_plan), eval_seeds)
    informed_scores = scores({order: (order, order) for order in ORDERS}, eval_seeds)
    blind, informed = blind_scores["return"], informed_scores["return"]
    soups = {"blind": blind_scores["right_soups"].mean(), "informed": informed_scores["right_soups"].mean()}
    value, value_se = mean_and_se(informed - blind)
    return {
        "blind_plan": list(blind_plan),
        "blind": mean_and_se(blind)[0],
        "blind_se": mean_and_se(blind)[1],
        "blind_right_soups": float(soups["blind"]),
        "informed": mean_and_se(informed)[0],
        "informed_se": mean_and_se(informed)[1],
        "informed_right_soups": float(soups["informed"]),
        "value": value,
        "value_se": value_se,
    }


FILLS = ("its pot", "any free pot")  # after naming a pot, the speaking cook fills only it, or either when free


def speaking_plan(order: str, said: str, fills: str) -> tuple:
    """The plan of an informed cook that told the waiter ``said``: the order's soup in the pot it named (with
    ``both``, or ``fills="any free pot"``: in either pot, as the silent informed cook)."""
    if said == "both" or fills == "any free pot":
        return (order, order)
    return (order, None) if said == "top" else (None, order)


def value_of_speaking(tune_seeds=TUNE_SEEDS, eval_seeds=EVAL_SEEDS) -> dict:
    """What the cook's own message is worth to an informed cook: silent (the waiter only serves), the best
    single thing to tell the waiter whatever the order, and the best thing to tell it for each order, each
    with the better of ``FILLS`` for that order (all chosen on ``tune_seeds``), scored on ``eval_seeds``.
    ``speaking`` and ``adapting`` are the paired differences of the last with the silent and with the fixed
    cook; ``waiter_alone``, a cook that says the fixed thing and then stands still: what the waiter makes by
    itself."""

    def informed(choice_of, seeds):  # choice_of: {order: (said, fills)}
        plans = {order: speaking_plan(order, said, fills) for order, (said, fills) in choice_of.items()}
        return scores(plans, seeds, {order: said for order, (said, _) in choice_of.items()})

    choices = [(said, fills) for said in COOK_INTENTS for fills in FILLS if said != "both" or fills == FILLS[1]]
    tuned = {(order, c): informed({order: c}, tune_seeds)["return"].mean() for order in ORDERS for c in choices}
    adaptive = {order: max(choices, key=lambda c: tuned[order, c]) for order in ORDERS}

    def fixed_choice(said):  # the better fill for each order, saying ``said`` whatever the order
        return {order: max((c for c in choices if c[0] == said), key=lambda c: tuned[order, c]) for order in ORDERS}

    fixed = max(COOK_INTENTS, key=lambda said: np.mean([tuned[o, c] for o, c in fixed_choice(said).items()]))
    cooks = {"silent": fixed_choice("both"), "fixed": fixed_choice(fixed), "adaptive": adaptive}
    results = {name: informed(choice_of, eval_seeds) for name, choice_of in cooks.items()}
    results["waiter_alone"] = scores(dict.fromkeys(ORDERS), eval_seeds, dict.fromkeys(ORDERS, fixed))
    out = {
        "fixed_said": fixed,
        "fixed_fills": {order: fills for order, (_, fills) in cooks["fixed"].items()},
        "adaptive_said": {order: said for order, (said, _) in adaptive.items()},
        "adaptive_fills": {order: fills for order, (_, fills) in adaptive.items()},
    }
    for name, r in results.items():
        out[name], out[name + "_se"] = mean_and_se(r["return"])
        out[name + "_right_soups"] = float(r["right_soups"].mean())
    for name, baseline in (("speaking", "silent"), ("adapting", "fixed")):
        out[name], out[name + "_se"] = mean_and_se(results["adaptive"]["return"] - results[baseline]["return"])
    return out


def main(out: str = "") -> None:
    """Print what the waiter's message, and the cook's own, are worth to scripted cooks (about 6 minutes on one
    core).

    Args:
        out: also write the figures, with the seeds and the commit, to this JSON file
    """
    r = value_of_information()
    print(
        f"{len(PLANS)} plans, chosen on seeds {TUNE_SEEDS.start}-{TUNE_SEEDS.stop - 1}, scored on seeds "
        f"{EVAL_SEEDS.start}-{EVAL_SEEDS.stop - 1} x {len(ORDERS)} orders (mean return; +- is one SE)\n"
    )
    for name in ("blind", "informed"):
        plan = f" {r['blind_plan']}" if name == "blind" else ""
        print(f"{name}{plan}: {r[name]:.1f} +- {r[name + '_se']:.1f} ({r[name + '_right_soups']:.2f} soups of the order)")
    print(f"value of the message: {r['value']:+.1f} +- {r['value_se']:.1f}")
    speech = value_of_speaking()
    print(f"\nthe informed cook telling the waiter which pot it fills ({', '.join(COOK_INTENTS)}; both = silent):")
    said = ", ".join(f"{o}: {s} ({speech['adaptive_fills'][o]})" for o, s in speech["adaptive_said"].items())
    for name, what in (("silent", "both"), ("fixed", speech["fixed_said"]), ("adaptive", said)):
        print(f"{name} ({what}): {speech[name]:.1f} +- {speech[name + '_se']:.1f} ({speech[name + '_right_soups']:.2f} soups)")
    print(
        f"value of speaking: {speech['speaking']:+.1f} +- {speech['speaking_se']:.1f}; "
        f"of saying what the order needs: {speech['adapting']:+.1f} +- {speech['adapting_se']:.1f}"
    )
    alone = f"{speech['waiter_alone']:.1f} +- {speech['waiter_alone_se']:.1f} ({speech['waiter_alone_right_soups']:.2f} soups)"
    print(f"a cook that says {speech['fixed_said']} and stands still (the waiter alone): {alone}")
    if out:
        from envs.files import git_commit, write_json_atomic

        write_json_atomic(
            out,
            {
                "command": "python -m envs.overcooked_scripted --out " + out,
                "commit": git_commit(),
                "plans": [list(p) for p in PLANS],
                "tune_seeds": [TUNE_SEEDS.start, TUNE_SEEDS.stop],
                "eval_seeds": [EVAL_SEEDS.start, EVAL_SEEDS.stop],
                **r,
                "speaking": speech,
            },
        )
        print(f"wrote {out}")


if __name__ == "__main__":
    import tyro

    tyro.cli(main, prog="python -m envs.overcooked_scripted")  # not the file path: it is run as a module
