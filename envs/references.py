"""The scripted reference strategies each domain is judged against (results/scripted_<domain>.json, made by
``python -m envs.<domain>_scripted``): the best plan that does not know the intent and the informed one. Table 1
prints them beside the agents; tune.py scores a trial by the share of them its agents reach."""

import json
from pathlib import Path

from envs.domains import DOMAINS

REPO = Path(__file__).resolve().parent.parent


def lander_design(run_args: dict) -> tuple[float, bool]:
    """(zone_penalty, zone_ends_episode) of a lander run's Args (defaults of the runs that predate them)."""
    return run_args.get("zone_penalty", 1.0), run_args.get("zone_ends_episode", False)


def scripted_references(domain: str, path, designs=frozenset()) -> dict | None:
    """The scripted best-blind and informed strategies of a domain as its shipped analysis ``path`` (a
    results/scripted_<domain>.json, relative to the repository) scored them, read by the domain's
    ``read_scripted`` (envs/domains/<domain>.py): {"source", "command", "commit", "best_blind" / "informed":
    {"name", "mean", "se", facts}} (overcooked also "informed_speaking": the informed cook that tells the waiter
    which pot it fills). Lander has a row per design: ``designs`` is the set of (zone_penalty, zone_ends_episode)
    of the agents compared, and one design must be asked for (``lander_design``). None if the file is not there or
    has no row for that setting."""
    full = REPO / path
    if not full.exists():
        return None
    data = json.loads(full.read_text())
    strategies = DOMAINS[domain].read_scripted(data, designs)
    if strategies is None:
        return None
    return {"source": str(path), "command": data["command"], "commit": data["commit"]} | strategies
