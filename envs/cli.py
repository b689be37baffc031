"""How the scripts end on bad input: one line on stderr naming the file and the rule broken, exit code 2.

Shared code raises ``InputError`` (a ``ValueError``) for what the user can fix: a checkpoint that is damaged,
truncated or of another kind (``envs.checkpoint``), a shipped file that differs from the manifest
(``envs.manifest``), a message file that breaks a rule (``envs.comm.MessageSource``), a message the encoder
cannot read (``envs.sbert.check_readable``). A script reads its input inside ``with bad_input_exits(args.debug):``
before it writes anything; there an ``InputError`` becomes ``error: <message>`` and exit code 2 (as a mistyped
option does), without a traceback unless ``--debug`` or ``SEEDS_DEBUG=1`` asks for it. Phrasings in messages
are shown by ``quote``, which cuts them to 80 characters. Any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import os
import sys
import traceback
from contextlib import contextmanager

DEBUG_ENV = "SEEDS_DEBUG"  # set (to anything but "" or "0") to see the traceback of bad input, as --debug does


class InputError(ValueError):
    """Bad input the user can fix; its message names the file (and phrasing) and says the rule broken."""


def quote(text, limit: int = 80) -> str:
    """``repr(text)`` for a one-line error message: at most ``limit`` characters of it, with the full length
    said when it is cut (a 10,000-character phrasing is not echoed)."""
    shown = repr(text)
    if len(shown) <= limit:
        return shown
    size = f" ({len(text)} characters)" if isinstance(text, str) else ""
    return shown[: limit - 3] + "..." + size


def debugging(debug: bool = False) -> bool:
    return debug or os.environ.get(DEBUG_ENV, "") not in ("", "0")


@contextmanager
def bad_input_exits(debug: bool = False):
    """Turn an ``InputError`` raised inside into ``error: <message>`` on stderr and exit code 2."""
    try:
        yield
    except InputError as exc:
        if debugging(debug):
            traceback.print_exc()
        sys.stdout.flush()
        print(f"error: {exc}", file=sys.stderr, flush=True)
        raise SystemExit(2) from None


def check_at_least(args, least: dict[str, int]) -> None:
    """An ``InputError`` for the first option of ``least`` ({Args field: its least value}) set below its least
    value, named as on the command line: a count of 0 or a negative seed fails here, not as a numpy traceback."""
    for name, bound in least.items():
        value = getattr(args, name)
        if value < bound:
            raise InputError(f"--{name.replace('_', '-')} {value}: must be {bound} or more")


# the least value of each seed and count of a PPO script's Args (--eval-episodes 0: no evaluation)
PPO_AT_LEAST = {
    "seed": 0,
    "num_envs": 1,
    "num_steps": 1,
    "num_minibatches": 1,
    "update_epochs": 1,
    "save_every": 1,
    "eval_episodes": 0,
    "eval_seed": 0,
}


def check_training_args(args) -> None:
    """An ``InputError`` for a PPO script's run that cannot train: a seed or count below ``PPO_AT_LEAST``, a
    --total-timesteps below one batch (no iteration would run: no checkpoint, an untrained agent evaluated), or
    more minibatches than a batch has steps."""
    check_at_least(args, PPO_AT_LEAST)
    batch = args.num_envs * args.num_steps
    if args.total_timesteps < batch:
        raise InputError(
            f"--total-timesteps {args.total_timesteps}: less than one batch; a run trains at least --num-envs "
            f"{args.num_envs} x --num-steps {args.num_steps} = {batch} steps"
        )
    if args.num_minibatches > batch:
        raise InputError(f"--num-minibatches {args.num_minibatches}: more than the {batch} steps of a batch")


RAY_FORMS = (
    "host:port (the GCS of a running cluster, as `ray start --head` prints it), ray://host:port (a Ray client server) or auto"
)


def check_ray_address(address: str | None, timeout: float = 3.0) -> None:
    """An ``InputError`` unless ``address`` (--ray-address) is empty, ``auto`` (found by Ray itself) or a
    ``[ray://]host:port`` that accepts a TCP connection within ``timeout`` seconds: ``ray.init`` spends 35 s on a
    ``ray://`` address where nothing listens, and waits for ever on a plain one."""
    import socket

    if not address or address == "auto":
        return
    where = address.removeprefix("ray://")
    host, _, port = where.rpartition(":")
    if not host or not port.isdigit():
        raise InputError(f"--ray-address {address}: not an address Ray takes; it takes {RAY_FORMS}")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as error:
        reason = f"no answer within {timeout:g} s" if isinstance(error, TimeoutError) else (error.strerror or str(error))
        raise InputError(
            f"--ray-address {address}: nothing answers at {where} ({reason.lower()}); Ray takes {RAY_FORMS}"
        ) from None
