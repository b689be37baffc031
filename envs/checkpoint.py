"""Reading checkpoints (agents of the PPO scripts, message VAEs) so that a file that is not what was asked for
fails with one line saying what it is and what was expected, and a damaged one is refused.

What is checked, in order: the file can be read; a manifest that lists it (``envs.manifest``: the shipped
files) has its SHA-256; ``torch.load(weights_only=True)`` reads it (a truncated file or another kind of file
does not); it is a dict; the tensors of each part it has match the digest it carries (``with_digests``, which
every checkpoint saved now gets: ``"sha256": {part: tensor_digest(part)}``). A part that a later step removes,
such as the optimizer state that ``table1.py --ship`` drops, is skipped. Files saved before digests existed
carry none and are checked by the manifest alone. ``read_agent`` adds what an agent must be: of the script's
domain, and for ``--resume`` with its optimizer state.
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import torch

from envs.cli import InputError
from envs.files import atomic_path, disk_space_checked
from envs.manifest import DamagedFile, verify
from envs.messages import INTENTS


class CheckpointError(InputError):
    """A file that is not the checkpoint that was asked for."""


def tensor_digest(tree) -> str:
    """SHA-256 of the tensors (name, dtype, shape, bytes) and plain values of a nested dict/list of them."""
    h = hashlib.sha256()

    def walk(obj, name):
        if isinstance(obj, torch.Tensor):
            t = obj.detach().cpu().contiguous()
            h.update(f"{name}:{t.dtype}:{tuple(t.shape)}:".encode())
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
        elif isinstance(obj, dict):
            for key in sorted(obj, key=str):
                walk(obj[key], f"{name}/{key}")
        elif isinstance(obj, (list, tuple)):
            for i, value in enumerate(obj):
                walk(value, f"{name}/{i}")
        else:
            h.update(f"{name}={obj!r};".encode())

    walk(tree, "")
    return h.hexdigest()


def with_digests(checkpoint: dict, parts) -> dict:
    """``checkpoint`` with ``"sha256"``: the ``tensor_digest`` of each of its ``parts``, checked when it is read."""
    return {**checkpoint, "sha256": {part: tensor_digest(checkpoint[part]) for part in parts}}


def save_atomically(path: Path | str, checkpoint: dict) -> None:
    """``torch.save(checkpoint)`` to ``path`` through a temporary file, so that a crash or a full disk leaves the
    last checkpoint as it was; a full disk is an ``InputError`` naming the file, the bytes needed and free."""
    with disk_space_checked(path, lambda: serialized_size(checkpoint)):
        with atomic_path(path) as tmp:
            torch.save(checkpoint, tmp)


def serialized_size(checkpoint: dict) -> int:
    """The bytes torch.save writes for ``checkpoint`` (serialized in memory)."""
    buffer = io.BytesIO()
    torch.save(checkpoint, buffer)
    return buffer.tell()


def read_checkpoint(path: Path | str, expected: str) -> tuple[dict, bytes]:
    """(the checkpoint dict, the file's bytes), or a ``CheckpointError`` / ``DamagedFile`` that says what the file
    is and that ``expected`` (e.g. "a lander agent saved by ppo_comm_lander.py") was asked for."""
    path = Path(path)
    try:
        data = path.read_bytes()  # read once: the bytes checked are the bytes loaded
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such file (expected {expected})") from None
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot be read ({exc.strerror or exc}; expected {expected})") from None
    verify(path, data)
    try:
        checkpoint = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated zip, random bytes, a pickle of objects: torch's own messages mislead here
        if not data.startswith(b"PK\x03\x04"):  # torch.save writes a zip archive
            kind = "not a PyTorch file"
        elif "weights_only" in str(exc):
            kind = "a PyTorch file of Python objects, not of tensors and plain values"
        else:
            kind = "a truncated or damaged PyTorch file"
        raise CheckpointError(
            f"{path}: cannot be read as a checkpoint ({kind}, {len(data)} bytes); expected {expected}"
        ) from None
    if not isinstance(checkpoint, dict):
        raise CheckpointError(f"{path}: holds a {type(checkpoint).__name__}, not a checkpoint; expected {expected}")
    for part, digest in (checkpoint.get("sha256") or {}).items():
        if part in checkpoint and tensor_digest(checkpoint[part]) != digest:
            raise DamagedFile(f"{path}: its {part!r} tensors do not match the SHA-256 saved with them: the file is damaged")
    return checkpoint, data


def describe(checkpoint: dict) -> str:
    """What a checkpoint read by ``read_checkpoint`` is, in a few words, for error messages."""
    if "model" in checkpoint and "args" in checkpoint:
        domain = checkpoint.get("domain", "?")
        if "optimizer" in checkpoint:
            return f"a {domain} run checkpoint of ppo_comm_{domain}.py"
        return f"a shipped {domain} agent of ppo_comm_{domain}.py (weights only, no optimizer state)"
    if "state_dict" in checkpoint and "config" in checkpoint:
        return f"a message-VAE checkpoint of vae_train.py ({checkpoint['config'].get('domain', '?')} corpus)"
    return "a PyTorch file of another kind (keys: " + ", ".join(map(str, list(checkpoint)[:6])) + ")"


def read_agent(path: Path | str, domain: str, *, for_resume: bool = False) -> dict:
    """An agent checkpoint of ``domain`` (``ppo_comm_<domain>.py``'s ``save_agent``); ``for_resume``: a run's own
    checkpoint, with the optimizer state that --resume continues from."""
    script = f"ppo_comm_{domain}.py"
    expected = f"a {domain} {'run checkpoint (runs/<run>/agent.pt)' if for_resume else 'agent'} saved by {script}"
    saved, _ = read_checkpoint(path, expected)
    is_agent = "model" in saved and "args" in saved
    if not is_agent or saved.get("domain") != domain:
        hint = ""
        if is_agent and saved.get("domain") in INTENTS:
            other = f"ppo_comm_{saved['domain']}.py"
            hint = f" (python {other} {'--resume' if for_resume else '--eval-only --checkpoint'} {path})"
        raise CheckpointError(f"{path} is {describe(saved)}; {script} takes {expected}{hint}")
    if for_resume and "optimizer" not in saved:
        raise CheckpointError(
            f"{path} is {describe(saved)}; --resume continues a run from its own checkpoint "
            f"(runs/<run>/agent.pt, with the optimizer state); evaluate this one with "
            f"python {script} --eval-only --checkpoint {path}"
        )
    return saved
