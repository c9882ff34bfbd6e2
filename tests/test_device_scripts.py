"""The scripts that prepare a GPU machine: slim_wheel.py and device_check.sh's refusals.

(Their real run, on the real wheels, is the dry run in README "On a GPU".)
"""

from __future__ import annotations

import base64
import hashlib
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from helpers import ROOT, load_script

slim_wheel = load_script("slim_wheel")

INFO = "toy-1.0.dist-info"
FILES = {
    "toy/__init__.py": b"from . import keep\n",
    "toy/keep.py": b"X = 1\n",
    "toy/toy_spectral.so": b"\0" * 4096,
    "toy/toy_mono.so": b"\1" * 4096,
    "toy/include/toy.h": b"int toy;\n",
    f"{INFO}/METADATA": b"Metadata-Version: 2.1\nName: toy\nVersion: 1.0\n",
    f"{INFO}/WHEEL": b"Wheel-Version: 1.0\nGenerator: test\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
}


def _hash(data: bytes) -> str:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"sha256={digest}"


def make_wheel(path: Path) -> Path:
    record = [f"{name},{_hash(data)},{len(data)}" for name, data in FILES.items()]
    record.append(f"{INFO}/RECORD,,")
    with zipfile.ZipFile(path, "w") as z:
        for name, data in FILES.items():
            z.writestr(name, data)
        z.writestr(f"{INFO}/RECORD", "\n".join(record) + "\n")
    return path


def test_slim_drops_what_matches_and_keeps_the_rest_exact(tmp_path):
    src = make_wheel(tmp_path / "toy-1.0-py3-none-any.whl")
    dst = tmp_path / "slim" / src.name
    dropped = slim_wheel.slim(src, dst, ["toy/*_spectral.so", "toy/*_mono.so", "*/include/*"])
    assert dropped == ["toy/include/toy.h", "toy/toy_mono.so", "toy/toy_spectral.so"]
    with zipfile.ZipFile(dst) as z:
        names = set(z.namelist())
        assert names == (set(FILES) - set(dropped)) | {f"{INFO}/RECORD", f"{INFO}/SLIMMED"}
        for name in names & set(FILES):
            assert z.read(name) == FILES[name], name
        record = [line.split(",")[0] for line in z.read(f"{INFO}/RECORD").decode().split()]
        assert set(record) == names
        assert z.read(f"{INFO}/SLIMMED").decode().split() == dropped
    again = tmp_path / "again" / src.name               # the same bytes every time
    slim_wheel.slim(src, again, ["toy/*_spectral.so", "toy/*_mono.so", "*/include/*"])
    assert again.read_bytes() == dst.read_bytes()
    # and pip installs it, as the device will
    target = tmp_path / "site"
    out = subprocess.run([sys.executable, "-m", "pip", "install", "--no-index", "--no-deps",
                          "--disable-pip-version-check", "-q", "--target", str(target),
                          str(dst)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert (target / "toy/keep.py").read_bytes() == FILES["toy/keep.py"]
    assert not (target / "toy/toy_spectral.so").exists()


def test_slim_refuses_what_would_go_wrong(tmp_path):
    src = make_wheel(tmp_path / "toy-1.0-py3-none-any.whl")
    dst = tmp_path / "out.whl"
    with pytest.raises(ValueError, match=r"'toy/\*_polarized.so' matches no file"):
        slim_wheel.slim(src, dst, ["toy/*_mono.so", "toy/*_polarized.so"])
    with pytest.raises(ValueError, match="metadata"):
        slim_wheel.slim(src, dst, ["*/METADATA"])
    assert not dst.exists()                            # nothing half-written
    dst.write_bytes(b"finished")
    with pytest.raises(FileExistsError, match="out.whl"):
        slim_wheel.slim(src, dst, ["toy/*_mono.so"])
    assert dst.read_bytes() == b"finished"             # never clobbered


def _check(*args, cwd=ROOT):
    return subprocess.run(["bash", str(ROOT / "scripts/device_check.sh"), *args],
                          capture_output=True, text=True, timeout=60, cwd=cwd)


def test_device_check_refuses_bad_arguments_before_doing_anything(tmp_path):
    out = _check("--variant", "scalar_rgb")
    assert out.returncode == 2 and "--variant 'scalar_rgb'" in out.stderr
    out = _check("--caps", "45,260")
    assert out.returncode == 2 and "four whole numbers" in out.stderr
    out = _check("--wheels", str(tmp_path / "none"))
    assert out.returncode == 2 and "no wheels in" in out.stderr
    (tmp_path / "w").mkdir()
    (tmp_path / "w" / "a.whl").write_bytes(b"")
    (tmp_path / "res").mkdir()
    (tmp_path / "res" / "summary.md").write_text("a finished result")
    out = _check("--wheels", str(tmp_path / "w"), "--out", str(tmp_path / "res"))
    assert out.returncode == 2 and "is not empty" in out.stderr
    assert (tmp_path / "res" / "summary.md").read_text() == "a finished result"
    out = _check("--all-tests")
    assert out.returncode == 2 and "--all-tests goes with --quick" in out.stderr
    assert "--quick" in _check("--help").stdout


def test_the_quick_suite_names_test_files_that_exist():
    # --quick runs QUICK_TESTS; a file renamed away would fail the dry run's tests stage
    text = (ROOT / "scripts/device_check.sh").read_text()
    files = re.search(r"^QUICK_TESTS=\(([^)]*)\)", text, re.M).group(1).split()
    assert len(files) >= 5 and "tests/test_ray_local.py" in files
    missing = [f for f in files if not (ROOT / f).is_file()]
    assert missing == [], f"scripts/device_check.sh QUICK_TESTS: no such file {missing}"


junit_summary = load_script("junit_summary")

OUTCOMES = '''
import pytest
def test_passes(): pass
@pytest.mark.skip(reason="LLVM only: one thread")
def test_marked(): pass
@pytest.mark.parametrize("i", [1, 2])
def test_inside(i): pytest.skip("LLVM only: one thread")
def test_other_reason(): pytest.skip("no GPU")
def test_fails(): assert 1 == 2, "one is not two"
def test_xfails(): pytest.xfail("known")
'''


@pytest.mark.slow
def test_junit_summary_lists_every_skipped_test_under_its_reason(tmp_path):
    (tmp_path / "test_outcomes.py").write_text(OUTCOMES)
    (tmp_path / "test_whole.py").write_text(
        "import pytest\npytest.skip('needs ray', allow_module_level=True)\n")
    xml = tmp_path / "out.xml"
    subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p",
                    "no:randomly", "--junitxml", str(xml), "."], cwd=tmp_path,
                   capture_output=True, timeout=120)
    s = junit_summary.summarise(xml)
    assert s["counts"] == {"passed": 1, "failed": 1, "errors": 0, "skipped": 4, "xfailed": 1,
                           "modules skipped": 1}
    assert s["skipped"] == {
        "LLVM only: one thread": ["test_outcomes::test_marked", "test_outcomes::test_inside[1]",
                                  "test_outcomes::test_inside[2]"],
        "no GPU": ["test_outcomes::test_other_reason"],
        "needs ray": ["test_whole (whole module)"]}
    assert [name for name, _ in s["failed"]] == ["test_outcomes::test_fails"]
    text = junit_summary.markdown(s)
    assert text.startswith("1 passed, 1 failed, 0 errors, 4 skipped, 1 xfailed; "
                           "1 module(s) skipped whole\n")
    assert ("- LLVM only: one thread (3): test_outcomes::test_marked, "
            "test_outcomes::test_inside[1], test_outcomes::test_inside[2]") in text
    assert "- test_outcomes::test_fails: AssertionError: one is not two" in text
    (tmp_path / "not.xml").write_text("<html/>")
    assert junit_summary.main([str(tmp_path / "not.xml")]) == 1
