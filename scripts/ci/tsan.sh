#!/usr/bin/env bash
# The concurrency tests of the core suite built with ThreadSanitizer (gcc), in build-tsan/:
# one Extractor shared by threads, concurrent oneDNN encoder runs with plan eviction, our
# kernels' thread split, the caching allocator, the signal guard, extract's decode thread
# (ExtractFolder) and concurrent network loads. Run by .ci/run (cold build + run ~6.5 min on
# 2 cores); the result is recorded in docs/BENCHMARKS.md ("ThreadSanitizer").
#   bash scripts/ci/tsan.sh [GTEST_FILTER ...]   (each filter runs in its own process)
# libgomp, oneDNN, OpenBLAS and libtorch are not instrumented: interceptor calls from them
# are ignored (ignore_noninstrumented_modules) and reports inside them alone suppressed
# (scripts/ci/tsan.supp); a report with one of our frames on either side counts.
# StopSignals runs in a process of its own: its test forks, and TSan does not deliver
# signals reliably in the child of a multi-threaded process.
set -euo pipefail
cd "$(dirname "$0")/../.."
source scripts/ccache_env.sh
B=${TSAN_BUILD_DIR:-build-tsan}
if [ $# -gt 0 ]; then FILTERS=("$@"); else
  FILTERS=('StopSignals.*'
           'ExtractorShared.ConcurrentCallsGiveTheSingleThreadResults:OneDnnVgg.CachedPlansEvictionAndConcurrentRunsGiveTheSameFeatures:CpuKernelThreads.*:CachingAllocator.*:ExtractFolder.*')
fi
if [ ! -f "$B/CMakeCache.txt" ]; then
  cmake -S . -B "$B" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1 -DNDEBUG" \
    -DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DDEDODE_BUILD_PYTHON=OFF -DDEDODE_USE_PCH=OFF \
    -DCMAKE_CXX_FLAGS="-fsanitize=thread" -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=thread" \
    -DCMAKE_SHARED_LINKER_FLAGS="-fsanitize=thread" >/dev/null
fi
cmake --build "$B" -j "$(nproc)" --target dedode_core_tests
export TSAN_OPTIONS="ignore_noninstrumented_modules=1:halt_on_error=0:report_signal_unsafe=0:second_deadlock_stack=1:suppressions=$PWD/scripts/ci/tsan.supp"
: >"$B/tsan.log"
failed=0
for filter in "${FILTERS[@]}"; do
  DEDODE_DEFAULT_MALLOC=0 "$B/src/dedode/dedode_core_tests" --gtest_filter="$filter" >>"$B/tsan.log" 2>&1 || failed=1
done
grep -E "^\[ |WARNING: ThreadSanitizer" "$B/tsan.log" || true
reports=$(grep -c "WARNING: ThreadSanitizer" "$B/tsan.log" || true)
echo "tsan: $reports report(s), tests $([ $failed -eq 0 ] && echo passed || echo FAILED); log in $B/tsan.log"
[ "$reports" -eq 0 ] && [ $failed -eq 0 ]
