"""The ablation driver on a tiny two-material suite (a few steps per run)."""

from __future__ import annotations

import json

import pytest

import neubtf_mi

neubtf_mi.set_variant()

from helpers import make_dataset  # noqa: E402

from neubtf_mi.cli import main  # noqa: E402
from neubtf_mi.jobs.ablation import find_suite, markdown_table, run_ablation  # noqa: E402
from neubtf_mi.train.recipe import Recipe  # noqa: E402
from neubtf_mi.train.trainer import TrainOptions  # noqa: E402


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    root = tmp_path_factory.mktemp("suite")
    make_dataset(root / "alpha", seed=1)
    make_dataset(root / "beta", n_pairs=8, seed=2)
    return root


@pytest.mark.slow
def test_ablation_table_and_reuse(suite, tmp_path):
    logs = []
    recipe = Recipe(train=TrainOptions(steps=4, batch_size=512))
    res = run_ablation(find_suite(suite), tmp_path, configs=(1, 4), recipe=recipe,
                       speed_queries=4096, log=logs.append)
    rows = {r["config"]: r for r in res["rows"]}
    assert set(rows) == {1, 4} and res["materials"] == ["alpha", "beta"]
    assert rows[1]["mb"] > rows[4]["mb"]                       # 7 interp vs 4 cat channels
    assert rows[1]["mb_at_512"] == pytest.approx(19.6, abs=0.1)   # the poster's MB
    assert rows[4]["mb_at_512"] == pytest.approx(11.2, abs=0.1)
    for r in rows.values():
        assert set(r["psnr"]) == {"alpha", "beta"} and r["it_per_s"] > 0
        assert r["mean_train_steps_per_s"] > 0
    md = markdown_table(res)
    assert "| 1 | ✗ | ✗ | ✗ |" in md and "| 4 | ✓ | ✓ | ✗ |" in md
    again = []
    res2 = run_ablation(find_suite(suite), tmp_path, configs=(1,), recipe=recipe,
                        speed_queries=4096, log=again.append)
    assert sum("reusing" in line for line in again) == 2
    assert res2["rows"][0]["psnr"] == rows[1]["psnr"]


def test_ablate_cli(suite, tmp_path, capsys):
    out = tmp_path / "abl"
    rc = main(["ablate", "--suite", str(suite), "--materials", "alpha", "--configs", "3",
               "--steps", "2", "--set", "train.batch_size=256", "--out", str(out),
               "--no-progress"])
    assert rc == 0
    data = json.loads((out / "ablation.json").read_text())
    assert data["rows"][0]["config"] == 3 and (out / "ablation.md").is_file()
    assert data["options"]["loss"] == "poster"          # the poster's, unless --set says
    mse = tmp_path / "abl-mse"
    assert main(["ablate", "--suite", str(suite), "--materials", "alpha", "--configs", "3",
                 "--steps", "2", "--set", "train.batch_size=256", "--out", str(mse),
                 "--no-progress", "--set", "train.loss=mse"]) == 0
    assert json.loads((mse / "ablation.json").read_text())["options"]["loss"] == "mse"
    assert "train.loss = mse" in (mse / "ablation.md").read_text()
    assert main(["ablate", "--suite", str(suite), "--materials", "alpha", "--configs", "9",
                 "--out", str(out)]) == 1
    assert "unknown configuration '9'" in capsys.readouterr().err
