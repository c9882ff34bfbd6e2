"""neubtf train / eval from the command line: outputs, JSON, images, clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

import neubtf_mi

neubtf_mi.set_variant()

from helpers import make_dataset  # noqa: E402

from neubtf_mi.cli import main  # noqa: E402
from neubtf_mi.metrics import psnr_pair  # noqa: E402
from neubtf_mi.color import srgb_encode


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    data = make_dataset(root / "ds")
    out = root / "m.npz"
    assert main(["train", str(data), "--config", "cat", "--steps", "6", "--set", "train.batch_size=1024",
                 "--no-progress", "-o", str(out)]) == 0
    return data, out


def test_eval_json_and_images(trained, tmp_path, capsys):
    data, weights = trained
    capsys.readouterr()
    png = tmp_path / "cmp.png"
    assert main(["eval", str(weights), str(data), "--json", "--images", str(png),
                 "--n-images", "2"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["config"]["pyramid_mode"] == "cat" and rep["config_name"] == "cat"
    assert rep["config"]["resolution"] == 16 and rep["config"]["parallax"] is False
    assert rep["mb"] > 0 and np.isfinite(rep["psnr"]) and rep["psnr"] == rep["psnr_linear"]
    assert set(rep["per_lod"]) == {"0", "1"}
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_inputs_name_the_culprit(trained, tmp_path, capsys):
    data, weights = trained
    assert main(["eval", str(tmp_path / "missing.npz"), str(data)]) == 1
    assert "missing.npz" in capsys.readouterr().err
    assert main(["eval", str(weights), str(tmp_path / "nodata")]) == 1
    assert "nodata" in capsys.readouterr().err
    assert main(["train", str(data), "-o", str(tmp_path / "x.txt")]) == 1
    assert "--output" in capsys.readouterr().err
    assert main(["train", str(data), "-o", str(tmp_path / "y.npz"), "--steps", "-3"]) == 1
    assert "steps" in capsys.readouterr().err
    assert main(["train", str(data), "-o", str(tmp_path / "z.npz"), "--set", "model.channels=0"]) == 1
    assert "channels" in capsys.readouterr().err


def test_psnr_conventions():
    ref = np.full((4, 3), 0.25)
    assert psnr_pair(ref + 0.01, ref)["psnr_linear"] == pytest.approx(40.0)
    assert psnr_pair(ref, ref)["psnr_srgb"] == float("inf")
    assert srgb_encode(np.array([0.0, 1.0, 2.0])).tolist() == pytest.approx([0.0, 1.0, 1.0])
