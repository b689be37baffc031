"""Stage 1a: the message corpus and its Sentence-BERT embeddings.

    python gen_messages.py --domain lander      # validate data/messages/lander.json -> data/embeddings/lander.npz
    python gen_messages.py --domain merge --backend openai --base-url http://localhost:8000/v1 \
        --model my-model --n-per-intent 20     # ask an LLM for 20 new phrasings per intent -> a draft file
    python gen_messages.py --domain merge --backend file --input runs/drafts/merge_<time>.json --split auto
                                               # merge a reviewed draft into the corpus, re-embed, re-record

The default backend uses the shipped corpus as it is and works offline. The ``openai`` backend talks to
any OpenAI-compatible chat-completions endpoint (a local vLLM / llama.cpp / Ollama server, or a hosted
API, key from ``$OPENAI_API_KEY`` or ``--api-key-env``) and writes the new phrasings, vetted and free of
duplicates, to a draft file (``--drafts-dir``) after every reply, so a crash or Ctrl-C loses nothing already
received; the corpus is not touched. Merging a draft (or any file of phrasings) is its own step, ``--backend
file``: it adds them to the split(s) asked for, re-embeds the corpus and, for the tracked corpus under
``data/``, re-records its files in ``data/MANIFEST.json``. Embeddings are recomputed only when the corpus or the
SBERT model changed (content hash).
"""

from __future__ import annotations

import datetime
import json
import math
import random
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

from envs.cli import InputError, bad_input_exits, quote
from envs.domains import CORPORA, CorpusName
from envs.embeddings import embedding_hash, embeddings_path, load_embeddings, write_embeddings
from envs.files import write_json_atomic
from envs.llm import chat_completion
from envs.messages import (
    INTENTS,
    MAX_MESSAGE_CHARS,
    CorpusError,
    corpus_path,
    flatten,
    load_corpus,
    normalise,
    validate_message,
)
from envs.sbert import DEFAULT_SBERT, embed


@dataclass
class Args:
    domain: CorpusName = "lander"
    """which corpus: data/messages/<domain>.json"""
    backend: Literal["corpus", "openai", "file"] = "corpus"
    """corpus: use the corpus as it is (offline); openai: first ask an OpenAI-compatible endpoint for new
    phrasings; file: first merge phrasings from --input (e.g. LLM output saved from a chat session)"""
    messages_dir: str = "data/messages"
    """folder of the corpus files"""
    embeddings_dir: str = "data/embeddings"
    """folder of the embedding files"""
    sbert_model: str = DEFAULT_SBERT
    """Sentence-BERT model: the packaged default, any sentence-transformers name in your local cache, or a path"""
    force: bool = False
    """recompute the embeddings even if the content hash says they are up to date"""
    check_sizes: bool = True
    """enforce the shipped-corpus minimums (150 phrasings per intent, 30 in a tutorial domain; a third held out); off for
    small corpora"""
    debug: bool = False
    """on bad input (a corpus or --input file that breaks a rule) show the traceback too (or SEEDS_DEBUG=1)"""

    # file backend
    input: str = ""
    """JSON file {"<intent>": ["text" or {"text": ..., "style": ...}, ...]} to merge into the corpus, or a draft of
    the openai backend"""

    # openai backend
    drafts_dir: str = "runs/drafts"
    """where the openai backend writes its draft, <domain>_<UTC time>.json, for review before --backend file"""
    base_url: str = ""
    """OpenAI-compatible API root, e.g. http://localhost:8000/v1 (/chat/completions is appended)"""
    model: str = ""
    """model name sent to the endpoint"""
    api_key_env: str = "OPENAI_API_KEY"
    """environment variable holding the API key (unset: no Authorization header, fine for local servers)"""
    n_per_intent: int = 20
    """new phrasings wanted per intent"""
    split: Literal["train", "test", "auto"] = "train"
    """the split merged phrasings join (the other split is not touched); auto: hold out --test-fraction of each
    style"""
    test_fraction: float = 1 / 3
    """with --split auto: the share of new phrasings (of each style tag) held out as unseen wording"""
    note: str = ""
    """a note on how these phrasings were made, kept in the corpus provenance"""
    intents: tuple[str, ...] = ()
    """only these intents (default: all intents of the domain)"""
    temperature: float = 1.0
    """sampling temperature: high, because diversity of wording is the point"""
    max_rounds: int = 3
    """requests per intent at most, to top up after duplicates and invalid lines"""
    max_retries: int = 5
    """retries of one request after an error or a time-out"""
    retry_backoff: float = 2.0
    """seconds before the first retry; doubled after each"""
    timeout: float = 60.0
    """seconds to wait for one reply"""
    seed: int = 0
    """seed for the choice of example phrasings shown to the LLM"""


# What the LLM is told about each domain and intent is the domain's brief and intent_briefs (envs/domains); this is
# what it is told about every one of them.
STYLE_BRIEF = (
    "Vary the wording as real people would: terse and long, imperative and descriptive, warnings, indirect "
    "statements, negations, synonyms for the key words (the direction, the hazard, the dish), casual slang, "
    "realistic typos, ALL CAPS, and messages of two or three sentences."
)


def build_prompt(domain: str, intent: str, n: int, examples: list[str]) -> list[dict]:
    shown = "".join(f"- {e}\n" for e in examples)
    user = (
        f"{CORPORA[domain].brief}\n\nWrite {n} new, distinct messages the partner could send when "
        f"{CORPORA[domain].intent_briefs[intent]}. {STYLE_BRIEF} Each message is one line of at most "
        f"{MAX_MESSAGE_CHARS} characters and must be unambiguous about its meaning.\n\n"
        + (f"Examples of the kind of message wanted (do not repeat them):\n{shown}\n" if examples else "")
        + "Reply with a JSON list of strings and nothing else."
    )
    return [
        {"role": "system", "content": "You write diverse, realistic radio messages for a simulation data set."},
        {"role": "user", "content": user},
    ]


def parse_reply(content: str) -> list:
    """Candidate phrasings from an LLM reply: a JSON list (also inside a code fence or prose), else one per line.

    Items come back as they are (possibly not strings); validation happens afterwards.
    """
    text = content.strip()
    fenced = re.search(r"```[\w+-]*[ \t]*\n?(.*?)```", text, re.DOTALL)  # its language tag is not a phrasing
    if fenced:
        text = fenced.group(1).strip()
    candidates = [text]
    if "[" in text and "]" in text:
        candidates.append(text[text.find("[") : text.rfind("]") + 1])
    for candidate in candidates:
        try:
            data = json.loads(candidate)
        except json.JSONDecodeError:
            continue
        if isinstance(data, dict):  # {"messages": [...]} and the like
            data = next((v for v in data.values() if isinstance(v, list)), None)
        if isinstance(data, list):
            items = [x.get("text", x) if isinstance(x, dict) else x for x in data]
            return [x.strip() if isinstance(x, str) else x for x in items]
    lines = []
    for line in text.splitlines():
        line = re.sub(r"^\s*(?:[-*\u2022]|\d+[.):]|\(\d+\))\s+", "", line).strip()
        if len(line) >= 2 and line[0] == line[-1] and line[0] in "\"'":
            line = line[1:-1].strip()
        if line and not line.endswith(":"):  # skip "Here are 20 messages:" preambles
            lines.append(line)
    return lines


CODE_TAGS = {"json", "python", "py", "bash", "sh", "shell", "javascript", "js", "text", "txt", "markdown", "md", "yaml"}
# a reply that is not phrasings: a refusal, an apology, code (a call, an assignment, a statement, braces)
REFUSAL = re.compile(
    r"\b(?:I'?m sorry|I am sorry|as an AI|as a language model|I (?:cannot|can ?not|can't|won't|am unable to|'m unable to) "
    r"(?:help|assist|comply|provide|create|generate|write|do that|fulfil))",
    re.IGNORECASE,
)
PREAMBLE = re.compile(r"(?:sure|certainly|of course|here (?:are|is|you go))\b", re.IGNORECASE)
CODE = re.compile(
    r"^(?:import |from \S+ import |def |class |return\b|print\(|#include|\$ )|^[\w.]+\(.*\)$|^\w+ ?=[^=]|[{};]$|^[{}\[\]]|`",
)


def reply_problem(item) -> str | None:
    """Why ``item`` of a chat reply is not a phrasing to add, or None: the corpus rules (``validate_message``),
    and what a model says instead of phrasings (a code-fence tag, a line of code, a refusal)."""
    problem = validate_message(item)
    if problem is not None:
        return problem
    if item.lower().strip("`") in CODE_TAGS:
        return "a code-fence tag"
    if CODE.search(item):
        return "code, not a message"
    if REFUSAL.search(item):
        return "a refusal, not a message"
    if PREAMBLE.match(item):
        return "the model's preamble, not a message"
    return None


def vet_reply(content: str) -> tuple[list[str], list[tuple[object, str]]]:
    """(the phrasings of a chat reply, [(each rejected item, why)]): every item of ``parse_reply`` that breaks a
    rule of ``reply_problem``, and every line of a code block in another language than JSON, is rejected."""
    in_code = {}  # a line of a code block -> the block's language
    for tag, block in re.findall(r"```([\w+-]*)[ \t]*\n?(.*?)```", content, re.DOTALL):
        if tag.lower() not in ("", "json"):
            in_code.update({line.strip(): tag for line in block.splitlines()})
    accepted, rejected = [], []
    for item in parse_reply(content):
        problem = f"in a ```{in_code[item]} code block" if isinstance(item, str) and item in in_code else None
        problem = problem or reply_problem(item)
        if problem:
            rejected.append((item, problem))
        else:
            accepted.append(item)
    return accepted, rejected


def new_phrasings(items: list, seen: set, limit: int | None = None) -> tuple[list, int, int]:
    """The valid ``(text, style)`` items that are new (at most ``limit``), and the numbers of duplicates and of
    invalid ones dropped. ``seen`` holds the normalised form of every phrasing so far and is updated, so
    duplicates are caught across intents, splits and replies."""
    fresh, dropped_duplicate, dropped_invalid = [], 0, 0
    for text, style in items:
        if validate_message(text) is not None:
            dropped_invalid += 1
        elif normalise(text) in seen:
            dropped_duplicate += 1
        elif limit is None or len(fresh) < limit:
            seen.add(normalise(text))
            fresh.append((text, style))
    return fresh, dropped_duplicate, dropped_invalid


def merge_phrasings(corpus: dict, intent: str, items: list, args: Args, rng: random.Random, seen: set) -> dict:
    """Add the valid, new ``(text, style)`` items to one split, or both for ``--split auto``; returns counts of what
    was added and dropped (``new_phrasings``)."""
    fresh, dropped_duplicate, dropped_invalid = new_phrasings(items, seen)
    by_split = {"train": [], "test": []}
    if args.split == "auto":  # hold out a share of every style, so both splits cover every kind of wording
        by_style: dict[str, list[str]] = {}
        for text, style in fresh:
            by_style.setdefault(style, []).append(text)
        for texts in by_style.values():
            rng.shuffle(texts)
            n_test = math.ceil(len(texts) * args.test_fraction)
            by_split["test"] += texts[:n_test]
            by_split["train"] += texts[n_test:]
    else:
        by_split[args.split] = [text for text, _ in fresh]
    for split, texts in by_split.items():
        corpus["intents"][intent][split].extend(texts)
    return {
        "train": len(by_split["train"]),
        "test": len(by_split["test"]),
        "duplicates": dropped_duplicate,
        "invalid": dropped_invalid,
    }


def read_input_file(path: str, domain: str) -> tuple[dict[str, list[tuple[str, str]]], dict | None]:
    """``{"<intent>": ["text" | {"text": ..., "style": ...}, ...]}``, or a draft of the openai backend
    (``{"draft_of": domain, "provenance": {...}, "intents": {...}}``) -> (``{intent: [(text, style), ...]}``, the
    draft's provenance or None)."""
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CorpusError(f"{path}: not JSON ({exc})") from None
    provenance = None
    if isinstance(data, dict) and "draft_of" in data:
        if data["draft_of"] != domain:
            raise CorpusError(f"{path}: a draft of the {data['draft_of']} corpus, not of {domain}")
        data, provenance = data.get("intents"), data.get("provenance")
    if not isinstance(data, dict) or set(data) - set(INTENTS[domain]):
        raise CorpusError(f"{path}: expected an object keyed by intents of {domain}: {list(INTENTS[domain])}")
    out = {}
    for intent, items in data.items():
        if not isinstance(items, list):
            raise CorpusError(f"{path}: {intent} must be a list")
        pairs = [(x.get("text"), str(x.get("style", ""))) if isinstance(x, dict) else (x, "") for x in items]
        out[intent] = [(text.strip() if isinstance(text, str) else text, style) for text, style in pairs]
    return out, provenance


def existing_corpus(args: Args) -> dict:
    """The corpus --domain names (a new, empty one if there is none yet)."""
    path = corpus_path(args.domain, args.messages_dir)
    if path.exists():
        return load_corpus(args.domain, args.messages_dir, check_sizes=False)
    print(f"starting a new corpus at {path}")
    return {"domain": args.domain, "intents": {i: {"train": [], "test": []} for i in INTENTS[args.domain]}, "provenance": {}}


def chosen_intents(args: Args, available=None) -> tuple[str, ...]:
    intents = args.intents or (tuple(available) if available else INTENTS[args.domain])
    unknown = set(intents) - set(INTENTS[args.domain])
    if unknown:
        raise InputError(f"unknown intents {sorted(unknown)} for {args.domain}; known: {list(INTENTS[args.domain])}")
    return intents


def ask_llm(args: Args) -> Path:
    """New phrasings from the LLM endpoint, vetted and new to the corpus, into a draft file written after every
    reply; the corpus is not touched. Returns the draft's path."""
    if not (args.base_url and args.model):
        raise InputError("the openai backend needs --base-url and --model")
    corpus = existing_corpus(args)
    intents = chosen_intents(args)
    stamp = datetime.datetime.now(datetime.UTC)
    draft_path = Path(args.drafts_dir) / f"{args.domain}_{stamp.strftime('%Y%m%dT%H%M%SZ')}.json"
    if draft_path.exists():
        raise InputError(f"{draft_path} exists already; wait a second or give another --drafts-dir")
    seen = {normalise(text) for text in flatten(corpus)[0]}
    rng = random.Random(args.seed)
    provenance = {
        "date": stamp.isoformat(timespec="seconds"),
        "backend": "openai",
        "base_url": args.base_url,
        "model": args.model,
        "temperature": args.temperature,
        "seed": args.seed,
        **({"note": args.note} if args.note else {}),
    }
    draft = {"draft_of": args.domain, "provenance": provenance, "intents": {}}
    for intent in intents:
        totals = {"new": 0, "duplicates": 0, "invalid": 0}
        draft["intents"][intent] = []
        for round_ in range(args.max_rounds):
            wanted = args.n_per_intent - totals["new"]
            if wanted <= 0:
                break
            print(f"  {intent}: asking for {wanted} phrasings (round {round_ + 1}/{args.max_rounds})", flush=True)
            examples = rng.sample(corpus["intents"][intent]["train"], min(8, len(corpus["intents"][intent]["train"])))
            reply, rejected = vet_reply(chat_completion(args, build_prompt(args.domain, intent, wanted, examples)))
            for item, why in rejected:  # listed, so a model that answers off the format is seen at once
                print(f"    rejected {quote(item)}: {why}", flush=True)
            if not reply:  # nothing of it reaches the draft
                raise RuntimeError(
                    f"{args.base_url}: the reply for {intent} has no phrasing ({len(rejected)} items rejected, "
                    f"listed above); {args.model} did not answer with a JSON list of messages"
                )
            fresh, duplicates, invalid = new_phrasings([(text, "") for text in reply], seen, limit=wanted)
            draft["intents"][intent] += [text for text, _ in fresh]
            totals["new"] += len(fresh)
            totals["duplicates"] += duplicates
            totals["invalid"] += invalid + len(rejected)
            draft_path.parent.mkdir(parents=True, exist_ok=True)
            write_json_atomic(draft_path, draft)
        print(
            f"  {intent}: {totals['new']} new phrasings (dropped {totals['duplicates']} duplicates, "
            f"{totals['invalid']} invalid)",
            flush=True,
        )
    n = sum(map(len, draft["intents"].values()))
    print(
        f"wrote {n} new phrasings to {draft_path}; the corpus is unchanged. Read them, delete what you would not "
        f"keep, then merge: python gen_messages.py --domain {args.domain} --backend file --input {draft_path} "
        "--split auto"
    )
    return draft_path


def merge_file(args: Args) -> None:
    """Merge the phrasings of --input (a draft or a file of your own) into the corpus, written atomically."""
    if not args.input:
        raise InputError("the file backend needs --input FILE.json")
    from_file, draft_provenance = read_input_file(args.input, args.domain)
    corpus = existing_corpus(args)
    seen = {normalise(text) for text in flatten(corpus)[0]}
    rng = random.Random(args.seed)
    record = {
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "backend": "file",
        "input": args.input,
        "split": args.split,
        "seed": args.seed,
        "added": {},
    }
    if args.split == "auto":
        record.update(test_fraction=args.test_fraction, split_rule="stratified by style tag")
    if draft_provenance:
        record["draft"] = draft_provenance  # the model and endpoint that wrote the phrasings
    if args.note:
        record["note"] = args.note
    corpus["provenance"].setdefault("history", []).append(record)
    for intent in chosen_intents(args, from_file):
        counts = merge_phrasings(corpus, intent, from_file.get(intent, []), args, rng, seen)
        record["added"][intent] = {"train": counts["train"], "test": counts["test"]}
        print(
            f"  {intent}: +{counts['train']} train, +{counts['test']} test "
            f"(dropped {counts['duplicates']} duplicates, {counts['invalid']} invalid)",
            flush=True,
        )
    write_json_atomic(corpus_path(args.domain, args.messages_dir), corpus)


def record_in_manifest(args: Args) -> None:
    """Re-record the corpus and its embeddings in data/MANIFEST.json when they are the tracked ones, saying so."""
    from envs.manifest import DATA_DIR, record_files

    changed = [corpus_path(args.domain, args.messages_dir), embeddings_path(args.domain, args.embeddings_dir)]
    if all(Path(path).resolve().is_relative_to(DATA_DIR) for path in changed):
        manifest = record_files(changed)
        print(f"re-recorded {', '.join(str(p) for p in changed)} in {manifest}; commit them together")


def write_embeddings_if_stale(args: Args) -> bool:
    corpus = load_corpus(args.domain, args.messages_dir, check_sizes=args.check_sizes)
    texts = flatten(corpus)[0]
    counts = ", ".join(
        f"{intent} {len(splits['train'])}/{len(splits['test'])}" for intent, splits in corpus["intents"].items()
    )
    print(f"{args.domain} corpus is valid: {len(texts)} phrasings (train/test per intent: {counts})")
    out = embeddings_path(args.domain, args.embeddings_dir)
    content_hash = embedding_hash(corpus, args.sbert_model)
    if out.exists() and not args.force and load_embeddings(out)["content_hash"] == content_hash:
        print(f"{out} is up to date (content hash {content_hash[:12]}); --force recomputes it")
        return False
    start = time.time()
    print(f"embedding {len(texts)} phrasings with {args.sbert_model} ...", flush=True)
    vectors = embed(texts, args.sbert_model)
    write_embeddings(out, corpus, args.sbert_model, vectors)
    print(f"wrote {out}: {vectors.shape[0]} x {vectors.shape[1]} in {time.time() - start:.1f}s")
    return True


if __name__ == "__main__":
    args = tyro.cli(Args, description=__doc__)
    with bad_input_exits(args.debug):  # a corpus or --input file that breaks a rule (CorpusError): exit code 2
        try:
            if args.backend == "openai":
                ask_llm(args)  # a draft; the corpus and its embeddings stay as they are
                sys.exit(0)
            if args.backend == "file":
                merge_file(args)
            if write_embeddings_if_stale(args) or args.backend == "file":
                record_in_manifest(args)
        except (RuntimeError, OSError) as exc:  # the endpoint or the disk failed, not the input: exit code 1
            print(f"error: {exc}", file=sys.stderr)
            sys.exit(1)
