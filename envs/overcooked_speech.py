"""The cook's own messages in KitchenOrders (the second direction of two-way communication).

Every ``speak_every`` steps the cook chooses one of ``COOK_INTENTS`` (a second action head): which pot it
fills, ``top`` or ``bottom``, so the waiter fills the other one, or ``both``, so the waiter only plates and
serves. ``CookSpeech`` says a random phrasing of that intent from a ``MessageSource`` of the
``overcooked_cook`` corpus (the train split in training, unseen wording in evaluation), and the waiter acts
on what it *understands*: ``WaiterReading`` encodes the phrasing with a ``MessageEncoder`` and takes the
intent whose centroid (the mean latent of the corpus's train phrasings) is nearest. So the cook's intent
reaches the waiter only through natural language and the semantic encoder, never as a token id;
``reading=None`` is the exact channel of the oracle.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from envs.comm import MessageSource, check_source
from envs.latent_cache import encode_cached
from envs.overcooked import COOK_INTENTS

SPEECH_DOMAIN = "overcooked_cook"


class WaiterReading:
    """What the waiter takes each phrasing of ``sources`` to mean: the nearest intent centroid of its latent
    (``encoder``: a ``MessageEncoder`` of the cook's corpus; centroids from the corpus's train split)."""

    def __init__(self, encoder, sources):
        train = MessageSource.from_corpus(SPEECH_DOMAIN, "train")
        check_source(encoder, train)
        self.centroids = np.stack([encode_cached(encoder, train.phrasings[i]).mean(0) for i in COOK_INTENTS])
        self.table = {}
        for source in sources:
            check_source(encoder, source)
            for texts in source.phrasings.values():
                for text, latent in zip(texts, encode_cached(encoder, texts)):
                    self.table[text] = COOK_INTENTS[int(np.argmin(((self.centroids - latent) ** 2).sum(1)))]

    def understand(self, text: str) -> str:
        return self.table[text]

    def accuracy(self, source: MessageSource) -> float:
        """The share of ``source``'s phrasings the waiter understands as their intent."""
        pairs = [(intent, text) for intent, texts in source.phrasings.items() for text in texts]
        return float(np.mean([self.understand(text) == intent for intent, text in pairs]))


class CookSpeech(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Gives the cook a voice: the action becomes ``[move, say]`` (``MultiDiscrete([6, 3])``); every
    ``speak_every`` steps (from the first) ``say`` (an index into ``COOK_INTENTS``) is said as a random
    phrasing of ``source`` and the waiter acts on what ``reading`` understands (``reading=None``: exactly what
    was said). Between messages the waiter keeps to the last one. Adds to ``info``: ``cook_message`` (the last
    phrasing), ``cook_intent``, and over the episode so far ``understood`` (the share of messages the waiter
    understood as meant) and ``said_<intent>`` (the share of messages of each intent)."""

    def __init__(self, env: gym.Env, source: MessageSource, reading: WaiterReading | None, speak_every: int = 1):
        gym.utils.RecordConstructorArgs.__init__(self, source=source, reading=reading, speak_every=speak_every)
        gym.Wrapper.__init__(self, env)
        if speak_every < 1:
            raise ValueError("speak_every must be >= 1")
        if source.domain != SPEECH_DOMAIN:
            raise ValueError(f"the cook speaks phrasings of {SPEECH_DOMAIN}, got a source of {source.domain}")
        self.source, self.reading, self.speak_every = source, reading, speak_every
        self.kitchen = env.unwrapped  # whose waiter hears the cook; looked up once, not through every wrapper each step
        self.action_space = gym.spaces.MultiDiscrete([env.action_space.n, len(COOK_INTENTS)])
        self.rng = np.random.default_rng()
        self._clear()

    def _clear(self):
        self.t, self.cook_message, self.cook_intent = 0, "", ""
        self.said = dict.fromkeys(COOK_INTENTS, 0)
        self.understood = 0

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self.rng = np.random.default_rng([seed, 104729])  # the cook's phrasings, seeded with the env
        self._clear()
        return obs, self._info(info)

    def step(self, action):
        move, say = int(action[0]), int(action[1])
        if self.t % self.speak_every == 0:
            self.cook_intent = COOK_INTENTS[say]
            texts = self.source.phrasings[self.cook_intent]
            self.cook_message = texts[int(self.rng.integers(len(texts)))]
            heard = self.cook_intent if self.reading is None else self.reading.understand(self.cook_message)
            self.kitchen.tell_waiter(heard)
            self.said[self.cook_intent] += 1
            self.understood += heard == self.cook_intent
        self.t += 1
        obs, reward, terminated, truncated, info = self.env.step(move)
        return obs, reward, terminated, truncated, self._info(info)

    def _info(self, info):
        spoken = max(sum(self.said.values()), 1)
        shares = {f"said_{intent}": count / spoken for intent, count in self.said.items()}
        return {
            **info,
            "cook_message": self.cook_message,
            "cook_intent": self.cook_intent,
            "understood": self.understood / spoken,
            **shares,
        }
