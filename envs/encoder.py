"""``MessageEncoder``: natural-language message -> low-dimensional latent (Stage 1 -> Stage 2 bridge)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch

from envs.adapter import load_adapted_sbert
from envs.cli import InputError
from envs.files import REPO_ROOT
from envs.keywords import KeywordIntentClassifier
from envs.latent_cache import encode_cached
from envs.sbert import (
    DEFAULT_SBERT,
    check_readable,
    encode_texts,
    load_sbert,
    resolve_sbert,
    sbert_dimension,
    sbert_dimension_from_files,
    sbert_identity,
)
from envs.spelling import KnownWords, SpellingCorrector
from envs.vae import load_checkpoint

VAE_DIR = REPO_ROOT / "data" / "vae"


def checkpoint_path(name_or_path: str | Path) -> Path:
    """A shipped checkpoint by name (``"lander"`` -> ``data/vae/lander.pt``, ``"lander_plain"``, ...) or a path."""
    name = str(name_or_path)
    if "/" not in name and "\\" not in name and not name.endswith(".pt"):
        return VAE_DIR / f"{name}.pt"
    return Path(name_or_path)


class CachedEncoder:
    """What every message encoder shares: input checks, a cache by exact text, ``encode`` / ``encode_one``.

    A subclass calls ``super().__init__(latent_dim, cache_size)`` and implements ``_compute(new_messages)
    -> float32 (n, latent_dim)``. One that reads messages with SBERT sets ``sbert_model`` and implements
    ``_load_sbert()``: ``sbert`` is then loaded on first use (long messages warn that they are truncated,
    messages SBERT cannot read are refused as ``on_unknown`` says, ``envs.sbert.check_readable``), and
    ``cache_identity()`` names what its latents depend on, so that ``envs.latent_cache`` can keep the
    latents of whole message sources on disk. A repeated message costs a dictionary lookup (up to
    ``cache_size`` distinct messages; the oldest are dropped first).
    """

    sbert_model: str | None = None
    _sbert = None

    @property
    def sbert(self):
        """The SBERT model that reads the messages (None for an encoder without one), loaded on first use:
        a run whose latents all come from the disk cache never loads it."""
        if self._sbert is None and self.sbert_model is not None:
            self._sbert = self._load_sbert()
        return self._sbert

    def _load_sbert(self):
        raise NotImplementedError

    @property
    def max_tokens(self) -> int | None:
        """The word pieces SBERT reads of a message (256 for all-MiniLM-L6-v2); None without SBERT."""
        return None if self.sbert is None else int(self.sbert.max_seq_length)

    def __init__(self, latent_dim: int, cache_size: int = 100_000, on_unknown: str = "error"):
        self.latent_dim = int(latent_dim)
        self.cache_size = cache_size
        self._cache: dict[str, np.ndarray] = {}
        self.on_unknown = on_unknown
        self._readable: set[str] = set()  # messages check_readable has passed, not checked again

    def cache_identity(self) -> dict | None:
        """What the latents depend on besides the message, for ``envs.latent_cache`` keys; None: not cached."""
        return None

    def compute_latents(self, messages: list[str]) -> np.ndarray:
        """``encode(messages)``, for a message source missing from the disk cache; an encoder that reads frozen
        SBERT overrides it to take SBERT's embeddings from the disk cache too (``SbertEmbeddings``)."""
        return self.encode(messages)

    def _new(self, messages: list[str]) -> list[str]:
        return [m for m in dict.fromkeys(messages) if m not in self._cache]

    def remember(self, messages: list[str], latents: np.ndarray) -> None:
        """Take latents computed earlier (``envs.latent_cache``) into the cache by text; known ones are kept."""
        for message, latent in zip(messages, latents):
            if message not in self._cache:
                self._store(message, latent)

    def _store(self, message: str, latent: np.ndarray) -> None:
        if len(self._cache) >= self.cache_size:
            self._cache.pop(next(iter(self._cache)))  # dicts keep insertion order: drop the oldest
        self._cache[message] = latent

    def check_messages(self, messages) -> list[str]:
        """``messages`` as a list, or the ``TypeError`` / ``ValueError`` of ``encode``'s input rules (with SBERT:
        ``UnreadableMessage`` for a message mostly of word pieces it does not know, unless ``on_unknown`` relaxes it)."""
        if isinstance(messages, str):
            raise TypeError("encode() takes a list of messages, not a single str; use encode_one(message)")
        if not isinstance(messages, (list, tuple)):
            raise TypeError(f"encode() takes a list of strings, got {type(messages).__name__}")
        for i, message in enumerate(messages):
            if not isinstance(message, str):
                raise TypeError(f"message {i} is a {type(message).__name__}, not a str: {message!r}")
            if not message.strip():
                raise ValueError(f"message {i} is empty or whitespace-only: {message!r}")
        self.check_readable(messages)
        return list(messages)

    def check_readable(self, messages: list[str]) -> None:
        """``envs.sbert.check_readable`` with this encoder's SBERT model and ``on_unknown`` (nothing to check
        without SBERT); reads only the tokenizer, so latents from the disk cache still need no SBERT."""
        if self.sbert_model is None or self.on_unknown == "ignore":
            return
        new = [m for m in dict.fromkeys(messages) if m not in self._readable]
        if new:
            check_readable(new, self.sbert_model, self.on_unknown)
            self._readable.update(new)

    def _compute(self, messages: list[str]) -> np.ndarray:
        raise NotImplementedError

    def encode(self, messages: list[str]) -> np.ndarray:
        messages = self.check_messages(messages)
        latents = {m: self._cache[m] for m in messages if m in self._cache}
        new = [m for m in dict.fromkeys(messages) if m not in latents]
        if new:
            self._warn_if_truncated(new)
            for message, latent in zip(new, self._compute(new)):
                latents[message] = latent
                self._store(message, latent)
        if not messages:
            return np.zeros((0, self.latent_dim), dtype=np.float32)
        return np.stack([latents[m] for m in messages])

    def encode_one(self, message: str) -> np.ndarray:
        """The latent of one message, float32 ``(latent_dim,)``."""
        return self.encode([message])[0]

    def _warn_if_truncated(self, messages: list[str]) -> None:
        if self.sbert_model is None:
            return
        for message in messages:
            n_tokens = len(self.sbert.tokenizer(message, add_special_tokens=True)["input_ids"])
            if n_tokens > self.max_tokens:
                warnings.warn(
                    f"message of {n_tokens} word pieces is longer than SBERT's limit of {self.max_tokens}; "
                    f"only its beginning is encoded: {message[:60]!r}...",
                    UserWarning,
                    stacklevel=3,
                )


class MessageEncoder(CachedEncoder):
    """Maps messages to the latent means of a trained message VAE: SBERT embedding, then the VAE encoder.

    If the checkpoint carries a LoRA adapter for SBERT (``vae_train.py --finetune-epochs``, our
    intent-aware extension), it is merged into a private copy of the SBERT model at load time.

    ``MessageEncoder("lander")`` loads ``data/vae/lander.pt`` (``"lander_plain"``: the paper's plain VAE;
    or give a checkpoint path) and the SBERT
    model recorded in it. ``encode(["keep right", ...])`` returns a float32 array ``(n, latent_dim)``.
    Messages are embedded in batches and cached by their exact text, so a repeated message costs a
    dictionary lookup (up to ``cache_size`` distinct messages; the oldest are dropped first).

    Input rules (a clear error, never a silent wrong vector):
    - ``encode`` takes a list (or tuple) of strings; a bare ``str`` is refused rather than iterated
      character by character (use ``encode_one`` for a single message);
    - a non-string, or an empty or whitespace-only message, raises ``TypeError`` / ``ValueError``;
    - ``sbert_model=`` or ``latent_dim=`` that differ from the checkpoint, or an SBERT model whose
      embedding size differs from the one the VAE was trained on, raise ``ValueError``.

    What SBERT can read: all-MiniLM-L6-v2 knows English word pieces; other scripts (Chinese, emoji) are ``[UNK]``
    to it and such messages would all encode alike, so a message more than half ``[UNK]`` raises
    ``envs.sbert.UnreadableMessage`` (``on_unknown="warn"``: a warning instead; ``"ignore"``: accepted).
    Accented Latin text is read without its accents. Sentence-BERT reads at most ``max_tokens`` word pieces (256 for
    all-MiniLM-L6-v2): the rest of a longer message is ignored, so the latent reflects only its
    beginning. A ``UserWarning`` says so the first time such a message is encoded (not again when its
    latent comes from the disk cache, ``envs.latent_cache``).

    SBERT is loaded on the first message that must be embedded, so an encoder whose messages come from the
    disk cache never loads it. The checks above still run at construction: the embedding size is read from
    the SBERT model's files (the model is loaded there only if they do not say it), and checked again
    against the model when it is loaded.
    """

    def __init__(
        self,
        checkpoint: str | Path = "lander",
        *,
        sbert_model: str | None = None,
        latent_dim: int | None = None,
        batch_size: int = 64,
        cache_size: int = 100_000,
        on_unknown: str = "error",
    ):
        self.path = checkpoint_path(checkpoint)
        self.vae, ckpt = load_checkpoint(self.path)
        self.config = ckpt["config"]
        self.sbert_model = self.config["sbert_model"]
        super().__init__(self.config["latent_dim"], cache_size, on_unknown)
        self.intents = tuple(self.config.get("intents", ()))
        if sbert_model is not None and resolve_sbert(sbert_model) != resolve_sbert(self.sbert_model):
            raise ValueError(
                f"{self.path} was trained on embeddings of SBERT model {self.sbert_model!r}, not {sbert_model!r}; "
                "retrain the VAE for that model (gen_messages.py --sbert-model ..., then vae_train.py)"
            )
        if latent_dim is not None and latent_dim != self.latent_dim:
            raise ValueError(f"{self.path} has a {self.latent_dim}-d latent, but {latent_dim} was asked for")
        self.adapter = ckpt.get("sbert_adapter")
        self.checkpoint_sha256 = ckpt["file_sha256"]
        self._check_embedding_dim(sbert_dimension_from_files(self.sbert_model) or sbert_dimension(self.sbert))
        self.mean = ckpt["embedding_mean"]
        self.std = ckpt["embedding_std"]
        self.batch_size = batch_size
        self._spelling = None

    @property
    def spelling(self) -> SpellingCorrector | None:
        """The robust encoder's spelling correction (vae_train.py --spelling-correction), applied to every message
        before SBERT reads it; None for an encoder trained without it."""
        if self._spelling is None and self.config.get("spelling_words"):
            self._spelling = SpellingCorrector(self.config["spelling_words"], KnownWords(self.sbert.tokenizer))
        return self._spelling

    def __repr__(self) -> str:
        return f"MessageEncoder({str(self.path)!r}, sbert={self.sbert_model!r}, latent_dim={self.latent_dim})"

    def _check_embedding_dim(self, embedding_dim: int) -> None:
        if embedding_dim != self.config["embedding_dim"]:
            raise ValueError(
                f"SBERT model {self.sbert_model!r} gives {embedding_dim}-d embeddings, but {self.path} "
                f"was trained on {self.config['embedding_dim']}-d ones"
            )

    def _load_sbert(self):
        if self.adapter:  # intent-aware extension: a private copy of SBERT with the checkpoint's LoRA update merged in
            sbert = load_adapted_sbert(self.sbert_model, self.adapter)
        else:
            sbert = load_sbert(self.sbert_model)
        self._check_embedding_dim(sbert_dimension(sbert))
        return sbert

    def cache_identity(self) -> dict:
        """The checkpoint's bytes (weights, standardisation, LoRA adapter, config), the SBERT model and its
        batch size (batches change the last bits of an embedding)."""
        return {
            "encoder": "vae",
            "checkpoint_sha256": self.checkpoint_sha256,
            "sbert": sbert_identity(self.sbert_model),
            "batch_size": self.batch_size,
        }

    def compute_latents(self, messages: list[str]) -> np.ndarray:
        new = self._new(messages)
        # frozen SBERT reading the messages as written: the plain VAEs and SbertEncoder share its embeddings
        if new and not self.adapter and not self.config.get("spelling_words"):
            # on_unknown: the messages passed this encoder's own check (check_messages) already
            embeddings = SbertEmbeddings(self.sbert_model, batch_size=self.batch_size, on_unknown="ignore")
            self.remember(new, self.encode_embeddings(encode_cached(embeddings, new)))
        return self.encode(messages)

    @torch.no_grad()
    def encode_embeddings(self, embeddings: np.ndarray) -> np.ndarray:
        """Latent means of already computed (unit-norm) SBERT embeddings, float32 ``(n, latent_dim)``."""
        x = (torch.as_tensor(np.asarray(embeddings, dtype=np.float32)) - self.mean) / self.std
        mu, _ = self.vae.encode(x)
        return mu.numpy().astype(np.float32)

    def _compute(self, messages: list[str]) -> np.ndarray:
        if self.spelling is not None:
            messages = [self.spelling.correct(message) for message in messages]
        return self.encode_embeddings(encode_texts(self.sbert, messages, self.batch_size))


class SbertEncoder(CachedEncoder):
    """Frozen Sentence-BERT embeddings as the message vector, no VAE (the encoder ablation of
    ``robustness.py``): ``SbertEncoder()`` gives the 384-d embeddings of all-MiniLM-L6-v2 (any other SBERT
    model by name or path). Same ``encode`` / ``encode_one`` and input rules as ``MessageEncoder``.

    The unit-norm embedding is multiplied by sqrt(dim), so a coordinate has a spread of about 1 (0.8-0.9 on
    our corpora, at most 5 in absolute value), like the VAE latents it is compared with; unscaled, every
    coordinate would be ~0.05 and the policy network would start out all but blind to the message.
    """

    def __init__(
        self, sbert_model: str = DEFAULT_SBERT, *, batch_size: int = 64, cache_size: int = 100_000, on_unknown: str = "error"
    ):
        self.sbert_model = sbert_model
        self.batch_size = batch_size
        super().__init__(sbert_dimension_from_files(sbert_model) or sbert_dimension(self.sbert), cache_size, on_unknown)

    def __repr__(self) -> str:
        return f"SbertEncoder({self.sbert_model!r}, latent_dim={self.latent_dim})"

    def _load_sbert(self):
        sbert = load_sbert(self.sbert_model)
        # no latent_dim yet while __init__ loads the model to learn its size (files that do not say it)
        if hasattr(self, "latent_dim") and sbert_dimension(sbert) != self.latent_dim:
            raise ValueError(
                f"SBERT model {self.sbert_model!r} gives {sbert_dimension(sbert)}-d embeddings, but "
                f"its files say {self.latent_dim}"
            )
        return sbert

    def cache_identity(self) -> dict:
        return {
            "encoder": "sbert",
            "sbert": sbert_identity(self.sbert_model),
            "batch_size": self.batch_size,
            "scale": "sqrt(dim)",
        }

    def compute_latents(self, messages: list[str]) -> np.ndarray:
        new = self._new(messages)
        if new:
            embeddings = encode_cached(
                SbertEmbeddings(self.sbert_model, batch_size=self.batch_size, on_unknown="ignore"), new
            )  # checked by check_messages
            self.remember(new, embeddings * np.float32(np.sqrt(self.latent_dim)))
        return self.encode(messages)

    def _compute(self, messages: list[str]) -> np.ndarray:
        return encode_texts(self.sbert, messages, self.batch_size) * np.float32(np.sqrt(self.latent_dim))


class SbertEmbeddings(SbertEncoder):
    """The unit-norm embeddings of a frozen SBERT model, unscaled: what ``SbertEncoder`` scales and a plain VAE
    reads. Those encoders take them from the disk cache (``envs.latent_cache``), so a message source is passed
    through SBERT once for all of them."""

    def __repr__(self) -> str:
        return f"SbertEmbeddings({self.sbert_model!r}, dim={self.latent_dim})"

    def cache_identity(self) -> dict:
        return {"encoder": "sbert-embeddings", "sbert": sbert_identity(self.sbert_model), "batch_size": self.batch_size}

    def compute_latents(self, messages: list[str]) -> np.ndarray:
        return self.encode(messages)

    def _compute(self, messages: list[str]) -> np.ndarray:
        return encode_texts(self.sbert, messages, self.batch_size)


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


def load_encoder(spec: str, domain: str, *, latent_dim: int | None = None, on_unknown: str = "error") -> CachedEncoder:
    """The message encoder a script's ``--vae-checkpoint`` names: a VAE checkpoint (``MessageEncoder``),
    ``"keywords"`` (``KeywordEncoder``: the templated baseline, a one-hot of the intent its
    rules find), ``"sbert"`` / ``"sbert:<model>"`` (``SbertEncoder``: frozen SBERT, no VAE).

    ``latent_dim`` (the script's ``--message-dim``) must equal the encoder's vector size; a mismatch is an
    ``InputError`` that names the size to pass, never a silently reshaped observation. ``on_unknown``: what the
    SBERT-based encoders do with a message they cannot read (``envs.sbert.check_readable``).
    """
    spec = str(spec)
    if spec == "keywords":
        encoder = KeywordEncoder(domain)
    elif spec == "sbert" or spec.startswith("sbert:"):
        encoder = SbertEncoder(spec.partition(":")[2] or DEFAULT_SBERT, on_unknown=on_unknown)
    else:
        encoder = MessageEncoder(spec, on_unknown=on_unknown)
    if latent_dim is not None and latent_dim != encoder.latent_dim:
        raise InputError(
            f"encoder {spec!r} gives {encoder.latent_dim}-d message vectors, but the message slot "
            f"has {latent_dim} (pass --message-dim {encoder.latent_dim})"
        )
    return encoder
