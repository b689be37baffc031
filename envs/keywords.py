"""The rigid baseline the paper argues against: keyword rules that map a message to its intent.

``KeywordIntentClassifier("lander").predict(["Danger on the left!"]) -> ["left"]``. The rules are what a
hand-written, templated interface would check: the first rule (in order) with a keyword in the message
wins; a message without any keyword gets the domain's ``default`` intent. The rules of each domain are in its
module (``envs/domains/<domain>.py``: ``keyword_rules``, ``keyword_default``). Written once from the intent
definitions (not tuned on the corpus), so they read "The safe lane is on the right" as `right` and miss
"Cloud over pad"; that brittleness, and what typos do to it, is what ``robustness.py`` measures against
the semantic encoders. As a message encoder for RL they are ``envs.encoder.KeywordEncoder``.
"""

from __future__ import annotations

import re

from envs.domains import CORPORA


class KeywordIntentClassifier:
    def __init__(self, domain: str):
        known = sorted(name for name, spec in CORPORA.items() if spec.keyword_rules)
        if domain not in known:
            raise ValueError(f"no keyword rules for domain {domain!r}; known: {known}")
        self.domain = domain
        self.default = CORPORA[domain].keyword_default
        self.intents = list(CORPORA[domain].intents)
        self.rules = [
            (intent, re.compile(r"\b(" + "|".join(re.escape(k) for k in words) + r")\b", re.IGNORECASE))
            for intent, words in CORPORA[domain].keyword_rules
        ]

    def predict(self, messages: list[str]) -> list[str]:
        if isinstance(messages, str):
            raise TypeError("predict takes a list of messages, not a single string")
        return [next((intent for intent, pattern in self.rules if pattern.search(m)), self.default) for m in messages]
