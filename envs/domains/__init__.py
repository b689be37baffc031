"""The domains, one module each: what is specific to a domain and is not its environment class or its PPO script
(``envs.domains.base.Domain`` says what that is). Every script and test reads a domain from here.

    DOMAINS["lander"].intents          # ("left", "right", "center", "none")
    DOMAINS["merge"].total_timesteps   # 200_000, the paper's budget

A new domain is a module beside these (a ``Domain``) and one line in ``REGISTERED`` below (docs/new_domain.md).
"""

from importlib import import_module
from typing import Literal

from envs.domains.base import Domain
from envs.domains.overcooked import COOK

# the RL domains (an environment, a PPO script, a Table 1 block), in the tables' order: "<module>:<name>" of each
# one's Domain, as Gymnasium's register() names an entry point
REGISTERED = (
    "envs.domains.lander:LANDER",
    "envs.domains.merge:MERGE",
    "envs.domains.overcooked:OVERCOOKED",
    "envs.domains.doors:DOORS",
)


def _load(entry_point: str) -> Domain:
    module, _, name = entry_point.partition(":")
    return getattr(import_module(module), name)


DOMAINS: dict[str, Domain] = {domain.name: domain for domain in map(_load, REGISTERED)}
# every message corpus (data/messages/<name>.json): the RL domains' and the Overcooked cook's own
CORPORA: dict[str, Domain] = {**DOMAINS, COOK.name: COOK}
# the choices of a --domain option: tyro refuses any other
DomainName = Literal[tuple(DOMAINS)]
CorpusName = Literal[tuple(CORPORA)]
