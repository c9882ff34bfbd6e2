"""The two small MLPs (offset and decoder), as ``drjit.nn`` modules.

Structure and allocation are separate, as in ``drjit.nn``: :func:`mlp_structure`
declares the layers, :func:`init_layers` draws the initial weights with numpy
(deterministic for a seed, and exactly the initialisations of the papers), and
:func:`pack_layers` turns plain ``(W, b)`` arrays into a packed module ready for
cooperative-vector evaluation and backpropagation. :func:`unpack_layers` is the
inverse, used when saving weights.

Precision: on CUDA, ``nn.matvec`` runs on the tensor cores through OptiX and
takes 16-bit floats only (Dr.Jit 1.5, docs "Cooperative vectors: performance
considerations"); on the CPU half precision is emulated (FP16 <-> FP32 round
trips) and slow. So :func:`half_precision` is true on CUDA only: the packed
buffer is then ``TensorXf16``, :func:`evaluate` casts the inputs to half and
the outputs back to float32, and Adam keeps a float32 copy of the weights
(``dr.opt.Adam``'s ``promote_fp16``, on by default). Weights files hold float32
either way.
"""

from __future__ import annotations

import math
import weakref

import drjit as dr
import drjit.nn as nn
import mitsuba as mi
import numpy as np

from . import gemm_backward

TWO_PI = 2.0 * math.pi

#: Run the MLPs in half precision on the CPU too: the CUDA path's arithmetic,
#: testable without a GPU (slow; tests only).
FORCE_HALF = False


def half_precision() -> bool:
    """Whether the MLPs' cooperative vectors are 16-bit here (CUDA; see module doc)."""
    return FORCE_HALF or dr.backend_v(mi.Float) == dr.JitBackend.CUDA


#: Taylor coefficients of sin(x) / x in x^2, up to x^12: on |x| <= pi/2 the truncation
#: error is below (pi/2)^15 / 15! = 7e-10, far under float32's resolution.
_SIN_TAYLOR = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(7))


def sin_two_pi(t):
    r""":math:`\sin(2\pi t)` for a finite Float ``t`` (an integer t, every float32 from 2^23 on, gives 0).

    Why not ``dr.sin``: it reduces its argument again (Cody-Waite, both octant
    polynomials), 53 Dr.Jit variables per call against 25 here; a sine network
    traced inside a symbolic render spent a third of its trace on them.
    How: ``u = t - round(t)`` is in [-1/2, 1/2] and, folded by
    :math:`\sin(2\pi(\pm\frac12 - u)) = \sin(2\pi u)` into [-1/4, 1/4],
    :math:`x = 2\pi u` lies in [-pi/2, pi/2], where the Taylor polynomial of
    :data:`_SIN_TAYLOR` is within 1.1e-7 of the exact value on all of [0, 1)
    (``dr.sin`` of the float32 product ``2 pi t``: 4.2e-7), and never above 1 in
    magnitude (tests/test_stability.py).
    """
    return _sin_two_pi_reduced(t - dr.round(t))


def _sin_two_pi_reduced(u):
    """:func:`sin_two_pi` of a phase already reduced to [-1/2, 1/2] (:meth:`Sine._phase`)."""
    u = dr.select(dr.abs(u) > 0.25, dr.copysign(0.5, u) - u, u)
    x = TWO_PI * u
    x2 = x * x
    tail = _SIN_TAYLOR[-1]                 # (sin(x) / x - 1) / x^2, Horner in x^2
    for c in reversed(_SIN_TAYLOR[1:-1]):
        tail = dr.fma(tail, x2, c)
    return dr.fma(x * x2, tail, x)          # x + x^3 tail: the leading x is exact


class Sine(nn.Module):
    r"""SIREN activation :math:`\sin(\omega_0 x)`, applied per CoopVec entry.

    ``dr.sin`` loses all accuracy beyond |x| ~ 1e5 and returns NaN/Inf for
    |x| >~ 1e10, so the argument is first reduced to one period:
    :math:`\sin(2\pi u)` with :math:`u = t - \mathrm{round}(t)`, :math:`t = \omega_0 x /
    2\pi`. The reduction is exact (subtracting an integer from a float32 is), has the
    same derivative (``round`` is flat), and is
    finite for every finite input. Non-finite inputs give 0.
    In half precision the phase is computed in float32 (an fp16 reduction of
    ``omega0 x / 2 pi`` keeps ~5 bits at |x| ~ 1), the result cast back.
    """

    DRJIT_STRUCT = {"omega0": float}

    def __init__(self, omega0: float = 30.0):
        self.omega0 = float(omega0)

    def _phase(self, x):
        """``omega0 x / 2 pi`` reduced to [-1/2, 1/2] (float32), and whether it is finite."""
        t = mi.Float(x) * (self.omega0 / TWO_PI)
        u = t - dr.round(t)
        return u, dr.isfinite(u)

    def __call__(self, arg):
        out = []
        for x in arg:
            t, ok = self._phase(x)
            out.append(type(x)(dr.select(ok, _sin_two_pi_reduced(t), 0.0)))
        return nn.CoopVec(*out)

    def slope(self, x):
        """The derivative at ``x`` (a Float): ``omega0 cos(...)``, 0 where the value is 0."""
        t, ok = self._phase(x)
        return dr.select(ok, self.omega0 * dr.cos(TWO_PI * t), 0.0)

    def __repr__(self):
        return f"Sine(omega0={self.omega0})"


def layer_sizes(n_in: int, hidden: int, depth: int, n_out: int) -> list[tuple[int, int]]:
    """``(in, out)`` of every Linear layer: ``depth`` hidden layers, one output."""
    dims = [n_in] + [hidden] * depth + [n_out]
    return list(zip(dims[:-1], dims[1:]))


def parameter_count(n_in: int, hidden: int, depth: int, n_out: int) -> int:
    return sum(i * o + o for i, o in layer_sizes(n_in, hidden, depth, n_out))


def mlp_structure(n_in, hidden, depth, n_out, activation, omega0=30.0) -> nn.Sequential:
    """The unallocated layer sequence: Linear, act, ..., Linear (no output act)."""
    layers = []
    for k, (i, o) in enumerate(layer_sizes(n_in, hidden, depth, n_out)):
        layers.append(nn.Linear(i, o))
        if k < depth:
            layers.append(Sine(omega0) if activation == "sine" else nn.ReLU())
    return nn.Sequential(*layers)


def init_layers(n_in, hidden, depth, n_out, activation, omega0, rng: np.random.Generator):
    """Initial ``[(W, b), ...]`` as float32 numpy arrays, ``W`` of shape (out, in).

    * ``relu`` (NeuMIP, PyTorch's default): ``W, b ~ U(±1/sqrt(n_in))``.
    * ``sine`` (SIREN): first layer ``W ~ U(±1/n_in)``, later layers
      ``W ~ U(±sqrt(6/n_in)/omega0)``, so that ``omega0 * W x`` keeps unit-variance
      pre-activations through the network; biases ``U(±1/sqrt(n_in))``.
    """
    layers = []
    for k, (i, o) in enumerate(layer_sizes(n_in, hidden, depth, n_out)):
        if activation == "sine":
            bound = 1.0 / i if k == 0 else math.sqrt(6.0 / i) / omega0
        else:
            bound = 1.0 / math.sqrt(i)
        w = rng.uniform(-bound, bound, size=(o, i)).astype(np.float32)
        b = rng.uniform(-1.0 / math.sqrt(i), 1.0 / math.sqrt(i), size=o).astype(np.float32)
        layers.append((w, b))
    return layers


def pack_layers(structure: nn.Sequential, layers) -> nn.Sequential:
    """Allocate ``structure`` with the given ``(W, b)`` arrays and pack it.

    The packed module holds all coefficients in one differentiable buffer,
    ``module['weights']`` (training layout: valid for rendering and for
    backpropagation alike), of float16 where :func:`half_precision`.
    """
    n_in = layers[0][0].shape[1]
    tensor = mi.TensorXf16 if half_precision() else mi.TensorXf
    net = structure.alloc(tensor, n_in)
    linears = [l for l in net.layers if isinstance(l, nn.Linear)]
    if len(linears) != len(layers):
        raise ValueError(f"MLP has {len(linears)} layers, got weights for {len(layers)}")
    for lin, (w, b) in zip(linears, layers):
        lin.weights = tensor(mi.TensorXf(np.ascontiguousarray(w, dtype=np.float32)))
        lin.bias = tensor(mi.TensorXf(np.ascontiguousarray(b, dtype=np.float32)))
    return nn.pack(net, layout="training")


def unpack_layers(packed: nn.Sequential) -> list[tuple[np.ndarray, np.ndarray]]:
    """The ``(W, b)`` float32 arrays of a packed module, in layer order."""
    plain = nn.unpack(packed)
    if isinstance(plain, tuple):
        plain = plain[0]
    out = []
    for lin in plain.layers:
        if isinstance(lin, nn.Linear):
            out.append((np.array(mi.TensorXf(lin.weights).numpy(), dtype=np.float32),
                        np.array(mi.TensorXf(lin.bias).numpy(), dtype=np.float32).reshape(-1)))
    return out


# ----------------------------------------------------------------------------- literal weights
#
# Why. Dr.Jit 1.5's LLVM backend compiles a cooperative-vector matvec inside a
# symbolic call (a Mitsuba BSDF dispatch in Dr.Jit's default mode: stock
# ``path``, ``prb``, ``volpath`` under plain ``mi.render``) with one 16-lane
# ``llvm.masked.gather`` per weight: a callable reads its buffers through
# per-lane pointers (drjit-core ``src/llvm_coop_vec.cpp``, the ``callable_depth
# > 0`` branches), where a kernel outside a call loads each weight once and
# broadcasts it: a matvec in a symbolic ``dr.switch`` costs many times what it
# costs in straight code, a loop or an evaluated switch
# (``benchmarks/bench_symbolic.py --minimal``; experiments/symbolic-mode).
#
# What. Where a call is being recorded on LLVM and a network's weights need no
# gradient, :func:`evaluate` traces the network with its weights as literal
# constants instead (:func:`_literal_forward`): the same layers, the same
# activations and the same order of fused multiply-adds as the matvec (bias
# first, then the inputs in order), so the same values, at the cost of straight
# code. The price: the kernel's code holds the weights, so it is compiled once
# per weight set (then Dr.Jit's kernel cache serves it), and it is not differentiable in the weights, which is why a
# buffer with gradients enabled always takes the matvec. Code that changes
# weights without gradients and renders after each change (a sweep) compiles
# each time: set ``LITERALS_IN_CALLS = False`` there.
#
# The literal copy of a packed network is made outside any symbolic scope (it
# reads the buffer back) by :func:`prepare_literals`, which the BSDF calls when
# it is created and when its parameters change. It is used only while the
# buffer is the one it was read from: the copy holds a reference to that
# buffer, so Dr.Jit cannot reuse its variable index, and any write into the
# buffer gives it a new one. A stale or missing copy falls back to the matvec:
# slower, never wrong.

#: Use literal weights inside symbolic calls on LLVM (see above). Off: always the matvec.
LITERALS_IN_CALLS = True

#: id(packed) -> (weak reference to packed, buffer, [(W, b), ...], activations); an
#: entry goes with its network (packed modules are not hashable, hence the id).
_LITERALS: dict[int, tuple] = {}


def prepare_literals(packed: nn.Sequential) -> None:
    """Keep a literal copy of ``packed``'s current weights for :func:`evaluate`.

    Call outside symbolic scopes (it reads the buffer back); a no-op off LLVM.
    """
    if dr.backend_v(mi.Float) != dr.JitBackend.LLVM or dr.flag(dr.JitFlag.SymbolicScope):
        return
    buffer = packed["weights"]
    acts = [layer for layer in packed.layers if not isinstance(layer, nn.Linear)]
    key = id(packed)
    alive = weakref.ref(packed, lambda _: _LITERALS.pop(key, None))
    _LITERALS[key] = (alive, buffer, literal_layers(unpack_layers(packed)), acts)


def literal_layers(layers: list) -> list:
    """``[(W, b), ...]`` (numpy) as Dr.Jit literal variables, ``W`` as rows.

    Made once, outside symbolic scopes, and reused by every trace: a symbolic
    render traces each network again (Mitsuba's ``path`` even records its loop
    twice: drjit-core's ``jit_var_loop`` records it again after dropping its
    loop-invariant state; ``bench_symbolic.py --minimal``), and creating a literal
    per weight per trace was a large share of the trace's time
    (experiments/symbolic-mode).
    """
    return [([[mi.Float(float(v)) for v in row] for row in w], [mi.Float(float(v)) for v in b])
            for w, b in layers]


def _literal_layers(packed: nn.Sequential):
    """``(layers, activations)`` if :func:`evaluate` should trace literal weights, else None."""
    if not (LITERALS_IN_CALLS and dr.flag(dr.JitFlag.SymbolicScope)
            and dr.flag(dr.JitFlag.SymbolicCalls)):
        return None
    entry = _LITERALS.get(id(packed))
    if entry is None:
        return None
    alive, buffer, layers, acts = entry
    current = packed["weights"]
    if alive() is not packed:
        return None
    # ``index_ad``, not ``dr.grad_enabled``: a buffer being differentiated keeps
    # the matvec also where its gradient is suspended (prb's primal pass), or
    # every step of an optimisation would compile a kernel of its new weights.
    if current.index != buffer.index or current.index_ad != 0:
        return None
    return layers, acts


def _literal_forward(layers, acts, inputs: list) -> list:
    """The network on ``inputs`` with its weights as literals (the matvec's order of FMAs);
    ``layers`` from :func:`literal_layers`."""
    x = list(inputs)
    for k, (w, b) in enumerate(layers):
        y = []
        for row, acc in zip(w, b):
            for w_i, x_i in zip(row, x):
                acc = dr.fma(w_i, x_i, acc)
            y.append(acc)
        x = list(acts[k](nn.CoopVec(*y))) if k < len(acts) else y
    return x


def evaluate(packed: nn.Sequential, inputs: list) -> list:
    """Run the MLP on a list of Dr.Jit Float arrays; returns a list of Floats.

    The value is always ``packed``'s own network. Inside a symbolic call on
    LLVM its weights may be traced as literals (same values, faster; see
    "literal weights" above). Inside
    :func:`neubtf_mi.model.gemm_backward.enabled` (the training step), its
    gradient is computed with BLAS on the host where that can run (float32,
    LLVM). In half precision the inputs go in as float16 and the outputs come
    back as float32 (both casts are differentiable).
    """
    if half_precision():
        out = packed(nn.CoopVec(*(mi.Float16(x) for x in inputs)))
        return [mi.Float(y) for y in out]
    if gemm_backward.applies() and (dr.grad_enabled(packed["weights"])
                                    or any(dr.grad_enabled(x) for x in inputs)):
        # (without a gradient to compute, the matvec below: the GEMM backward's
        # forward would write out activations nobody reads)
        return gemm_backward.evaluate(packed, inputs)
    literal = _literal_layers(packed)
    if literal is not None:
        return _literal_forward(*literal, inputs)
    return list(packed(nn.CoopVec(*inputs)))
