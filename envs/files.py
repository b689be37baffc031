"""Small file helpers every stage uses: writes that a crash cannot leave half done, and the commit the code
runs at (recorded in every artifact)."""

from __future__ import annotations

import errno
import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent


@contextmanager
def atomic_path(path: Path | str):
    """Yield a temporary path beside ``path``; on success it replaces ``path`` in one rename.

    A crash or Ctrl-C while writing leaves the previous file untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".tmp-{path.stem}-", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes the file private; give it the usual permissions
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def claim_dir(path: Path | str) -> Path:
    """Make the directory ``path`` for this process alone (an exclusive ``mkdir``, atomic on every filesystem):
    two runs started in the same second with the same name would otherwise write into one folder."""
    from envs.cli import InputError

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        path.mkdir()
    except FileExistsError:
        raise InputError(
            f"{path} is the folder of another run (same options and seed, started in the same second); "
            "start this one again, or give it another --exp-name"
        ) from None
    return path


NO_SPACE = (errno.ENOSPC, errno.EDQUOT)


RESUME_HINT = "free some space (the run goes on from its last checkpoint with --resume)"


@contextmanager
def disk_space_checked(path: Path | str, needed, then: str = RESUME_HINT):
    """Turn a write of ``path`` that runs out of disk space into an ``InputError`` naming the file, the bytes it
    needs (``needed()``, asked only then) and those free, and what to do (``then``): an ``OSError`` ENOSPC or
    EDQUOT, or the ``RuntimeError`` torch.save raises then ("[enforce fail at inline_container.cc] unexpected pos")."""
    from envs.cli import InputError

    path = Path(path)
    try:
        yield
    except (OSError, RuntimeError) as error:
        free = shutil.disk_usage(path.parent if path.parent.exists() else ".").free
        size = needed()
        out_of_space = error.errno in NO_SPACE if isinstance(error, OSError) else free < size
        if not out_of_space:
            raise
        raise InputError(
            f"{path}: no space left on the device to write it ({size:,} bytes needed, {free:,} free); {then}"
        ) from error


def write_json_atomic(path: Path | str, obj) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(obj, f, indent=1, ensure_ascii=False)
            f.write("\n")


def git_commit(repo: Path | str = Path(__file__).resolve().parent.parent) -> str:
    """The commit the code runs at (with ``-dirty`` if tracked files differ), or ``"unknown"`` outside git."""
    import subprocess

    try:
        commit = subprocess.run(
            ["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True, check=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return commit + ("-dirty" if dirty else "")
