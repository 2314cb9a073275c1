#!/usr/bin/env bash
# ipet triangulate vs aniposelib on the same synthetic sessions (12 cameras, dog, default
# noise): MPJPE (mean/median/p95 mm) and throughput (frames/s) side by side with ratios, the
# robust stage's branches (how many points the all-view DLT, the trimmed refit and the pair
# search decide, and the MPJPE with and without the trimmed refit: the numbers behind
# crates/triangulate/src/robust.rs), plus scaling with cameras (4..24) and frames. Installs
# aniposelib into target/bench-venv.
# Usage: scripts/bench_triangulate.sh [seconds-per-session]
set -euo pipefail
cd "$(dirname "$0")/.."
SECS=${1:-20}
cargo build --release -q --bin ipet
cargo build --release -q -p triangulate --example robust_paths
IPET=$PWD/target/release/ipet
VENV=target/bench-venv
if ! "$VENV/bin/python" -c "import aniposelib" 2>/dev/null; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q aniposelib==0.8.0
fi
DATA=target/bench-data
rm -rf "$DATA"
$IPET -q synth --out "$DATA/main" --sessions 1 --seconds "$SECS" --seed 21
echo "== ipet vs aniposelib (dog, 12 cameras, ${SECS} s x 60 fps per session, 2 cores) =="
for s in "$DATA"/main/sessions/s000*; do
  "$VENV/bin/python" scripts/bench_triangulate.py "$s" --ipet "$IPET" --ransac-points 100 > "$s/bench.jsonl"
done
"$VENV/bin/python" - "$DATA"/main/sessions/s000*/bench.jsonl <<'PY'
import json, sys
rows = {}
for f in sys.argv[1:]:
    for line in open(f):
        o = json.loads(line)
        rows.setdefault(o["method"], []).append(o)
def avg(m, k):
    v = [r[k] for r in rows[m] if k in r]
    return sum(v) / len(v) if v else float("nan")
print(f"{'method':34} {'mean mm':>9} {'median':>8} {'p95':>8} {'cover':>6} {'frames/s':>11}")
for m in rows:
    print(f"{m:34} {avg(m,'mean_mm'):9.2f} {avg(m,'median_mm'):8.2f} {avg(m,'p95_mm'):8.2f} {avg(m,'coverage'):6.3f} {avg(m,'fps'):11.1f}")
full, optim = "ipet robust,rts,refine", "aniposelib triangulate_optim"
sub = [r["optim_subset"]["mean_mm"] for r in rows[full]]
print()
print(f"full ipet pipeline vs aniposelib triangulate_optim (same first frames): MPJPE {sum(sub)/len(sub):.2f} vs {avg(optim,'mean_mm'):.2f} mm"
      f" -> ratio {sum(sub)/len(sub)/avg(optim,'mean_mm'):.3f} (target <= 0.5); speed ratio {avg(full,'fps')/avg(optim,'fps'):.0f}x (stage time)")
print(f"  whole process, cold (ipet started, reads, all stages, writes): {avg(full,'process_fps_cold'):.0f} frames/s"
      f" (warm {avg(full,'process_fps_warm'):.0f}) vs {avg(optim,'fps'):.1f} -> {avg(full,'process_fps_cold')/avg(optim,'fps'):.0f}x (target >= 1000x)")
rob, ran = "ipet robust (same points)", "aniposelib triangulate_ransac"
pps_ipet = avg("ipet robust", "fps") * 20
print(f"robust vs triangulate_ransac (same points): MPJPE {avg(rob,'mean_mm'):.2f} vs {avg(ran,'mean_mm'):.2f} mm; "
      f"speed {pps_ipet:.0f} vs {avg(ran,'points_per_s'):.1f} points/s -> {pps_ipet/avg(ran,'points_per_s'):.0f}x (target >= 10000x)")
PY
echo
echo "== robust stage branches (dog, 12 cameras, first session) =="
target/release/examples/robust_paths "$(ls -d "$DATA"/main/sessions/s000* | head -1)"
echo
echo "== scaling with cameras (ipet robust,rts,refine; 1 session x ${SECS} s) =="
printf '%8s %12s %10s\n' cameras frames/s "mean mm"
for n in 4 8 12 16 24; do
  $IPET -q synth --out "$DATA/cams$n" --sessions 1 --seconds "$SECS" --seed 22 --cameras "$n"
  s="$DATA/cams$n/sessions/s0001"
  $IPET -q --threads 2 triangulate "$s"
  python3 - "$s/triangulated/dog_report.toml" "$n" <<'PY'
import sys, tomllib
r = tomllib.load(open(sys.argv[1], "rb"))
secs = sum(s["seconds"] for s in r["stage"])
print(f"{sys.argv[2]:>8} {r['frames']/secs:12.0f} {r['stage'][-1].get('mpjpe_mean_mm', float('nan')):10.2f}")
PY
done
echo
echo "== scaling with frames (12 cameras) =="
printf '%8s %12s\n' seconds frames/s
for t in 10 30 60; do
  $IPET -q synth --out "$DATA/len$t" --sessions 1 --seconds "$t" --seed 23
  s="$DATA/len$t/sessions/s0001"
  $IPET -q --threads 2 triangulate "$s"
  python3 - "$s/triangulated/dog_report.toml" "$t" <<'PY'
import sys, tomllib
r = tomllib.load(open(sys.argv[1], "rb"))
secs = sum(s["seconds"] for s in r["stage"])
print(f"{sys.argv[2]:>8} {r['frames']/secs:12.0f}")
PY
done
