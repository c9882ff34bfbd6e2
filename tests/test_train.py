"""The trainer: the loss goes down, runs are deterministic, a killed run resumes exactly.

Tiny synthetic datasets (16 x 16 texels, a dozen direction pairs) keep every
test to a few seconds on two cores.
"""

from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest

import neubtf_mi

neubtf_mi.set_variant()

from neubtf_mi.model import weights  # noqa: E402
from neubtf_mi.train.checkpoint import checkpoint_path  # noqa: E402
from neubtf_mi.train.trainer import TrainOptions, train  # noqa: E402
from helpers import BIT_EXACT, OPTS, RES, Killed, arrays, assert_same, stop_at  # noqa: E402


@pytest.mark.slow
def test_loss_goes_down(data, tmp_path):
    r = train(data, 3, steps=40, eval_every=5, **{**OPTS, "lr": 1e-2})
    loss = [v for _, v in r.history["loss"]]
    psnr = [v for _, v in r.history["psnr"]]
    assert loss[-1] < 0.5 * loss[0], loss
    assert psnr[-1] > psnr[0] + 3, psnr
    assert r.info["psnr_linear"] > 25
    assert set(r.info["per_lod"]) == {"0", "1"}
    assert r.model.lod_range == (0.0, 1.0)       # the data's levels: what rendering clamps to


@BIT_EXACT
@pytest.mark.slow
def test_deterministic_for_a_seed(data, tmp_path, one_thread):
    a, b, c = tmp_path / "a.npz", tmp_path / "b.npz", tmp_path / "c.npz"
    train(data, 4, steps=8, output=a, **OPTS)
    train(data, 4, steps=8, output=b, **OPTS)
    train(data, 4, steps=8, output=c, **{**OPTS, "seed": 4})
    wa, wb, wc = arrays(a), arrays(b), arrays(c)
    for k in wa:
        np.testing.assert_array_equal(wa[k], wb[k], err_msg=k)
    assert any(not np.array_equal(wa[k], wc[k]) for k in wa)
    info = weights.info(a)["info"]
    assert info["training"]["steps"] == 8 and info["training"]["seed"] == 3
    # Provenance: the dataset's name and meta.json, no absolute path anywhere.
    assert info["dataset"] == {"name": "ds", "meta": json.loads((data / "meta.json").read_text())}
    assert str(tmp_path) not in json.dumps(info) and str(data) not in json.dumps(info)
    assert not checkpoint_path(a).exists()          # removed once the run completed


@BIT_EXACT
@pytest.mark.parametrize("config", [4, pytest.param(1, marks=pytest.mark.slow)])
def test_resume_after_kill_matches_straight_run(data, tmp_path, config, one_thread):
    straight, resumed = tmp_path / "straight.npz", tmp_path / "resumed.npz"
    train(data, config, steps=16, output=straight, **OPTS)
    with pytest.raises(Killed):
        train(data, config, steps=16, output=resumed, checkpoint_every=4, callback=stop_at(11),
              **OPTS)
    assert not resumed.exists() and checkpoint_path(resumed).exists()   # checkpoint at step 8
    r = train(data, config, steps=16, output=resumed, checkpoint_every=4, **OPTS)
    assert r.info["resumed_from"] == 8
    assert_same(straight, resumed, 0.0)


@BIT_EXACT
def test_ctrl_c_checkpoints_and_resumes(data, tmp_path, one_thread):
    straight, resumed = tmp_path / "straight.npz", tmp_path / "resumed.npz"
    train(data, 4, steps=12, output=straight, **OPTS)

    def ctrl_c(step, record):
        if step == 5:
            os.kill(os.getpid(), signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        train(data, 4, steps=12, output=resumed, checkpoint_every=100, callback=ctrl_c, **OPTS)
    r = train(data, 4, steps=12, output=resumed, resume=True, **OPTS)
    assert r.info["resumed_from"] in (5, 6)        # the step the signal landed in completes
    assert_same(straight, resumed, 0.0)


def test_checkpoint_of_another_run_is_refused(data, tmp_path):
    out = tmp_path / "m.npz"
    with pytest.raises(Killed):
        train(data, 4, steps=6, output=out, checkpoint_every=2,
              callback=lambda s, r: (_ for _ in ()).throw(Killed) if s == 3 else None, **OPTS)
    with pytest.raises(ValueError, match="different run"):
        train(data, 4, steps=6, output=out, **{**OPTS, "lr": 1e-2})
    r = train(data, 4, steps=6, output=out, resume=False, **{**OPTS, "lr": 1e-2})
    assert r.info["resumed_from"] is None
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        train(data, 4, steps=6, output=tmp_path / "none.npz", resume=True, **OPTS)


def test_schedules():
    o = TrainOptions(steps=101, lr=1.0, schedule="cosine", lr_final=0.1)
    assert o.learning_rate(0) == 1.0 and abs(o.learning_rate(100) - 0.1) < 1e-12
    assert abs(o.learning_rate(50) - 0.55) < 1e-12
    s = TrainOptions(steps=101, lr=1.0, schedule="step", lr_final=0.01)
    assert [s.learning_rate(k) for k in (0, 60, 90)] == pytest.approx([1.0, 0.1, 0.01])
    with pytest.raises(ValueError, match="schedule"):
        TrainOptions(schedule="linear")
    with pytest.raises(ValueError, match="batch_size"):
        TrainOptions(batch_size=0)


def test_sampler_targets_match_their_queries(data):
    """Each sample's target is the texel its uv (texel centre) and directions name."""
    from neubtf_mi.data import load_dataset
    from neubtf_mi.train.batches import DatasetBatches
    ds = load_dataset(data)
    b = DatasetBatches(ds, batch_size=256, seed=5)(7)
    uv, rgb = np.array(b.uv.numpy()).T, np.array(b.rgb.numpy()).T
    wi, lod = np.array(b.wi.numpy()).T, np.array(b.lod.numpy())
    x, y = (uv * RES - 0.5).round().astype(int).T
    assert np.allclose(uv * RES - 0.5, np.stack([x, y], 1), atol=1e-5)   # texel centres
    train_set = set(ds.train_indices.tolist())
    for k in range(0, 256, 17):
        n = [i for i in train_set if np.allclose(ds.wi[i], wi[k]) and ds.lod[i] == lod[k]]
        assert len(n) == 1, "batch wi/lod must come from one training image"
        np.testing.assert_allclose(rgb[k], ds.rgb[n[0], y[k], x[k]], rtol=1e-3)
    b2 = DatasetBatches(ds, batch_size=256, seed=5)(7)
    assert np.array_equal(np.array(b2.rgb.numpy()), np.array(b.rgb.numpy()))
    assert not np.array_equal(np.array(DatasetBatches(ds, 256, seed=5)(8).uv.numpy()),
                              np.array(b.uv.numpy()))


@BIT_EXACT
@pytest.mark.slow
def test_sigkill_then_rerun_resumes_exactly(data, tmp_path, one_thread):
    """A real `neubtf train` process killed with SIGKILL after a checkpoint; the same
    command run again resumes from it and ends bit-identical to a straight run."""
    import subprocess
    import sys
    import time
    out = tmp_path / "killed.npz"
    cmd = [sys.executable, "-m", "neubtf_mi.cli", "--threads", "1", "train", str(data),
           "--steps", "400", "--set", "train.batch_size=1024", "--every", "5",
           "--no-progress", "-o", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpt = checkpoint_path(out)
    deadline = time.time() + 60
    while not ckpt.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.005)
    proc.kill()
    proc.wait()
    assert ckpt.exists() and not out.exists(), "the run must die after its first checkpoint"
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    assert 0 < weights.info(out)["info"]["resumed_from"] < 400
    straight = tmp_path / "straight.npz"
    train(data, steps=400, batch_size=1024, seed=0, output=straight)   # the CLI's default recipe
    assert_same(straight, out, 0.0)


def test_host_sampler_path_draws_the_same_batches(data, monkeypatch):
    """Datasets too large for the device are gathered on the host: same batches."""
    from neubtf_mi.data import load_dataset
    from neubtf_mi.train import batches as sampler_mod
    ds = load_dataset(data)
    device = sampler_mod.DatasetBatches(ds, 512, seed=2)(3)
    monkeypatch.setattr(sampler_mod, "DEVICE_BYTES_LIMIT", 0)
    host_sampler = sampler_mod.DatasetBatches(ds, 512, seed=2)
    assert host_sampler.host
    host = host_sampler(3)
    for name in ("uv", "wi", "rgb"):
        np.testing.assert_array_equal(np.array(getattr(host, name).numpy()),
                                      np.array(getattr(device, name).numpy()), err_msg=name)
