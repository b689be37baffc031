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
