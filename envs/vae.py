"""The message VAE (Kingma & Welling 2014) over Sentence-BERT embeddings, and its checkpoint format.

Used by ``vae_train.py`` and ``plain_vae_sweep.py`` (training, ``fit_vae``) and ``envs.encoder.MessageEncoder``
(inference). A checkpoint is a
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
import torch.nn.functional as F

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


def fit_vae(
    model: MessageVAE,
    x_train: torch.Tensor,
    *,
    epochs: int,
    batch_size: int,
    learning_rate: float,
    beta: float,
    generator: torch.Generator,
    intent_head: nn.Module | None = None,
    labels: torch.Tensor | None = None,
    intent_weight: float = 0.0,
    on_epoch=None,
) -> list[dict]:
    """Train ``model`` in place on the standardised embeddings ``x_train`` (Adam, minibatches drawn and noise drawn
    from ``generator``); returns the per-epoch mean losses. The loss is reconstruction + ``beta`` * KL, plus, only
    when ``intent_head`` and ``labels`` are given, ``intent_weight`` * the cross-entropy of ``intent_head`` on the
    latent mean (``vae_train.py``'s intent-aware VAE): called without them, as ``plain_vae_sweep.py`` does, the
    training cannot see an intent label. ``on_epoch(epoch, losses)`` runs after every epoch (logging)."""
    parameters = list(model.parameters()) + (list(intent_head.parameters()) if intent_head is not None else [])
    optimizer = torch.optim.Adam(parameters, lr=learning_rate)
    history = []
    for epoch in range(1, epochs + 1):
        permutation = torch.randperm(len(x_train), generator=generator)
        sums = {"loss": 0.0, "recon": 0.0, "kl": 0.0, "intent": 0.0}
        for start in range(0, len(x_train), batch_size):
            mb_inds = permutation[start : start + batch_size]
            mb_x = x_train[mb_inds]
            recon, mu, logvar = model(mb_x, generator=generator)
            recon_loss = ((recon - mb_x) ** 2).sum(1).mean()  # Gaussian log-likelihood, unit variance
            kl_loss = (-0.5 * (1 + logvar - mu**2 - logvar.exp())).sum(1).mean()
            loss = recon_loss + beta * kl_loss
            intent_loss = torch.zeros(())
            if intent_head is not None and labels is not None:
                intent_loss = F.cross_entropy(intent_head(mu), labels[mb_inds])
                loss = loss + intent_weight * intent_loss
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            for key, value in (("loss", loss), ("recon", recon_loss), ("kl", kl_loss), ("intent", intent_loss)):
                sums[key] += value.item() * len(mb_inds)
        epoch_losses = {key: value / len(x_train) for key, value in sums.items()}
        history.append({"epoch": epoch, **epoch_losses})
        if on_epoch is not None:
            on_epoch(epoch, epoch_losses)
    return history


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
