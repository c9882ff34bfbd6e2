"""The fidelity suite's metrics and stages on a tiny case (neubtf_mi/jobs/fidelity.py)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import neubtf_mi

neubtf_mi.set_variant()   # $NEUBTF_VARIANT (conftest)

from neubtf_mi.evaluate.validate import Setup, compare  # noqa: E402
from neubtf_mi.jobs import fidelity as fid  # noqa: E402
from neubtf_mi.metrics import scale_free  # noqa: E402
from neubtf_mi.train.recipe import DataRecipe, ModelRecipe, Recipe  # noqa: E402
from neubtf_mi.train.trainer import TrainOptions  # noqa: E402


def test_scale_free_numbers_of_a_known_difference():
    rng = np.random.default_rng(0)
    ref = rng.uniform(0.5, 1.5, (32, 32, 3))
    r = scale_free(1.1 * ref, ref)
    assert r["ratio"] == pytest.approx(1.1)
    assert r["rel_rmse"] == pytest.approx(0.1 * np.sqrt(np.mean(ref ** 2)) / ref.mean())
    # Scale-free: the same numbers for a render 100x dimmer.
    assert scale_free(0.011 * ref, 0.01 * ref) == pytest.approx(r)
    with pytest.raises(ValueError, match="positive mean"):
        scale_free(ref, 0 * ref)


def test_per_pixel_error_sees_what_the_box_filter_averages_away():
    setup = Setup(resolution=16, downsample=4, border=0.0)
    ref = np.full((16, 16, 3), 0.5)
    checker = (np.indices((16, 16)).sum(0) % 2 * 2 - 1)[..., None]   # +-1, zero mean per 4x4
    r = compare(ref + 0.1 * checker, ref, setup)
    assert r["rel_rmse"] == pytest.approx(0, abs=1e-9) and r["ratio"] == pytest.approx(1)
    assert r["rel_rmse_pixel"] == pytest.approx(0.2)
    # Outside the mask nothing counts: a border of 1/4 drops the upset corner block.
    upset = ref.copy()
    upset[:4, :4] = 5.0
    assert compare(upset, ref, dataclasses.replace(setup, border=0.25))["rel_rmse_pixel"] == 0


TINY = fid.SuiteOptions(resolution=8, render=16, spp=2, downsample=2, tiles=2)
#: Two recipes on one data design (16 pairs: quick to generate), at a tiny budget.
SIXTEEN = DataRecipe(directions=16)
RECIPES = tuple(Recipe(name=name, data=SIXTEEN,
                       train=TrainOptions(steps=8, batch_size=1024, loss=loss))
                for name, loss in (("mse16", "mse"), ("rel16", "relative")))


def test_with_seeds_adds_each_recipe_from_other_seeds():
    out = fid.with_seeds(RECIPES, 3)
    assert [r.name for r in out] == ["mse16", "mse16-seed1", "mse16-seed2",
                                     "rel16", "rel16-seed1", "rel16-seed2"]
    assert out[0] is RECIPES[0]
    assert out[2].train == dataclasses.replace(RECIPES[0].train, seed=2)
    assert out[2].data == RECIPES[0].data and out[2].model == RECIPES[0].model
    assert fid.with_seeds(RECIPES, 1) == list(RECIPES)
    with pytest.raises(ValueError, match="seeds"):
        fid.with_seeds(RECIPES, 0)


def _case(recipe, material, setup, rel):
    return {"recipe": recipe, "kind": "glossy", "material": material, "setup": setup,
            "train_seconds": 10.0,
            "neural": {"rel_rmse": rel, "rel_rmse_pixel": 2 * rel, "ratio": 1 + rel},
            "noise_floor": {"rel_rmse": 0.01, "rel_rmse_pixel": 0.02},
            "oracle": {"rel_rmse": rel / 4, "rel_rmse_pixel": rel / 2}}


def test_a_recipe_from_several_seeds_gets_a_row_over_all_of_them():
    cases = [_case("mse", "a", "mirror", 0.10), _case("mse", "b", "mirror", 0.20),
             _case("mse-seed1", "a", "mirror", 0.30), _case("mse-seed1", "b", "mirror", 0.05),
             _case("rel", "a", "mirror", 0.40)]
    rows = {r["recipe"]: r for r in fid.summarise(cases)}
    assert list(rows) == ["mse", "mse-seed1", "mse (2 seeds)", "rel"]
    both = rows["mse (2 seeds)"]
    assert both["cases"] == 4 and both["rel_rmse_worst"] == 0.30
    assert both["rel_rmse_median"] == pytest.approx(0.15)
    assert both["worst_case"] == "a @ mirror, mse-seed1"
    assert both["oracle_worst"] == pytest.approx(0.075)     # the seeds' data are the same
    assert rows["mse"]["rel_rmse_worst"] == 0.20 and rows["mse"]["worst_case"] == "b @ mirror"
    assert fid.base_recipe("mse-texel-seed12") == "mse-texel"
    assert fid.base_recipe("mse-texel") == "mse-texel"
    assert fid.base_recipe("a-seedless") == "a-seedless"


@pytest.mark.slow
def test_tiny_suite_reports_every_case_and_a_rerun_reuses_them(tmp_path):
    materials = (fid.Material("bumps-plastic", "bumps", "roughplastic", 0.2),)
    setups = {k: fid.SETUPS[k] for k in ("default", "mirror")}
    bad = Recipe(name="bad", data=SIXTEEN, model=ModelRecipe(hidden=-1),
                 train=RECIPES[0].train)
    lines = []
    r = fid.run_suite(tmp_path, materials=materials, recipes=RECIPES + (bad,), setups=setups,
                      options=TINY, progress=False, log=lines.append)
    # A failed training is a row (two cases naming the error); the others go on.
    failed = [c for c in r["cases"] if "error" in c]
    assert [c["recipe"] for c in failed] == ["bad", "bad"] and "hidden" in failed[0]["error"]
    cases = [c for c in r["cases"] if "error" not in c]
    assert len(cases) == 4
    for c in cases:
        for who in ("neural", "noise_floor", "oracle"):
            for key in ("rel_rmse", "rel_rmse_pixel", "ratio"):
                assert np.isfinite(c[who][key]) and c[who][key] >= 0, (c["recipe"], who, key)
        assert c["train_seconds"] > 0
    assert [(s["recipe"], s["kind"], s["cases"]) for s in r["summary"]] == [
        ("mse16", "glossy", 2), ("rel16", "glossy", 2)]
    mine = [c for c in cases if c["recipe"] == "rel16"]
    assert r["summary"][1]["rel_rmse_worst"] == max(c["neural"]["rel_rmse"] for c in mine)
    assert r["summary"][1]["rel_rmse_median"] == pytest.approx(
        np.median([c["neural"]["rel_rmse"] for c in mine]))
    md = fid.markdown(r)
    assert (tmp_path / "fidelity.md").read_text() == md
    assert "bumps-plastic @ " in md and "| rel16 | glossy | 2 |" in md and "failed" in md
    assert "oracle worst" in md
    # The oracle is the data's, not the recipe's: the same for both recipes.
    assert {c["setup"]: c["oracle"]["rel_rmse"] for c in cases if c["recipe"] == "rel16"} \
        == {c["setup"]: c["oracle"]["rel_rmse"] for c in cases if c["recipe"] == "mse16"}
    assert json.loads((tmp_path / "fidelity.json").read_text())["cases"] == r["cases"]
    assert (tmp_path / "fidelity.png").stat().st_size > 10000
    page = (tmp_path / "weights" / "viewer.html").read_text()    # the trained ones, to look at
    assert "bumps-plastic-mse16" in page and "bumps-plastic-bad" not in page
    # One dataset for the three recipes, one reference pair per setup for the two trained.
    assert len(list((tmp_path / "data").iterdir())) == 1
    assert len(list((tmp_path / "references").glob("reference-*.npz"))) == 2

    lines.clear()
    again = fid.run_suite(tmp_path, materials=materials, recipes=RECIPES, setups=setups,
                          options=TINY, progress=False, log=lines.append)
    assert again["cases"] == cases
    assert lines and all("reusing" in line for line in lines)   # nothing trained or rendered
    # Another validation setup is another case: rendered again, the weights reused.
    lines.clear()
    other = fid.run_suite(tmp_path, materials=materials, recipes=RECIPES[:1], setups=setups,
                          options=dataclasses.replace(TINY, spp=3), progress=False,
                          log=lines.append)
    assert sum("rel. RMSE" in line for line in lines) == 2
    assert other["options"]["spp"] == 3 and not any("trained" in line for line in lines)
