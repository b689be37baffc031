"""The manifest of shipped files: ``data/MANIFEST.json`` gives the SHA-256 of every file under ``data/``, so that
a shipped agent, VAE or embeddings file that was damaged or replaced is refused when it is loaded.

    python -m envs.manifest            # write data/MANIFEST.json for the files under data/ as they are now
    python -m envs.manifest --check    # exit 1 unless every listed file matches and every file is listed

Run the first after shipping anything into ``data/`` (``table1.py --ship``, ``vae_train.py --out data/vae/...``,
``gen_messages.py``) and commit the manifest with the files. Agents (``envs.checkpoint.read_checkpoint``), VAE
checkpoints (``envs.vae.load_checkpoint``) and embeddings (``envs.embeddings.load_embeddings``) are checked
against it on every load: a listed file whose bytes differ is refused (``DamagedFile``). A file the manifest
does not list yet, such as an agent shipped since it was written, loads (checked by the digest of its tensors
that every checkpoint saved now carries); ``--check`` lists it, so the test suite passes while shipments are
under way and ``--check`` says when the manifest is due. The corpus (``data/messages``), which
``gen_messages.py`` edits in place and validates itself, is checked by ``--check`` only.

A manifest covers the files below the folder it is in, by paths relative to that folder: a copy of ``data/``
with its manifest is checked in the same way (the tests damage such a copy).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

from envs.cli import InputError
from envs.files import REPO_ROOT, write_json_atomic

MANIFEST_NAME = "MANIFEST.json"
DATA_DIR = REPO_ROOT / "data"
FORMAT = 1
COMMAND = "python -m envs.manifest"


class DamagedFile(InputError):
    """A file whose bytes or tensors are not those recorded for it."""


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def shipped_files(root: Path | str = DATA_DIR) -> list[Path]:
    """Every file under ``root`` but the manifest and hidden ones (``.tmp-*`` files of an interrupted write)."""
    root = Path(root)
    return sorted(
        p
        for p in root.rglob("*")
        if p.is_file()
        and p.name != MANIFEST_NAME
        and not any(part.startswith(".") or part == "__pycache__" for part in p.relative_to(root).parts)
    )


def write_manifest(root: Path | str = DATA_DIR) -> Path:
    """``<root>/MANIFEST.json``: the path (relative to ``root``), size and SHA-256 of every shipped file."""
    root = Path(root)
    return _write(root, {p.relative_to(root).as_posix(): _entry(p) for p in shipped_files(root)})


def record_files(paths, root: Path | str = DATA_DIR) -> Path:
    """Re-record ``paths`` (files below ``root``) in ``<root>/MANIFEST.json``, its other entries as they are."""
    root = Path(root)
    files = dict(read_manifest(root / MANIFEST_NAME) or {})
    files.update({Path(p).resolve().relative_to(root.resolve()).as_posix(): _entry(Path(p)) for p in paths})
    return _write(root, dict(sorted(files.items())))


def _entry(path: Path) -> dict:
    return {"bytes": path.stat().st_size, "sha256": sha256(path.read_bytes())}


def _write(root: Path, files: dict) -> Path:
    path = root / MANIFEST_NAME
    about = f"SHA-256 of every file below this folder; {COMMAND} rewrites it, --check compares"
    write_json_atomic(path, {"format": FORMAT, "about": about, "files": files})
    return path


def read_manifest(path: Path) -> dict | None:
    """The ``files`` of a manifest, or None if ``path`` is not one of ours."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data["files"] if isinstance(data, dict) and isinstance(data.get("files"), dict) else None


_CACHE: dict[Path, tuple[int, dict | None]] = {}  # manifest path -> (mtime_ns, files), so a load reads it once


def manifest_entry(path: Path | str) -> tuple[Path, dict] | None:
    """(the manifest, its entry) for ``path``: the nearest ``MANIFEST.json`` of ours in the folders above it, if
    that lists the file; None if no manifest covers it."""
    path = Path(path).resolve()
    for folder in path.parents:
        manifest = folder / MANIFEST_NAME
        try:
            mtime = manifest.stat().st_mtime_ns
        except OSError:
            continue
        if _CACHE.get(manifest, (None,))[0] != mtime:
            _CACHE[manifest] = (mtime, read_manifest(manifest))
        files = _CACHE[manifest][1]
        if files is None:
            continue  # someone else's MANIFEST.json: look further up
        entry = files.get(path.relative_to(folder).as_posix())
        return (manifest, entry) if entry is not None else None
    return None


def verify(path: Path | str, data: bytes) -> None:
    """Raise ``DamagedFile`` if a manifest lists ``path`` with another SHA-256 than that of ``data`` (its bytes)."""
    found = manifest_entry(path)
    if found is not None and sha256(data) != found[1]["sha256"]:
        manifest, entry = found
        raise DamagedFile(
            f"{path}: its bytes do not match the SHA-256 that {manifest} records for it ({len(data)} "
            f"bytes, {entry['bytes']} shipped): the file is damaged or was replaced; restore it "
            f"(git checkout -- {path}) or, if you replaced it on purpose, record it: {COMMAND}"
        )


def check(root: Path | str = DATA_DIR) -> tuple[list[str], list[str], list[str]]:
    """(listed files that differ, listed files that are gone, files under ``root`` the manifest does not list)."""
    root = Path(root)
    files = read_manifest(root / MANIFEST_NAME)
    if files is None:
        raise InputError(f"{root / MANIFEST_NAME}: no manifest there (write one: {COMMAND})")
    damaged = [
        name
        for name, entry in files.items()
        if (root / name).is_file() and sha256((root / name).read_bytes()) != entry["sha256"]
    ]
    gone = [name for name in files if not (root / name).is_file()]
    unlisted = [p.relative_to(root).as_posix() for p in shipped_files(root) if p.relative_to(root).as_posix() not in files]
    return damaged, gone, unlisted


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], prog=COMMAND)
    parser.add_argument(
        "--check",
        action="store_true",
        help="compare instead of writing: exit 1 if a listed file differs or is gone, or a file is not listed",
    )
    parser.add_argument("--root", default=str(DATA_DIR), help="the folder of shipped files (default: data/)")
    options = parser.parse_args()
    if not options.check:
        path = write_manifest(options.root)
        print(f"wrote {path}: {len(read_manifest(path))} files")
        raise SystemExit(0)
    try:
        damaged, gone, unlisted = check(options.root)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(1) from None
    for label, names in (
        ("differs from the manifest", damaged),
        ("is listed but gone", gone),
        ("is not listed (shipped since; record it: " + COMMAND + ")", unlisted),
    ):
        for name in names:
            print(f"{name}: {label}")
    print(
        "the manifest matches every file"
        if not (damaged or gone or unlisted)
        else f"{len(damaged)} differ, {len(gone)} gone, {len(unlisted)} not listed"
    )
    raise SystemExit(1 if damaged or gone or unlisted else 0)
