"""LoRA adapters (Hu et al. 2021) for the Sentence-BERT transformer: our intent-aware extension.

The paper keeps Sentence-BERT frozen. With all-MiniLM-L6-v2, mirrored messages ("hazard on the left" /
"... on the right") are nearly the same vector and "keep right" means "the hazard is left", so no
classifier on the frozen embeddings separates the intents of unseen wording well (see the README).
``vae_train.py --finetune-epochs N`` therefore adapts SBERT on the *train* split with low-rank updates
of its linear layers; only the small A and B matrices are stored in the VAE checkpoint, and
``MessageEncoder`` merges them into a private copy of the base model (no cost per message).
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn

from envs.sbert import load_sbert

# the attention projections and feed-forward layers of every BERT layer (the unused pooler is left alone)
DEFAULT_TARGETS = ("query", "key", "value", "dense")


class LoRALinear(nn.Module):
    """``base(x) + scale * x A^T B^T`` with ``A: (rank, in)``, ``B: (out, rank)``; ``B = 0`` at the start."""

    def __init__(self, base: nn.Linear, rank: int, alpha: float):
        super().__init__()
        self.base = base
        self.scale = alpha / rank
        self.A = nn.Parameter(torch.empty(rank, base.in_features))
        self.B = nn.Parameter(torch.zeros(base.out_features, rank))
        nn.init.kaiming_uniform_(self.A, a=math.sqrt(5))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.base(x) + (x @ self.A.T @ self.B.T) * self.scale


def transformer_of(sbert) -> nn.Module:
    """The Hugging Face model inside a SentenceTransformer's first module."""
    module = sbert[0]
    return module.auto_model if hasattr(module, "auto_model") else module.model


def add_lora(sbert, rank: int, alpha: float, targets=DEFAULT_TARGETS) -> dict[str, LoRALinear]:
    """Freeze ``sbert`` and wrap its target linear layers in LoRA; returns them by qualified name."""
    model = transformer_of(sbert)
    for parameter in sbert.parameters():
        parameter.requires_grad_(False)
    wrapped = {}
    for name, module in list(model.named_modules()):
        if not name.startswith("encoder."):
            continue
        for child_name, child in list(module.named_children()):
            if isinstance(child, nn.Linear) and child_name in targets:
                lora = LoRALinear(child, rank, alpha)
                setattr(module, child_name, lora)
                wrapped[f"{name}.{child_name}"] = lora
    if not wrapped:
        raise ValueError(f"no linear layers named {targets} in {type(model).__name__}")
    return wrapped


def lora_state(wrapped: dict[str, LoRALinear]) -> dict[str, torch.Tensor]:
    """The learned low-rank factors, detached (what a checkpoint stores)."""
    state = {}
    for name, lora in wrapped.items():
        state[f"{name}.A"] = lora.A.detach().clone()
        state[f"{name}.B"] = lora.B.detach().clone()
    return state


def unwrap_lora(sbert, wrapped: dict[str, LoRALinear]) -> None:
    """Put the plain linear layers back (with the update merged in), so the model runs at full speed."""
    model = transformer_of(sbert)
    for name, lora in wrapped.items():
        parent_name, child_name = name.rsplit(".", 1)
        with torch.no_grad():
            lora.base.weight += (lora.B @ lora.A) * lora.scale
        setattr(model.get_submodule(parent_name), child_name, lora.base)


@torch.no_grad()
def merge_lora(sbert, state: dict[str, torch.Tensor], scale: float) -> None:
    """Add stored low-rank updates to ``sbert``'s weights in place: ``W += scale * B A``."""
    model = transformer_of(sbert)
    names = sorted({key.rsplit(".", 1)[0] for key in state})
    for name in names:
        linear = model.get_submodule(name)
        if not isinstance(linear, nn.Linear):
            raise ValueError(f"adapter targets {name}, which is not a linear layer of this SBERT model")
        update = state[f"{name}.B"] @ state[f"{name}.A"]
        if update.shape != linear.weight.shape:
            raise ValueError(f"adapter for {name} has shape {tuple(update.shape)}, the layer {tuple(linear.weight.shape)}")
        linear.weight += scale * update


def load_adapted_sbert(sbert_model: str, adapter: dict):
    """A private copy of ``sbert_model`` with a checkpoint's ``{"scale", "state"}`` adapter merged in."""
    sbert = load_sbert(sbert_model, fresh=True)
    merge_lora(sbert, adapter["state"], adapter["scale"])
    return sbert
