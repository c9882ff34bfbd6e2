"""What a new user runs into at the command line: refusals, one-line errors, help text.

Each test states one edge: a mistake that must give a clear error naming the
file or parameter (never a traceback or a third-party message), or an output that
must be written where the user asked for it.
"""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import mitsuba as mi
import numpy as np
import pytest

import neubtf_mi

neubtf_mi.set_variant()

from helpers import interrupt_at, make_dataset  # noqa: E402

from neubtf_mi.cli import COMMANDS, main  # noqa: E402
from neubtf_mi.model import weights  # noqa: E402
from neubtf_mi.train import trainer  # noqa: E402
from neubtf_mi.train.checkpoint import (  # noqa: E402
    CheckpointError, checkpoint_path, read_checkpoint)

ROOT = Path(__file__).resolve().parents[1]
PREVIEW = ROOT / "scenes" / "preview.xml"
TRAIN = ["--steps", "4", "--set", "train.batch_size=256", "--every", "1", "--no-progress"]


@pytest.fixture(scope="module")
def material(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("edges_m") / "m.npz"
    assert main(["train", str(data), *TRAIN, "-o", str(out)]) == 0
    return out


@pytest.fixture
def text_npz(tmp_path):
    path = tmp_path / "notes.npz"
    path.write_text("these are my notes, not weights\n")
    return path


# -- train writes over nothing without --overwrite ---------------------------------------

def test_train_refuses_an_existing_output_without_overwrite(data, material, tmp_path, capsys):
    out = tmp_path / "m.npz"
    out.write_bytes(material.read_bytes())
    before = out.read_bytes()
    assert main(["train", str(data), *TRAIN, "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"--output {out}: already exists; pass --overwrite" in err
    assert out.read_bytes() == before
    assert main(["train", str(data), *TRAIN, "--steps", "2", "-o", str(out), "--overwrite"]) == 0
    assert weights.info(out)["info"]["training"]["steps"] == 2


def test_train_continues_its_own_checkpoint_without_overwrite(data, material, tmp_path,
                                                               capsys, monkeypatch):
    """An --overwrite run interrupted after step 2 leaves the old output and its own
    checkpoint: the same command without --overwrite resumes it, and says so on a
    --no-progress run."""
    out = tmp_path / "m.npz"
    out.write_bytes(material.read_bytes())
    real = trainer.train
    interrupt_at(monkeypatch, trainer, "train", 2)
    assert main(["train", str(data), *TRAIN, "-o", str(out), "--overwrite"]) == 130
    monkeypatch.setattr(trainer, "train", real)
    assert checkpoint_path(out).is_file()
    capsys.readouterr()
    assert main(["train", str(data), *TRAIN, "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"resuming from {checkpoint_path(out)} at step 2" in err
    assert weights.info(out)["info"]["resumed_from"] == 2
    assert not checkpoint_path(out).exists()
    # --restart discards the checkpoint, so it is a new run: refused again
    assert main(["train", str(data), *TRAIN, "-o", str(out), "--restart"]) == 1
    assert "--overwrite" in capsys.readouterr().err


# -- argparse errors, not tracebacks --------------------------------------------------------

@pytest.mark.parametrize("threads", ["-2", "0", "two"])
def test_threads_must_be_a_positive_integer(threads, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--threads", threads, "info", str(ROOT / "scenes/materials/bumps.npz")])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "argument --threads:" in err and "Traceback" not in err


@pytest.mark.slow
def test_eval_needs_at_least_one_image(data, material, tmp_path, capsys):
    png = tmp_path / "e.png"
    with pytest.raises(SystemExit) as exit_:
        main(["eval", str(material), str(data), "--n-images", "0", "--images", str(png)])
    assert exit_.value.code == 2 and "argument --n-images:" in capsys.readouterr().err
    from neubtf_mi.cli.eval import comparison_image
    from neubtf_mi.data import load_dataset
    with pytest.raises(ValueError, match="n=0"):
        comparison_image(weights.load(material), load_dataset(data), png, n=0)
    assert not png.exists()


# -- our errors, not Dr.Jit's, numpy's or Mitsuba's ----------------------------------------

def test_a_text_file_named_npz_is_not_a_weights_file(text_npz, tmp_path, capsys):
    with pytest.raises(weights.WeightsError) as exc:
        weights.load(text_npz)
    assert str(exc.value).startswith(f"{text_npz}: not a weights file")
    assert main(["info", str(text_npz)]) == 1
    err = capsys.readouterr().err
    assert "not a weights file" in err and "pickle" not in err
    # the same through the BSDF, under neubtf render
    assert main(["render", str(PREVIEW), "-D", f"material={text_npz}", "-D", "res=8",
                 "--spp", "1", "-o", str(tmp_path / "x.png")]) == 1
    err = capsys.readouterr().err
    assert "not a weights file" in err and "pickle" not in err


def test_a_text_file_named_like_a_checkpoint_is_not_one(text_npz):
    with pytest.raises(CheckpointError, match="not a checkpoint") as exc:
        read_checkpoint(text_npz)
    assert "pickle" not in str(exc.value)


def test_render_names_a_film_of_zero_pixels(tmp_path, capsys):
    assert main(["render", str(PREVIEW), "-D", "res=0", "-o", str(tmp_path / "x")]) == 1
    err = capsys.readouterr().err
    assert "the film is 0 x 0 pixels" in err and "-D res=0" in err
    assert "jit_var" not in err and not list(tmp_path.iterdir())


@pytest.mark.slow
def test_scalar_variant_is_told_which_variants_the_plugins_need():
    code = ("import mitsuba as mi\nmi.set_variant('scalar_rgb')\nimport neubtf_mi\n"
            f"for call in (lambda: neubtf_mi.load_file({str(PREVIEW)!r}),\n"
            "             lambda: neubtf_mi.load_string('<scene version=\"3.0.0\">'\n"
            "                 '<bsdf type=\"neubtf\"/></scene>'),\n"
            "             neubtf_mi.register):\n"
            "    try:\n        call()\n"
            "    except neubtf_mi.VariantError as e:\n        print('refused:', e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, cwd=ROOT)
    lines = [l for l in out.stdout.splitlines() if l.startswith("refused:")]
    assert len(lines) == 3, out.stdout + out.stderr
    assert all("JIT RGB variant (llvm_ad_rgb or cuda_ad_rgb)" in l for l in lines), lines
    assert str(PREVIEW) in lines[0] and "not found" not in out.stdout + out.stderr


# -- outputs where the user asked ----------------------------------------------------------

@pytest.mark.slow
def test_render_writes_jpeg_and_refuses_other_suffixes(tmp_path, capsys):
    jpg = tmp_path / "x.jpg"
    assert main(["render", str(PREVIEW), "-D", "res=8", "--spp", "1", "-o", str(jpg)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.jpg"]
    assert jpg.read_bytes()[:3] == b"\xff\xd8\xff"                    # JPEG, not PNG
    assert list(mi.Bitmap(str(jpg)).size()) == [8, 8]
    capsys.readouterr()
    assert main(["render", str(PREVIEW), "-D", "res=8", "-o", str(tmp_path / "y.tif")]) == 1
    err = capsys.readouterr().err
    assert "y.tif: cannot write '.tif' images" in err and ".jpg" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.jpg"]


def test_preview_and_generate_name_a_dataset_by_its_folder(tmp_path):
    from neubtf_mi.cli.preview import sheet_title
    from neubtf_mi.data import load_dataset
    named = load_dataset(make_dataset(tmp_path / "mine", n_pairs=2))   # material "synthetic"
    assert sheet_title(named) == "mine (synthetic)"
    assert sheet_title(load_dataset(make_dataset(tmp_path / "synthetic", n_pairs=2))) \
        == "synthetic"
    # a dataset made from a height map is named by its folder, not by the map's file
    height = tmp_path / "h.exr"
    mi.Bitmap(np.random.default_rng(0).random((4, 4, 1)).astype(np.float32)).write(str(height))
    assert main(["generate", "--height", str(height), "--resolution", "4", "--directions",
                 "2", "--spp", "1", "--lods", "1", "--interreflections", "0",
                 "--no-progress", "--out", str(tmp_path / "stone")]) == 0
    ds = load_dataset(tmp_path / "stone")
    assert ds.meta["material"] == "stone" and sheet_title(ds) == "stone"
    assert ds.meta["producer"]["height_map"] == str(height)


# -- help text -----------------------------------------------------------------------------

#: Words of a change log, which help text (a manual) has no place for.
HISTORY = re.compile(r"\bissue \d|\b(this|last) stop\b|\bold spelling\b|\bformerly\b|"
                     r"\bpreviously\b|\bno longer\b|\bused to\b|\bbefore the last\b", re.I)


def _help(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 0
    return capsys.readouterr().out


def _entries(text: str) -> list[str]:
    """The help's entries (an option or positional with its help), whitespace folded."""
    entries = []
    for line in text.splitlines():
        if re.match(r"  \S", line):
            entries.append(line)
        elif re.match(r"   ", line) and entries:
            entries[-1] += " " + line
    return [" ".join(e.split()) for e in entries]


@pytest.mark.parametrize("command", [None] + [name for name, _, _ in COMMANDS])
def test_help_states_each_default_once_and_no_history(command, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "100")
    text = _help(["--help"] if command is None else [command, "--help"], capsys)
    assert HISTORY.search(text) is None, HISTORY.search(text)
    entries = _entries(text)
    assert entries
    for entry in entries:
        assert entry.count("(default:") <= 1, entry
        assert not re.search(r"\(default: (None|True|False|\[)", entry), entry


# -- shipped files -------------------------------------------------------------------------

def test_scenes_name_only_shipped_materials():
    shipped = {p.name for p in (ROOT / "scenes" / "materials").glob("*.npz")}
    for scene in (ROOT / "scenes").glob("*.xml"):
        named = set(re.findall(r"materials/([\w.-]+\.npz)", scene.read_text()))
        assert named <= shipped, f"{scene.name} names {sorted(named - shipped)}"
    gallery = (ROOT / "scenes" / "gallery.xml").read_text()
    assert len(re.findall(r'<default name="m\d" value="materials/', gallery)) == 4
    assert "four spheres" in gallery


def test_package_data_globs_match_files():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    package_data = config["tool"].get("setuptools", {}).get("package-data", {})
    for package, globs in package_data.items():
        for pattern in globs:
            assert list((ROOT / package.replace(".", "/")).glob(pattern)), \
                f"pyproject.toml ships {package}/{pattern}, which matches no file"


@pytest.mark.slow
def test_python_api_example_runs_scaled_down(tmp_path):
    out = tmp_path / "example"
    run = subprocess.run([sys.executable, str(ROOT / "examples" / "python_api.py"),
                          "--threads", "1", "--resolution", "8", "--directions", "16",
                          "--steps", "3", "--sampler-steps", "3", "--res", "8", "--spp", "1",
                          "--out", str(out)], capture_output=True, text=True, timeout=600,
                         cwd=ROOT)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "dB linear PSNR" in run.stdout and "rendered in" in run.stdout
    assert list(mi.Bitmap(str(out / "weave_preview.exr")).size()) == [8, 8]
    assert weights.info(out / "weave.npz")["info"]["training"]["steps"] == 3


@pytest.mark.slow
def test_fit_to_images_example_runs_scaled_down(tmp_path):
    out = tmp_path / "fit"
    run = subprocess.run([sys.executable, str(ROOT / "examples" / "fit_to_images.py"),
                          "--threads", "1", "--materials", "bricks-diffuse", "--resolution", "8",
                          "--pairs", "4", "--train-steps", "3", "--res", "8", "--ref-spp", "2",
                          "--fit-steps", "2", "--fit-spp", "2", "--out", str(out)],
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert run.returncode == 0, run.stderr[-2000:]
    table = (out / "fit_to_images.md").read_text()
    assert "| bricks-diffuse |" in table and " dB** |" in table
    assert weights.info(next((out / "bricks-diffuse").glob("fitted-*.npz")))["info"][
        "image_fit"]["options"]["steps"] == 2


@pytest.mark.slow
def test_train_sampler_phase_continues_without_overwrite(data, tmp_path, capsys, monkeypatch,
                                                         tiny_gate):
    """``train --sampler`` interrupted in its sampler phase has written the BTF: the same
    command (no --overwrite) continues that phase instead of refusing the output."""
    from neubtf_mi.train import sampler_fit
    out = tmp_path / "m.npz"
    argv = ["train", str(data), *TRAIN, "-o", str(out), "--sampler", "--set", "sampler.steps=3",
            "--set", "sampler.batch_size=256", "--set", "sampler.force=true"]
    real = sampler_fit.fit_sampler
    interrupt_at(monkeypatch, sampler_fit, "fit_sampler", 1)
    assert main(argv) == 130
    monkeypatch.setattr(sampler_fit, "fit_sampler", real)
    assert out.is_file() and sampler_fit.sampler_checkpoint_path(out).is_file()
    capsys.readouterr()
    assert main(argv) == 0
    assert "resuming from" in capsys.readouterr().err
    assert weights.load(out).sampler is not None
