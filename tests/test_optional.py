"""Optional dependencies (``tests/optional.py``): without Ray the suite still
collects and reports the Ray tests as skipped, with the reason; a Ray that is
installed but broken fails.

Each case runs pytest in a subprocess on the Ray test modules, with Ray hidden
(a plugin that sets ``sys.modules["ray"] = None``, as on a machine without it)
or replaced by a package that fails to import.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from optional import missing_reason, require
from helpers import load_script

ROOT = Path(__file__).resolve().parents[1]
junit_summary = load_script("junit_summary")
RAY_MODULES = ["tests/test_ray_local.py", "tests/test_ray_cluster.py"]


def _pytest(tmp_path, *args):
    """pytest in a subprocess from the repository root, ``tmp_path`` first on the path."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(tmp_path), str(ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider",
                           *args], capture_output=True, text=True, timeout=240, cwd=ROOT, env=env)


def test_without_ray_the_ray_tests_are_collected_as_skipped(tmp_path):
    (tmp_path / "hide_ray.py").write_text("import sys\nsys.modules['ray'] = None\n")
    xml = tmp_path / "tests.xml"
    # with one test that runs: only skipped modules would be "no tests collected"
    other = "tests/test_optional.py::test_require_takes_a_top_level_name_and_skips_only_what_is_missing"
    out = _pytest(tmp_path, "-p", "hide_ray", "--junitxml", str(xml), *RAY_MODULES, other)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "1 passed, 2 skipped" in out.stdout
    reason = missing_reason("ray", "cluster")
    for module in RAY_MODULES:                 # reported at the module's own line
        assert f"SKIPPED [1] {module}:" in out.stdout and reason in out.stdout, out.stdout
    assert "error" not in out.stdout.lower()
    summary = junit_summary.summarise(xml)
    assert summary["counts"]["modules skipped"] == 2 and summary["counts"]["errors"] == 0
    assert sorted(summary["skipped"][reason]) == [
        "tests.test_ray_cluster (whole module)", "tests.test_ray_local (whole module)"]


@pytest.mark.slow
def test_a_broken_ray_fails_instead_of_skipping(tmp_path):
    # An installed Ray whose own import fails (a dependency of it missing).
    (tmp_path / "ray").mkdir()
    (tmp_path / "ray" / "__init__.py").write_text("import ray_dependency_that_is_missing\n")
    out = _pytest(tmp_path, "tests/test_ray_cluster.py")     # imports Ray at collection
    assert out.returncode == 2, out.stdout                    # interrupted: collection error
    assert "ERROR collecting tests/test_ray_cluster.py" in out.stdout, out.stdout
    assert "No module named 'ray_dependency_that_is_missing'" in out.stdout
    assert "SKIPPED" not in out.stdout


def test_require_takes_a_top_level_name_and_skips_only_what_is_missing():
    require("numpy", extra="test")             # installed: no skip
    with pytest.raises(ValueError, match="top-level"):
        require("ray.cluster_utils", extra="cluster")
    with pytest.raises(pytest.skip.Exception, match=r"\.\[bench\]"):
        require("a_package_that_is_not_installed", extra="bench")
