"""The learned sampler's gain in image space and the gate of ``neubtf train-sampler``:
the arithmetic on known numbers, a sampler peaked in the wrong bins loses, a shipped
sampler that helps wins, and the command attaches a sampler only where it pays (or
with --force) and says why, with the numbers."""

from pathlib import Path

import numpy as np
import pytest

from neubtf_mi.evaluate import sampler_gain
from neubtf_mi.evaluate.sampler_gain import (GainSettings, efficiency, gain, measure, pays,
                                             relative_mse)
from neubtf_mi.model import weights
from neubtf_mi.train.recipe import Recipe
from neubtf_mi.model.importance_sampler import ImportanceSampler, SamplerConfig

ROOT = Path(__file__).resolve().parents[1]
#: Tiny, for tests: about a second a material.
TINY = GainSettings(resolution=24, spp=8, reference_spp=256, seeds=3)


def test_efficiency_arithmetic_on_a_known_case():
    ref = np.full((2, 2, 3), 2.0)
    img = ref.copy()
    img[0, 0, 0] = 4.0                              # one of 12 values off by 2
    assert relative_mse(img, ref) == pytest.approx((4.0 / 12) / 4.0)
    assert relative_mse(ref, ref) == 0.0
    assert efficiency(0.01, 0.5) == pytest.approx(200.0)
    # half the error in 1.25x the time: 1.6x as efficient
    assert gain({"learned": 0.05, "cosine": 0.1}, {"learned": 1.25, "cosine": 1.0}) == \
        pytest.approx(1.6)
    # the same error, 10 % slower: a loss
    assert gain({"learned": 0.1, "cosine": 0.1}, {"learned": 1.1, "cosine": 1.0}) < 1
    scenes = {"sky": {"gain": 1.2}, "sky+lamp": {"gain": 0.99}}
    assert not pays({"scenes": scenes})
    scenes["sky+lamp"]["gain"] = 1.0
    assert pays({"scenes": scenes})


def test_the_lamp_gives_its_share_of_the_sky_irradiance():
    """The lamp's radiance gives the plane's centre ``share`` times the sky's irradiance,
    recomputed here by quadrature on the sphere."""
    theta, rows = sampler_gain.sky_rows(64)
    assert rows[0].sum() < rows[31].sum()                          # brighter at the horizon
    mu = np.linspace(0, 1, 200_001)                                 # cos(theta), upper half
    t = np.arccos(mu)
    lum = np.stack([np.interp(t, theta, rows[:, c]) for c in range(3)], 1)
    sky = 2 * np.pi * np.trapezoid(lum * mu[:, None], mu, axis=0)
    c = np.asarray(sampler_gain.LAMP_CENTER)
    d = np.linalg.norm(c)
    lamp = np.asarray(sampler_gain.lamp_radiance(0.5)) * np.pi * sampler_gain.LAMP_RADIUS ** 2 \
        * (c[1] / d) / d ** 2
    assert lamp == pytest.approx(0.5 * sky, rel=0.01)


def wrong_bins(model):
    """A sampler that puts almost all its mass in two bins at the square's corner (the
    grazing rim), whatever the query: far from the BTF."""
    s = ImportanceSampler.create(SamplerConfig(bins=4, seed=1), model.cfg.features)
    layers = s.layers()
    w, b = layers[-1]
    b = np.full(b.shape, -10.0, np.float32)
    b[0] = b[4] = 10.0                      # row 0's and column 0's logits
    layers[-1] = (np.zeros_like(w), b)
    s.set_layers(layers)
    model.sampler = s
    return model


@pytest.fixture
def one_second_each(monkeypatch):
    """Every timed render reports 1 CPU s: the gain is then the error ratio alone. The
    tests that render judge the error; timings are for benchmarks (a 24² render takes
    milliseconds, and one hiccup of the shared machine turned a losing sampler's error
    ratio of 0.14 into a gain of 1.3)."""
    real = sampler_gain._timed
    monkeypatch.setattr(sampler_gain, "_timed", lambda *a, **k: (real(*a, **k)[0], 1.0))


def test_a_sampler_in_the_wrong_bins_loses(small_model, one_second_each):
    record = measure(wrong_bins(small_model), TINY)
    for name, m in record["scenes"].items():
        assert m["gain"] < 0.8, (name, m)
        assert m["rel_mse"]["learned"] > 1.5 * m["rel_mse"]["cosine"], (name, m)
    assert not pays(record)
    assert record["settings"]["resolution"] == 24


def test_the_renders_are_timed(small_model):
    record = measure(wrong_bins(small_model), GainSettings(resolution=8, spp=2,
                                                           reference_spp=8, seeds=1))
    for m in record["scenes"].values():
        assert m["seconds"]["learned"] > 0 and m["seconds"]["cosine"] > 0


@pytest.mark.slow
def test_a_sampler_that_helps_wins(one_second_each):
    """grooves, a conductor with narrow glints: its shipped sampler halves the error
    or better at equal spp in both scenes."""
    model = weights.load(ROOT / "scenes/materials/grooves.npz")
    record = measure(model, TINY)
    for name, m in record["scenes"].items():
        assert m["rel_mse"]["learned"] < 0.8 * m["rel_mse"]["cosine"], (name, m)
        assert m["gain"] > 1, (name, m)
    assert pays(record)


def test_a_model_without_a_sampler_is_refused(small_model):
    with pytest.raises(ValueError, match="no learned sampler"):
        measure(small_model, TINY)


def fixed_measurement(gains):
    """A stand-in for :func:`measure` returning the given gain per scene (the CLI's
    decision and message, apart from the rendering)."""
    def fake(model, settings=None):
        assert model.sampler is not None
        return {"scenes": {name: {"gain": g, "rel_mse": {"learned": 0.0123, "cosine": 0.0456},
                                  "seconds": {"learned": 0.789, "cosine": 0.654}}
                           for name, g in zip(sampler_gain.SCENES, gains)},
                "settings": {}, "threads": 1}
    return fake


@pytest.mark.slow
def test_cli_keeps_the_sampler_only_where_it_pays(small_model, tmp_path, capsys, monkeypatch):
    from neubtf_mi.cli import main
    src = weights.save(small_model, tmp_path / "m.npz")
    args = ["--steps", "3", "--set", "sampler.batch_size=512", "--no-progress"]
    # it loses in one scene: no sampler in the output, and the command says why
    monkeypatch.setattr(sampler_gain, "measure", fixed_measurement([1.3, 0.91]))
    out = tmp_path / "lost.npz"
    assert main(["train-sampler", str(src), "-o", str(out), *args]) == 0
    text = capsys.readouterr().out
    assert weights.load(out).sampler is None
    assert "WITHOUT the sampler" in text and "does not pay in image space in sky+lamp" in text
    assert "sky: gain 1.30x" in text and "sky+lamp: gain 0.91x" in text
    assert "relative MSE learned 0.0123, cosine 0.0456" in text
    assert "seconds learned 0.789, cosine 0.654" in text
    info = weights.load(out).info
    assert "sampler" not in info
    assert info["sampler_refused"]["image_gain"]["scenes"]["sky+lamp"]["gain"] == 0.91
    # --force attaches it anyway, with the numbers and the fact
    forced = tmp_path / "forced.npz"
    assert main(["train-sampler", str(src), "-o", str(forced), *args, "--set", "sampler.force=true"]) == 0
    assert "attached (forced), though it does not pay in sky+lamp" in capsys.readouterr().out
    model = weights.load(forced)
    assert model.sampler is not None
    assert model.info["sampler"]["image_gain"]["forced"] is True
    assert "sampler_refused" not in model.info
    # the forced file records sampler.force in its recipe; with it off again, a material
    # with a sampler rewritten in place by a losing one has none
    assert Recipe.load(forced).sampler.force
    assert main(["train-sampler", str(forced), "-o", str(forced), *args,
                 "--set", "sampler.force=false"]) == 0
    captured = capsys.readouterr()
    assert "replacing its sampler (removing it if the new one does not pay)" in captured.err
    assert weights.load(forced).sampler is None
    assert "sampler" not in weights.load(forced).info
    # it pays in both: attached, the numbers in the file
    monkeypatch.setattr(sampler_gain, "measure", fixed_measurement([1.3, 1.05]))
    won = tmp_path / "won.npz"
    assert main(["train-sampler", str(src), "-o", str(won), *args]) == 0
    assert "sampler attached: it pays in image space in both scenes" in \
        capsys.readouterr().out
    rec = weights.load(won).info["sampler"]["image_gain"]
    assert rec["pays"] is True and rec["forced"] is False
    assert rec["scenes"]["sky"]["rel_mse"]["cosine"] == 0.0456


@pytest.mark.slow
def test_cli_measures_and_refuses_for_real(small_model, tmp_path, capsys, monkeypatch):
    """Through the real measurement (tiny): a sampler trained 3 steps on a random BTF,
    then scrambled into the wrong bins, does not pay; the message's numbers are the
    file's."""
    from neubtf_mi.cli import main
    from neubtf_mi.train import sampler_fit
    monkeypatch.setattr(sampler_gain, "DEFAULT_SETTINGS", TINY)
    real = sampler_fit.SamplerFit.finish

    def scrambled(self, run):
        wrong_bins(self.model)
        return real(self, run)
    monkeypatch.setattr(sampler_fit.SamplerFit, "finish", scrambled)
    src = weights.save(small_model, tmp_path / "m.npz")
    out = tmp_path / "o.npz"
    assert main(["train-sampler", str(src), "-o", str(out), "--steps", "3",
                 "--set", "sampler.batch_size=512", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "measuring the sampler's gain in image space" in captured.err
    model = weights.load(out)
    assert model.sampler is None
    rec = model.info["sampler_refused"]["image_gain"]
    assert rec["pays"] is False and rec["settings"]["resolution"] == 24
    for name, m in rec["scenes"].items():
        assert f"{name}: gain {m['gain']:.2f}x" in captured.out
