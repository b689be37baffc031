"""The rigid baseline the paper argues against: keyword rules that map a message to its intent.

``KeywordIntentClassifier("lander").predict(["Danger on the left!"]) -> ["left"]``. The rules are what a
hand-written, templated interface would check: the first rule (in order) with a keyword in the message
wins; a message without any keyword gets the domain's ``default`` intent. Written once from the intent
definitions (not tuned on the corpus), so they read "The safe lane is on the right" as `right` and miss
"Cloud over pad"; that brittleness, and what typos do to it, is what ``robustness.py`` measures against
the semantic encoders.
"""

from __future__ import annotations

import re

import numpy as np

from envs.encoder import CachedEncoder
from envs.messages import INTENTS

# domain -> (default intent, [(intent, keywords)]) in priority order; keywords match whole words
RULES = {
    "lander": (
        "none",
        [
            (
                "none",
                [
                    "all clear",
                    "clear",
                    "no danger",
                    "no hazard",
                    "no zone",
                    "nothing",
                    "safe everywhere",
                    "all green",
                    "no threat",
                ],
            ),
            ("center", ["center", "centre", "central", "middle", "pad", "straight down", "overhead"]),
            ("left", ["left", "port"]),
            ("right", ["right", "starboard"]),
        ],
    ),
    "merge": (
        "left",
        [
            ("left", ["left", "driver side", "driver's side"]),
            ("right", ["right", "passenger side", "ramp", "on-ramp"]),
        ],
    ),
}


class KeywordIntentClassifier:
    def __init__(self, domain: str):
        if domain not in RULES:
            raise ValueError(f"no keyword rules for domain {domain!r}; known: {sorted(RULES)}")
        self.domain = domain
        self.default, rules = RULES[domain]
        self.intents = list(INTENTS[domain])
        self.rules = [
            (intent, re.compile(r"\b(" + "|".join(re.escape(k) for k in words) + r")\b", re.IGNORECASE))
            for intent, words in rules
        ]

    def predict(self, messages: list[str]) -> list[str]:
        if isinstance(messages, str):
            raise TypeError("predict takes a list of messages, not a single string")
        return [next((intent for intent, pattern in self.rules if pattern.search(m)), self.default) for m in messages]


class KeywordEncoder(CachedEncoder):
    """The keyword rules as a message encoder for RL (``--vae-checkpoint keywords``): the message vector is
    the one-hot of the intent ``KeywordIntentClassifier`` finds (``--message-dim`` = the number of intents),
    so the agent gets the templated interface's reading of the message, right or wrong."""

    def __init__(self, domain: str):
        self.classifier = KeywordIntentClassifier(domain)
        super().__init__(len(self.classifier.intents))

    def __repr__(self) -> str:
        return f"KeywordEncoder({self.classifier.domain!r}, latent_dim={self.latent_dim})"

    def _compute(self, messages: list[str]) -> np.ndarray:
        one_hot = np.eye(self.latent_dim, dtype=np.float32)
        return np.stack([one_hot[self.classifier.intents.index(i)] for i in self.classifier.predict(messages)])
