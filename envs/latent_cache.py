"""The latents of whole message sources, cached on disk, so a run whose phrasings were encoded before starts
without loading Sentence-BERT.

``encode_cached(encoder, texts)`` equals ``encoder.encode(texts)``. An entry is ``<cache dir>/<key>.npz``
with ``key`` = sha256 of (``FORMAT``, the encoder's ``cache_identity()``, the phrasings in order). The
identity of a VAE encoder is the sha256 of its checkpoint file's bytes, the SBERT model it reads with and
the batch size; that of frozen SBERT is the model (``envs.sbert.sbert_identity``) and the batch size.
Encoders that read frozen SBERT (the plain VAEs, ``SbertEncoder``) also cache SBERT's embeddings
(``envs.encoder.SbertEmbeddings``), so a new plain VAE on known phrasings needs no SBERT pass. An encoder
without an identity (the keyword rules, cheaper to rerun than to read; a ``PrecomputedLatents`` table) is
not cached. A changed phrasing, a retrained checkpoint or a bumped ``FORMAT`` is a new key, so an entry is
never stale: old ones are simply not read again.

The cache dir is ``$SEEDS_CACHE_DIR/latents``, by default ``.cache/latents`` in the repository
(git-ignored). Entries are written atomically and can be deleted at any time; a process that misses an entry
holds ``<key>.npz.lock`` while it computes it, so another one that needs the same entry (the runs of a sweep,
started together on one corpus) waits and reads it instead of encoding it again. An entry that fails to load,
or whose stored key, shape or digest of the latents does not match, is reported with a ``UserWarning``,
recomputed and rewritten, never used.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from envs.files import REPO_ROOT, atomic_path

FORMAT = 1  # bump when the way latents are computed changes, so every older entry is recomputed
CACHE_DIR_ENV = "SEEDS_CACHE_DIR"


def cache_dir() -> Path:
    """Where the entries are: ``$SEEDS_CACHE_DIR/latents``, else ``<repo>/.cache/latents``."""
    return Path(os.environ.get(CACHE_DIR_ENV) or REPO_ROOT / ".cache") / "latents"


def cache_key(identity: dict, texts: list[str]) -> str:
    payload = json.dumps({"format": FORMAT, "encoder": identity, "texts": list(texts)}, ensure_ascii=False, sort_keys=True)
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()


def digest(latents: np.ndarray) -> str:
    """sha256 of the array's dtype, shape and bytes."""
    header = f"{latents.dtype.str}{latents.shape}".encode()
    return hashlib.sha256(header + np.ascontiguousarray(latents).tobytes()).hexdigest()


def read_entry(path: Path, key: str, shape: tuple[int, int]) -> np.ndarray | None:
    """The latents stored at ``path``, or None if there are none (a warning if the file is there but bad)."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            stored_key, latents, stored_digest = str(data["key"]), data["latents"], str(data["digest"])
    except FileNotFoundError:  # deleted since
        return None
    except Exception as exc:  # truncated, not an .npz, arrays missing: whatever it is, it is not used
        problem = f"cannot be read ({type(exc).__name__}: {exc})"
    else:
        if stored_key != key:
            problem = "holds the latents of another key"
        elif latents.dtype != np.float32 or latents.shape != shape:
            problem = f"holds {latents.dtype} latents of shape {latents.shape}, expected float32 {shape}"
        elif digest(latents) != stored_digest:
            problem = "holds latents that do not match their digest"
        else:
            return latents
    warnings.warn(f"latent cache entry {path} {problem}; recomputing it", UserWarning, stacklevel=3)
    return None


def entry_version(path: Path):
    """What tells one state of an entry's file from another (None: no file)."""
    try:
        stat = path.stat()
    except OSError:
        return None
    return stat.st_mtime_ns, stat.st_size, stat.st_ino


@contextmanager
def entry_lock(path: Path):
    """An exclusive lock (POSIX ``flock``) on ``<entry>.lock`` while the entry is computed; where there is none
    to be had (not POSIX, a read-only cache), no lock: at worst two processes compute the same entry."""
    lock = None
    try:
        import fcntl

        path.parent.mkdir(parents=True, exist_ok=True)
        lock = open(path.with_name(path.name + ".lock"), "a")
        fcntl.flock(lock, fcntl.LOCK_EX)
    except (ImportError, OSError):
        pass
    try:
        yield
    finally:
        if lock is not None:
            lock.close()  # releases the lock


def write_entry(path: Path, key: str, identity: dict, latents: np.ndarray) -> None:
    """Write one entry atomically; a cache that cannot be written costs a warning, never the run."""
    try:
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:  # np.savez on a file object keeps the temporary name (no ".npz" added)
                np.savez(
                    f,
                    latents=latents,
                    key=np.array(key),
                    digest=np.array(digest(latents)),
                    identity=np.array(json.dumps(identity, sort_keys=True)),
                )
    except OSError as exc:
        warnings.warn(
            f"could not write the latent cache entry {path} ({exc}); set {CACHE_DIR_ENV} to a "
            "writable directory to keep latents between runs",
            UserWarning,
            stacklevel=3,
        )


def encode_cached(encoder, texts: list[str]) -> np.ndarray:
    """``encoder.encode(texts)``, read from the disk cache when this encoder encoded exactly these phrasings
    before (the encoder's in-memory cache then learns them too, and SBERT is not loaded)."""
    identity = encoder.cache_identity() if hasattr(encoder, "cache_identity") else None
    if identity is None:
        return encoder.encode(texts)
    texts = encoder.check_messages(texts)
    if not texts:
        return encoder.encode(texts)
    key = cache_key(identity, texts)
    path = cache_dir() / f"{key}.npz"
    shape = (len(texts), encoder.latent_dim)
    seen = entry_version(path)
    latents = read_entry(path, key, shape)
    if latents is None:
        with entry_lock(path):  # another process may be computing it: wait, then read what it wrote
            if entry_version(path) not in (None, seen):
                latents = read_entry(path, key, shape)
            if latents is None:
                latents = np.ascontiguousarray(encoder.compute_latents(texts), dtype=np.float32)
                write_entry(path, key, identity, latents)
    encoder.remember(texts, latents)
    return latents
