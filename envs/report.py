"""Table 1 as text and pictures: the markdown of table1.md (``markdown``: one block per domain and preset, its
scripted references, by-intent and speech tables) and the plots (learning curves, the lander's 2-d latent).
"""

import json

import numpy as np

from envs.domains import DOMAINS
from envs.experiments import (
    CONDITIONS,
    DEFAULT_CONDITIONS,
    LABELS,
    PRESETS,
    block_conditions,
    hears_message,
    sections,
    shipped_files,
)
from envs.messages import INTENTS
from envs.training import drop_replayed, finished_runs, read_curve


def estimate(interval, digits=2) -> str:
    """A value with its CI, or with the reason it has none (a sample of a single seed)."""
    ci = interval["ci"]
    return (
        f"{interval['value']:.{digits}f} [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"
        if ci
        else f"{interval['value']:.{digits}f} (1 seed, no CI)"
    )


def fact_cell(fact: str, value: float) -> str:
    return f"{value:.1f}" if fact.startswith("steps") else f"{value:.2f}"  # a count of steps, or a rate


def cells(row, facts) -> dict[str, str]:
    """The markdown cells of one row, by column name (the wrong message is shown by its first fact)."""
    vs, wrong, lied = row.get("vs_none"), row.get("wrong_message"), row.get("true_vs_wrong")
    budget = "/".join(f"{t / 1e6:g}M" if t >= 1e6 else f"{t / 1e3:g}k" for t in row["total_timesteps"])
    return {
        "steps": budget,
        "seeds x episodes": f"{row['seeds']} x {row['episodes'] // max(row['seeds'], 1)}",
        "return": f"{row['mean']:.2f} +- {row['se']:.2f}",
        "IQM [95% CI]": estimate(row["iqm"]),
        "per-seed means": ", ".join(f"{m:.1f}" for m in row["seed_means"]),
        **{fact: fact_cell(fact, row[fact]) for fact in facts},
        "d vs none": f"{vs['cohens_d']:.3f}" if vs else "",
        "p vs none": f"{vs['p_value']:.2g}" if vs else "",
        "P(> none) [95% CI]": estimate(vs["probability_of_improvement"]) if vs else "",
        "gap closed": (
            ""
            if "gap_closed" not in row
            else "n/a (oracle <= none)"
            if row["gap_closed"] is None
            else f"{row['gap_closed']:.0%}"
        ),
        "wrong msg: return": f"{wrong['mean']:.2f} +- {wrong['se']:.2f}" if wrong else "n/a",
        f"wrong msg: {facts[0]}": fact_cell(facts[0], wrong[facts[0]]) if wrong else "n/a",
        "true vs wrong: d (p)": f"{lied['cohens_d']:.3f} ({lied['p_value']:.2g})" if lied else "n/a",
    }


def table_lines(rows, columns, facts) -> list[str]:
    lines = ["| condition | " + " | ".join(columns) + " |", "|---|" + "---|" * len(columns)]
    for condition, row in rows.items():
        row_cells = cells(row, facts)
        lines.append(f"| {LABELS[condition]} | " + " | ".join(row_cells[c] for c in columns) + " |")
    return lines


def scripted_lines(block, facts) -> list[str]:
    """What scripted strategies score (no learning): the best blind one and the informed one, and where
    `none` and `comm` stand between them."""
    ref = block["scripted"]
    if ref is None:
        return [f"Scripted references: not shipped for this setting ({DOMAINS[block['domain']].scripted})", ""]
    blind, informed, speaking = ref["best_blind"], ref["informed"], ref.get("informed_speaking")
    strategies = [("best blind", blind), ("informed", informed)] + ([("informed and speaking", speaking)] if speaking else [])
    described = [
        f"{name} ({r['name']}) {r['mean']:.2f} +- {r['se']:.2f}, "
        + ", ".join(f"{fact} {r[fact]:.2f}" for fact in facts if fact in r)
        for name, r in strategies
    ]
    where = "".join(
        f"; `{c}` {block['rows'][c]['mean'] - blind['mean']:+.2f} from the best blind"
        for c in ("none", "comm")
        if c in block["rows"]
    )
    penalty = ""
    if "penalty" in ref:
        penalty = f" at zone_penalty {ref['penalty']:g}" + (", ending the episode" if ref["ends_episode"] else "")
    spoken = ""
    if speaking:
        spoken = f" {described[2]}: speaking is worth {speaking['mean'] - informed['mean']:+.2f} more."
    return [
        f"Scripted, no learning{penalty} (`{ref['command']}`, commit {ref['commit'][:7]}): {described[0]}; "
        f"{described[1]}: the message is worth {informed['mean'] - blind['mean']:+.2f} to them{where}.{spoken}",
        "",
    ]


def intent_lines(block) -> list[str]:
    """The headline rows per intent (the true intent of the episode: the zone, the side, the order): return and
    the domain's intent facts, with the true message and, below, the wrong one."""
    rows, domain = block["rows"], block["domain"]
    intents = [i for i in INTENTS[domain] if any(i in row["by_intent"] for row in rows.values())]
    short = {"entered_zone": "entered", "right_soups": "right soups"}

    def cell(figures):
        facts = ", ".join(f"{short.get(f, f)} {figures[f]:.2f}" for f in DOMAINS[domain].intent_facts if f in figures)
        return f"{figures['mean']:.1f}" + (f" ({facts})" if facts else "")

    lines = ["| condition | message | " + " | ".join(intents) + " |", "|---|---|" + "---|" * len(intents)]
    for condition, row in rows.items():
        for name, figures in (("true", row), ("wrong", row.get("wrong_message"))):
            if figures is None:  # no wrong message for a condition that hears none
                continue
            per = figures["by_intent"]
            lines.append(
                f"| {LABELS[condition] if name == 'true' else ''} | {name if hears_message(condition) else 'none'} | "
                + " | ".join(cell(per[i]) if i in per else "" for i in intents)
                + " |"
            )
    return lines


def speech_lines(block) -> list[str]:
    """For the conditions that speak (``speech_by_intent``): by the episode's true intent, the share of the
    agent's messages of each of its intents and the share its partner understood; [] if none speaks."""
    facts = DOMAINS[block["domain"]].speech_facts
    speakers = {c: row["speech"] for c, row in block["rows"].items() if row.get("speech")}
    if not speakers:
        return []
    lines = [
        f"What the agent said, by the episode's true {DOMAINS[block['domain']].intent_name}: the share of its "
        "messages of each of its intents (a phrasing of it, unseen wording) and the share its partner's encoder "
        "read as meant.",
        "",
        f"| condition | {DOMAINS[block['domain']].intent_name} | " + " | ".join(facts) + " |",
        "|---|---|" + "---|" * len(facts),
    ]
    for condition, speech in speakers.items():
        for name, figures in speech.items():
            label = LABELS[condition] if name == "all" else ""
            lines.append(f"| {label} | {name} | " + " | ".join(f"{figures[f]:.2f}" for f in facts) + " |")
    return [*lines, ""]


def block_title(domain: str, preset: str) -> str:
    """The heading of a domain's block: the preset's title, or its own for a domain the paper has no runs of."""
    if DOMAINS[domain].tutorial and preset == "paper":
        return f"{domain}, CleanRL's default PPO settings (a tutorial domain, not the paper's: docs/new_domain.md)"
    return f"{domain}, {PRESETS[preset].get('titles', {}).get(domain, PRESETS[preset]['title'])}"


def markdown(result) -> str:
    headline, others = result["headline_actions"], result["eval_actions"][1:]
    cycles = {
        domain: " <-> ".join(wrong) if len(wrong) == 2 else " -> ".join([*wrong, next(iter(wrong))])
        for domain, wrong in result["wrong_intent"].items()
    }
    why = " (argmax, as in the shipped agents' recorded evaluations; the paper does not say which it used)"
    lines = [
        f"# Table 1, reproduced (messages: {result['messages']})",
        "",
        "Evaluation return, mean +- standard error over all episodes of all seeds; Cohen's d (pooled SD) "
        "and Welch's t-test p-value against `none`. Our reward scales differ from the paper's (its zone "
        "geometry, penalty and merge road are not published): compare the sign and size of the effect "
        "and its significance, not the absolute returns.",
        "",
        "As deep-RL papers now report them (rliable): IQM, the interquartile mean of all episodes, with a 95% "
        "stratified bootstrap CI (seeds resampled within each intent, 2000 replicates; none for a single "
        "seed); P(> none), the probability of improvement over `none` (per intent, the chance that a seed's "
        "mean return beats a `none` seed's, ties half, averaged over intents), with the same CI. Seeds, not "
        "episodes, are the unit of both: with 1-2 seeds the intervals are wide and P takes few values.",
        "",
        f"Wrong msg: the same episodes with a partner that names a wrong intent every episode "
        f"({'; '.join(f'{domain} {cycle}' for domain, cycle in cycles.items())}); "
        "true vs wrong: Cohen's d and Welch's p of the true-message return against it. An agent that reads "
        "the message does clearly worse when lied to (d > 0); `none` hears no message (n/a). Gap closed: "
        "(condition - `none`) / (`oracle` - `none`), of the mean return. Lander's steps_in_zone (mean steps "
        "inside the zone) and entered_zone (share of episodes that enter it) are over the episodes that have "
        "a zone (left, right, center).",
        "",
        f"Headline: {headline} actions{why if headline == 'greedy' else ''}"
        + "".join(
            f"; {mode} actions (drawn from the policy, seeded per episode) in the second table of each domain"
            for mode in others
        )
        + ".",
        "",
    ]
    for block in result["domains"].values():
        domain, paper = block["domain"], block["paper"]
        facts = DOMAINS[domain].facts
        main = [
            "steps",
            "seeds x episodes",
            "return",
            "IQM [95% CI]",
            "per-seed means",
            *facts,
            "d vs none",
            "p vs none",
            "P(> none) [95% CI]",
            "gap closed",
            "wrong msg: return",
            f"wrong msg: {facts[0]}",
            "true vs wrong: d (p)",
        ]
        compact = [
            "return",
            "IQM [95% CI]",
            *facts,
            "d vs none",
            "p vs none",
            "P(> none) [95% CI]",
            "wrong msg: return",
            "true vs wrong: d (p)",
        ]
        title = block_title(domain, block["preset"])
        lines += [
            f"## {title}",
            "",
            *table_lines(block["rows"], main, facts),
            "",
            *scripted_lines(block, facts),
            f"By the episode's true {DOMAINS[domain].intent_name} ({headline} actions; wrong: the partner names the "
            f"next {DOMAINS[domain].intent_name} of {cycles[domain]}): the return and, in brackets, "
            + ", ".join(DOMAINS[domain].intent_facts)
            + ".",
            "",
            *intent_lines(block),
            "",
            *speech_lines(block),
            f"Paper: w/ comm {paper['comm']['mean']} +- {paper['comm']['se']}, w/o comm "
            f"{paper['none']['mean']} +- {paper['none']['se']}, Cohen's d {paper['cohens_d']}, "
            f"p < {paper['p_below']}."
            if paper
            else "Paper: not a domain of the paper (a tutorial domain: docs/new_domain.md)."
            if DOMAINS[domain].tutorial
            else "Paper: not a domain of the paper (it proposes Overcooked as future work).",
            "",
        ]
        for mode in others:
            lines += [f"### {title}, {mode} actions", "", *table_lines(block[f"rows_{mode}"], compact, facts), ""]
    return "\n".join(lines)


def binned(steps, values, edges):
    steps, values = np.asarray(steps), np.asarray(values)
    index = np.digitize(steps, edges) - 1
    return np.array([values[index == i].mean() if (index == i).any() else np.nan for i in range(len(edges) - 1)])


def condition_style(condition: str) -> tuple[str, str]:
    """A condition's colour and line style, the same in every panel: Table 1's rows first (none blue, comm_plain
    orange, comm green, oracle red), then the plain VAE's latent sizes, then the rest (dashed past ten)."""
    plain = [c for c in CONDITIONS if c.startswith("comm_plain_z")]
    order = [*DEFAULT_CONDITIONS, *plain, *(c for c in CONDITIONS if c not in DEFAULT_CONDITIONS and c not in plain)]
    i = order.index(condition)
    return f"C{i % 10}", "-" if i < 10 else "--"


def plot_curves(args, curves, out):
    """Mean and SE band over seeds of the binned training return, per section (domain and preset) and condition."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [name for name in curves if curves[name]]
    if not names:
        return None
    fig, axes = plt.subplots(1, len(names), figsize=(6 * len(names), 4), squeeze=False)
    for ax, name in zip(axes[0], names):
        for condition, runs in curves[name].items():
            last = max(max(s) for s, _ in runs)
            edges = np.linspace(0, last, 41)
            per_seed = np.array([binned(s, v, edges) for s, v in runs])
            mean = np.nanmean(per_seed, axis=0)
            se = np.nanstd(per_seed, axis=0, ddof=1) / np.sqrt(len(runs)) if len(runs) > 1 else 0 * mean
            centres = (edges[:-1] + edges[1:]) / 2
            color, style = condition_style(condition)
            ax.plot(centres, mean, color=color, linestyle=style, label=f"{condition} ({len(runs)} seeds)")
            ax.fill_between(centres, mean - se, mean + se, color=color, alpha=0.25)
        ax.set_title(name)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("training episodic return")
        ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def collect_curves(args):
    curves = {}
    for section, domain, preset in sections(args):
        curves[section] = {}
        for condition in block_conditions(args, domain, preset):
            if args.from_runs:
                runs = [read_curve(run) for run in finished_runs(args, domain, condition, preset).values()]
            else:
                runs = []
                for path in shipped_files(args, domain, preset, condition, "_curve.json"):
                    curve = json.loads(path.read_text())
                    runs.append(drop_replayed(curve["steps"], curve["episodic_return"]))
            if runs:
                curves[section][condition] = runs
    return curves


def plot_latent(out):
    """The 2-d lander message latent of the corpus, train (o) and test (x), coloured by intent."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from envs.encoder import MessageEncoder
    from envs.latent_cache import encode_cached
    from envs.messages import load_corpus

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, name in zip(axes, ("lander_plain", "lander")):
        encoder = MessageEncoder(name)
        for intent, splits in load_corpus("lander")["intents"].items():
            for split, marker in (("train", "o"), ("test", "x")):
                z = encode_cached(encoder, splits[split])
                ax.scatter(z[:, 0], z[:, 1], s=6, marker=marker, alpha=0.5, label=f"{intent} ({split})")
        ax.set_title(f"{name}: 2-d message latent")
    axes[1].legend(fontsize=7, markerscale=2)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
