#!/usr/bin/env bash
# Benchmarks of `ipet sync` (issue 5). Usage: bash scripts/bench_sync.sh [OUT_DIR] [TRIALS]
#  1. sync of 12 one-minute 1080p recordings: wall time of `ipet sync` vs the ffprobe calls
#     alone (sequential and parallel), and a check of the recovered trims;
#  2. ego alignment error on synthetic claps at SNR 20 / 10 / 0 dB, and on the GoPro files'
#     own AAC tracks cut at known 48 kHz sample offsets with added noise
#     (crates/capture-sync/examples/bench_align.rs);
#  3. `ipet sync --audio-align` on a real track cut with ffmpeg at a known sample offset;
#  4. a PNG of the alignment errors (scripts/bench_sync_plot.py, matplotlib in .venv).
set -euo pipefail
cd "$(dirname "$0")/.."
TARGET=${CARGO_TARGET_DIR:-target}
IPET=${IPET:-$TARGET/release/ipet}
OUT=${1:-$TARGET/bench-sync}
TRIALS=${2:-40}
W=$OUT/work
mkdir -p "$W/cams"
[ -x "$IPET" ] || { echo "error: $IPET not built; run: cargo build --release -p ipet" >&2; exit 1; }
now() { date +%s.%N; }
median() { sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }

echo "== 1. 12 one-minute 1080p recordings (29.97 fps, H.264 + AAC, tmcd) =="
if [ ! -f "$W/base.mp4" ]; then
  nice ffmpeg -nostdin -v error -y -f lavfi -i testsrc2=size=1920x1080:rate=30000/1001 \
    -f lavfi -i sine=frequency=440:sample_rate=48000 -t 60 \
    -c:v libx264 -preset ultrafast -crf 40 -g 30 -c:a aac -b:a 64k -shortest "$W/base.mp4"
fi
for i in $(seq 1 12); do
  n=$(printf %02d "$i"); ff=$(printf %02d $((2 * (i - 1))))
  [ -f "$W/cams/cam$n.mp4" ] || ffmpeg -nostdin -v error -y -i "$W/base.mp4" -map 0 -c copy \
    -timecode "10:00:00:$ff" "$W/cams/cam$n.mp4"
done
ls -l "$W/cams" | awk 'NR>1 {s+=$5} END {printf "12 files, %.1f MB\n", s/1e6}'
t_ipet=(); t_seq=(); t_par=()
for rep in 1 2 3 4 5; do
  a=$(now); "$IPET" -q sync "$W/cams" --no-ego -o "$W/sync.toml"; b=$(now)
  t_ipet+=("$(echo "$b - $a" | bc -l)")
  a=$(now); for f in "$W"/cams/*.mp4; do ffprobe -v error -print_format json -show_streams -show_format "$f" >/dev/null; done; b=$(now)
  t_seq+=("$(echo "$b - $a" | bc -l)")
  a=$(now); ls "$W"/cams/*.mp4 | xargs -P "$(nproc)" -n 1 ffprobe -v error -print_format json -show_streams -show_format >/dev/null; b=$(now)
  t_par+=("$(echo "$b - $a" | bc -l)")
done
mi=$(printf '%s\n' "${t_ipet[@]}" | median); ms=$(printf '%s\n' "${t_seq[@]}" | median); mp=$(printf '%s\n' "${t_par[@]}" | median)
printf "ipet sync (12 files)            median of 5: %.3f s\n" "$mi"
printf "ffprobe only, sequential        median of 5: %.3f s   ratio ipet/ffprobe = %.2f\n" "$ms" "$(echo "$mi / $ms" | bc -l)"
printf "ffprobe only, %d in parallel     median of 5: %.3f s   ratio ipet/ffprobe = %.2f\n" "$(nproc)" "$mp" "$(echo "$mi / $mp" | bc -l)"
# cam k starts 2(k-1) frames after cam01: the latest is cam12, cam k drops 22 - 2(k-1) frames.
python3 - "$W/sync.toml" <<'PY'
import sys, tomllib
m = tomllib.load(open(sys.argv[1], "rb"))
bad = [c["name"] for i, c in enumerate(m["camera"]) if c["trim_in"] != 22 - 2 * i or c["fps"] != "30000/1001"]
print("trims exact for all 12 cameras" if not bad else f"WRONG trims: {bad}")
print(f"overlap {m['overlap']['start_timecode']}, {m['overlap']['frames']} frames")
PY

echo; echo "== 2. alignment error (ms), $TRIALS trials per row =="
BENCH_ALIGN=${BENCH_ALIGN:-$TARGET/release/examples/bench_align}
if [ -z "${SKIP_BUILD:-}" ]; then nice cargo build -q --release -p capture-sync --example bench_align; fi
"$BENCH_ALIGN" tests/fixtures/gopro/karma.mp4 tests/fixtures/gopro/max-heromode.mp4 "$TRIALS" | tee "$OUT/align.tsv" | column -t

echo; echo "== 3. ipet sync --audio-align on a real track cut at 12345 samples (48 kHz) =="
ffmpeg -nostdin -v error -y -i tests/fixtures/gopro/karma.mp4 -vn -af "atrim=start_sample=12345,asetpts=PTS-STARTPTS" \
  -ac 1 "$W/karma_cut.wav"
"$IPET" sync --audio-align tests/fixtures/gopro/karma.mp4 "$W/karma_cut.wav" --max-lag 2
echo "truth: -12345/48000 = -0.257188 s"

echo; echo "== 4. figure =="
PY=${PY:-.venv/bin/python}
[ -x "$PY" ] || PY=python3
if ! "$PY" -c "import matplotlib" 2>/dev/null; then
  "$PY" -m pip install -q matplotlib 2>/dev/null || echo "matplotlib not available; no PNG"
fi
"$PY" scripts/bench_sync_plot.py "$OUT/align.tsv" "$OUT/sync_alignment_error.png" || true
echo "outputs: $OUT/align.tsv $OUT/sync_alignment_error.png $W/sync.toml"
