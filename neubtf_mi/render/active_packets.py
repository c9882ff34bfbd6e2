"""Run a BSDF method's work only in the packets that have an active lane (symbolic calls, LLVM).

Why. Dr.Jit 1.5's LLVM backend runs a symbolic call's callable on every 16-lane
packet that reaches the call, also on packets none of whose lanes is active:
with one target (a scene with one ``neubtf`` material), the kernel's IR is a
direct ``call`` of the callable under the packet's mask, with no branch around
it. Under stock ``path`` the BSDF is called once per loop iteration, so a packet
whose camera rays all missed the surface, and every packet in the iteration
where its rays escape to the environment, runs the whole network for nothing.
On a plane of ``bumps`` that covers part of the view (``benchmarks/
bench_symbolic.py``; experiments/symbolic-mode), this made a symbolic render
cost well above the same render wavefront, where an evaluated call runs only the
lanes that call it.

Measured without neubtf (``python benchmarks/bench_symbolic.py --minimal``): a
single-target ``dr.switch`` with a fraction of its packets active costs what it
costs with all of them active, and so does the
same work under a symbolic ``dr.if_stmt`` (no branch either). A symbolic
``dr.while_loop`` branches: each packet loops while any of its lanes is
active. So :func:`where_active` records the work as the body of a loop of at
most one iteration: a packet without an active lane runs none of it.

The loop is recorded once (``OptimizeLoops`` off for it: there is no loop state
to optimise, and Dr.Jit would otherwise trace the body twice, and the networks'
literal weights are thousands of operations to trace). It is not used where a
gradient is being recorded (reverse-mode derivatives of symbolic loops are not
what ``prb`` needs there) nor where Dr.Jit evaluates calls (wavefront: the call
already runs only its own lanes), nor on CUDA.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from .passes import evaluated


def applies(*inputs) -> bool:
    """Whether :func:`where_active` wraps: a symbolic call on LLVM, no gradient
    recorded through ``inputs``."""
    return (not evaluated() and dr.flag(dr.JitFlag.SymbolicScope)
            and dr.backend_v(mi.Float) == dr.JitBackend.LLVM
            and not dr.grad_enabled(inputs))


def where_active(work, active, zeros):
    """``work()``, computed only in packets where some lane of ``active`` is set.

    ``zeros``: a value of ``work()``'s type and width, all zero: what lanes
    outside ``active`` return (the call's result there is discarded anyway).
    Call only where :func:`applies` says so.
    """
    active = mi.Bool(active)

    def cond(done, value):
        return active & ~done

    def body(done, value):
        return mi.Bool(True), work()

    with dr.scoped_set_flag(dr.JitFlag.OptimizeLoops, False):
        _, value = dr.while_loop((dr.zeros(mi.Bool, dr.width(zeros)), zeros), cond, body,
                                 labels=("done", "value"), label="neubtf: active packets")
    return value
