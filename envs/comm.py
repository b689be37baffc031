"""The heuristic partner and the communication wrapper (Stage 2, Algorithm 1 lines 6-8).

``MessageSource`` holds the phrasings a partner may say for each intent (the corpus ``train`` split for
training, ``test`` for evaluation on unseen wording, or a user file). ``CommWrapper`` makes the partner
speak at reset and every ``message_every`` steps and appends what the agent hears to the observation:

- ``comm``: the latent mean of the message (``MessageEncoder``); latents of the whole source are
  computed once up front (read from the disk cache, ``envs.latent_cache``, when they were computed
  before), so communication costs no SBERT call per step;
- ``none``: zeros in the same slot (identical network and hyperparameters, only the information differs);
- ``oracle``: a one-hot of the true intent (the upper bound).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np

from envs.cli import InputError, quote
from envs.latent_cache import encode_cached
from envs.messages import INTENTS, MAX_FILE_BYTES, MAX_FILE_PHRASINGS, load_corpus, validate_message
from envs.sbert import UnreadableMessage

COMM_MODES = ("comm", "none", "oracle")
LATENT_BOUND = 10.0  # observation-space bound of the message slot


class MessagesError(InputError):
    """A message source (a user's file of phrasings) that breaks a rule; the message names the file."""


class MessageSource:
    """Phrasings per intent: ``MessageSource.from_corpus("lander", "test")`` or ``.from_file(path, "lander")``.

    Every intent of the domain needs at least one phrasing, and every phrasing must pass
    ``envs.messages.validate_message`` (a one-line string of at most 300 characters with a letter in it); a
    source that breaks a rule raises ``MessagesError`` naming it, the intent, the phrasing (cut to 80
    characters) and the rule. Whether the encoder can read the phrasings is checked where they are encoded
    (``check_source``)."""

    def __init__(self, domain: str, phrasings: dict[str, list[str]], name: str):
        expected = f"{domain} has {', '.join(INTENTS[domain])}"
        unknown = [i for i in phrasings if i not in INTENTS[domain]]
        if unknown:
            raise MessagesError(f"{name}: unknown intents {', '.join(map(quote, unknown))}; {expected}")
        missing = [i for i in INTENTS[domain] if not phrasings.get(i)]
        if missing:
            raise MessagesError(f"{name}: no phrasings for {', '.join(missing)} ({expected}; each needs at least one)")
        for intent, texts in phrasings.items():
            for k, text in enumerate(texts):
                reason = validate_message(text)
                if reason:
                    raise MessagesError(f"{name}: intent {intent}, phrasing {k + 1}: {quote(text)}: {reason}")
        self.domain, self.name = domain, name
        self.phrasings = {i: list(phrasings[i]) for i in INTENTS[domain]}

    @classmethod
    def from_corpus(cls, domain: str, split: str = "test") -> MessageSource:
        corpus = load_corpus(domain)
        return cls(domain, {i: s[split] for i, s in corpus["intents"].items()}, f"corpus:{split}")

    @classmethod
    def from_file(cls, path: str | Path, domain: str) -> MessageSource:
        """A user file ``{"<intent>": ["...", ...]}`` (every intent of the domain needs at least one), or one
        with a section per domain, ``{"lander": {"<intent>": [...]}, "merge": {...}}``, of which the domain's
        section is read. Any problem is a ``MessagesError`` naming the file."""
        shape = f'{{"<intent>": ["message", ...]}} with the intents of {domain} ({", ".join(INTENTS[domain])})'
        try:
            size = Path(path).stat().st_size
            if size > MAX_FILE_BYTES:
                raise MessagesError(
                    f"{path}: {size:,} bytes, more than a messages file may hold ({MAX_FILE_BYTES:,} bytes, "
                    f"{MAX_FILE_PHRASINGS:,} phrasings); split it, or keep the phrasings you mean to test"
                )
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise MessagesError(f"{path}: no such file (expected a JSON file {shape})") from None
        except OSError as exc:
            raise MessagesError(f"{path}: cannot be read ({exc.strerror or exc})") from None
        except UnicodeDecodeError:
            raise MessagesError(f"{path}: not UTF-8 text (expected a JSON file {shape})") from None
        except json.JSONDecodeError as exc:
            raise MessagesError(
                f"{path}: not JSON ({exc.msg}, line {exc.lineno} column {exc.colno}); expected {shape}"
            ) from None
        name = str(path)
        if isinstance(data, dict) and data and set(data) <= set(INTENTS):  # one section per domain
            if domain not in data:
                raise MessagesError(f"{path}: has sections for {', '.join(data)}, none for {domain}")
            data, name = data[domain], f"{path} [{domain}]"
        if not isinstance(data, dict):
            raise MessagesError(f"{name}: holds a JSON {type(data).__name__}, expected an object {shape}")
        for intent, texts in data.items():
            if not isinstance(texts, list):
                raise MessagesError(
                    f"{name}: intent {quote(intent)} holds a {type(texts).__name__}, expected a list of phrasings"
                )
        count = sum(map(len, data.values()))
        if count > MAX_FILE_PHRASINGS:
            raise MessagesError(f"{name}: {count:,} phrasings, more than a messages file may hold ({MAX_FILE_PHRASINGS:,})")
        return cls(domain, without_duplicates(data, name), name)

    @classmethod
    def resolve(cls, spec: str, domain: str) -> MessageSource:
        """``"train"`` / ``"test"`` (corpus splits) or a path to a JSON file."""
        return cls.from_corpus(domain, spec) if spec in ("train", "test") else cls.from_file(spec, domain)


def without_duplicates(data: dict, name: str) -> dict:
    """A user file's phrasings with each repeat within an intent dropped (a warning says how many); a phrasing
    under two intents is a ``MessagesError``: which intent it means is ambiguous."""
    intent_of, kept, dropped = {}, {}, 0
    for intent, texts in data.items():
        kept[intent] = []
        for text in texts:
            if not isinstance(text, str):  # MessageSource names the rule it breaks
                kept[intent].append(text)
                continue
            if text in intent_of and intent_of[text] != intent:
                raise MessagesError(
                    f"{name}: {quote(text)} is a phrasing of both {intent_of[text]} and {intent}; a message means one intent"
                )
            if text in intent_of:
                dropped += 1
                continue
            intent_of[text] = intent
            kept[intent].append(text)
    if dropped:
        warnings.warn(f"{name}: {dropped} repeated phrasing(s) within an intent dropped", stacklevel=3)
    return kept


def check_source(encoder, source: MessageSource) -> None:
    """Whether ``encoder`` can read every phrasing of ``source`` (``envs.sbert.check_readable``, for the
    encoders that read with SBERT); an ``UnreadableMessage`` naming the source and the intent otherwise."""
    if not hasattr(encoder, "check_readable"):
        return
    for intent, texts in source.phrasings.items():
        try:
            encoder.check_readable(texts)
        except UnreadableMessage as exc:
            raise UnreadableMessage(f"{source.name}: intent {intent}: {exc}") from None


class PrecomputedLatents:
    """The latents of every phrasing of a source, computed once by a ``MessageEncoder`` (or read from the
    disk cache); it stands in for the encoder in ``CommWrapper`` (same ``encode`` and ``latent_dim``), so
    environments in worker processes carry a small table instead of SBERT."""

    def __init__(self, encoder, source: MessageSource):
        check_source(encoder, source)
        texts = [text for phrasings in source.phrasings.values() for text in phrasings]
        self.latent_dim = encoder.latent_dim
        self.table = dict(zip(texts, encode_cached(encoder, texts)))

    def encode(self, texts: list[str]) -> np.ndarray:
        missing = [t for t in texts if t not in self.table]
        if missing:
            raise KeyError(f"{len(missing)} messages were not precomputed, e.g. {missing[0]!r}")
        return np.stack([self.table[t] for t in texts]).astype(np.float32)


class CommWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Appends the partner's latest message (as the agent perceives it) to a Box observation.

    The wrapped env must report its true intent in ``info[intent_key]`` at reset (``zone`` for the
    lander, ``side`` for merge). ``info["message"]`` and ``info["intent"]`` say what was said (the
    intent the partner named; both ``""`` while it is silent). ``partner`` (``envs.partners.
    UnreliablePartner``) makes the partner deceptive or silent, ``envs.partners.WrongIntentPartner`` makes
    it name a wrong intent every episode; ``None`` is the truthful partner.
    """

    def __init__(
        self,
        env: gym.Env,
        mode: str,
        source: MessageSource,
        *,
        encoder=None,
        message_every: int = 0,
        intent_key: str = "zone",
        message_dim: int | None = None,
        partner=None,
    ):
        gym.utils.RecordConstructorArgs.__init__(
            self,
            mode=mode,
            source=source,
            encoder=encoder,
            message_every=message_every,
            intent_key=intent_key,
            message_dim=message_dim,
            partner=partner,
        )
        gym.Wrapper.__init__(self, env)
        if mode not in COMM_MODES:
            raise ValueError(f"mode must be one of {COMM_MODES}, got {mode!r}")
        if mode == "comm" and encoder is None:
            raise ValueError("mode 'comm' needs a MessageEncoder")
        if message_every < 0:
            raise ValueError("message_every must be >= 0 (0: speak only at reset)")
        self.mode, self.source, self.message_every, self.intent_key = mode, source, message_every, intent_key
        self.partner = None if partner is None or partner.truthful else partner
        self.intents = list(INTENTS[source.domain])
        if mode == "oracle":
            self.message_dim = len(self.intents)
        elif encoder is None and message_dim is None:
            raise ValueError("mode 'none' needs message_dim (the size of the slot that comm would fill)")
        else:
            self.message_dim = int(encoder.latent_dim if encoder is not None else message_dim)
            if encoder is not None and message_dim is not None and message_dim != encoder.latent_dim:
                raise ValueError(f"message_dim {message_dim} != the encoder's latent size {encoder.latent_dim}")
        # every phrasing of the source encoded once, up front, one intent at a time
        if mode == "comm":
            check_source(encoder, source)
        self.latents = {i: encode_cached(encoder, source.phrasings[i]) for i in self.intents} if mode == "comm" else None
        base = env.observation_space
        if not isinstance(base, gym.spaces.Box) or len(base.shape) != 1:
            raise TypeError("CommWrapper needs a 1-d Box observation space")
        if self.latents is not None:  # VAE latent means are ~N(0, 1): a source far outside is a broken encoder
            largest = max(float(np.abs(v).max()) for v in self.latents.values())
            if largest > LATENT_BOUND:
                raise ValueError(f"a message latent of {source.name} reaches {largest:.1f}, beyond +-{LATENT_BOUND}")
        bound = np.full(self.message_dim, LATENT_BOUND, dtype=np.float32)
        self.observation_space = gym.spaces.Box(
            np.concatenate([base.low, -bound]).astype(np.float32),
            np.concatenate([base.high, bound]).astype(np.float32),
            dtype=np.float32,
        )
        self.message_vector = np.zeros(self.message_dim, dtype=np.float32)
        self.message, self.intent, self.named_intent, self.t = "", "", "", 0
        self.partner_rng = np.random.default_rng()

    def _speak(self) -> None:
        """The partner says one phrasing of the intent it names (the true one unless it deceives), drawn
        uniformly from the source; a silent partner leaves zeros in the slot."""
        if self.partner is not None and self.partner.stays_silent(self.partner_rng):
            self.message, self.message_vector = "", np.zeros(self.message_dim, dtype=np.float32)
            return
        named = self.named_intent
        index = int(self.partner_rng.integers(len(self.source.phrasings[named])))
        self.message = self.source.phrasings[named][index]
        if self.mode == "comm":
            self.message_vector = self.latents[named][index]
        elif self.mode == "oracle":
            self.message_vector = np.eye(self.message_dim, dtype=np.float32)[self.intents.index(named)]
        else:
            self.message_vector = np.zeros(self.message_dim, dtype=np.float32)

    def _observe(self, obs, info):
        info = {**info, "message": self.message, "intent": self.named_intent if self.message else ""}
        return np.concatenate([obs, self.message_vector], dtype=np.float32), info

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self.partner_rng = np.random.default_rng([seed, 7919])  # the partner's own stream, seeded with the env
        self.intent, self.t = info[self.intent_key], 0
        self.named_intent = (
            self.intent if self.partner is None else self.partner.episode_intent(self.intent, self.intents, self.partner_rng)
        )
        self._speak()
        return self._observe(obs, info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        if self.message_every and self.t % self.message_every == 0:
            self._speak()
        obs, info = self._observe(obs, info)
        return obs, reward, terminated, truncated, info
