// Graceful stops on SIGINT / SIGTERM for the long-running commands (extract, match-pairs,
// sfm, train). While a StopSignals guard lives, the first SIGINT or SIGTERM only records
// itself: the work loops poll StopRequested() between items, commit what is done (the
// open part, a checkpoint at the current step), remove their temporaries and return early,
// and the command exits with StopExitCode() (130 for SIGINT, 143 for SIGTERM, as a shell
// reports a process killed by them). A second signal ends the process at once with that
// code (committed work is safe on disk either way: h5_parts.h, util/atomic_file.h).
// Without a guard the signals keep their default action.
//
// Where the signal lands matters: a handler that interrupts a thread deep in oneDNN's sgemm
// was seen to end in heap corruption (LightGlue under match-pairs, 2 of 3 runs). Programs
// therefore call InitStopSignals() first thing in main(), before any thread exists: SIGINT
// and SIGTERM are then blocked in every thread and taken by one watcher thread (sigwait),
// which records them for a guard or, with no guard alive, applies the default action. Without
// InitStopSignals (a library user) the guard installs an async handler instead.
#pragma once

#include <string>

namespace dedode::util {

class StopSignals {
 public:
  // `command` names the program in the one line printed when the first signal arrives.
  explicit StopSignals(const std::string& command);
  ~StopSignals();  // restores the previous handlers (a pending stop stays recorded)
  StopSignals(const StopSignals&) = delete;
  StopSignals& operator=(const StopSignals&) = delete;
};

bool StopRequested();
int StopSignal();       // the signal that asked to stop (SIGINT / SIGTERM), 0 if none
int StopExitCode();     // 128 + StopSignal(), 0 if none
const char* StopSignalName();  // "SIGINT" | "SIGTERM" | ""
void RequestStopForTest(int signal);  // as if `signal` had arrived (0 clears)

// Blocks SIGINT / SIGTERM in the calling thread (and the threads it starts later) and starts
// the watcher thread. Call once, at the start of main(), before any other thread is created.
void InitStopSignals();
// In a forked child before exec: the signals unblocked again (the mask survives exec).
void UnblockStopSignals();

}  // namespace dedode::util
