#!/usr/bin/env bash
# The concurrency tests of the core suite built with ThreadSanitizer (gcc), in build-tsan/:
# one Extractor shared by threads, concurrent oneDNN encoder runs with plan eviction, our
# kernels' thread split, the caching allocator, the signal watcher. (extract's decode thread
# is exercised by the CLI tests of the app suite, not built here.) Not in CI (a cold TSan build of the core and its tests is ~20 min on 2
# cores); the last result is recorded in docs/BENCHMARKS.md ("ThreadSanitizer").
#   bash scripts/ci/tsan.sh [GTEST_FILTER]
# libgomp and libtorch are not instrumented: reports inside them alone are suppressed
# (scripts/ci/tsan.supp); a report with one of our frames on either side counts.
set -euo pipefail
cd "$(dirname "$0")/../.."
source scripts/ccache_env.sh
B=${TSAN_BUILD_DIR:-build-tsan}
FILTER=${1:-'ExtractorShared.ConcurrentCallsGiveTheSingleThreadResults:OneDnnVgg.CachedPlansEvictionAndConcurrentRunsGiveTheSameFeatures:CpuKernelThreads.*:CachingAllocator.*:StopSignals.*'}
if [ ! -f "$B/CMakeCache.txt" ]; then
  cmake -S . -B "$B" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1 -DNDEBUG" \
    -DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DDEDODE_BUILD_PYTHON=OFF -DDEDODE_USE_PCH=OFF \
    -DCMAKE_CXX_FLAGS="-fsanitize=thread" -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=thread" \
    -DCMAKE_SHARED_LINKER_FLAGS="-fsanitize=thread" >/dev/null
fi
cmake --build "$B" -j "$(nproc)" --target dedode_core_tests
export TSAN_OPTIONS="halt_on_error=0:report_signal_unsafe=0:second_deadlock_stack=1:suppressions=$PWD/scripts/ci/tsan.supp"
DEDODE_DEFAULT_MALLOC=0 "$B/src/dedode/dedode_core_tests" --gtest_filter="$FILTER" 2>&1 | tee "$B/tsan.log" | grep -E "^\[ |WARNING: ThreadSanitizer" || true
reports=$(grep -c "WARNING: ThreadSanitizer" "$B/tsan.log" || true)
echo "tsan: $reports report(s); log in $B/tsan.log"
[ "$reports" -eq 0 ]
