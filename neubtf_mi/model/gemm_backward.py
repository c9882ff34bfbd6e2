"""The MLPs' backward pass with the weight gradients as one GEMM per layer.

Why: Dr.Jit's cooperative-vector backward on the LLVM backend accumulates the
weight gradients query by query, with atomics (``dW += delta x^T`` for every
query of the batch: ~4,700 scatter-adds per query for a 40-32-32-3 MLP), which
made a training step cost many times its forward pass. Over a whole batch the
same sums are one small matrix product per layer. docs/training.md ("Training
speed") has the numbers.

What stays the same: the *forward* is the MLP's own ``drjit.nn`` layers,
evaluated by Dr.Jit (this module calls the packed module's layers one after
the other, which is what ``nn.Sequential`` does). Only the gradient is computed
differently, and only where that can be:

* outside symbolic loops and calls: a GEMM needs its operands evaluated, which
  cannot happen inside a symbolic loop. ``prb`` differentiates a material
  inside its loop; there Dr.Jit's own backward serves, unchanged;
* on the LLVM backend: the arrays live in host memory, so numpy reads them
  without a copy. On CUDA the cooperative-vector backward is Dr.Jit's tuned
  one and stays (``dr.matmul`` would run there, but is untested, and slower
  than numpy's BLAS on the CPU at these shapes: experiments/training-step-layout);
* when the caller asks for it with :func:`enabled` (the training step does).

The math, for layer ``k`` with input activations ``a_{k-1}`` (``n_in x B``),
``z_k = W_k a_{k-1} + b_k`` and ``a_k = sigma(z_k)`` (no activation after the
last layer), given the output gradient ``delta_L = dL/dz_L``::

    delta_{k-1} = (W_k^T delta_k) * sigma'(z_{k-1})     per query, in a Dr.Jit kernel
    dL/dx = W_0^T delta_0                               (a transposed matvec)
    [dW_k | db_k] = delta_k [a_{k-1}; 1]^T              one GEMM over the batch

Kernels: the forward writes ``a_{k-1}`` and ``sigma'(z_k)`` of every layer out
as it computes them (the first kernel that runs it is the loss's reduction);
the backward through the layers is one more kernel per MLP; numpy then stacks
the rows and runs the GEMMs.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import contextvars
import functools

import drjit as dr
import drjit.nn as nn
import mitsuba as mi
import numpy as np
import threadpoolctl

_ENABLED = contextvars.ContextVar("neubtf_gemm_backward", default=False)


@contextlib.contextmanager
def enabled(on: bool = True):
    """Within this context, MLP evaluations that can use the GEMM backward do."""
    token = _ENABLED.set(bool(on))
    try:
        yield
    finally:
        _ENABLED.reset(token)


def applies() -> bool:
    """Whether an MLP evaluation here should take the GEMM backward."""
    return (_ENABLED.get()
            and dr.backend_v(mi.Float) == dr.JitBackend.LLVM
            and not dr.flag(dr.JitFlag.SymbolicScope))


class _Layer:
    """One Linear layer of a packed MLP and the activation that follows it."""

    def __init__(self, linear, activation):
        self.linear = linear
        self.activation = activation     # None (last layer), nn.ReLU or a Sine
        w, b = linear.weights, linear.bias
        self.n_out, self.n_in = (int(s) for s in w.shape)
        self.w_offset, self.w_stride = int(w.offset), int(w.stride)
        self.b_offset = int(b.offset)

    def scatter_grad(self, flat: np.ndarray, g: np.ndarray) -> None:
        """Write ``[dW | db]`` (``n_out x (n_in + 1)``) into a flat packed gradient."""
        rows = flat[self.w_offset:self.w_offset + self.n_out * self.w_stride]
        rows.reshape(self.n_out, self.w_stride)[:, :self.n_in] = g[:, :-1]
        flat[self.b_offset:self.b_offset + self.n_out] = g[:, -1]


def layers_of(packed: nn.Sequential) -> list[_Layer]:
    """The Linear layers of a packed ``Linear, act, ..., Linear`` MLP."""
    mods = list(packed.layers)
    out = []
    for k, mod in enumerate(mods):
        if isinstance(mod, nn.Linear):
            nxt = mods[k + 1] if k + 1 < len(mods) else None
            out.append(_Layer(mod, None if isinstance(nxt, nn.Linear) else nxt))
    return out


def derivative(activation, z: list) -> list:
    """``sigma'(z)`` for the activations of :mod:`neubtf_mi.model.mlp`.

    Each activation its own derivative: Dr.Jit's ``nn.ReLU`` is 1 where
    ``z > 0``; an activation of ours brings a ``slope(z)`` method (the sine:
    :meth:`~neubtf_mi.model.mlp.Sine.slope`). Any other one is an error, not a
    guess (a wrong derivative would train silently wrong).
    """
    if isinstance(activation, nn.ReLU):
        return [dr.select(x > 0, 1.0, 0.0) for x in z]
    slope = getattr(activation, "slope", None)
    if slope is None:
        raise TypeError(f"neubtf: the GEMM backward has no derivative of the activation "
                        f"{type(activation).__name__}; give it a slope(z) method "
                        "(as neubtf_mi.model.mlp.Sine) or train with fast=False")
    return [slope(x) for x in z]


_BLAS = None


def _one_blas_thread():
    """numpy's BLAS on one thread.

    OpenBLAS's worker threads spin for a while after each call, and starve the
    Dr.Jit kernels that follow, and one BLAS thread is as fast at these thin
    shapes (experiments/training-step-layout).
    """
    global _BLAS
    if _BLAS is None:                 # inspecting the loaded libraries takes ~ms
        _BLAS = threadpoolctl.ThreadpoolController()
    return _BLAS.limit(limits=1, user_api="blas")


def _broadcast(x, width: int):
    """``x`` as a Float of ``width`` entries (width-1 values, e.g. literal 0, repeat).

    (``dr.full(mi.Float, x, width)`` refuses a width-1 ``Float`` value.)
    """
    x = mi.Float(x)
    return x if dr.width(x) == width else x + dr.zeros(mi.Float, width)


#: Queries per block of :func:`weight_gradient` (two 32-row blocks: ~4 MB).
BLOCK = 16384


def weight_gradient(deltas: list, acts: list) -> np.ndarray:
    """``[dW | db] = delta [a; 1]^T`` from evaluated rows (lists of Floats).

    The batch is cut into blocks of :data:`BLOCK` queries. For each block the
    rows are copied into two small matrices, which stay in cache for their
    GEMM; the blocks run on as many Python threads as Dr.Jit has (idle while
    this runs; numpy releases the GIL), each with one BLAS thread, and the
    per-block products are summed in block order, so the result does not
    depend on the scheduling. Why not one big stack and one GEMM: at 2^20
    queries the copy alone is a large share of the step
    (experiments/training-step-layout).
    """
    d_rows = [d.numpy() for d in deltas]
    a_rows = [a.numpy() for a in acts]
    width = len(d_rows[0])

    def block(start):
        sl = slice(start, min(start + BLOCK, width))
        d = np.stack([r[sl] for r in d_rows])
        a = np.stack([r[sl] for r in a_rows])
        return np.concatenate([d @ a.T, d.sum(axis=1, keepdims=True)], axis=1)

    starts = range(0, width, BLOCK)
    with _one_blas_thread():
        workers = min(max(1, dr.thread_count()), len(starts))
        if workers == 1:
            parts = [block(s) for s in starts]
        else:
            parts = list(_pool(workers).map(block, starts))
    return functools.reduce(np.add, parts)


@functools.lru_cache(maxsize=None)
def _pool(workers: int) -> concurrent.futures.ThreadPoolExecutor:
    """One pool per worker count, kept (six GEMMs a step; idle threads sleep)."""
    return concurrent.futures.ThreadPoolExecutor(workers, thread_name_prefix="neubtf-gemm")


class _GemmBackwardMLP(dr.CustomOp):
    """``outputs = MLP(inputs)``; weight gradients as one GEMM per layer."""

    def eval(self, weights, inputs, holder):
        self.layers = layers_of(holder.packed)
        self.weights = weights
        self.width = width = max(dr.width(x) for x in inputs)
        self.in_widths = [dr.width(x) for x in inputs]
        # Per layer: its input activations a_{k-1} and, for hidden layers,
        # sigma'(z_k). Scheduled, so the first kernel that runs the forward
        # (the loss's reduction) writes them out; the backward kernels then
        # read them instead of computing the forward again.
        self.acts, self.slopes = [], []
        h = [_broadcast(x, width) for x in inputs]
        with dr.suspend_grad():
            for layer in self.layers:
                self.acts.append(h)
                z = list(layer.linear(nn.CoopVec(*h)))
                if layer.activation is None:
                    h = z
                else:
                    self.slopes.append(derivative(layer.activation, z))
                    h = list(layer.activation(nn.CoopVec(*z)))
        dr.schedule(self.acts, self.slopes, h)
        return h

    def forward(self):
        raise RuntimeError("neubtf: the GEMM backward has no forward-mode derivative; "
                           "use forward mode outside neubtf_mi.model.gemm_backward.enabled()")

    def backward(self):
        width = self.width
        grad_out = self.grad_out()      # (not inside suspend_grad: it would read 0)
        with dr.suspend_grad():
            delta = [_broadcast(g, width) for g in grad_out]
            # Backward through the layers, query by query (a transposed matvec,
            # like the forward's): delta_{k-1} = (W_k^T delta_k) * sigma'(z_{k-1}).
            deltas = [None] * len(self.layers)
            for k in range(len(self.layers) - 1, -1, -1):
                deltas[k] = delta
                delta = list(nn.matvec(self.layers[k].linear.weights, nn.CoopVec(*delta),
                                       transpose=True))
                if k > 0:
                    delta = [d * s for d, s in zip(delta, self.slopes[k - 1])]
            dr.eval(deltas, delta)          # one kernel
            grad_w = np.zeros(dr.width(self.weights), np.float32)
            for layer, d, a in zip(self.layers, deltas, self.acts):
                layer.scatter_grad(grad_w, weight_gradient(d, a))
            grad_w = mi.Float(grad_w)
            dx = [row if w == width else dr.sum(row) for row, w in zip(delta, self.in_widths)]
        self.set_grad_in("weights", grad_w)
        self.set_grad_in("inputs", dx)

    def name(self):
        return "GemmBackwardMLP"


class _Holder:
    """Carries the packed module into the op as is (not a PyTree, so not detached)."""

    def __init__(self, packed):
        self.packed = packed


def evaluate(packed: nn.Sequential, inputs: list) -> list:
    """``packed(inputs)`` as a custom op whose backward is whole-batch GEMMs."""
    return list(dr.custom(_GemmBackwardMLP, packed["weights"], list(inputs), _Holder(packed)))
