"""Training checkpoints: weights + exact Adam state + step + seed, as a pickle-free ``.npz``.

Layout (``numpy.load(path, allow_pickle=False)`` reads it):

``header``
    UTF-8 JSON as ``uint8``: ``{"format": "neubtf-checkpoint", "version": 1,
    "step": k, "objective": "btf" | "sampler", "config": {...}, "run": {...training
    options, seed, data...}, "history": {...}, "elapsed": seconds}`` (``objective``,
    ``config`` and ``run`` are the objective's ``identity``,
    :class:`neubtf_mi.train.trainer.Objective`).
``param.<key>``
    the optimiser's current value of each parameter (``decoder.pyramid``,
    ``decoder.mlp``, ...), float32, flat.
``adam.<key>.t`` / ``.m`` / ``.v``
    :class:`drjit.opt.Adam`'s per-parameter state: the step counter ``t``
    (uint32) and the first/second moment EMAs (float32, flat). Dr.Jit keeps
    them in ``opt.state[key] = (value, promoted, lr, (t, m, v, v_max))``.

The random state is the seed: batch ``k`` is a function of ``(seed, k)`` only,
so restoring ``step`` restores the batches exactly. Writing is atomic
(temporary file + ``os.replace``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import drjit as dr
import numpy as np

from ..atomic import NotAnArchive, atomic_savez, read_npz

FORMAT_NAME = "neubtf-checkpoint"
FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint is unreadable or does not belong to this run."""


def checkpoint_path(output, tag: str = "") -> Path:
    """Where the checkpoint of a run writing ``output`` lives: ``<stem>.ckpt.npz``, or
    ``<stem>.<tag>.ckpt.npz`` for an objective with a ``tag`` (the sampler's), so that
    two objectives writing one output keep apart checkpoints."""
    output = Path(output)
    return output.with_name(output.stem + (f".{tag}" if tag else "") + ".ckpt.npz")


def _adam_entry(opt, key):
    # ``value`` is the parameter, or its float32 master copy when Adam promoted
    # a float16 one (the MLP weights on CUDA, model/mlp.py): exact either way.
    value, promoted, lr, extra = opt.state[key]
    t, m, v, v_max = extra
    if v_max is not None or lr is not None:
        raise CheckpointError("checkpoint: only plain Adam (no AMSGrad or per-parameter "
                              "learning rates) can be saved")
    return value, t, m, v


def save_checkpoint(path, opt, step: int, header: dict) -> Path:
    """Write the optimiser's parameters and Adam moments at ``step`` (atomic)."""
    arrays = {}
    for key in opt.keys():
        value, t, m, v = _adam_entry(opt, key)
        arrays[f"param.{key}"] = np.asarray(dr.detach(value).numpy(), np.float32)
        arrays[f"adam.{key}.t"] = np.asarray(np.asarray(t.numpy()).reshape(-1)[:1], np.uint32)
        arrays[f"adam.{key}.m"] = np.asarray(m.numpy(), np.float32)
        arrays[f"adam.{key}.v"] = np.asarray(v.numpy(), np.float32)
    head = {"format": FORMAT_NAME, "version": FORMAT_VERSION, **header, "step": int(step)}
    arrays["header"] = np.frombuffer(json.dumps(head).encode(), dtype=np.uint8)
    return atomic_savez(path, arrays)


def checkpoint_to_resume(ckpt, resume):
    """``(header, arrays)`` of the checkpoint a run continues, or None to start afresh.

    ``resume``: ``"auto"`` (continue ``ckpt`` if it exists), ``True`` (require
    it), ``False`` (ignore it). ``ckpt`` None means the run has no output path.
    """
    if resume is True and (ckpt is None or not Path(ckpt).exists()):
        raise FileNotFoundError(f"{ckpt or 'resume'}: no checkpoint to resume from"
                                + ("" if ckpt else " (resuming needs an output path)"))
    if ckpt is not None and Path(ckpt).exists() and resume:
        return read_checkpoint(ckpt)
    return None


def resume_state(ckpt, resume, opt, history: dict, mismatch) -> tuple[int, float, dict]:
    """Where a run starts: ``(step, elapsed seconds, history)``, with ``opt`` restored
    from the checkpoint it continues (:func:`checkpoint_to_resume`), or ``(0, 0.0,
    history)`` for a fresh start; a resumed run says so on stderr (one line).
    ``mismatch(header)`` says why a checkpoint is not this run's (a non-empty
    string), or returns None when it is."""
    found = checkpoint_to_resume(ckpt, resume)
    if found is None:
        return 0, 0.0, history
    header, arrays = found
    why = mismatch(header)
    if why:
        raise ValueError(f"{ckpt}: checkpoint of a different run ({why}); use the same "
                         "settings, or --restart (resume=False) to discard it")
    restore_optimizer(ckpt, opt, arrays)
    step = int(header["step"])
    print(f"resuming from {ckpt} at step {step}", file=sys.stderr)
    return step, float(header.get("elapsed", 0.0)), header.get("history", history)


def read_checkpoint(path) -> tuple[dict, dict]:
    """``(header, arrays)`` of a checkpoint file; raises :class:`CheckpointError`."""
    path = Path(path)
    try:
        arrays = read_npz(path)
        header = json.loads(arrays.pop("header").tobytes().decode())
    except NotAnArchive:
        raise CheckpointError(f"{path}: not a checkpoint (not an .npz archive); delete it or "
                              "pass --restart to start over") from None
    except (ValueError, KeyError) as exc:
        raise CheckpointError(f"{path}: not a readable checkpoint ({exc}); delete it or "
                              "pass --restart to start over") from None
    if header.get("format") != FORMAT_NAME or header.get("version") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: not a {FORMAT_NAME} v{FORMAT_VERSION} file")
    return header, arrays


def restore_optimizer(path, opt, arrays: dict) -> None:
    """Load parameters and Adam moments from ``arrays`` into ``opt`` (same keys/sizes)."""
    for key in list(opt.keys()):
        value = opt.state[key][0]
        try:
            p, t = arrays[f"param.{key}"], arrays[f"adam.{key}.t"]
            m, v = arrays[f"adam.{key}.m"], arrays[f"adam.{key}.v"]
        except KeyError as exc:
            raise CheckpointError(f"{path}: missing array {exc}") from None
        if p.shape != (dr.width(value),) or m.shape != p.shape or v.shape != p.shape:
            raise CheckpointError(f"{path}: {key} has {p.shape[0]} values, the model "
                                  f"{dr.width(value)}: the checkpoint is for another model")
        # A promoted float16 parameter (model/mlp.py on CUDA) keeps its float32
        # master: assigning it through opt[key] would register a plain float32.
        promoted = opt.state[key][1]
        opt[key] = type(value)(p)
        Float = type(opt.state[key][0].array)
        UInt = dr.uint32_array_t(dr.leaf_t(Float))
        new = opt.state[key][0]
        opt.state[key] = (new, promoted, None, (UInt(int(t[0])), Float(m), Float(v), None))
    dr.eval(opt.state)
