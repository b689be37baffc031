"""What a domain is: everything specific to it that is not its environment class or its PPO script.

The message side (``intents`` to ``train_negations``) is all a corpus needs: gen_messages.py, vae_train.py and the
encoders read it. The RL side (``script`` on) is what a domain with an environment adds: its Table 1 block, its
budget, what its episodes are judged by, its scripted references and its unseen scenarios (robustness.py).
Observation and action sizes are not here: they come from the environment.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Domain:
    name: str
    # what the partner can mean, in a fixed order: the corpus's intents, the oracle's one-hot, the evaluation's
    # balance (episode k has intent k mod n)
    intents: tuple[str, ...]
    latent_dim: int  # the message latent of the paper's VAE (comm_plain's, vae_train.py's default)
    brief: str  # what gen_messages.py tells the LLM about the domain
    intent_briefs: dict[str, str]  # ... and about each intent
    # the templated baseline (envs.keywords): the intent of a message without any keyword, and (intent, keywords)
    # rules in priority order, keywords matching whole words
    keyword_default: str = ""
    keyword_rules: tuple[tuple[str, tuple[str, ...]], ...] = ()
    # the partner's harder noise (envs.partners): the words that name each intent in a wrong clause, and clauses
    # that name a wrong intent ({wrong}) in passing (misleading) or deny it (negations); the train_ ones are the
    # robust encoder's, so no evaluation sentence is ever trained on
    place_words: dict[str, tuple[str, ...]] = field(default_factory=dict)
    misleading: tuple[str, ...] = ()
    negations: tuple[str, ...] = ()
    train_misleading: tuple[str, ...] = ()
    train_negations: tuple[str, ...] = ()

    # RL: a domain with an environment and a PPO script ("" for a corpus only)
    script: str = ""  # the PPO script, run from the repository root
    env_id: str = ""
    # what envs/__init__.py registers with Gymnasium: register(env_id, entry_point, max_episode_steps)
    entry_point: str = ""  # "<module>:<class>" of the environment
    max_episode_steps: int | None = None
    total_timesteps: int = 0  # the paper preset's budget (Table 1, and the script's default)
    # what an episode is judged by besides its return (the script's episode_facts), as Table 1 shows them: the first
    # also in its wrong-message column; fact_intents: a fact over the episodes of these intents only
    facts: tuple[str, ...] = ()
    fact_intents: dict[str, tuple[str, ...]] = field(default_factory=dict)
    intent_name: str = ""  # what an intent is called in the tables (zone, side, order)
    intent_facts: tuple[str, ...] = ()  # the facts of Table 1's by-intent table
    speech_facts: tuple[str, ...] = ()  # for an agent that speaks: what it said, per episode
    # the scripted references (results/scripted_<name>.json, made by python -m envs.<name>_scripted) and how to
    # read the best blind and the informed strategy from that file (envs.references)
    scripted: str = ""
    read_scripted: Callable[[dict, set], dict | None] | None = None
    # robustness.py's unseen scenarios: name -> env arguments on top of the training env's (the first: {}, the
    # training scenario itself)
    scenarios: dict[str, dict] = field(default_factory=dict)
    # a tutorial domain (docs/new_domain.md), not one of the paper's: its hand-written corpus may be smaller
    # (envs.messages.min_phrasings), its Table 1 block says what it is, and it is in no script's default --domains
    tutorial: bool = False
