# Sourced by the build scripts: makes ccache work with the precompiled libtorch headers
# (without these settings every compile that uses the PCH is "uncacheable") and lets a
# clean clone in another folder reuse the cache: paths below the checkout are hashed
# relative to it, and the PCH by the checksum file CMake writes next to it
# (src/dedode/CMakeLists.txt) instead of its bytes. Settings the caller already exported win.
_dedode_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export CCACHE_SLOPPINESS=${CCACHE_SLOPPINESS:-pch_defines,time_macros,include_file_mtime,include_file_ctime}
# pch_external_checksum is a config option of its own, not a sloppiness: listed as one it was
# silently ignored and every clean clone missed (ccache hashed the .gch bytes, which differ
# between build folders).
export CCACHE_PCH_EXTSUM=${CCACHE_PCH_EXTSUM:-true}
export CCACHE_BASEDIR=${CCACHE_BASEDIR:-$_dedode_root}
export CCACHE_NOHASHDIR=${CCACHE_NOHASHDIR:-1}
export CCACHE_MAXSIZE=${CCACHE_MAXSIZE:-8G}
unset _dedode_root
