"""The rigid baseline the paper argues against: keyword rules that map a message to its intent.

``KeywordIntentClassifier("lander").predict(["Danger on the left!"]) -> ["left"]``. The rules are what a
hand-written, templated interface would check: the first rule (in order) with a keyword in the message
wins; a message without any keyword gets the domain's ``default`` intent. Written once from the intent
definitions (not tuned on the corpus), so they read "The safe lane is on the right" as `right` and miss
"Cloud over pad"; that brittleness, and what typos do to it, is what ``robustness.py`` measures against
the semantic encoders. As a message encoder for RL they are ``envs.encoder.KeywordEncoder``.
"""

from __future__ import annotations

import re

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
    "overcooked": (
        "onion",
        [
            ("mixed", ["mixed", "mix", "combo", "combination", "blend", "two onions", "one tomato", "a tomato"]),
            ("tomato", ["tomato", "tomatoes"]),
            ("onion", ["onion", "onions"]),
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
