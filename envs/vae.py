"""The message VAE (Kingma & Welling 2014) over Sentence-BERT embeddings, and its checkpoint format.

Used by ``vae_train.py`` (training) and ``envs.encoder.MessageEncoder`` (inference). A checkpoint is a
plain dict of tensors, numbers and strings so it loads with ``torch.load(weights_only=True)``::

    {"format": 1,
     "state_dict": {...},            # MessageVAE weights
     "embedding_mean": Tensor(d),    # per-dimension standardisation of the SBERT embeddings
     "embedding_std": Tensor(d),
     "config": {...},                # vars(Args) of vae_train.py plus sbert_model, embedding_dim,
                                     # latent_dim, hidden_sizes, intents, corpus/embedding hash
     "sbert_adapter": None | {"scale": float, "state": {name: Tensor}},   # LoRA factors (envs.adapter)
     "sha256": {part: str}}          # envs.checkpoint.tensor_digest of the four parts above, checked on load
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn as nn

from envs.checkpoint import CheckpointError, describe, read_checkpoint, with_digests
from envs.files import atomic_path
from envs.manifest import sha256

CHECKPOINT_FORMAT = 1


class MessageVAE(nn.Module):
    """MLP VAE: standardised embedding -> (mu, logvar) of a diagonal Gaussian latent -> reconstruction."""

    def __init__(self, embedding_dim: int, latent_dim: int, hidden_sizes: tuple[int, ...] = (256, 128)):
        super().__init__()
        layers, width = [], embedding_dim
        for size in hidden_sizes:
            layers += [nn.Linear(width, size), nn.ReLU()]
            width = size
        self.encoder = nn.Sequential(*layers)
        self.mu = nn.Linear(width, latent_dim)
        self.logvar = nn.Linear(width, latent_dim)
        layers, width = [], latent_dim
        for size in reversed(hidden_sizes):
            layers += [nn.Linear(width, size), nn.ReLU()]
            width = size
        layers.append(nn.Linear(width, embedding_dim))
        self.decoder = nn.Sequential(*layers)

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.encoder(x)
        return self.mu(h), self.logvar(h)

    def forward(self, x: torch.Tensor, generator: torch.Generator | None = None):
        mu, logvar = self.encode(x)
        noise = torch.randn(mu.shape, generator=generator, dtype=mu.dtype)
        z = mu + noise * torch.exp(0.5 * logvar)  # reparameterisation trick
        return self.decoder(z), mu, logvar


def save_checkpoint(
    path: Path | str, model: MessageVAE, mean: torch.Tensor, std: torch.Tensor, config: dict, adapter: dict | None = None
) -> None:
    checkpoint = {
        "format": CHECKPOINT_FORMAT,
        "state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
        "embedding_mean": mean.detach().clone().float(),
        "embedding_std": std.detach().clone().float(),
        "config": dict(config),
        "sbert_adapter": adapter,
    }
    with atomic_path(path) as tmp:
        torch.save(with_digests(checkpoint, ("state_dict", "embedding_mean", "embedding_std", "sbert_adapter")), tmp)


def load_checkpoint(path: Path | str) -> tuple[MessageVAE, dict]:
    """The VAE in eval mode, and the checkpoint dict, with ``"file_sha256"`` added: the hash of the bytes
    loaded (what caches of the encoder's output are keyed by; not stored in the file). Refuses, with a
    ``CheckpointError`` that says what the file is, anything but our plain-data format, and a damaged file
    (``envs.checkpoint.read_checkpoint``: the manifest of shipped files, the digests saved in the file)."""
    path = Path(path)
    expected = f"a message-VAE checkpoint of format {CHECKPOINT_FORMAT} (vae_train.py)"
    if not path.exists():
        raise CheckpointError(
            f"{path}: no such file (expected {expected}; train one with "
            "`python vae_train.py --domain <domain>`, or name a shipped one: lander, lander_plain, ...)"
        )
    checkpoint, data = read_checkpoint(path, expected)  # one read: the hash is of exactly the weights loaded
    if checkpoint.get("format") != CHECKPOINT_FORMAT or "state_dict" not in checkpoint:
        raise CheckpointError(f"{path} is {describe(checkpoint)}, not {expected}")
    checkpoint["file_sha256"] = sha256(data)
    config = checkpoint["config"]
    model = MessageVAE(config["embedding_dim"], config["latent_dim"], tuple(config["hidden_sizes"]))
    model.load_state_dict(checkpoint["state_dict"])
    model.eval()
    return model, checkpoint
