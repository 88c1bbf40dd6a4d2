#!/usr/bin/env bash
# Side-by-side: occsim's POC and the peer script (scikit-image, OpenCV) on the same frames.
#   benches/peer.sh [VENV_DIR]
# Creates a venv (numpy scipy scikit-image opencv-python-headless from PyPI), dumps the peer's
# 64x64 LED-array, 32x32 blob and 512x1024 array frames with poc_peer.py --dump, scores the peers
# on them (--eval-npy, one thread) and occsim (cargo bench --bench poc -- --peer DIR, one
# thread), and prints each figure with the ratio occsim / peer.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
peer="${PEER_SCRIPT:-$here/../shared/bench/poc_peer.py}"
target="${CARGO_TARGET_DIR:-$here/target}"
venv="${1:-$target/venv-peer}"
work="$target/peer-frames"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q numpy scipy scikit-image opencv-python-headless
fi
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
cargo bench --bench poc --no-run -q 2>/dev/null || cargo bench --bench poc --no-run
bench="$(ls -t "$target"/release/deps/poc-* | grep -v '\.d$' | head -1)"
for case in "array 64x64 1001" "blob 32x32 1001" "array 512x1024 101"; do
  set -- $case
  dir="$work/$1-$2"
  [ -f "$dir/frames.npy" ] || "$venv/bin/python" "$peer" --dump "$dir" --scene "$1" --size "$2" --frames "$3" >/dev/null
  "$venv/bin/python" "$peer" --eval-npy "$dir/frames.npy" --truth "$dir/truth.csv" --json > "$dir/peers.json"
  taskset -c 0 "$bench" --peer "$dir" > "$dir/occsim.txt"
  "$venv/bin/python" - "$dir" "$1 $2" <<'PY'
import json, re, sys
d, label = sys.argv[1], sys.argv[2]
peers = json.load(open(f"{d}/peers.json"))["results"]
ours = {}
for line in open(f"{d}/occsim.txt"):
    m = re.search(r"(continuous|paper_grid)\s+rmse ([\d.]+) px\s+max ([\d.]+) px\s+(\d+) pairs/s", line)
    if m:
        ours[m.group(1)] = (float(m.group(2)), float(m.group(3)), float(m.group(4)))
o = ours["continuous"]
print(f"\n### {label} (peer frames, {peers[0]['pairs']} pairs, one thread)\n")
print("| method | RMSE px | max px | pairs/s | occsim RMSE / it | occsim pairs/s / it |")
print("|---|---|---|---|---|---|")
for name, (r, m, p) in ours.items():
    print(f"| occsim {name} | {r:.4f} | {m:.3f} | {p:,.0f} | | |")
for p in peers:
    print(f"| {p['method']} | {p['rmse_px']:.4f} | {p['max_abs_px']:.3f} | {p['pairs_per_s']:,.0f} | "
          f"{o[0] / p['rmse_px']:.2f} | {o[2] / p['pairs_per_s']:.1f} |")
PY
done
