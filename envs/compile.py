"""``torch.compile`` for the PPO scripts' minibatch loss (``--compile-update``), with an eager fallback.

On a CPU the update of these small networks is bound by PyTorch's per-operation dispatch, not arithmetic:
inductor fuses the loss's ~40 small operations (and, through AOTAutograd, their backward) into a few C++
kernels. It needs a C++ compiler; without one, or if compiling fails, the loss runs eagerly and one line says
so. The first call compiles (tens of seconds cold, seconds from inductor's on-disk cache), inside the run's
measured time.
"""

import os
import shutil
import sys
import time


def cxx_compiler() -> str | None:
    """The C++ compiler inductor would call ($CXX, else g++), if it is on the PATH."""
    return shutil.which(os.environ.get("CXX", "g++"))


class CompiledLoss:
    """``fn`` compiled by inductor when ``enabled`` and a compiler is present, else ``fn`` itself. If the first
    compiled call fails (nothing has been updated yet: the loss is a pure function), it says why in one line
    and runs eagerly from then on."""

    def __init__(self, fn, enabled: bool):
        self.fn, self.eager, self.first = fn, fn, enabled
        if enabled and cxx_compiler() is None:
            compiler = os.environ.get("CXX", "g++")
            print(f"--compile-update: no C++ compiler ({compiler} not on the PATH); the update runs eagerly", file=sys.stderr)
            self.first = False
        elif enabled:
            import torch

            self.fn = torch.compile(fn)

    def __call__(self, *args, **kwargs):
        if not self.first:
            return self.fn(*args, **kwargs)
        self.first, start = False, time.time()
        try:
            out = self.fn(*args, **kwargs)
        except Exception as error:  # torch._dynamo / inductor errors have no common public base class
            reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            print(f"--compile-update: compiling failed ({reason[:200]}); the update runs eagerly", file=sys.stderr)
            self.fn = self.eager
            return self.fn(*args, **kwargs)
        print(f"--compile-update: the loss compiled in {time.time() - start:.1f} s", flush=True)
        return out
