"""``neubtf factorise DATA -k K -o OUT.npz``: a full-table dataset -> a table file.

The truncated factorisation (DFMF: YUV decorrelation, ``K`` SVD components per
channel) that the ``btftable`` BSDF renders, or with ``-k full`` the table itself
(:mod:`neubtf_mi.data.btf_table`). Prints the energy kept and the bytes.
"""

from __future__ import annotations

import argparse
import json


def _components(text: str):
    if text == "full":
        return text
    try:
        k = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of components >= 1 or 'full', "
                                         f"got {text!r}") from None
    if k < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {k}")
    return k


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("data", metavar="DATA",
                   help="a full-table dataset: one level, one (light, view) pair per image, "
                        "every pair of its light and view sets once (e.g. neubtf generate "
                        "--distribution ubo2003 --directions 6561 --test-fraction 0 --lods 1)")
    p.add_argument("-k", "--components", type=_components, required=True, metavar="K",
                   help="components per colour channel (1 up to the table's rank, "
                        "min(pairs, texels)), or 'full': the table unfactorised")
    p.add_argument("-o", "--output", required=True, metavar="OUT.npz", help="table file to write")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args) -> int:
    import os
    from pathlib import Path
    from ..data import btf_table

    out = Path(args.output)
    if out.suffix != ".npz":
        raise ValueError(f"--output {out}: table files end in .npz")
    if out.exists() and not args.overwrite:
        raise FileExistsError(f"--output {out}: already exists; pass --overwrite to replace it")
    table = btf_table.full_table(args.data)
    full_bytes = table.memory_bytes()
    if args.components != "full":
        table = btf_table.factorise(table, args.components)
    btf_table.save(table, out)
    summary = {"output": str(out), "kind": table.kind, "k": table.k,
               "lights": len(table.lights), "views": len(table.views),
               "resolution": list(table.resolution), "rank_bound": table.rank_bound,
               "energy": table.energy, "file_bytes": os.path.getsize(out),
               "memory_bytes": table.memory_bytes(), "full_table_memory_bytes": full_bytes}
    if args.json:
        print(json.dumps(summary, indent=1))
        return 0
    h, w = table.resolution
    print(f"{args.data}: {len(table.lights)} lights x {len(table.views)} views, {h} x {w} "
          f"texels (rank at most {table.rank_bound})")
    if table.kind == "full":
        print(f"{out}: the full table")
    else:
        e = table.energy
        print(f"{out}: {table.k} components per channel; energy kept {100 * e['all']:.4f} % "
              f"(Y {100 * e['Y']:.4f}, U {100 * e['U']:.4f}, V {100 * e['V']:.4f} %)")
    print(f"  {summary['file_bytes']:,} bytes on disk, {summary['memory_bytes']:,} in memory "
          f"(the full table: {full_bytes:,})")
    return 0
