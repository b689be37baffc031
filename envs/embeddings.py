"""The embeddings file of a corpus: its phrasings' Sentence-BERT embeddings, ``data/embeddings/<domain>.npz``.

The file keeps the content hash of what made it (``embedding_hash``: corpus, model, format), so a re-run with
unchanged inputs can skip the SBERT pass, and the SHA-256 of the array (checked on load, as is the manifest of
shipped files, ``envs.manifest``).
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import numpy as np

from envs.cli import InputError
from envs.files import REPO_ROOT, atomic_path
from envs.messages import flatten

# bump when the way embeddings are computed changes, so stale .npz files are recomputed
EMBEDDING_FORMAT = 1
EMBEDDINGS_DIR = REPO_ROOT / "data" / "embeddings"


def embedding_hash(corpus: dict, sbert_model: str) -> str:
    """Content hash of everything that determines the embeddings file."""
    texts, intents, splits = flatten(corpus)
    payload = json.dumps(
        {"format": EMBEDDING_FORMAT, "sbert": sbert_model, "texts": texts, "intents": intents, "splits": splits},
        ensure_ascii=False,
    )
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()


def embeddings_path(domain: str, embeddings_dir: Path | str = EMBEDDINGS_DIR) -> Path:
    return Path(embeddings_dir) / f"{domain}.npz"


def array_digest(array: np.ndarray) -> str:
    """SHA-256 of an array's dtype, shape and bytes."""
    header = f"{array.dtype.str}{array.shape}".encode()
    return hashlib.sha256(header + np.ascontiguousarray(array).tobytes()).hexdigest()


def load_embeddings(path: Path | str) -> dict:
    """The arrays of an embeddings file, strings as Python ``str``; a file that differs from the manifest of
    shipped files (``envs.manifest``) or whose embeddings do not match their saved SHA-256 is refused."""
    from envs.manifest import DamagedFile, verify

    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file (python gen_messages.py --domain <domain> writes it)") from None
    verify(path, data)
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as arrays:
            out = {key: arrays[key] for key in arrays.files}
    except Exception as exc:  # a truncated or damaged zip (its CRC), or not an .npz at all
        raise DamagedFile(f"{path}: cannot be read as an embeddings file ({type(exc).__name__}: {exc})") from None
    saved_digest = str(out.pop("embeddings_sha256", ""))  # files written before digests have none
    if saved_digest and array_digest(out["embeddings"]) != saved_digest:
        raise DamagedFile(f"{path}: its embeddings do not match the SHA-256 saved with them: the file is damaged")
    for key in ("sbert_model", "content_hash", "domain"):
        out[key] = str(out[key])
    out["dim"] = int(out["dim"])
    return out


def write_embeddings(path: Path | str, corpus: dict, sbert_model: str, vectors: np.ndarray) -> None:
    texts, intents, splits = flatten(corpus)
    assert len(texts) == len(vectors), "one embedding per phrasing"
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:  # np.savez on a file object keeps the temporary name (no ".npz" added)
            np.savez(
                f,
                embeddings=vectors.astype(np.float32),
                texts=np.array(texts, dtype=str),
                intents=np.array(intents, dtype=str),
                split=np.array(splits, dtype=str),
                sbert_model=np.array(sbert_model),
                dim=np.array(vectors.shape[1]),
                domain=np.array(corpus["domain"]),
                content_hash=np.array(embedding_hash(corpus, sbert_model)),
                embeddings_sha256=np.array(array_digest(vectors.astype(np.float32))),
            )
