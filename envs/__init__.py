"""Shared, tested code of the project, one concern per module. Importing ``envs`` (or any submodule) registers the
environment of every domain (``envs.domains``) with Gymnasium and imports nothing else, so it stays cheap.

Domains
    ``domains``       one module per domain (``domains/lander.py``, ...): what is specific to it and is not its
                      environment or PPO script (intents, briefs, keyword rules, partner clauses, budget, facts,
                      scripted references, unseen scenarios); the registry ``DOMAINS`` / ``CORPORA``
Stage 1, messages and encoders
    ``messages``      the corpora: intents (the domains'), schema, train/test split rules, loading
    ``sbert``         Sentence-BERT, offline: loading, embedding, what it can read (``[UNK]``)
    ``embeddings``    a corpus's embeddings file (``data/embeddings/<domain>.npz``)
    ``vae``           the message VAE and its checkpoint format
    ``adapter``       LoRA adapters on SBERT (the intent-aware encoder)
    ``encoder``       ``MessageEncoder``: message -> latent; the keyword and frozen-SBERT baselines
    ``keywords``      the templated baseline: a domain's keyword rules as an intent classifier
    ``latent_cache``  latents of whole message sources, cached on disk
    ``llm``           a chat-completions call to an OpenAI-compatible endpoint (new phrasings; robustness timing)
Stage 2, environments and communication
    ``lander``, ``lander_scripted``   DangerZoneLander-v0, and scripted landers: what the message is worth
    ``merge``, ``merge_scripted``     SideMerge-v0, and scripted drivers: what the message is worth
    ``overcooked``, ``overcooked_scripted``   KitchenOrders-v0 (Overcooked, a waiter who knows the order), and
                      scripted cooks: what the message is worth
    ``highway_fast``  bit-identical, faster highway-env road, vehicles and observation for SideMerge
    ``overcooked_fast``   the overcooked package's state transition for our kitchen, state for state, faster
    ``comm``          the heuristic partner and the message slot of the observation (``CommWrapper``)
    ``partners``      unreliable partners: typos, chatter, deception, silence
    ``wrappers``      small wrappers of the PPO training loop
Runs, evaluation and sweeps
    ``runs``          a PPO script's bookkeeping (save, --resume, --eval-only, the evaluation at the end), handed
                      the script's Args, make_env and Agent (``Script``)
    ``experiments``   Table 1's presets and conditions, a run's preset and condition, the shipped agents, loading
                      and evaluating one
    ``training``      Table 1's runs: finished and interrupted ones, the commands that train the rest, shipping
    ``report``        Table 1 as markdown and plots
    ``evaluation``    an agent's evaluation episodes, their summary, pooling over seeds, t-test and Cohen's d
    ``rl_statistics`` rliable's IQM and probability of improvement with stratified bootstrap CIs
    ``sweep``         training sweeps on Ray (local, or a cluster by address)
Files and bad input
    ``files``         atomic writes, the commit the code runs at
    ``checkpoint``    reading agents and VAEs safely (damaged, foreign or wrong-domain files)
    ``manifest``      the SHA-256 of every shipped file (``data/MANIFEST.json``)
    ``cli``           one line and exit code 2 on bad input
"""

from gymnasium.envs.registration import register, registry

from envs.domains import DOMAINS

for _domain in DOMAINS.values():  # each domain's env, as its module names it (envs/domains/<name>.py)
    if _domain.env_id not in registry:
        register(id=_domain.env_id, entry_point=_domain.entry_point, max_episode_steps=_domain.max_episode_steps)
