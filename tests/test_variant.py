import subprocess
import sys

import mitsuba as mi
import pytest

import neubtf_mi


def test_no_variant_says_how_to_set_one():
    code = ("import neubtf_mi\n"
            "try:\n    neubtf_mi.register()\n"
            "except neubtf_mi.VariantError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert "mi.set_variant('llvm_ad_rgb')" in out.stdout, out.stderr


def test_unsupported_variant_is_refused():
    with pytest.raises(neubtf_mi.VariantError, match="scalar_rgb"):
        neubtf_mi.set_variant("scalar_rgb")


def test_plugin_is_registered_after_set_variant():
    code = ("import mitsuba as mi, neubtf_mi\n"
            "mi.set_variant('llvm_ad_rgb')\n"
            "from neubtf_mi.model import NeuralBTF, poster_config\n"
            "m = NeuralBTF.create(poster_config(3, resolution=4))\n"
            "from neubtf_mi.render.bsdf import in_memory\n"
            "b = mi.load_dict({'type': 'neubtf', 'weights': in_memory(m)})\n"
            "print(type(b).__name__)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.stdout.strip() == "NeuBTF", out.stderr
