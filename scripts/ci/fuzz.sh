#!/usr/bin/env bash
# Builds the libFuzzer targets (src/dedode/fuzz) with clang-14 + ASan + UBSan and runs each
# for SECONDS (default 30), seeded from the real fixtures in ../shared. Prints, per target:
# executions, executions/s, corpus size, crashes/leaks/timeouts; exits non-zero on any.
#   bash scripts/ci/fuzz.sh [SECONDS] [TARGET...]      TARGET in pickle checkpoint npy scene image interop model_files
# Corpora persist in build-fuzz/corpus/<target>; crash inputs go to build-fuzz/artifacts/<target>.
set -euo pipefail
cd "$(dirname "$0")/../.."
source scripts/ccache_env.sh
SECONDS_PER_TARGET=${1:-30}
shift || true
TARGETS=("$@")
[ ${#TARGETS[@]} -gt 0 ] || TARGETS=(pickle checkpoint npy scene image interop model_files)
SHARED=${DEDODE_SHARED_DIR:-$(cd .. && pwd)/shared}
B=${FUZZ_BUILD_DIR:-build-fuzz}
bash scripts/install_deps.sh >/dev/null
if [ ! -f "$B/CMakeCache.txt" ]; then
  CC=clang-14 CXX=clang++-14 cmake -S . -B "$B" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DDEDODE_BUILD_FUZZERS=ON -DDEDODE_BUILD_TESTS=OFF -DDEDODE_USE_PCH=OFF \
    -DCMAKE_CXX_COMPILER_LAUNCHER=ccache \
    -DCMAKE_CXX_FLAGS="-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer" >/dev/null
fi
cmake --build "$B" -j "$(nproc)" --target $(printf 'fuzz_%s ' "${TARGETS[@]}")

# Seeds from the fixtures (small files only; libFuzzer mutates them).
SEEDS="$B/seeds"
if [ ! -d "$SEEDS" ]; then
  mkdir -p "$SEEDS"/{pickle,checkpoint,npy,scene,image,interop}
  REF="$SHARED/fixtures/reference"
  /usr/bin/python3 - "$REF" "$SHARED" "$SEEDS" <<'PY'
import glob, io, os, sys, zipfile
ref, shared, seeds = sys.argv[1:4]
# Pickles: data.pkl of every fixture checkpoint, and the LoFTR scene infos.
for p in glob.glob(os.path.join(ref, "*.pth")):
    with zipfile.ZipFile(p) as z:
        for n in z.namelist():
            if n.endswith("data.pkl"):
                open(os.path.join(seeds, "pickle", os.path.basename(p) + ".pkl"), "wb").write(z.read(n))
for p in glob.glob(os.path.join(shared, "fixtures/megadepth1500_scene_info/*.npz"))[:2]:
    data = open(p, "rb").read()
    open(os.path.join(seeds, "pickle", os.path.basename(p)), "wb").write(data)
    open(os.path.join(seeds, "scene", os.path.basename(p)), "wb").write(b"\x01" + data)
# Small checkpoints written by torch.save, plus the tiny DINOv2 fixture.
try:
    import torch
    for i, sd in enumerate([{"w": torch.zeros(3)}, {"a.weight": torch.arange(6.).view(2, 3), "a.b": torch.ones(2, dtype=torch.int64)},
                            {"model": {"x": torch.ones(1, dtype=torch.float16)}}]):
        torch.save(sd, os.path.join(seeds, "checkpoint", f"small{i}.pth"))
    torch.save(torch.eye(8), os.path.join(seeds, "checkpoint", "steerer8.pth"))
    torch.save(torch.eye(8), "/tmp/dedode_fuzz_steerer8.pth")
    open(os.path.join(seeds, "interop", "steerer.pth"), "wb").write(b"\x03" + open("/tmp/dedode_fuzz_steerer8.pth", "rb").read())
    os.remove("/tmp/dedode_fuzz_steerer8.pth")
except Exception as e:
    print("no python3-torch for checkpoint seeds:", e)
os.system(f"cp '{ref}/dinov2_tiny_random.pth' '{seeds}/checkpoint/'")
os.system(f"cp src/dedode/io/testdata/legacy/*_legacy.pth '{seeds}/checkpoint/'")  # the legacy (pre-1.6) format
# .npy files below 100 kB.
for p in glob.glob(os.path.join(ref, "*.npy")):
    if os.path.getsize(p) < 100_000:
        os.system(f"cp '{p}' '{seeds}/npy/'")
PY
fi
# Image and scene seeds made by our own binaries (small PNG/JPEG/BMP/WebP/TIFF/Sun raster/PAM/JPEG 2000,
# pairs file, COLMAP model), and the hostile images the fuzzer found before.
if [ ! -f "$SEEDS/.made" ]; then
  cmake --build build --target dedode_cli -j "$(nproc)" >/dev/null 2>&1 || true
  if [ -x build/src/dedode/dedode ]; then
    T=$(mktemp -d)
    build/src/dedode/dedode synth --out "$T" --textures "$SHARED/datasets/photos/train" --num-scenes 1 --num-images 3 \
      --size 64x48 --supersample 1 --seed 1 >/dev/null
    img=$(ls "$T"/Undistorted_SfM/*/images/*.jpg | head -1)
    cp "$img" "$SEEDS/image/synth.jpg"
    # Small hloc files for the interop target: features.h5, matches.h5, a pairs file.
    build/src/dedode/dedode extract "$(dirname "$img")" -o "$T/f.h5" --detector S --descriptor S --size 64x48 -n 40 \
      --as-half >/dev/null 2>&1
    build/src/dedode/dedode match-pairs --features "$T/f.h5" --pairs exhaustive -o "$T/m.h5" --matcher dual-softmax \
      --pairs-out "$T/pairs.txt" >/dev/null 2>&1
    for x in "0 pairs.txt" "1 f.h5" "2 m.h5"; do
      set -- $x
      [ -f "$T/$2" ] && { printf "\\x0$1"; cat "$T/$2"; } > "$SEEDS/interop/seed_$2"
    done
    /usr/bin/python3 - "$T" "$SEEDS" <<'PY'
import glob, os, struct, sys
t, seeds = sys.argv[1:3]
pairs = open(os.path.join(t, "pairs_calibrated.txt"), "rb").read()
open(os.path.join(seeds, "scene", "pairs.txt"), "wb").write(b"\x00" + pairs)
det = glob.glob(os.path.join(t, "prep_scene_info/detections/*.npy"))[0]
open(os.path.join(seeds, "scene", "detections.npy"), "wb").write(b"\x02" + open(det, "rb").read())
info = glob.glob(os.path.join(t, "prep_scene_info/*.npy"))[0]
open(os.path.join(seeds, "scene", "info.npy"), "wb").write(b"\x03" + open(info, "rb").read())
m = glob.glob(os.path.join(t, "Undistorted_SfM/*/sparse-txt"))[0]
c, i, p = (open(os.path.join(m, f), "rb").read() for f in ("cameras.txt", "images.txt", "points3D.txt"))
c, i = c[:65535], i[:65535]
open(os.path.join(seeds, "scene", "colmap_text"), "wb").write(b"\x04" + struct.pack("<HH", len(c), len(i)) + c + i + p[:20000])
# The JPEG with an EXIF block (IFD0 -> Exif IFD: FocalLengthIn35mmFilm, FocalLength) for the
# EXIF reader in the image target.
jpg = open(os.path.join(seeds, "image", "synth.jpg"), "rb").read()
exif = struct.pack("<2sHI", b"II", 42, 8) + struct.pack("<HHHII I", 1, 0x8769, 4, 1, 26, 0)
exif += struct.pack("<H", 2) + struct.pack("<HHII", 0xA405, 3, 1, 28) + struct.pack("<HHII", 0x920A, 5, 1, 56) + struct.pack("<I", 0)
exif += struct.pack("<II", 45, 10)
seg = b"Exif\x00\x00" + exif
open(os.path.join(seeds, "image", "exif.jpg"), "wb").write(jpg[:2] + b"\xff\xe1" + struct.pack(">H", len(seg) + 2) + seg + jpg[2:])
PY
    for ext in png bmp webp pgm tif ras pam jp2; do
      /usr/bin/python3 -c "import cv2" 2>/dev/null && /usr/bin/python3 -c "import cv2; im=cv2.imread('$img'); im=im if '$ext' == 'jp2' else im[:24,:32]; cv2.imwrite('$SEEDS/image/synth.$ext', cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) if '$ext' == 'pgm' else im)" || true
    done
    rm -rf "$T"
  fi
  cp "$SHARED"/fixtures/homography/*.png "$SEEDS/image/" 2>/dev/null || true
  cp src/dedode/io/testdata/hostile/*.webp "$SEEDS/image/"
  find "$SEEDS/image" -size +200k -delete
  touch "$SEEDS/.made"
fi
# Training configs and LightGlue weights (fuzz_model_files), and the merge mode of
# fuzz_interop (byte 4 + a features.h5).
if [ ! -f "$SEEDS/.made_model_files" ]; then
  mkdir -p "$SEEDS/model_files"
  for c in configs/train_detector_tiny_synthetic.json configs/train_descriptor_tiny_homography.json; do
    { printf '\x00'; cat "$c"; } > "$SEEDS/model_files/$(basename "$c")"
  done
  [ -f "$SEEDS/interop/seed_f.h5" ] && { printf '\x04'; tail -c +2 "$SEEDS/interop/seed_f.h5"; } > "$SEEDS/interop/seed_merge.h5"
  # A small depth map as MegaDepth stores them (dataset "depth", float32).
  /usr/bin/python3 -c "
import io, sys, h5py, numpy as np
b = io.BytesIO()
with h5py.File(b, 'w') as f: f['depth'] = np.linspace(0, 5, 24 * 32, dtype=np.float32).reshape(24, 32)
open(sys.argv[1], 'wb').write(b'\x02' + b.getvalue())" "$SEEDS/model_files/depth.h5" || echo "no python3-h5py for the depth seed"
  # A one-layer, width-32 LightGlue cut from the parity fixture (92 kB: under -max_len).
  /usr/bin/python3 - "$SEEDS/model_files/lightglue.pth" <<'PY' || echo "no python3-torch for the LightGlue seed"
import io, re, sys, torch
sd = torch.load("src/dedode/models/testdata/lightglue/small_lightglue.pth")
keep = {k: v for k, v in sd.items()
        if not re.match(r"(self_attn|cross_attn|log_assignment|token_confidence)\.\d", k)
        or re.match(r"(self_attn|cross_attn|log_assignment)\.0\.", k)}
shrink = lambda t: t[tuple(slice(0, s // 2) if s >= 4 and s % 2 == 0 else slice(None) for s in t.shape)].clone()
small = {k: shrink(v) for k, v in keep.items()}
small["confidence_thresholds"] = sd["confidence_thresholds"][:1].clone()
buf = io.BytesIO()
torch.save(small, buf)
open(sys.argv[1], "wb").write(b"\x01" + buf.getvalue())
PY
  touch "$SEEDS/.made_model_files"
fi

status=0
printf '%-11s %8s %12s %10s %8s %8s\n' target seconds executions exec/s corpus findings
for t in "${TARGETS[@]}"; do
  C="$B/corpus/$t"; A="$B/artifacts/$t"
  mkdir -p "$C" "$A"
  log="$B/fuzz_$t.log"
  maxlen=262144
  [ "$t" = pickle ] && maxlen=65536  # whole-file pickles: smaller inputs, many more executions
  # libhdf5 1.10 mallocs what a corrupt header declares (a 4 KB file: a 1 GiB local heap)
  # and fails with "addr overflow" before touching it (RSS +1 MiB, checked with h5py): the
  # targets that open .h5 files are held to the RSS limit instead of a per-malloc one.
  malloc_limit=256
  case "$t" in interop | model_files) malloc_limit=2048 ;; esac
  set +e
  # Leaks inside libhdf5 on corrupt files (its own error paths; our handles are RAII) are
  # suppressed as in the sanitizer run (lsan.supp); leaks in our code still count.
  LSAN_OPTIONS="suppressions=$PWD/scripts/ci/lsan.supp:print_suppressions=0" \
  ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:allocator_may_return_null=1} UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    "$B/src/dedode/fuzz_$t" "$C" "$SEEDS/$t" -max_total_time="$SECONDS_PER_TARGET" -timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=$malloc_limit \
    -max_len=$maxlen -print_final_stats=1 -artifact_prefix="$A/" >"$log" 2>&1
  rc=$?
  set -e
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  eps=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  corpus=$(ls "$C" | wc -l)
  findings=$(ls "$A" | wc -l)
  printf '%-11s %8s %12s %10s %8s %8s\n' "$t" "$SECONDS_PER_TARGET" "$execs" "$eps" "$corpus" "$findings"
  if [ $rc -ne 0 ] || [ "$findings" -ne 0 ]; then
    status=1
    echo "fuzz_$t: exit $rc, see $log and $A" >&2
    tail -30 "$log" >&2
  fi
done
exit $status
