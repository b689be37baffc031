"""Unreliable partners (paper section 4: noisy, deceptive, silent), for evaluation and population training.

Two kinds of unreliability, applied at two places:

- *What is said* (noisy wording): ``noisy_source`` returns a copy of a ``MessageSource`` whose phrasings
  carry character-level typos and/or irrelevant chatter. The partner then speaks from it as usual, so
  the latents of the noisy phrasings are still computed once up front (one SBERT pass per noise level,
  not one per step).
- *Whether and what it tells* (``UnreliablePartner``, given to ``CommWrapper``): a *deceptive* partner
  names a wrong intent (uniformly one of the others) for the whole episode with probability
  ``deception``; a *silent* partner drops each utterance with probability ``silence``, and the agent then
  sees zeros in the message slot (what a `none` agent always sees). Each rate is a number or a
  ``(low, high)`` range drawn once per episode: a range is a population of partners whose reliability
  varies per episode (Strouse et al. 2021), used by the scripts' ``--partner-deception`` /
  ``--partner-silence``.
- *Always the wrong intent* (``WrongIntentPartner``, given to ``CommWrapper`` the same way): every episode
  the partner names the image of the true intent under a fixed derangement (``derangement``), the
  counterfactual of ``table1.py``'s wrong-message columns: does the agent read the message at all?
"""

from __future__ import annotations

import string

import numpy as np

from envs.comm import MessageSource
from envs.domains import CORPORA
from envs.messages import MAX_MESSAGE_CHARS

# Sentences that say nothing about any intent of either domain, mixed into messages by ``add_chatter``.
CHATTER = (
    "Hope you're having a good day.",
    "Coffee machine is broken again, by the way.",
    "Sorry, I was eating lunch.",
    "Can you hear me okay?",
    "Nice weather today.",
    "Let me check my notes.",
    "Over.",
    "Copy that.",
    "Just a sec.",
    "Testing, testing.",
    "My shift ends in ten minutes.",
    "Radio's a bit crackly today.",
    "Um, okay, so.",
    "Thanks for waiting.",
    "Did you see the game last night?",
    "Anyway.",
)

# Harder noise (``add_wrong_clause``): a clause that names a wrong intent without saying anything about this
# episode (misleading chatter), and one that says a wrong intent is *not* the case (a negation, consistent with the
# message). A reader of keywords trips on both; a reader of meaning should not. They are per domain, since the words
# that name an intent differ (the lander names zones, merge the side a vehicle comes from, overcooked a soup): each
# domain's ``misleading``, ``negations`` and ``place_words`` (envs/domains/<domain>.py).

_LETTERS = string.ascii_lowercase


def add_typos(text: str, rate: float, rng: np.random.Generator) -> str:
    """Each letter, with probability ``rate``, is deleted, doubled, replaced by a random letter or swapped
    with the next letter (one of the four, uniformly; a letter before a non-letter is kept instead of
    swapped). Never returns a text without letters."""
    if not 0.0 <= rate <= 1.0:
        raise ValueError(f"typo rate must be in [0, 1], got {rate}")
    chars, out, i = list(text), [], 0
    while i < len(chars):
        c = chars[i]
        if c.isalpha() and rng.random() < rate:
            kind = int(rng.integers(4))
            if kind == 0:  # delete
                pass
            elif kind == 1:  # double
                out += [c, c]
            elif kind == 2:  # substitute
                out.append(_LETTERS[int(rng.integers(26))])
            elif i + 1 < len(chars) and chars[i + 1].isalpha():  # swap with the next letter
                out += [chars[i + 1], c]
                i += 1
            else:
                out.append(c)
        else:
            out.append(c)
        i += 1
    noisy = "".join(out).strip()  # a deleted first or last letter must not leave a dangling space
    return noisy if any(ch.isalpha() for ch in noisy) else text[:1] if text[:1].isalpha() else text


def add_chatter(text: str, rate: float, rng: np.random.Generator, sentences=CHATTER) -> str:
    """With probability ``rate``, one irrelevant sentence of ``sentences`` before or after the message."""
    if not 0.0 <= rate <= 1.0:
        raise ValueError(f"chatter rate must be in [0, 1], got {rate}")
    if rng.random() >= rate:
        return text
    chatter = sentences[int(rng.integers(len(sentences)))]
    return f"{chatter} {text}" if rng.random() < 0.5 else f"{text} {chatter}"


def add_wrong_clause(text: str, intent: str, domain: str, templates, rate: float, rng: np.random.Generator) -> str:
    """With probability ``rate``, one clause of ``templates`` (the domain's ``misleading`` or ``negations``, or their
    train_ ones) before or after the message, naming a place of an intent other than ``intent``; the shortest
    clause where that one would make the message longer than a message may be, none where any would."""
    if not 0.0 <= rate <= 1.0:
        raise ValueError(f"clause rate must be in [0, 1], got {rate}")
    if rng.random() >= rate:
        return text
    places = CORPORA[domain].place_words
    wrong = [word for other in CORPORA[domain].intents if other != intent for word in places.get(other, ())]
    word = wrong[int(rng.integers(len(wrong)))]
    clause = templates[int(rng.integers(len(templates)))].format(wrong=word)
    if len(text) + 1 + len(clause) > MAX_MESSAGE_CHARS:  # a message stays a message: the shortest clause, or none
        clause = min((template.format(wrong=word) for template in templates), key=len)
        if len(text) + 1 + len(clause) > MAX_MESSAGE_CHARS:
            return text
    return f"{clause} {text}" if rng.random() < 0.5 else f"{text} {clause}"


def noisy_source(
    source: MessageSource,
    typo_rate: float = 0.0,
    chatter_rate: float = 0.0,
    seed: int = 0,
    misleading_rate: float = 0.0,
    negation_rate: float = 0.0,
) -> MessageSource:
    """``source`` with every phrasing corrupted once (the same corruption for the same seed): typos at
    ``typo_rate`` per letter, then chatter with probability ``chatter_rate``, then (each only if its rate is
    above 0, so the corruptions above stay as they were) a misleading clause with probability
    ``misleading_rate`` and a negation with probability ``negation_rate`` (``add_wrong_clause``)."""
    rng, domain = np.random.default_rng([seed, 104729]), CORPORA[source.domain]

    def corrupt(text, intent):
        text = add_chatter(add_typos(text, typo_rate, rng), chatter_rate, rng)
        if misleading_rate > 0:
            text = add_wrong_clause(text, intent, source.domain, domain.misleading, misleading_rate, rng)
        if negation_rate > 0:
            text = add_wrong_clause(text, intent, source.domain, domain.negations, negation_rate, rng)
        return text

    phrasings = {intent: [corrupt(text, intent) for text in texts] for intent, texts in source.phrasings.items()}
    name = f"{source.name}+typos{typo_rate:g}+chatter{chatter_rate:g}"
    name += f"+misleading{misleading_rate:g}" if misleading_rate > 0 else ""
    name += f"+negation{negation_rate:g}" if negation_rate > 0 else ""
    return MessageSource(source.domain, phrasings, name)


# Training noise of the robust encoder (vae_train.py --augment-copies): the same kinds of corruption with
# sentences of their own (these, and each domain's train_misleading and train_negations), so no evaluation sentence
# (CHATTER, a domain's misleading and negations) is ever trained on
TRAIN_CHATTER = (
    "Quick update from me.",
    "Give me one second here.",
    "Right, where was I.",
    "Okay, listen up.",
    "Sorry for the noise on the line.",
    "Busy day over here.",
    "Roger.",
    "Hang on, my screen froze.",
    "Thanks, talk soon.",
    "Still there?",
)


def augment(
    text: str,
    intent: str,
    domain: str,
    rng: np.random.Generator,
    max_typo_rate: float = 0.35,
    chatter: float = 0.5,
    misleading: float = 0.25,
    negation: float = 0.25,
) -> str:
    """One noisy copy of a *train* phrasing for the robust encoder: typos at a rate drawn from
    ``[0, max_typo_rate]``, then with these probabilities a chatter sentence, a misleading clause and a
    negation, all from the training sentences (``TRAIN_CHATTER``, the domain's ``train_misleading`` and
    ``train_negations``)."""
    text = add_typos(text, float(rng.uniform(0.0, max_typo_rate)), rng)
    text = add_chatter(text, chatter, rng, TRAIN_CHATTER)
    text = add_wrong_clause(text, intent, domain, CORPORA[domain].train_misleading, misleading, rng)
    return add_wrong_clause(text, intent, domain, CORPORA[domain].train_negations, negation, rng)


def with_noisy_copies(source: MessageSource, copies: int, seed: int, max_typo_rate: float = 0.5) -> MessageSource:
    """``source`` with ``copies`` noisy copies of each of its phrasings added (``augment``: typos at a rate drawn
    up to ``max_typo_rate``, the robust encoders' setting, then chatter and misleading and negating clauses from
    the training sentences), reproducible from ``seed``: the training partner of ``ppo_comm_*.py
    --train-noise-copies``, which speaks like the robust encoder's training data. For the train split only: no
    evaluation sentence is ever added."""
    if copies < 0:
        raise ValueError(f"copies must be >= 0, got {copies}")
    rng = np.random.default_rng([seed, 15485863])
    phrasings = {
        intent: texts + [augment(text, intent, source.domain, rng, max_typo_rate) for _ in range(copies) for text in texts]
        for intent, texts in source.phrasings.items()
    }
    return MessageSource(source.domain, phrasings, f"{source.name}+{copies}noisy")


def _rate_range(name: str, value) -> tuple[float, float]:
    low, high = (float(value), float(value)) if np.isscalar(value) else map(float, value)
    if not 0.0 <= low <= high <= 1.0:
        raise ValueError(f"{name} must be a probability or a (low, high) range within [0, 1], got {value}")
    return low, high


def _draw(rate_range: tuple[float, float], rng: np.random.Generator) -> float:
    """This episode's rate; a fixed rate (low == high) consumes no random number."""
    low, high = rate_range
    return float(rng.uniform(low, high)) if low < high else low


class UnreliablePartner:
    """How far the partner can be trusted: ``deception`` (per episode, names a wrong intent) and
    ``silence`` (per utterance, says nothing), each a probability or a ``(low, high)`` range drawn per
    episode. ``UnreliablePartner()`` is the truthful partner of Table 1."""

    def __init__(self, deception=0.0, silence=0.0):
        self.deception = _rate_range("deception", deception)
        self.silence = _rate_range("silence", silence)
        self.silence_now = self.silence[0]

    @property
    def truthful(self) -> bool:
        return self.deception == (0.0, 0.0) and self.silence == (0.0, 0.0)

    def episode_intent(self, intent: str, intents: list[str], rng: np.random.Generator) -> str:
        """At reset: the intent the partner will name this episode (draws this episode's rates)."""
        deception, self.silence_now = _draw(self.deception, rng), _draw(self.silence, rng)
        if deception > 0 and rng.random() < deception:
            others = [i for i in intents if i != intent]
            return others[int(rng.integers(len(others)))]
        return intent

    def stays_silent(self, rng: np.random.Generator) -> bool:
        """At each utterance: whether it is dropped."""
        return self.silence_now > 0 and rng.random() < self.silence_now

    def __repr__(self):
        return f"UnreliablePartner(deception={self.deception}, silence={self.silence})"


def derangement(intents) -> dict[str, str]:
    """Each intent to the next one of ``intents``, the last to the first: a fixed permutation without fixed
    points (lander left -> right -> center -> none -> left; merge left <-> right), so every intent is named
    wrongly and every wrong name is used once."""
    intents = list(intents)
    if len(intents) < 2:
        raise ValueError(f"a derangement needs at least two intents, got {intents}")
    return {intent: intents[(k + 1) % len(intents)] for k, intent in enumerate(intents)}


class WrongIntentPartner:
    """A partner that, every episode, names ``derangement(intents)[true intent]`` and never falls silent;
    deterministic (it draws no random number, so the phrasing drawn for the wrong intent sits at the
    same position of the source as the truthful partner's would). Speaks otherwise as the truthful one."""

    truthful = False

    def episode_intent(self, intent: str, intents: list[str], rng: np.random.Generator) -> str:
        """At reset: the intent the partner will name this episode."""
        return derangement(intents)[intent]

    def stays_silent(self, rng: np.random.Generator) -> bool:
        return False

    def __repr__(self):
        return "WrongIntentPartner()"
