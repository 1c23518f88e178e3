// For a forked child that runs untrusted-input code (the HDF5 probe, io/h5_probe.cc; the
// append to a copy, interop/h5_parts.cc): the parent's crash handlers (ASan's, libFuzzer's,
// a user's) would turn a crash in the child into an ordinary exit code, so the child puts
// the default actions back and a crash ends it by its signal, which the parent reads with
// WIFSIGNALED.
#pragma once

#include <csignal>

namespace dedode::util {

inline void ResetCrashSignalsInChild() {
  for (const int sig : {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT}) std::signal(sig, SIG_DFL);
}

}  // namespace dedode::util
