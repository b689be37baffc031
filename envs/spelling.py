"""``SpellingCorrector``: misspelt words -> the nearest word of a fixed vocabulary, before SBERT reads a message.

Beyond the paper, for the robust encoder (``vae_train.py --spelling-correction``). Sentence-BERT splits a
misspelt word into word pieces that say little ("rght" -> "r", "##ght"), and at 30% letter typos most of a
message's key words are misspelt. A word the tokenizer knows as a whole word is taken as spelt right and left
alone (so unseen wording is read as written); any other word becomes the nearest word of ``words`` that the
tokenizer knows (the words of the phrasings the encoder was trained on, the most frequent first on a tie: the
LLM-written corpus has misspellings of its own, "lefft", which are not corrected *to*) within a
Damerau-Levenshtein distance of 1 for words of up to 4 letters, 2 up to 7 and 3 beyond, or stays as it is.
Candidates come from a symmetric-delete index (SymSpell's method), so a word costs a few dictionary lookups.
Accents are ignored when a word is looked up (the tokenizer drops them too); words in other scripts, and words
longer than 20 letters, are left as they are.
"""

from __future__ import annotations

import re
import unicodedata
from collections import Counter
from functools import lru_cache
from itertools import combinations

WORD = re.compile(r"[^\W\d_]+")  # a run of letters, accented or not
LONGEST = 20


def max_distance(length: int) -> int:
    """How many edits a word of ``length`` letters may be from its correction."""
    return 1 if length <= 4 else 2 if length <= 7 else 3


def vocabulary(texts) -> list[str]:
    """The lower-case words of ``texts``, the most frequent first (ties alphabetical): a corrector's ``words``."""
    counts = Counter(plain(word) for text in texts for word in WORD.findall(text))
    return sorted(counts, key=lambda word: (-counts[word], word))


def plain(word: str) -> str:
    """``word`` in lower case without its accents ("Café" -> "cafe")."""
    return "".join(c for c in unicodedata.normalize("NFKD", word.lower()) if not unicodedata.combining(c))


def deletes(word: str, distance: int) -> set[str]:
    """``word`` with every choice of up to ``distance`` letters removed (itself included)."""
    out = {word}
    for k in range(1, min(distance, len(word) - 1) + 1):
        out.update("".join(c for i, c in enumerate(word) if i not in drop) for drop in combinations(range(len(word)), k))
    return out


def edit_distance(a: str, b: str) -> int:
    """Damerau-Levenshtein distance (optimal string alignment: insertions, deletions, substitutions and swaps
    of adjacent letters, each 1)."""
    previous2, previous = None, list(range(len(b) + 1))
    for i in range(1, len(a) + 1):
        current = [i] + [0] * len(b)
        for j in range(1, len(b) + 1):
            current[j] = min(previous[j] + 1, current[j - 1] + 1, previous[j - 1] + (a[i - 1] != b[j - 1]))
            if i > 1 and j > 1 and a[i - 1] == b[j - 2] and a[i - 2] == b[j - 1]:
                current[j] = min(current[j], previous2[j - 2] + 1)
        previous2, previous = previous, current
    return previous[-1]


class SpellingCorrector:
    """``SpellingCorrector(words, known).correct(text)``: every word of ``text`` not in ``known`` (lower case)
    replaced by its nearest word of ``words`` that is in ``known`` (see the module docstring), in lower case;
    the rest of the text (punctuation, spaces, known words) as it was."""

    def __init__(self, words, known):
        self.known = known
        self.words = [word for word in words if word in self.known]
        self.rank = {word: rank for rank, word in enumerate(self.words)}
        self.index: dict[str, list[str]] = {}
        for word in self.words:
            for variant in deletes(word, max_distance(len(word))):
                self.index.setdefault(variant, []).append(word)
        self.correct_word = lru_cache(maxsize=100_000)(self._correct_word)

    def _correct_word(self, word: str) -> str:
        lower = plain(word)
        if lower in self.known or not lower.isascii() or len(lower) > LONGEST:
            return word
        limit = max_distance(len(lower))
        candidates = {c for variant in deletes(lower, limit) for c in self.index.get(variant, ())}
        scored = [(edit_distance(lower, c), self.rank[c], c) for c in candidates if abs(len(c) - len(lower)) <= limit]
        scored = [s for s in scored if s[0] <= min(limit, max_distance(len(s[2])))]
        return min(scored)[2] if scored else word

    def correct(self, text: str) -> str:
        return WORD.sub(lambda match: self.correct_word(match.group(0)), text)


SUFFIXES = ("s", "es", "ed", "d", "ing", "er", "ers", "est", "ly", "y", "ness", "ward", "wards")


class KnownWords:
    """Words taken as spelt right: the alphabetic entries of a WordPiece tokenizer's vocabulary (the words it
    reads as one piece), and those with a common English ending ("gusts", "venting", "nosing"): without the
    endings, real words outside the vocabulary would be "corrected" to others."""

    def __init__(self, tokenizer):
        self.words = frozenset(token for token in tokenizer.get_vocab() if token.isalpha() and token.islower())

    def __contains__(self, word: str) -> bool:
        if word in self.words:
            return True
        for suffix in SUFFIXES:
            stem = word[: -len(suffix)]
            if word.endswith(suffix) and len(stem) >= 3 and (stem in self.words or stem + "e" in self.words):
                return True
            if word.endswith(suffix) and len(stem) >= 4 and stem[-1] == stem[-2] and stem[:-1] in self.words:
                return True  # a doubled consonant: "slotting", "nudged" is above
        return False


def known_words(sbert_model: str) -> KnownWords:
    """``KnownWords`` of an SBERT model's tokenizer (by name or path), without loading the model."""
    from transformers import AutoTokenizer

    from envs.sbert import resolve_sbert

    return KnownWords(AutoTokenizer.from_pretrained(resolve_sbert(sbert_model)))
