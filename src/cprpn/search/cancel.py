"""Cancelling long kernels: a one-byte flag that a numba kernel polls while it runs.

Why a flag and not a callback: numba kernels cannot call Python cheaply, and the work that
scales with the map (a flood of a whole free space, a thinning pass, a skeleton's Dijkstra) must
still stop at a deadline. The kernels that poll run with ``nogil=True``, so another thread (the
deadline watchdog of :mod:`cprpn.planning.stop`) can set the flag while they work. A kernel that
sees it returns early; its Python wrapper raises :class:`Interrupted`.
"""
from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

NO_FLAG = np.zeros(1, np.uint8)  # never set: the flag of a search without a deadline
POLL_MASK = 4095                 # kernels look at the flag once every POLL_MASK + 1 steps


@intrinsic
def flag_set(typingctx, flag):
    """In a numba kernel: whether ``flag[0]`` is set, read with an atomic load.

    Why atomic: to the compiler a plain ``flag[0]`` is loop-invariant (nothing in the kernel
    writes it), so it may read it once and never again — measured: a flood of a 3840² map ran
    50 ms past the flag. An atomic (monotonic) load must be redone on every poll.
    """
    if not (isinstance(flag, types.Array) and flag.dtype == types.uint8):
        return None
    sig = types.boolean(flag)

    def codegen(context, builder, signature, args):
        arr = context.make_array(signature.args[0])(context, builder, args[0])
        value = builder.load_atomic(arr.data, "monotonic", 1)
        return builder.icmp_unsigned("!=", value, ir.Constant(value.type, 0))
    return sig, codegen


class Interrupted(Exception):
    """A search was cancelled through its flag before it could finish."""

    def __init__(self, stage: str = "") -> None:
        super().__init__(f"the time limit ran out during {stage}" if stage else "the time limit ran out")
        self.stage = stage


def raise_if_set(flag: np.ndarray | None, stage: str) -> None:
    """After a polling kernel returned: raise :class:`Interrupted` when the flag stopped it."""
    if flag is not None and flag[0]:
        raise Interrupted(stage)
