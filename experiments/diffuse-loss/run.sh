#!/bin/sh
# One training of the diffuse check: run.sh NAME CONFIG STEPS [--set ...]
# data: $OUT/$DATA (default out/diffuse-loss/bricks); weights $OUT/w/NAME.npz, record NAME.json
set -e
name=$1 config=$2 steps=$3; shift 3
out=${OUT:-out/diffuse-loss}
mkdir -p "$out/w"
python3 -m neubtf_mi.cli --threads 1 train "$out/${DATA:-bricks}" -o "$out/w/$name.npz" \
    --config "$config" --steps "$steps" --no-progress --json "$@" > "$out/w/$name.json"
python3 -c "import json,sys; r=json.load(open(sys.argv[1])); print(sys.argv[2], r['psnr_linear'], r['seconds'])" \
    "$out/w/$name.json" "$name"
