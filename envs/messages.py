"""Message corpora (Stage 1 data).

A corpus lives in ``data/messages/<domain>.json``::

    {"domain": "lander",
     "intents": {"left": {"train": ["..."], "test": ["..."]}, ...},
     "provenance": {...}}

The intents of each domain are a fixed contract (``INTENTS``, from ``envs.domains``): the envs' partners speak them
and the evaluations score them. ``test`` phrasings are the "unseen wording" of the paper: they are never used
to train the VAE or a policy, and no phrasing may appear in both splits, also after normalisation
(``normalise``). Their Sentence-BERT embeddings are ``envs.embeddings``; the model, ``envs.sbert``.
"""

from __future__ import annotations

import json
import re
import string
import unicodedata
from pathlib import Path

from envs.cli import InputError, quote
from envs.domains import CORPORA
from envs.files import REPO_ROOT

# the intents of each corpus, as its domain defines them (envs/domains/<domain>.py)
INTENTS = {name: domain.intents for name, domain in CORPORA.items()}
SPLITS = ("train", "test")
MIN_PHRASINGS_PER_INTENT = 150
MIN_TUTORIAL_PHRASINGS_PER_INTENT = 30  # a tutorial domain's hand-written corpus (envs.domains.base.Domain.tutorial)
MIN_TEST_FRACTION = 1 / 3
MAX_MESSAGE_CHARS = 300  # a radio message, not an essay; longer LLM replies are rejected
# a user's messages file (--eval-messages, --train-messages, table1.py --messages): what SBERT encodes in about a
# minute and a half on one core; a larger one is refused before it is read
MAX_FILE_BYTES = 5_000_000
MAX_FILE_PHRASINGS = 10_000
MESSAGES_DIR = REPO_ROOT / "data" / "messages"
_PUNCTUATION = re.compile(rf"[{re.escape(string.punctuation)}\u2018\u2019\u201c\u201d\u2026\u2013\u2014]")


# Left/right mirror images, for counterfactual augmentation of the left and right intents of both domains
# (vae_train.py --finetune-mirror): "keep right, the left is hot" (left) <-> "keep left, the right is hot" (right).
MIRRORED_INTENTS = {"left": "right", "right": "left"}
_MIRROR_WORDS = {
    "left": "right",
    "leftward": "rightward",
    "leftwards": "rightwards",
    "port": "starboard",
    "west": "east",
    "western": "eastern",
    "westward": "eastward",
    "westerly": "easterly",
    "nine": "three",
}


_MIRROR_WORDS.update({v: k for k, v in list(_MIRROR_WORDS.items())})
_MIRROR_PATTERN = re.compile(r"\b(" + "|".join(sorted(_MIRROR_WORDS, key=len, reverse=True)) + r")\b", re.IGNORECASE)


# "right" that is not a direction; a phrasing with one of these is not mirrored rather than mirrored wrongly
_NOT_A_DIRECTION = re.compile(
    r"\b(all right|right (now|away|there|here|above|over|on top|through|at the|in the))\b", re.IGNORECASE
)


def mirror_phrasing(text: str) -> str | None:
    """``text`` with left and right (port/starboard, west/east, nine/three o'clock) swapped, case kept.

    None if the phrasing names no side in words we can swap, or uses "right" in another sense.
    """
    if _NOT_A_DIRECTION.search(text) or not _MIRROR_PATTERN.search(text):
        return None

    def swap(match: re.Match) -> str:
        word = match.group(0)
        mirrored = _MIRROR_WORDS[word.lower()]
        if word.isupper():
            return mirrored.upper()
        return mirrored.capitalize() if word[0].isupper() else mirrored

    return _MIRROR_PATTERN.sub(swap, text)


class CorpusError(InputError):
    """A corpus file that breaks the schema or the split rules."""


def normalise(text: str) -> str:
    """The form used to detect duplicates and leakage: NFKC, lower case, no punctuation, single spaces."""
    text = unicodedata.normalize("NFKC", text).lower()
    text = _PUNCTUATION.sub(" ", text)
    return " ".join(text.split())


def validate_message(text) -> str | None:
    """Why ``text`` is not an acceptable phrasing, or None if it is."""
    if not isinstance(text, str):
        return f"not a string but a {type(text).__name__}"
    if not text.strip():
        return "empty or whitespace-only"
    if text != text.strip():
        return "leading or trailing whitespace"
    if "\n" in text or "\r" in text:
        return "contains a line break"
    if len(text) > MAX_MESSAGE_CHARS:
        return f"longer than {MAX_MESSAGE_CHARS} characters"
    if not any(ch.isalpha() for ch in text):
        return "contains no letters"
    return None


def min_phrasings(domain: str) -> int:
    """The phrasings per intent a shipped corpus of ``domain`` needs: 150, or 30 in a tutorial domain."""
    return MIN_TUTORIAL_PHRASINGS_PER_INTENT if CORPORA[domain].tutorial else MIN_PHRASINGS_PER_INTENT


def validate_corpus(corpus: dict, domain: str | None = None, *, check_sizes: bool = True) -> None:
    """Raise ``CorpusError`` listing every problem: schema, intents, bad phrasings, duplicates, leakage.

    ``check_sizes`` enforces the shipped-corpus minimums (``min_phrasings`` per intent, a third held out);
    tests and small user corpora can turn it off.
    """
    problems = []
    if not isinstance(corpus, dict) or not isinstance(corpus.get("intents"), dict):
        raise CorpusError('corpus must be a JSON object with an "intents" object')
    domain = domain or corpus.get("domain")
    if corpus.get("domain") != domain:
        problems.append(f'"domain" is {corpus.get("domain")!r}, expected {domain!r}')
    if domain not in INTENTS:
        raise CorpusError(f"unknown domain {domain!r}; known: {sorted(INTENTS)}")
    if not isinstance(corpus.get("provenance"), dict):
        problems.append('missing "provenance" object (say how the corpus was made)')
    if set(corpus["intents"]) != set(INTENTS[domain]):
        problems.append(f"intents are {sorted(corpus['intents'])}, expected {sorted(INTENTS[domain])}")

    seen: dict[str, tuple[str, str]] = {}  # normalised phrasing -> (intent, split) of first occurrence
    for intent, splits in corpus["intents"].items():
        if not isinstance(splits, dict) or set(splits) != set(SPLITS):
            problems.append(f"{intent}: must have exactly the splits {list(SPLITS)}")
            continue
        for split in SPLITS:
            if not isinstance(splits[split], list):
                problems.append(f"{intent}/{split}: must be a list of strings")
                continue
            for text in splits[split]:
                reason = validate_message(text)
                if reason:
                    problems.append(f"{intent}/{split}: {reason}: {quote(text)}")
                    continue
                key = normalise(text)
                if key in seen:
                    other = seen[key]
                    kind = "leaks across splits" if other[1] != split else "duplicate"
                    if other[0] != intent:
                        kind = f"appears under two intents ({other[0]} and {intent})"
                    problems.append(f"{intent}/{split}: {kind}: {quote(text)}")
                else:
                    seen[key] = (intent, split)
        if check_sizes and all(isinstance(splits.get(s), list) for s in SPLITS):
            n_train, n_test = len(splits["train"]), len(splits["test"])
            if n_train + n_test < min_phrasings(domain):
                problems.append(f"{intent}: {n_train + n_test} phrasings, need at least {min_phrasings(domain)}")
            if n_test < MIN_TEST_FRACTION * (n_train + n_test) - 1e-9:
                problems.append(f"{intent}: only {n_test} of {n_train + n_test} phrasings are held out as test")
    if problems:
        shown = "\n  ".join(problems[:20])
        more = f"\n  ... and {len(problems) - 20} more" if len(problems) > 20 else ""
        raise CorpusError(f"{len(problems)} problem(s) in the {domain} corpus:\n  {shown}{more}")


def corpus_path(domain: str, messages_dir: Path | str = MESSAGES_DIR) -> Path:
    return Path(messages_dir) / f"{domain}.json"


def load_corpus(domain: str, messages_dir: Path | str = MESSAGES_DIR, *, check_sizes: bool = True) -> dict:
    path = corpus_path(domain, messages_dir)
    if not path.exists():
        raise FileNotFoundError(f"no corpus at {path}")
    try:
        corpus = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CorpusError(f"{path}: not a JSON corpus ({exc})") from None
    validate_corpus(corpus, domain, check_sizes=check_sizes)
    return corpus


def flatten(corpus: dict) -> tuple[list[str], list[str], list[str]]:
    """(texts, intents, splits) in a fixed order: intents as in ``INTENTS``, train before test."""
    texts, intents, splits = [], [], []
    for intent in INTENTS[corpus["domain"]]:
        for split in SPLITS:
            for text in corpus["intents"][intent][split]:
                texts.append(text)
                intents.append(intent)
                splits.append(split)
    return texts, intents, splits
