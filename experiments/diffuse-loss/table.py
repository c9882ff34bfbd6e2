"""The README's tables from the runs' records: ``python3 experiments/diffuse-loss/table.py
[OUT]`` (default out/diffuse-loss): held-out PSNR (linear, peak 1) of ``neubtf train``'s
record and through the BSDF (``bsdf-DATA.json`` of bsdf_psnr.py), mse against poster."""
import json
import sys
from pathlib import Path

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/diffuse-loss")


def rec(name):
    p = out / "w" / f"{name}.json"
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):     # not run, or still running
        return None


bsdf = {}
for p in out.glob("bsdf-*.json"):
    d = json.loads(p.read_text())
    bsdf[p.stem[5:]] = d
    for w, r in d["weights"].items():
        bsdf[Path(w).stem] = r["psnr_bsdf"]

print("| data | steps | config | seed | mse (default) | poster | mse − poster | through the BSDF: mse / poster |")
print("|---|---|---|---|---|---|---|---|")
for data, prefix in (("bricks", ""), ("photo", "photo-"), ("rocks", "rocks-")):
    for steps in ("2k", "5k"):
        for c in (1, 2, 3):
            for seed in ("", "-seed1", "-seed2"):
                m, p = rec(f"{prefix}c{c}-mse-{steps}{seed}"), rec(f"{prefix}c{c}-poster-{steps}{seed}")
                if not (m and p):
                    continue
                bm = bsdf.get(f"{prefix}c{c}-mse-{steps}{seed}")
                bp = bsdf.get(f"{prefix}c{c}-poster-{steps}{seed}")
                b = f"{bm:.2f} / {bp:.2f}" if bm and bp else "–"
                print(f"| {data} | {m['training']['steps']} | {c} | {m['training']['seed']} "
                      f"| {m['psnr_linear']:.2f} | {p['psnr_linear']:.2f} "
                      f"| {m['psnr_linear'] - p['psnr_linear']:+.2f} | {b} |")
print()
for data in ("bricks", "photo", "rocks"):
    if data in bsdf:
        print(f"Lambertian ({data}): {bsdf[data]['lambertian']['psnr_bsdf']:.2f} dB")
old = rec("old-c2-2k")
if old:
    print(f"old code (3c3c615^) c2 2k at its defaults: {old['psnr_linear']:.3f} "
          f"({old['training']['loss']}); today's poster: {rec('c2-poster-2k')['psnr_linear']:.3f}")
print()
print("| data | steps | seed | Sin (2 − 1), mse | Sin (2 − 1), poster |")
print("|---|---|---|---|---|")
for data, prefix in (("bricks", ""), ("photo", "photo-"), ("rocks", "rocks-")):
    for steps in ("2k", "5k"):
        for seed in ("", "-seed1", "-seed2"):
            r = {(c, loss): rec(f"{prefix}c{c}-{loss}-{steps}{seed}") for c in (1, 2)
                 for loss in ("mse", "poster")}
            if not all(r.values()):
                continue
            g = {loss: r[2, loss]["psnr_linear"] - r[1, loss]["psnr_linear"]
                 for loss in ("mse", "poster")}
            print(f"| {data} | {r[1, 'mse']['training']['steps']} "
                  f"| {r[1, 'mse']['training']['seed']} | {g['mse']:+.2f} | {g['poster']:+.2f} |")
print()
print("| data | steps | config | seeds | mse mean | poster mean | mse − poster |")
print("|---|---|---|---|---|---|---|")
for steps in ("2k", "5k"):
    for c in (1, 2, 3):
        pairs = [(rec(f"c{c}-mse-{steps}{s}"), rec(f"c{c}-poster-{steps}{s}"))
                 for s in ("", "-seed1", "-seed2")]
        pairs = [(m, p) for m, p in pairs if m and p]
        if len(pairs) < 2:
            continue
        m = sum(a["psnr_linear"] for a, _ in pairs) / len(pairs)
        p = sum(b["psnr_linear"] for _, b in pairs) / len(pairs)
        print(f"| bricks | {pairs[0][0]['training']['steps']} | {c} | {len(pairs)} "
              f"| {m:.2f} | {p:.2f} | {m - p:+.2f} |")
