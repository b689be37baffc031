"""The scripted reference strategies each domain is judged against (results/scripted_<domain>.json, made by
``python -m envs.<domain>_scripted``): the best plan that does not know the intent and the informed one. Table 1
prints them beside the agents; tune.py scores a trial by the share of them its agents reach."""

import json
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def lander_design(run_args: dict) -> tuple[float, bool]:
    """(zone_penalty, zone_ends_episode) of a lander run's Args (defaults of the runs that predate them)."""
    return run_args.get("zone_penalty", 1.0), run_args.get("zone_ends_episode", False)


def scripted_references(domain: str, path, designs=frozenset()) -> dict | None:
    """The scripted best-blind and informed strategies of a domain as its shipped analysis ``path`` (a
    results/scripted_<domain>.json, relative to the repository) scored them: {"source", "command", "commit",
    "best_blind" / "informed": {"name", "mean", "se", facts}} (overcooked also "informed_speaking": the informed
    cook that tells the waiter which pot it fills). Lander has a row per design: ``designs`` is the set of
    (zone_penalty, zone_ends_episode) of the agents compared, and one design must be asked for (``lander_design``).
    None if the file is not there or has no row for that setting."""
    full = REPO / path
    if not full.exists():
        return None
    data = json.loads(full.read_text())
    meta = {"source": str(path), "command": data["command"], "commit": data["commit"]}
    if domain == "merge":
        strategies = data["strategies"]
        return meta | {
            role: {
                "name": data[role],
                "mean": strategies[data[role]]["mean_return"],
                "se": strategies[data[role]]["se_return"],
                "crashed": strategies[data[role]]["crash_rate"],
            }
            for role in ("best_blind", "informed")
        }
    if domain == "overcooked":

        def role(name, figures, key):
            soups = figures[key + "_right_soups"]
            return {"name": name, "mean": figures[key], "se": figures[key + "_se"], "right_soups": soups}

        told = ", ".join(f"{order}: {said}" for order, said in data["speaking"]["adaptive_said"].items())
        return meta | {
            "best_blind": role(f"{' + '.join(data['blind_plan'])} soups", data, "blind"),
            "informed": role("the order's soup", data, "informed"),
            "informed_speaking": role(f"telling the waiter which pot it fills: {told}", data["speaking"], "adaptive"),
        }
    row = next(
        (r for r in data["rows"] if len(designs) == 1 and (r["penalty"], r.get("ends_episode", False)) in designs),
        None,
    )
    if row is None:
        return None
    return meta | {
        "penalty": row["penalty"],
        "ends_episode": row.get("ends_episode", False),
        "best_blind": {
            "name": row["blind_plan"],
            "mean": row["blind"],
            "se": row["blind_se"],
            "entered_zone": row["blind_entered"],
            "landed": row["blind_landed"],
        },
        "informed": {
            "name": "the best plan for each zone",
            "mean": row["informed"],
            "se": row["informed_se"],
            "entered_zone": row["informed_entered"],
            "landed": row["informed_landed"],
        },
    }
