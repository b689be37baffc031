"""Beyond the paper (its sections 3.1 and 4): how robust the shipped agents and encoders are to unseen scenarios,
unreliable partners and noisy wording."""

#   python robustness.py                        # every section, from data/agents -> results/robustness.{md,json} + plots
#   python robustness.py --sections encoders timing      # no RL: intent accuracy under noise, decision-loop latency
#   python robustness.py --train                # train what it needs (latent-size VAEs, deception-population agents,
#                                               # agents with the other encoders), then run
#   python robustness.py --llm-base-url http://localhost:8000/v1 --llm-model M   # time an LLM call per message too
# Sections:
#   scenarios  unseen scenarios (lander zones moved/resized, merge point moved), described by the usual messages
#   partners   noisy (typos, chatter), deceptive and silent partners, on unseen wording; + population-trained agents
#   encoders   held-out intent accuracy of keyword rules, SBERT, plain VAEs of several latent sizes and the
#              intent-aware encoder, on clean and noisy unseen wording
#   timing     the per-step decision loop: encoder (cached / uncached) + policy, against an LLM call if reachable
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import tyro

from envs import experiments, training
from envs.cli import bad_input_exits, check_at_least, check_ray_address
from envs.comm import MessageSource, PrecomputedLatents
from envs.domains import DOMAINS, DomainName
from envs.evaluation import compare_with_baseline, evaluate_policy
from envs.files import git_commit, write_json_atomic
from envs.messages import INTENTS
from envs.partners import UnreliablePartner, noisy_source

# Scenarios never seen in training, as env arguments on top of the training env (the first entry is the
# training scenario itself, the reference): each domain's scenarios (envs/domains/<domain>.py)
SCENARIOS = {name: domain.scenarios for name, domain in DOMAINS.items()}
# Unreliable partners: kind -> levels; level 0 is the truthful partner of Table 1 (evaluated once, shared)
PARTNERS = {
    "typos": (0.0, 0.1, 0.2, 0.3),  # probability per letter (envs.partners.add_typos)
    "chatter": (0.0, 0.5, 1.0),  # probability that an irrelevant sentence is added to a message
    "deception": (0.0, 0.25, 0.5),  # probability that the partner names a wrong intent for the episode
    "silence": (0.0, 0.5, 1.0),  # probability that a message is dropped (zeros in the slot)
}
NOISE_SEED = 7  # the corruption of the test phrasings (the same for every agent and encoder)
# the encoders section's harder wording (envs.partners): a clause naming a wrong intent in passing ("The left
# lane was busy yesterday, anyway."), a negation of a wrong intent ("Not from the left."), and typos with chatter
HARDER_NOISE = {
    "misleading 1": {"misleading_rate": 1.0},
    "negation 1": {"negation_rate": 1.0},
    "mixed: typos 0.2 + chatter 1": {"typo_rate": 0.2, "chatter_rate": 1.0},
}
# the agents of the scenario and partner tables; agents trained with other encoders (table1's comm_keywords,
# comm_sbert, comm_plain_z<K>) are evaluated in the partners section only and tabled with the encoders
MAIN_CONDITIONS = ("none", "comm_plain", "comm", "two_way", "oracle", "comm_population", "comm_robust", "comm_robust_noisy")
ENCODER_CONDITIONS = ("comm_keywords", "comm_sbert", *(f"comm_plain_z{k}" for k in experiments.PLAIN_LATENT_SIZES))


@dataclass
class Args:
    sections: tuple[Literal["scenarios", "partners", "encoders", "timing"], ...] = (
        "scenarios",
        "partners",
        "encoders",
        "timing",
    )
    """which sections to run"""
    agents_dir: str = "data/agents"
    """the trained agents: <agents_dir>/<domain>/<condition>_seed<k>.pt (python table1.py --ship)"""
    preset: experiments.Preset = "paper"
    """the agents of which training preset (envs.experiments.PRESETS): paper <agents_dir>/<domain>/, rlzoo
    <agents_dir>/<domain>/rlzoo/ (lander only); --train trains with it"""
    domains: tuple[DomainName, ...] = ("lander", "merge")
    """which domains"""
    conditions: tuple[experiments.Condition, ...] = MAIN_CONDITIONS + ENCODER_CONDITIONS
    """which agents; missing ones are reported and skipped"""
    episodes: int = 60
    """evaluation episodes per agent and setting, balanced over intents, the same seeds for every agent"""
    eval_seed: int = 200_000
    """seed of the first evaluation episode (Table 1 uses 100000: these are other episodes)"""
    jobs: int = os.cpu_count() or 1
    """evaluations at once (processes, one thread each), and the CPUs of the local Ray that --train starts"""
    ray_address: str | None = None
    """--train on a running Ray cluster (auto, or ray://host:port) instead of a local Ray (see envs/sweep.py)"""
    out_dir: str = ""
    """where robustness.md, robustness.json and the plots go; default results/ (tracked) for the full run (every
    section, domain and condition, the default episodes, seeds, agents and encoders), else
    <runs_dir>/robustness__<what differs>, so a quick or partial run never replaces the tracked results"""
    vae_dir: str = "data/vae"
    """the encoders of the encoders section: <domain>.pt, <domain>_plain.pt, <domain>_plain_z<K>.pt"""
    latent_sizes: tuple[int, ...] = experiments.PLAIN_LATENT_SIZES
    """plain-VAE latent sizes of the encoders section (--train trains the missing ones)"""
    train: bool = False
    """train what is missing (latent-size VAEs; comm_population and other-encoder agents), then run"""
    seeds: int = 3
    """seeds of the comm_population agents for --train"""
    encoder_seeds: int = 1
    """seeds of the agents of each other encoder (comm_keywords, comm_sbert, comm_plain_z<K>) for --train"""
    encoder_rl_domains: tuple[DomainName, ...] = ("merge",)
    """domains where --train trains agents with the other encoders (a lander run is ~25 CPU-minutes, a merge
    run ~11)"""
    total_timesteps: int = 0
    """override the paper budgets for --train (0: 5M lander, 200k merge; small values for quick checks)"""
    runs_dir: str = "runs"
    """where --train writes its runs (and reads finished ones)"""
    phrasings_per_intent: int = 0
    """only the first N train and test phrasings of each intent, in every section (0: all; for quick checks)"""
    timing_repeats: int = 200
    """measurements per timing figure"""
    llm_base_url: str = ""
    """an OpenAI-compatible endpoint to time one chat completion per message against (empty: not measured)"""
    llm_model: str = ""
    """the model name for --llm-base-url"""
    llm_api_key_env: str = "OPENAI_API_KEY"
    """environment variable holding the endpoint's API key (if it needs one)"""
    keep_previous: bool = True
    """keep what an earlier <out_dir>/robustness.json has for the sections and domains this run does not
    recompute (e.g. rerun --sections encoders after training a new VAE)"""


# the options that shape the tracked results/robustness.*: any other value makes a quick or partial run
SHAPING = (
    "sections",
    "agents_dir",
    "preset",
    "domains",
    "conditions",
    "episodes",
    "eval_seed",
    "vae_dir",
    "latent_sizes",
    "phrasings_per_intent",
    "timing_repeats",
)


def default_out_dir(args) -> str:
    """results/ for the full run, else <runs_dir>/robustness__<option>_<value>... of the options that differ
    (table1.py decides the same way for its table)."""
    defaults = Args()
    differ = [name for name in SHAPING if getattr(args, name) != getattr(defaults, name)]
    if not differ:
        return "results"
    tags = []
    for name in differ:
        value = getattr(args, name)
        tags.append(f"{name}_{'_'.join(map(str, value)) if isinstance(value, tuple) else Path(str(value)).name}")
    return str(Path(args.runs_dir) / "__".join(["robustness", *tags]))


def agent_paths(args, domain):
    """{condition: [checkpoint paths]} of the agents present (of --preset)."""
    found = {}
    for condition in args.conditions:
        paths = [str(path) for path in experiments.shipped_files(args, domain, args.preset, condition)]
        if paths:
            found[condition] = paths
    return found


def evaluate_setting(task):
    """One agent, one setting -> its per-episode returns and facts (runs in a worker process)."""
    torch.set_num_threads(1)
    domain, path, source, latents, env_extra, partner, episodes, seed = task
    script, run_args, agent = experiments.load_agent(domain, path)
    voice = script.voice(run_args)[0] if script.voice else {}
    env = script.make_env(
        run_args.env_id,
        comm_mode=run_args.comm_mode,
        source=source,
        encoder=latents,
        message_every=run_args.message_every,
        message_dim=run_args.message_dim,
        env_kwargs={**script.env_kwargs(run_args), **env_extra},
        partner=partner,
        **voice,  # an agent that speaks (the Overcooked cook) says unseen wording of its own corpus
    )()
    rows, _ = evaluate_policy(env, agent, list(INTENTS[domain]), episodes, seed, script.intent_option, script.episode_facts)
    env.close()
    return rows


class Latents:
    """The latent tables of (encoder, message source) pairs, each computed once in the main process (or read
    from the disk cache, ``envs.latent_cache``) and handed to the workers; the encoders are Table 1's
    (``envs.experiments.message_encoder``, one per process)."""

    def __init__(self):
        self.tables = {}

    def get(self, script, run_args, source):
        key = (script.domain, run_args.vae_checkpoint, source.name)
        if key not in self.tables:
            self.tables[key] = PrecomputedLatents(experiments.message_encoder(script, run_args), source)
        return self.tables[key]


def run_settings(args, domain, settings, agents, latents, pool):
    """settings: {name: (message source, env kwargs, partner)} -> {name: {condition: pooled stats + vs none}}."""
    tasks, keys = [], []
    loaded = {path: experiments.load_agent(domain, path) for paths in agents.values() for path in paths}
    for name, (source, env_extra, partner) in settings.items():
        for condition, paths in agents.items():
            for path in paths:
                script, run_args, _ = loaded[path]
                table = latents.get(script, run_args, source) if run_args.comm_mode == "comm" else None
                tasks.append((domain, path, source, table, env_extra, partner, args.episodes, args.eval_seed))
                keys.append((name, condition))
    print(
        f"  {domain}: {len(tasks)} evaluations ({len(settings)} settings x {sum(map(len, agents.values()))} "
        f"agents x {args.episodes} episodes)",
        flush=True,
    )
    start, results = time.time(), {}
    for i, ((name, condition), rows) in enumerate(zip(keys, pool.map(evaluate_setting, tasks))):
        results.setdefault(name, {}).setdefault(condition, []).append(rows)
        if (i + 1) % (len(tasks) // 10 or len(tasks)) == 0:
            elapsed = time.time() - start
            print(
                f"    {i + 1}/{len(tasks)} done, {elapsed:.0f} s, ETA {elapsed / (i + 1) * (len(tasks) - i - 1):.0f} s",
                flush=True,
            )
    table = {}
    for name, per_condition in results.items():
        stats, returns = {}, {}
        for condition, rows_per_seed in per_condition.items():
            stats[condition], returns[condition] = experiments.pool(domain, rows_per_seed)
        compare_with_baseline(stats, returns, "none")
        compare_with_baseline(stats, returns, "comm", conditions=("comm_population",))
        table[name] = stats
    return table


def corpus_source(domain, split, per_intent=0):
    """A corpus split as a message source; only the first ``per_intent`` phrasings of each intent if > 0."""
    source = MessageSource.from_corpus(domain, split)
    if per_intent:
        source = MessageSource(domain, {i: texts[:per_intent] for i, texts in source.phrasings.items()}, source.name)
    return source


def scenarios_section(args, agents, latents, pool):
    out = {}
    for domain in args.domains:
        test = corpus_source(domain, "test", args.phrasings_per_intent)
        settings = {name: (test, extra, None) for name, extra in SCENARIOS[domain].items()}
        main = {c: paths for c, paths in agents[domain].items() if c in MAIN_CONDITIONS}
        out[domain] = run_settings(args, domain, settings, main, latents, pool)
    return out


def partner_settings(test):
    """{(kind, level): (message source, env kwargs, partner)} around the ``test`` phrasings, with level 0 shared
    by all kinds."""
    settings = {("clean", 0.0): (test, {}, None)}
    for kind, levels in PARTNERS.items():
        for level in levels[1:]:
            if kind == "typos":
                settings[(kind, level)] = (noisy_source(test, typo_rate=level, seed=NOISE_SEED), {}, None)
            elif kind == "chatter":
                settings[(kind, level)] = (noisy_source(test, chatter_rate=level, seed=NOISE_SEED), {}, None)
            elif kind == "deception":
                settings[(kind, level)] = (test, {}, UnreliablePartner(deception=level))
            else:
                settings[(kind, level)] = (test, {}, UnreliablePartner(silence=level))
    return settings


def partners_section(args, agents, latents, pool):
    out = {}
    for domain in args.domains:
        settings = partner_settings(corpus_source(domain, "test", args.phrasings_per_intent))
        table = run_settings(args, domain, {f"{k}@{v:g}": s for (k, v), s in settings.items()}, agents[domain], latents, pool)
        curves = {}
        for kind, levels in PARTNERS.items():
            curves[kind] = {f"{level:g}": table["clean@0" if level == 0 else f"{kind}@{level:g}"] for level in levels}
        out[domain] = curves
    return out


def nearest_centroid_accuracy(train_x, train_y, test_x, test_y):
    from sklearn.neighbors import NearestCentroid

    return float((NearestCentroid().fit(train_x, train_y).predict(test_x) == np.asarray(test_y)).mean())


def plain_vae_path(vae_dir, domain, size):
    """The plain VAE of ``domain`` with a ``size``-d latent: <domain>_plain.pt if it has that size, else
    <domain>_plain_z<size>.pt if that has it; None if neither does."""
    for path in (Path(vae_dir) / f"{domain}_plain.pt", Path(vae_dir) / f"{domain}_plain_z{size}.pt"):
        if path.exists() and torch.load(path, map_location="cpu", weights_only=True)["config"]["latent_dim"] == size:
            return path
    return None


def encoder_names(args, domain):
    """The encoders compared: (label, checkpoint path) for every plain VAE latent size present, the
    intent-aware encoder and the robust one (vae_train.py --augment-copies), where present."""
    names = []
    for size in args.latent_sizes:
        path = plain_vae_path(args.vae_dir, domain, size)
        if path:
            names.append((f"plain VAE, {size}-d", str(path)))
    for path, label in (
        (Path(args.vae_dir) / f"{domain}.pt", "intent-aware (LoRA SBERT + VAE)"),
        (Path(args.vae_dir) / f"{domain}_robust.pt", "robust (noise-augmented LoRA SBERT + VAE)"),
    ):
        if path.exists():
            size = torch.load(path, map_location="cpu", weights_only=True)["config"]["latent_dim"]
            names.append((f"{label}, {size}-d", str(path)))
    return names


def encoders_section(args):
    """Held-out intent accuracy (nearest centroid fitted on the clean train split) on clean and noisy test
    wording, for keyword rules, frozen SBERT and each VAE encoder."""
    from envs.encoder import MessageEncoder
    from envs.keywords import KeywordIntentClassifier
    from envs.sbert import encode_texts

    out = {}
    for domain in args.domains:
        train = corpus_source(domain, "train", args.phrasings_per_intent)
        test = corpus_source(domain, "test", args.phrasings_per_intent)
        variants = {"clean": test}
        for level in PARTNERS["typos"][1:]:
            variants[f"typos {level:g}"] = noisy_source(test, typo_rate=level, seed=NOISE_SEED)
        variants["chatter 1"] = noisy_source(test, chatter_rate=1.0, seed=NOISE_SEED)
        for name, noise in HARDER_NOISE.items():
            variants[name] = noisy_source(test, seed=NOISE_SEED, **noise)

        def flat(source):
            return (
                [t for i in source.phrasings for t in source.phrasings[i]],
                [i for i in source.phrasings for _ in source.phrasings[i]],
            )

        train_texts, train_y = flat(train)
        rows = {}
        keywords = KeywordIntentClassifier(domain)
        rows["keyword rules (templated baseline)"] = {
            name: float(np.mean([p == y for p, y in zip(keywords.predict(flat(s)[0]), flat(s)[1])]))
            for name, s in variants.items()
        }
        encoders = encoder_names(args, domain)
        if encoders:  # frozen SBERT, no VAE: the embeddings themselves (computed once, shared by the plain VAEs)
            sbert = MessageEncoder(encoders[0][1])
            train_x = encode_texts(sbert.sbert, train_texts, 64)
            test_x = {name: encode_texts(sbert.sbert, flat(s)[0], 64) for name, s in variants.items()}
            rows[f"frozen SBERT ({sbert.sbert_model}, {train_x.shape[1]}-d, no VAE)"] = {
                name: nearest_centroid_accuracy(train_x, train_y, test_x[name], flat(s)[1]) for name, s in variants.items()
            }
        for label, path in encoders:
            encoder = MessageEncoder(path)
            if encoder.config.get("sbert_adapter"):  # its own fine-tuned SBERT
                train_z, test_z = encoder.encode(train_texts), {n: encoder.encode(flat(s)[0]) for n, s in variants.items()}
            else:
                train_z = encoder.encode_embeddings(train_x)
                test_z = {name: encoder.encode_embeddings(x) for name, x in test_x.items()}
            rows[label] = {
                name: nearest_centroid_accuracy(train_z, train_y, test_z[name], flat(s)[1]) for name, s in variants.items()
            }
        out[domain] = {
            "variants": list(variants),
            "encoders": rows,
            "n_test": len(flat(test)[0]),
            "examples": {name: flat(s)[0][:3] for name, s in variants.items()},
        }
        print(f"  {domain}: " + "; ".join(f"{k}: {v['clean']:.3f}" for k, v in rows.items()), flush=True)
    return out


def time_call(fn, repeats):
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return {"median_ms": float(np.median(times) * 1e3), "p90_ms": float(np.percentile(times, 90) * 1e3), "repeats": repeats}


def timing_section(args):
    """Per decision: the policy alone, + a cached message latent, + an uncached one (SBERT + VAE), and, if an
    endpoint is given, one LLM chat completion asking for the intent."""
    from envs.encoder import MessageEncoder
    from envs.partners import add_typos

    torch.set_num_threads(1)
    out = {"threads": 1}
    for domain in args.domains:
        script = experiments.script_of(domain).SCRIPT
        encoder = MessageEncoder(domain)
        test = MessageSource.from_corpus(domain, "test")
        texts = [t for ts in test.phrasings.values() for t in ts]
        run_args = script.Args(comm_mode="comm", vae_checkpoint=domain, message_dim=encoder.latent_dim)
        env = script.make_env(
            run_args.env_id,
            comm_mode="comm",
            source=test,
            encoder=encoder,
            message_every=run_args.message_every,
            message_dim=run_args.message_dim,
            env_kwargs=script.env_kwargs(run_args),
        )()
        obs_dim, n_actions = env.observation_space.shape[0], env.action_space.n  # the agents' own sizes
        env.close()
        agent = script.Agent(obs_dim, n_actions)
        base_obs = np.zeros(obs_dim - encoder.latent_dim, dtype=np.float32)
        rng = np.random.default_rng(0)
        fresh = iter([add_typos(t, 0.2, rng) + f" ({k})" for k, t in enumerate(texts * 50)])  # never seen before
        encoder.encode(texts[:1])

        @torch.no_grad()
        def decide(latent):
            obs = torch.as_tensor(np.concatenate([base_obs, latent]))[None]
            return int(agent.actor(obs).argmax(1).item())

        zeros = np.zeros(encoder.latent_dim, dtype=np.float32)
        out[domain] = {
            "policy only": time_call(lambda: decide(zeros), args.timing_repeats),
            "policy + cached latent (same message)": time_call(
                lambda: decide(encoder.encode_one(texts[0])), args.timing_repeats
            ),
            "policy + uncached latent (new message: SBERT + VAE)": time_call(
                lambda: decide(encoder.encode_one(next(fresh))), min(args.timing_repeats, 100)
            ),
        }
        if args.llm_base_url:
            out[domain]["LLM chat completion alone (the intent of the message)"] = time_llm(args, domain, texts)
    if not args.llm_base_url:
        out["llm"] = "not measured: no LLM endpoint given (--llm-base-url); none is reachable from our machine"
    return out


def time_llm(args, domain, texts):
    from envs.llm import Endpoint, chat_completion

    llm = Endpoint(args.llm_base_url, args.llm_model, args.llm_api_key_env)
    intents = ", ".join(INTENTS[domain])
    state = {"k": 0}

    def ask():
        text = texts[state["k"] % len(texts)]
        state["k"] += 1
        chat_completion(
            llm, [{"role": "user", "content": f"Message: {text}\nWhich of {intents} does it mean? Answer with one word."}]
        )

    return time_call(ask, min(args.timing_repeats, 20))


def train_missing(args):
    """Latent-size VAEs, then comm_population agents and agents of the other encoders (ENCODER_CONDITIONS, in
    --encoder-rl-domains) at the paper budgets, in one queue (Table 1's runner, envs.training), shipped to --agents-dir."""
    import subprocess
    import sys

    jobs = []
    for domain in args.domains:
        for size in args.latent_sizes:
            path = Path(args.vae_dir) / f"{domain}_plain_z{size}.pt"
            if path.exists() or plain_vae_path(args.vae_dir, domain, size):  # an existing file is never overwritten
                continue
            jobs.append([sys.executable, "vae_train.py", "--domain", domain, "--latent-dim", str(size), "--out", str(path)])
    for argv in jobs:
        print("training", " ".join(argv[1:]), flush=True)
        subprocess.run(argv, check=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    common = dict(
        presets=(args.preset,),
        jobs=args.jobs,
        runs_dir=args.runs_dir,
        agents_dir=args.agents_dir,
        ray_address=args.ray_address,
        total_timesteps=args.total_timesteps,
    )
    sweeps = [training.Sweep(domains=args.domains, conditions=("comm_population",), seeds=args.seeds, **common)]
    encoder_domains = tuple(d for d in args.domains if d in args.encoder_rl_domains)
    if encoder_domains and args.encoder_seeds:
        sweeps.append(
            training.Sweep(domains=encoder_domains, conditions=ENCODER_CONDITIONS, seeds=args.encoder_seeds, **common)
        )
    training.train(*sweeps)
    for sweep in sweeps:
        training.ship(sweep)


def encoder_rl_rows(result, domain):
    """[(encoder label, condition, {"clean" / "typos 0.1" / ... / "chatter 1": pooled stats})] of the agents
    trained with each message encoder, from the partners section (those present; [] unless at least one
    agent of ENCODER_CONDITIONS is among them)."""
    curves = result.get("partners", {}).get(domain)
    if not curves:
        return []
    paper = DOMAINS[domain].latent_dim
    rows = [("keyword rules (templated baseline)", "comm_keywords"), ("frozen SBERT, no VAE", "comm_sbert")]
    rows += [
        (f"plain VAE, {k}-d" + (", the paper's" if k == paper else ""), "comm_plain" if k == paper else f"comm_plain_z{k}")
        for k in experiments.PLAIN_LATENT_SIZES
    ]
    rows += [("intent-aware (ours)", "comm"), ("robust (ours, noise-augmented)", "comm_robust")]
    variants = {
        ("clean" if level == "0" else f"{kind} {level}"): per_condition
        for kind in ("typos", "chatter")
        for level, per_condition in curves[kind].items()
        if not (kind == "chatter" and level == "0")
    }
    found = [
        (label, condition, {v: per_condition[condition] for v, per_condition in variants.items()})
        for label, condition in rows
        if condition in variants["clean"]
    ]
    return found if any(condition in ENCODER_CONDITIONS for _, condition, _ in found) else []


def fmt(row, facts=()):
    if row is None:
        return "—"
    vs = row.get("vs_none")
    text = f"{row['mean']:.2f} +- {row['se']:.2f}"
    for fact in facts:
        text += f" ({fact} {row[fact]:.2f})" if fact in row else ""  # results made before the fact existed
    if vs:
        text += f"; d {vs['cohens_d']:.2f}, p {vs['p_value']:.1g}"
    return text


def markdown(result) -> str:
    """robustness.md: where each part came from, then a table per section and domain."""
    lines = [
        "# Robustness of the shipped agents and encoders",
        "",
        "Made by `python robustness.py` (sections, domains, commit and settings of each part below). RL rows: "
        "greedy episodes per agent and setting, balanced over intents, pooled over the agents' seeds; mean +- "
        "SE of the return, Cohen's d and Welch p against `none` in the same setting.",
        "",
    ]
    for section, per_domain in result.get("runs", {}).items():
        for domain, run in per_domain.items():
            settings = (
                f", {run['episodes']} episodes per agent and setting from seed {run['eval_seed']}" if "episodes" in run else ""
            )
            if "preset" in run:
                settings += f", agents of the {run['preset']} preset"
            if run.get("phrasings_per_intent"):
                settings += f", the first {run['phrasings_per_intent']} phrasings of each intent only"
            lines.append(f"- {section} / {domain}: commit {run['commit'][:12]}, {run['date']}{settings}")
    lines.append("")
    for domain, block in result.get("scenarios", {}).items():
        lines += scenarios_lines(domain, block)
    for domain, curves in result.get("partners", {}).items():
        lines += partners_lines(domain, curves)
    for domain, block in result.get("encoders", {}).items():
        lines += encoders_lines(domain, block)
    for domain in result.get("partners", {}):
        lines += encoder_rl_lines(domain, encoder_rl_rows(result, domain))
    if result.get("timing"):
        lines += timing_lines(result["timing"])
    return "\n".join(lines)


def scenarios_lines(domain, block) -> list[str]:
    """Unseen scenarios: a row per scenario, a column per condition present."""
    facts = DOMAINS[domain].facts[:1]
    present = [c for c in MAIN_CONDITIONS if any(c in row for row in block.values())]
    lines = [
        f"## Unseen scenarios: {domain}",
        "",
        "| scenario | " + " | ".join(present) + " |",
        "|---|" + "---|" * len(present),
    ]
    for name, row in block.items():
        lines.append(f"| {name} | " + " | ".join(fmt(row.get(c), facts) for c in present) + " |")
    return lines + [""]


def partners_lines(domain, curves) -> list[str]:
    """Unreliable partners: a row per kind and level (the clean partner once), and population vs perfect-partner
    training under deception."""
    present = [c for c in MAIN_CONDITIONS if any(c in row for level in curves.values() for row in level.values())]
    lines = [
        f"## Unreliable partners: {domain} (unseen wording)",
        "",
        "| partner | level | " + " | ".join(present) + " |",
        "|---|---|" + "---|" * len(present),
    ]
    for kind, levels in curves.items():
        for level, row in levels.items():
            if kind != "typos" and level == "0":
                continue  # the clean partner is listed once, as typos 0
            lines.append(
                f"| {'clean' if level == '0' else kind} | {level} | " + " | ".join(fmt(row.get(c)) for c in present) + " |"
            )
    if "comm_population" in present:
        lines += [
            "",
            "Population-trained (`comm_population`, deception drawn per episode from [0, 0.5]) vs "
            "perfect-partner `comm` agents under deception:",
            "",
            "| deception | comm_population - comm | d | p |",
            "|---|---|---|---|",
        ]
        for level, row in curves["deception"].items():
            vs = row.get("comm_population", {}).get("vs_comm")
            if vs:
                lines.append(f"| {level} | {vs['mean_difference']:.2f} | {vs['cohens_d']:.2f} | {vs['p_value']:.2g} |")
    return lines + [""]


def encoders_lines(domain, block) -> list[str]:
    """Held-out intent accuracy of every encoder on clean and corrupted test wording."""
    lines = [
        f"## Encoders: {domain}, held-out intent accuracy (nearest centroid from the train split)",
        "",
        f"{block['n_test']} test phrasings (unseen wording), clean and corrupted (typos per letter, "
        "chatter = an irrelevant sentence added to every message).",
        "",
        "| encoder | " + " | ".join(block["variants"]) + " |",
        "|---|" + "---|" * len(block["variants"]),
    ]
    for name, accuracy in block["encoders"].items():
        lines.append(f"| {name} | " + " | ".join(f"{accuracy[v]:.3f}" for v in block["variants"]) + " |")
    return lines + [""]


def encoder_rl_lines(domain, rl_rows) -> list[str]:
    """The RL return of the agents trained with each encoder (``encoder_rl_rows``); nothing if there are none."""
    if not rl_rows:
        return []
    variants = list(rl_rows[0][2])
    lines = [
        f"## Encoders: {domain}, RL evaluation return of agents trained with each encoder (unseen wording)",
        "",
        "From the partners section (same episodes); mean +- SE, pooled over seeds; d and p: clean, against `none`.",
        "",
        "| encoder (condition) | seeds | " + " | ".join(variants) + " | d vs none | p |",
        "|---|---|" + "---|" * (len(variants) + 2),
    ]
    for label, condition, stats in rl_rows:
        vs = stats["clean"].get("vs_none") or {}
        lines.append(
            f"| {label} (`{condition}`) | {stats['clean']['seeds']} | "
            + " | ".join(f"{stats[v]['mean']:.2f} +- {stats[v]['se']:.2f}" for v in variants)
            + f" | {vs.get('cohens_d', float('nan')):.2f} | {vs.get('p_value', float('nan')):.2g} |"
        )
    return lines + [""]


def timing_lines(timing) -> list[str]:
    """Decision-loop latency per domain, and whether an LLM call was timed."""
    lines = [
        "## Decision-loop latency (one thread)",
        "",
        "| domain | per decision | median ms | p90 ms |",
        "|---|---|---|---|",
    ]
    for domain in [d for d, v in timing.items() if isinstance(v, dict)]:
        for name, t in timing[domain].items():
            lines.append(f"| {domain} | {name} | {t['median_ms']:.3f} | {t['p90_ms']:.3f} |")
    if "llm" in timing:
        lines += ["", f"LLM: {timing['llm']}."]
    return lines + [""]


def plot_partners(result, args, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    partners = result["partners"]
    fig, axes = plt.subplots(len(partners), len(PARTNERS), figsize=(4 * len(PARTNERS), 3.4 * len(partners)), squeeze=False)
    for ax_row, (domain, curves) in zip(axes, partners.items()):
        for ax, (kind, levels) in zip(ax_row, curves.items()):
            x = [float(level) for level in levels]
            for condition in MAIN_CONDITIONS:
                rows = [levels[level].get(condition) for level in levels]
                if any(r is None for r in rows):
                    continue
                mean, se = np.array([r["mean"] for r in rows]), np.array([r["se"] for r in rows])
                ax.plot(x, mean, marker="o", label=condition)
                ax.fill_between(x, mean - se, mean + se, alpha=0.2)
            ax.set_title(f"{domain}: {kind}")
            ax.set_xlabel(
                {
                    "typos": "typo rate per letter",
                    "chatter": "chatter probability",
                    "deception": "deception probability",
                    "silence": "silence probability",
                }[kind]
            )
            ax.set_ylabel("evaluation return")
        ax_row[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_encoders(result, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    blocks = result["encoders"]
    rl = {domain: rows for domain in blocks if (rows := encoder_rl_rows(result, domain))}
    fig, axes = plt.subplots(1 + bool(rl), len(blocks), figsize=(6 * len(blocks), 4 * (1 + bool(rl))), squeeze=False)
    for ax, domain in zip(axes[-1], blocks):
        if not rl:
            break
        if domain not in rl:
            ax.set_axis_off()
            continue
        for label, condition, stats in rl[domain]:
            variants = [v for v in stats if v == "clean" or v.startswith("typos")]
            x = [0.0] + [float(v.split()[1]) for v in variants[1:]]
            mean = np.array([stats[v]["mean"] for v in variants])
            se = np.array([stats[v]["se"] for v in variants])
            ax.plot(x, mean, marker="o", label=label)
            ax.fill_between(x, mean - se, mean + se, alpha=0.2)
        none = result["partners"][domain]["typos"]["0"].get("none")
        if none:
            ax.axhline(none["mean"], color="grey", linestyle=":", label="none (no message)")
        ax.set_title(f"{domain}: RL return of agents trained with each encoder")
        ax.set_xlabel("typo rate per letter")
        ax.set_ylabel("evaluation return")
        ax.legend(fontsize=7)
    for ax, (domain, block) in zip(axes[0], blocks.items()):
        variants = [v for v in block["variants"] if v == "clean" or v.startswith("typos")]
        x = [0.0] + [float(v.split()[1]) for v in variants[1:]]
        for name, accuracy in block["encoders"].items():
            ax.plot(x, [accuracy[v] for v in variants], marker="o", label=name)
        ax.axhline(1 / len(INTENTS[domain]), color="grey", linestyle=":", label="chance")
        ax.set_title(f"{domain}: held-out intent accuracy")
        ax.set_xlabel("typo rate per letter")
        ax.set_ylabel("accuracy (nearest centroid)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


if __name__ == "__main__":
    args = tyro.cli(Args, description=__doc__)
    with bad_input_exits():  # every count and the Ray address checked before anything runs
        check_at_least(args, {"episodes": 1, "jobs": 1, "timing_repeats": 1, "seeds": 0, "encoder_seeds": 0})
        check_at_least(args, {"eval_seed": 0, "total_timesteps": 0, "phrasings_per_intent": 0})
        if args.train:
            check_ray_address(args.ray_address)
    if not args.out_dir:
        args.out_dir = default_out_dir(args)
    if args.train:
        train_missing(args)
    start = time.time()
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    previous = out / "robustness.json"
    result = json.loads(previous.read_text()) if args.keep_previous and previous.exists() else {}
    result.update({"scenarios_defined": SCENARIOS, "partner_levels": PARTNERS})
    run = {"commit": git_commit(), "date": time.strftime("%Y-%m-%d %H:%M")}
    if args.phrasings_per_intent:
        run["phrasings_per_intent"] = args.phrasings_per_intent
    new = {}
    rl_sections = [s for s in ("scenarios", "partners") if s in args.sections]
    if rl_sections:
        agents = {domain: agent_paths(args, domain) for domain in args.domains}
        missing = experiments.missing_agents(agents, [(d, d) for d in args.domains], args.conditions)
        if not any(agents.values()):
            raise SystemExit(
                f"no agents in {args.agents_dir} for {args.domains} x {args.conditions} (python table1.py --ship, or --train)"
            )
        if missing:
            print("no agents for", ", ".join(missing), "(skipped)")
        latents = Latents()
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            for section in rl_sections:
                print(f"{section}:", flush=True)
                new[section] = (scenarios_section if section == "scenarios" else partners_section)(args, agents, latents, pool)
                for domain in args.domains:
                    result.setdefault("runs", {}).setdefault(section, {})[domain] = {
                        **run,
                        "episodes": args.episodes,
                        "eval_seed": args.eval_seed,
                        "preset": args.preset,
                        "agents": {c: [Path(p).name for p in ps] for c, ps in agents[domain].items()},
                        "missing": [m for m in missing if m.startswith(domain + "/")],
                    }
    if "encoders" in args.sections:
        print("encoders:", flush=True)
        new["encoders"] = encoders_section(args)
    if "timing" in args.sections:
        print("timing:", flush=True)
        new["timing"] = timing_section(args)
    for section, per_domain in new.items():  # only what this run recomputed replaces earlier results
        result.setdefault(section, {}).update(per_domain)
        if section not in rl_sections:
            for domain in args.domains:
                result.setdefault("runs", {}).setdefault(section, {})[domain] = dict(run)
    result["wall_time_s"] = round(time.time() - start, 1)
    text = markdown(result)
    (out / "robustness.md").write_text(text)
    write_json_atomic(out / "robustness.json", result)
    print(text)
    plots = []
    if "partners" in result:
        plots.append(plot_partners(result, args, out / "robustness_partners.png"))
    if "encoders" in result:
        plots.append(plot_encoders(result, out / "robustness_encoders.png"))
    print(
        f"wrote {out / 'robustness.md'}, {out / 'robustness.json'}"
        + "".join(f", {p}" for p in plots)
        + f" ({time.time() - start:.0f} s)"
    )
