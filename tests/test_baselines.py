"""The baselines of the equal-bytes table: bytes counted alike, and rows of a tiny run."""

from __future__ import annotations

import json
import os
from types import SimpleNamespace

import numpy as np
import pytest

from neubtf_mi.data import btf_table
from neubtf_mi.data.generate import generate_preset
from neubtf_mi.evaluate import baselines
from neubtf_mi.train.pbr_fit import PBROptions, fit_pbr
from neubtf_mi.data import load_dataset

from helpers import ROOT


@pytest.fixture(scope="module")
def table_data(tmp_path_factory):
    return generate_preset("bricks", tmp_path_factory.mktemp("bl") / "bricks", resolution=8,
                           lods=1, spp=1, progress=False, per_texel=False,
                           distribution="ubo2003", directions=6561, test_fraction=0)


def test_components_for_and_storage_count_the_arrays(table_data, tmp_path):
    table = btf_table.full_table(table_data)
    per_k = 4 * 3 * (81 * 81 + 64)
    fixed = 4 * 3 * (81 + 81)
    assert baselines.components_for(fixed + 3 * per_k, table) == 3
    assert baselines.components_for(1, table) == 1
    assert baselines.components_for(1e12, table) == 64
    files = baselines.make_tables(table_data, fixed + 2 * per_k, tmp_path / "t", factors=(1, 4))
    assert sorted(files) == ["table-1x", "table-4x", "table-full"]
    assert files["table-1x"].name == "k2.npz" and files["table-4x"].name == "k8.npz"
    size = baselines.storage("table", files["table-1x"])
    assert size == {"file": os.path.getsize(files["table-1x"]), "memory": fixed + 2 * per_k}
    assert baselines.storage("table", files["table-full"])["memory"] == \
        4 * (2 * 81 * 3 + 81 * 81 * 64 * 3)
    fit_pbr(load_dataset(table_data), PBROptions(steps=5), output=tmp_path / "pbr")
    size = baselines.storage("pbr", tmp_path / "pbr")
    assert size["memory"] == 4 * 64 * (3 + 3 + 1)         # albedo, normal, specular texels
    assert size["file"] == sum(os.path.getsize(p) for p in (tmp_path / "pbr").glob("*.exr")) \
        + os.path.getsize(tmp_path / "pbr" / "material.xml")
    with pytest.raises(ValueError, match="kind"):
        baselines.storage("jpeg", tmp_path)


def test_rows_of_a_tiny_run(table_data, tmp_path):
    full = btf_table.save(btf_table.full_table(table_data), tmp_path / "full.npz")
    fit_pbr(load_dataset(table_data), PBROptions(steps=50), output=tmp_path / "pbr")
    options = SimpleNamespace(tiles=2, render=32, downsample=4, spp=8)
    families = {"table-full": ("table", full), "pbr": ("pbr", tmp_path / "pbr")}
    rows = baselines.baseline_rows("bricks", table_data, families,
                                   {"default": ((30.0, 60.0), (40.0, 210.0))}, tmp_path,
                                   suite_options=options, log=lambda *a: None)
    assert [r["family"] for r in rows] == ["table-full", "pbr"]
    for r in rows:
        assert np.isfinite(r["rel_rmse"]) and 0.5 < r["ratio"] < 2, r
    # the table holds the data the reference is made of: closer than the PBR maps
    assert rows[0]["rel_rmse"] < rows[1]["rel_rmse"]
    summary = baselines.rmse_at_equal_bytes(rows)
    assert summary[0]["worst"] == rows[0]["rel_rmse"] and summary[0]["worst_setup"] == "default"


def test_the_suite_table_and_plot(tmp_path):
    from neubtf_mi.jobs import baselines as jobs_baselines
    rows = [{"material": "m", "kind": "glossy", "family": f, "setup": s, "file_bytes": b + 10,
             "memory_bytes": b, "rel_rmse": e * (2 if s == "mirror" else 1),
             "rel_rmse_pixel": 2 * e, "ratio": 1.0, "floor": 0.01,
             "render_over_diffuse": {"wavefront": 2.0 * b / 1000, "symbolic": 1.25}}
            for f, b, e in (("neural", 1000, 0.05), ("table-4x", 4000, 0.07), ("pbr", 500, 0.2))
            for s in ("default", "mirror")]
    text = jobs_baselines.markdown(rows)
    assert "| m | neural | 1,000 | 1,010 | **0.100** (mirror) | 0.075 | 2.0, 1.2 |" in text
    assert "| m | table-4x | 4,000 | 4,010 | **0.140** (mirror) | 0.105 | 8.0, 1.2 |" in text
    assert "| m | pbr | mirror | 0.4000 |" in text
    out = jobs_baselines.plot(rows, tmp_path / "p.png")
    assert out.stat().st_size > 1000


def test_a_suite_material_table_is_the_generators_ubo2003_table(tmp_path):
    """jobs/baselines.table_dataset: the suite material's maps and base on the 81 x 81
    UBO2003 pairs, one level, no held-out split (here ``bricks-diffuse`` at 8²: the same
    images as ``neubtf generate --preset bricks --distribution ubo2003 ...``)."""
    import dataclasses
    from neubtf_mi.jobs import baselines as jobs_baselines
    from neubtf_mi.jobs import fidelity
    material = {m.name: m for m in fidelity.MATERIALS}["bricks-diffuse"]
    options = dataclasses.replace(fidelity.SuiteOptions(), resolution=8)
    path = jobs_baselines.table_dataset(material, tmp_path, options, log=lambda *a: None)
    assert path == tmp_path / "data" / "bricks-diffuse-table81"
    cli = generate_preset("bricks", tmp_path / "cli", resolution=8, lods=1, progress=False,
                          per_texel=False, distribution="ubo2003", directions=6561,
                          test_fraction=0)
    ours, theirs = load_dataset(path), load_dataset(cli)
    assert np.array_equal(np.asarray(ours.rgb), np.asarray(theirs.rgb))
    assert np.array_equal(ours.wi, theirs.wi) and np.array_equal(ours.wo, theirs.wo)
    assert btf_table.full_table(path).rank_bound == 64


def test_bench_times_every_family_on_the_plane(table_data, tmp_path, capsys):
    """``neubtf bench --materials``: a weights file, a table file and a fit-pbr folder
    told apart by their contents, each timed beside diffuse; a file that is none of
    them is refused by name."""
    from neubtf_mi.cli import main
    from neubtf_mi.evaluate.render_bench import material_kind
    weights = ROOT / "scenes" / "materials" / "bumps.npz"
    table = btf_table.save(btf_table.factorise(btf_table.full_table(table_data), 2),
                           tmp_path / "k2.npz")
    fit_pbr(load_dataset(table_data), PBROptions(steps=5), output=tmp_path / "pbr")
    assert [material_kind(p) for p in (weights, table, tmp_path / "pbr",
                                       tmp_path / "pbr" / "material.xml")] == \
        ["neural", "table", "pbr", "pbr"]
    out = tmp_path / "bench.json"
    assert main(["bench", "--materials", str(weights), str(table), str(tmp_path / "pbr"),
                 "--res", "16", "--spp", "1", "--repeats", "1", "--modes", "symbolic",
                 "--json", str(out)]) == 0
    r = json.loads(out.read_text())["modes"]["symbolic"]
    assert r["diffuse_s"] > 0 and len(r["materials"]) == 3
    for m in r["materials"].values():
        assert m["seconds"] > 0 and m["over_diffuse"] == pytest.approx(
            m["seconds"] / r["diffuse_s"])
    assert f"| {table} |" in capsys.readouterr().out
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(ValueError, match="notes.txt: not a material"):
        material_kind(tmp_path / "notes.txt")


def test_the_suite_pbr_fit_is_reused_only_for_its_options(table_data, tmp_path, monkeypatch):
    """jobs/baselines.pbr_material: fitted once, reused while fit.json records the same
    options, fitted again under another BSDF (a conductor's: roughconductor)."""
    import dataclasses
    from neubtf_mi.jobs import baselines as jobs_baselines
    from neubtf_mi.jobs import fidelity
    monkeypatch.setattr(jobs_baselines, "PBR_STEPS", 5)
    bricks = {m.name: m for m in fidelity.MATERIALS}["bricks-diffuse"]
    log = []
    path = jobs_baselines.pbr_material(bricks, table_data, tmp_path, log=log.append)
    assert path == tmp_path / "pbr" / "bricks-diffuse" and log[0].startswith("fitting")
    assert jobs_baselines.pbr_material(bricks, table_data, tmp_path, log=log.append) == path
    assert len([line for line in log if line.startswith("fitting")]) == 1
    conductor = dataclasses.replace(bricks, bsdf="roughconductor")
    jobs_baselines.pbr_material(conductor, table_data, tmp_path, log=log.append)
    assert len([line for line in log if line.startswith("fitting")]) == 2
    assert json.loads((path / "fit.json").read_text())["bsdf"] == "roughconductor"
    assert (path / "roughness_alpha.exr").is_file()
