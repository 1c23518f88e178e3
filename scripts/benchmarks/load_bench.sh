#!/usr/bin/env bash
# Load: `extract` over 2,000 generated images and `match-pairs` over 50,000 pairs with the
# bundled S, sampling the process's resident memory every second, then `sfm` on 200
# generated views (docs/BENCHMARKS.md "Load"). Reports, per command: peak RSS after image
# (pair) 100 vs RSS at that point and at the end, throughput per 10 s progress window (min /
# median / max), total time. Not a CI test (~15-25 min on 2 cores).
#   bash scripts/benchmarks/load_bench.sh [WORK_DIR]      (default out/load; JSON in WORK_DIR/load.json)
#   ONLY=match bash scripts/benchmarks/load_bench.sh ...  (the two match-pairs runs on WORK_DIR/features.h5
#                                                          of an earlier run; extract / sfm entries kept)
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$(pwd)
D="$ROOT/${BUILD_DIR:-build}/src/dedode/dedode"
SHARED=${DEDODE_SHARED_DIR:-$ROOT/../shared}
W=${1:-out/load}
mkdir -p "$W"
W=$(cd "$W" && pwd)
IMAGES=${IMAGES:-2000}
PAIRS_WINDOW=${PAIRS_WINDOW:-25}  # sequential pairs: 2000 x 25 = 50,000 (minus the tail)

# Runs "$@" with its stderr in $1.log, sampling VmRSS (MiB) every second into $1.rss.
sampled() {
  local name=$1
  shift
  "$@" > "$W/$name.out" 2> "$W/$name.log" &
  local pid=$!
  : > "$W/$name.rss"
  local t0=$SECONDS
  while kill -0 "$pid" 2>/dev/null; do
    rss=$(awk '/VmRSS/ {print $2 / 1024}' "/proc/$pid/status" 2>/dev/null || true)
    [ -n "$rss" ] && echo "$((SECONDS - t0)) $rss" >> "$W/$name.rss"
    sleep 1
  done
  wait "$pid"
}

if [ ! -d "$W/data/Undistorted_SfM" ]; then
  echo "load: generating $IMAGES images (synth, 320x240)"
  "$D" synth --out "$W/data" --textures "$SHARED/datasets/photos/train" --num-scenes $((IMAGES / 8)) --num-images 8 \
    --size 320x240 --supersample 1 --seed 11 > "$W/synth.log"
fi
ONLY=${ONLY:-all}
rm -rf "$W"/matches*.h5*
t_extract=0
if [ "$ONLY" != match ]; then
rm -rf "$W"/features.h5*
start=$SECONDS
sampled extract "$D" extract "$W/data/Undistorted_SfM" -o "$W/features.h5" --detector S --descriptor S --size 320x240 -n 1000
t_extract=$((SECONDS - start))
fi
start=$SECONDS
sampled match "$D" match-pairs --features "$W/features.h5" --pairs sequential --window "$PAIRS_WINDOW" \
  -o "$W/matches.h5" --matcher dual-softmax
t_match=$((SECONDS - start))
# The same with a small description cache: the default (--cache-mb 1024) fills up to 1 GiB by
# design as new images come in; with 64 MiB it is full after ~120 images.
sampled match_small_cache "$D" match-pairs --features "$W/features.h5" --pairs sequential --window "$PAIRS_WINDOW" \
  -o "$W/matches_small_cache.h5" --matcher dual-softmax --cache-mb 64
t_sfm=0
if [ "$ONLY" != match ]; then
if [ ! -d "$W/sfm_data/Undistorted_SfM" ]; then
  "$D" synth --out "$W/sfm_data" --textures "$SHARED/datasets/photos/train" --num-scenes 1 --num-images 200 \
    --size 480x360 --seed 5 > "$W/synth_sfm.log"
fi
sfm_images=$(ls -d "$W"/sfm_data/Undistorted_SfM/*/images)
rm -rf "$W/sfm"
start=$SECONDS
sampled sfm "$D" sfm "$sfm_images" --out "$W/sfm" --detector S --descriptor S --matcher dual-softmax \
  --pairs sequential --window 8 -n 3000
t_sfm=$((SECONDS - start))
fi

/usr/bin/python3 - "$W" "$t_extract" "$t_match" "$t_sfm" <<'PY'
import json, re, statistics, sys
w, te, tm, ts = sys.argv[1], *map(int, sys.argv[2:5])
out = {"seconds": {"extract": te, "match_pairs": tm, "sfm": ts}}
for name in ("extract", "match", "match_small_cache"):
    rss = [tuple(map(float, l.split())) for l in open(f"{w}/{name}.rss") if l.strip()]
    prog = [(int(m.group(1)), int(m.group(2)), m.group(3)) for m in
            re.finditer(r"\[\s*(\d+)/(\d+)\].*?elapsed (\d+:\d+(?::\d+)?)", open(f"{w}/{name}.log").read())]
    def secs(t):
        p = [int(x) for x in t.split(":")]
        return sum(v * 60 ** i for i, v in enumerate(reversed(p)))
    prog = [(d, n, secs(t)) for d, n, t in prog]
    t100 = next((t for d, n, t in prog if d >= 100), None)
    at100 = [r for t, r in rss if t100 is not None and t >= t100]
    rates = [(d1 - d0) / (t1 - t0) for (d0, _, t0), (d1, _, t1) in zip(prog, prog[1:]) if t1 > t0]
    out[name] = {
        "items": prog[-1][1] if prog else None,
        "rss_at_100_mib": at100[0] if at100 else None,
        "peak_rss_after_100_mib": max(at100) if at100 else None,
        "rss_end_mib": rss[-1][1] if rss else None,
        "peak_minus_at_100_mib": (max(at100) - at100[0]) if at100 else None,
        "rate_per_s_min_median_max": [min(rates), statistics.median(rates), max(rates)] if rates else None,
        "progress_lines": len(prog),
    }
sfm_log = open(f"{w}/sfm.out").read() + open(f"{w}/sfm.log").read()
m = re.search(r"registered (\d+) / (\d+) images", sfm_log)
out["sfm"] = {"registered": m.group(0) if m else None, "peak_rss_mib": max(float(l.split()[1]) for l in open(f"{w}/sfm.rss") if l.strip())}
json.dump(out, open(f"{w}/load.json", "w"), indent=1)
print(json.dumps(out, indent=1))
PY
