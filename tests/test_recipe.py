"""The training recipe (neubtf_mi/train/recipe.py): one way to write a run down, read the
same by every entry point, recorded in the weights file, and trained again from it."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from neubtf_mi.cli import build_parser, main
from neubtf_mi.model import weights
from neubtf_mi.train.options import SamplerOptions, TrainOptions
from neubtf_mi.train.recipe import (BUILTIN, DataRecipe, ModelRecipe, Recipe, RecipeError,
                                    SamplerRecipe, valid_keys)

from helpers import make_dataset

ROOT = Path(__file__).resolve().parents[1]
DEFAULT, POSTER, LOBE_RELATIVE = BUILTIN["default"], BUILTIN["poster"], BUILTIN["lobe-relative"]


def parsed(command, *argv):
    return build_parser(command).parse_args([command, *argv])


def test_a_recipe_round_trips_through_toml_and_its_dict(tmp_path):
    odd = DEFAULT.with_changes({"model.config": "sin", "model.channels": 8, "train.lr": 3e-3,
                                "train.loss": "relative", "train.relative_eps": 0.2,
                                "data.per_texel": True,
                                "data.lods": "all", "sampler.train": True,
                                "sampler.bands": 2}, name="odd")
    assert odd.model.config == 2                     # a name is stored as its number
    for r in (DEFAULT, POSTER, LOBE_RELATIVE, odd):
        path = tmp_path / f"{r.name}.toml"
        path.write_text(r.to_toml())
        back = Recipe.load(path)
        assert back == r and back.name == r.name
        assert Recipe.from_dict(r.to_dict()) == r
    # The default recipe is every default: its file has labels and no section.
    assert DEFAULT.to_toml().strip() == f'name = "default"\ndescription = "{DEFAULT.description}"'
    assert odd.data.generator_kwargs() == {"per_texel": True, "lods": None}


def test_defaults_live_in_the_structures_they_configure():
    """None in a recipe is the structure's default: the recipe defines none of its own."""
    assert dataclasses.asdict(DEFAULT.train) == dataclasses.asdict(TrainOptions())
    assert DEFAULT.model.overrides() == {} and DEFAULT.data.generator_kwargs() == {}
    assert DEFAULT.sampler.options(7) == SamplerOptions(seed=7)
    from neubtf_mi.model.importance_sampler import SamplerConfig
    assert DEFAULT.sampler.config(7) == SamplerConfig(seed=7)
    for tp in (DataRecipe, SamplerRecipe):
        assert all(f.default in (None, False) for f in dataclasses.fields(tp))
    assert all(f.default is None for f in dataclasses.fields(ModelRecipe) if f.name != "config")
    from neubtf_mi.model.config import ModelConfig
    assert {f.name for f in dataclasses.fields(ModelRecipe)} - {"config"} == \
        {f.name for f in dataclasses.fields(ModelConfig)} - {"seed"}


def test_every_entry_point_builds_the_same_default_and_poster_recipes():
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import shipped_materials
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    from neubtf_mi.cli.ablate import recipe_of as ablate_recipe
    from neubtf_mi.cli.recipe_options import recipe_from_args
    from neubtf_mi.jobs.ablation import ABLATION_BUDGET
    from neubtf_mi.jobs.job import Job
    from neubtf_mi.jobs.suite import suite_jobs
    from neubtf_mi.train.trainer import as_recipe

    cli = recipe_from_args(parsed("train", "DATA", "-o", "x.npz"))
    suite = recipe_from_args(parsed("train-suite", "SUITE", "--out", "o"), with_config=False)
    job = Job.make("DATA", "x.npz").recipe
    (suite_job,) = suite_jobs({"m": "DATA"}, "o")
    for r in (cli, suite, job, suite_job.recipe, as_recipe("default"), as_recipe(5),
              shipped_materials.recipe_of("bumps")):
        assert r == DEFAULT
    assert as_recipe(4) == DEFAULT.with_config(4) != DEFAULT
    for r in (recipe_from_args(parsed("train", "D", "-o", "x.npz", "--recipe", "poster")),
              recipe_from_args(parsed("train-suite", "S", "--out", "o", "--recipe", "poster"),
                               with_config=False),
              Job.make("DATA", "x.npz", "poster").recipe,
              ablate_recipe(parsed("ablate", "--recipe", "poster"))):
        assert r == POSTER
    # The ablation's default is the poster's recipe at its quick budget, nothing else.
    assert ablate_recipe(parsed("ablate")) == POSTER.with_changes(ABLATION_BUDGET)
    # A preset's own file changes the model and the sampler only.
    grooves = shipped_materials.recipe_of("grooves")
    assert grooves.train == DEFAULT.train and grooves.data == DEFAULT.data
    assert grooves.model != DEFAULT.model and grooves.sampler.train


def test_the_built_ins_are_the_measured_recipes_and_the_default_trains_configuration_5(
        tmp_path, capsys):
    """Each built-in is the file the fidelity suite measured it as (the default's numbers in
    docs/training.md ran as experiments/relative-eps's eps-1 file, ``lobe-relative``'s as
    experiments/log-loss's), `neubtf train` without a recipe trains configuration 5 with the
    relative loss at 1 and `--recipe lobe-relative` at 0.05; every command's help names
    every built-in recipe without importing it."""
    from neubtf_mi.cli.recipe_options import BUILTIN_NAMES
    assert BUILTIN_NAMES == ", ".join(BUILTIN)
    for name, file in (("default", "relative-eps/recipes/lobe-relative-eps1.toml"),
                       ("lobe-relative", "log-loss/recipes/lobe-relative.toml")):
        assert BUILTIN[name] == Recipe.load(ROOT / "experiments" / file), name
    assert LOBE_RELATIVE == DEFAULT.with_changes({"train.relative_eps": 0.05})
    # mse: the default before configuration 5 (the `default` rows of older experiments).
    assert BUILTIN["mse"] == DEFAULT.with_changes({"model.config": 4, "train.loss": "mse"})
    assert POSTER.model.config == 4
    data = make_dataset(tmp_path / "ds")
    trained = {}
    for recipe in (None, "lobe-relative"):
        out = tmp_path / f"{recipe}.npz"
        assert main(["train", str(data), "-o", str(out), "--steps", "2",
                     "--set", "train.batch_size=256", "--no-progress",
                     *(["--recipe", recipe] if recipe else [])]) == 0
        info = weights.info(out)
        assert info["config"]["lobe"] is True and info["info"]["training"]["loss"] == "relative"
        assert Recipe.load(out).name == (recipe or "default")
        assert Recipe.load(out).train.relative_eps == (0.05 if recipe else 1.0)
        trained[recipe] = weights.read(out)[1]["decoder.mlp.0.weight"]
    # The relative loss's constant is trained with: the two differ in it alone.
    assert not np.array_equal(trained[None], trained["lobe-relative"])


def test_the_options_build_on_the_recipe_in_order():
    from neubtf_mi.cli.recipe_options import recipe_from_args
    r = recipe_from_args(parsed("train", "D", "-o", "x.npz", "--recipe", "poster", "--config", "1",
                                "--steps", "7", "--set", "train.steps=9",
                                "--set", "model.angular=half", "--set", "train.lr=none"))
    assert (r.model.config, r.train.steps, r.model.angular, r.train.lr) == (1, 9, "half", None)
    assert r.train.loss == "poster" and r.train.batch_size == POSTER.train.batch_size


@pytest.mark.parametrize("command,argv", [
    ("train", ["D", "-o", "x.npz"]), ("train-sampler", ["M.npz", "-o", "x.npz"]),
    ("ablate", []), ("train-suite", ["S", "--out", "o"])])
def test_training_commands_show_a_screen_of_options(command, argv, capsys):
    parser = build_parser(command)
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    options = [a for a in sub._actions if a.option_strings]
    assert len(options) <= 12, [a.option_strings for a in options]
    # Budget flags defer to the recipe: none of them carries a default of its own.
    for a in options:
        if a.dest in ("steps", "config"):
            assert a.default is None, (command, a.dest)
    with pytest.raises(SystemExit):
        main([command, "--help"])
    assert "--set" in capsys.readouterr().out


@pytest.mark.parametrize("setting,message", [
    ("train.stepz=3", "unknown recipe key 'train.stepz'; valid keys: data.resolution"),
    ("steps=3", "unknown recipe key 'steps'"),
    ("train.steps=abc", "train.steps = 'abc': expected int"),
    ("train.blur_anneal=1", "train.blur_anneal = 1: expected bool"),
    ("train.steps=0", "steps=0: must be a positive integer"),
    ("model.config=9", "unknown configuration 9"),
    ("train.loss", "expected section.key=value"),
])
def test_a_bad_setting_is_one_line_naming_it(setting, message, tmp_path, capsys):
    rc = main(["train", str(tmp_path / "nowhere"), "-o", str(tmp_path / "x.npz"),
               "--set", setting])
    err = capsys.readouterr().err
    assert rc == 1 and message in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    if "valid keys" in message:
        assert all(k in err for k in valid_keys())


def test_recipe_sources_that_cannot_be_read_are_named(tmp_path, small_model):
    bad = tmp_path / "bad.toml"
    bad.write_text("[train\nsteps = 1")
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[optimiser]\nlr = 1.0\n")
    wrong = tmp_path / "wrong.toml"
    wrong.write_text("[model]\nchannels = 'eight'\n")
    bare = weights.save(small_model, tmp_path / "bare.npz")      # written by no training run
    for source, text in ((tmp_path / "none.toml", "no such file"), (bad, "not valid TOML"),
                         (unknown, "unknown section(s) ['optimiser']"),
                         (wrong, "model.channels = 'eight': expected int"),
                         (bare, "records no recipe"), ("fancy", "not a built-in name")):
        with pytest.raises(RecipeError) as exc:
            Recipe.load(source)
        assert text in str(exc.value) and str(source) in str(exc.value)


def test_a_weights_file_trains_its_recipe_again_bit_for_bit(tmp_path, one_thread, capsys):
    """``neubtf --threads 1 train DATA --recipe A.npz -o B.npz`` gives A's arrays."""
    data = make_dataset(tmp_path / "ds")
    a, b, c = (tmp_path / f"{n}.npz" for n in "abc")
    assert main(["--threads", "1", "train", str(data), "-o", str(a), "--config", "3",
                 "--steps", "6", "--set", "train.batch_size=512", "--set", "model.channels=3",
                 "--set", "train.loss=relative", "--set", "train.seed=2",
                 "--no-progress"]) == 0
    assert f"neubtf view {a} -o {a.with_suffix('.html')}" in capsys.readouterr().err
    recorded = Recipe.load(a)
    assert (recorded.model.config, recorded.model.channels, recorded.train.loss,
            recorded.train.seed) == (3, 3, "relative", 2)
    assert main(["--threads", "1", "train", str(data), "-o", str(b), "--recipe", str(a),
                 "--no-progress"]) == 0
    (ha, xa), (hb, xb) = weights.read(a), weights.read(b)
    assert ha["config"] == hb["config"] and xa.keys() == xb.keys()
    for key in xa:
        assert np.array_equal(xa[key], xb[key]), key
    assert Recipe.load(b) == recorded
    # A recorded recipe changed on the way is another run.
    assert main(["--threads", "1", "train", str(data), "-o", str(c), "--recipe", str(a),
                 "--set", "train.seed=3", "--no-progress"]) == 0
    assert not np.array_equal(weights.read(c)[1]["decoder.mlp.0.weight"],
                              xa["decoder.mlp.0.weight"])


def test_the_shipped_materials_record_their_recipes():
    for path in sorted((ROOT / "scenes" / "materials").glob("*.npz")):
        recipe = Recipe.load(path)
        info = weights.info(path)
        from neubtf_mi.model.config import ModelConfig
        cfg = ModelConfig.from_dict(info["config"])
        assert all(getattr(cfg, k) == v for k, v in recipe.model.overrides().items()), path
        assert recipe.train.loss == info["info"]["training"]["loss"], path
        assert recipe.sampler.train == (info["sampler"] is not None), path


def test_neubtf_recipe_prints_and_writes_toml(tmp_path, capsys):
    assert main(["recipe", "poster", "--set", "train.steps=10"]) == 0
    text = capsys.readouterr().out
    assert "[train]\nsteps = 10\n" in text and 'loss = "poster"' in text
    out = tmp_path / "r.toml"
    assert main(["recipe", "poster", "--set", "train.steps=10", "-o", str(out)]) == 0
    assert Recipe.load(out) == POSTER.with_changes({"train.steps": 10})
    assert main(["recipe", "--keys"]) == 0
    assert "sampler.bands = None" in capsys.readouterr().out
