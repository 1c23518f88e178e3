#include "dedode/util/interrupt.h"

#include <pthread.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstring>
#include <thread>

namespace dedode::util {

namespace {

std::atomic<int> g_signal{0};
std::atomic<int> g_guards{0};
std::atomic<bool> g_watcher{false};  // InitStopSignals ran: signals arrive in the watcher thread only
char g_message[256];
std::atomic<size_t> g_message_len{0};
struct sigaction g_old_int, g_old_term;

void Announce() {
  const size_t n = g_message_len.load();
  if (n) {
    const ssize_t ignored = write(STDERR_FILENO, g_message, n);
    (void)ignored;
  }
}

// A signal while a guard lives: the first is recorded, a second ends the process at once.
void Record(int sig) {
  int expected = 0;
  if (!g_signal.compare_exchange_strong(expected, sig)) _exit(128 + expected);
  Announce();
}

void OnSignal(int sig) { Record(sig); }  // the fallback without a watcher thread

// No command is polling: the signal's default action (terminate), as if it had never been
// blocked or caught (the handler for pre-existing threads goes too).
void TerminateAsDefault(int sig) {
  signal(sig, SIG_DFL);
  sigset_t one;
  sigemptyset(&one);
  sigaddset(&one, sig);
  pthread_sigmask(SIG_UNBLOCK, &one, nullptr);
  raise(sig);
  _exit(128 + sig);
}

// What a signal does after InitStopSignals: recorded while a guard lives, else the default
// action. Run by the watcher thread, and as the handler for threads that existed before
// InitStopSignals (OpenBLAS starts its workers when the library loads) and so do not block
// the signals.
void Dispatch(int sig) {
  if (g_guards.load() > 0)
    Record(sig);
  else
    TerminateAsDefault(sig);
}

sigset_t StopSet() {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  return set;
}

void Watch() {
  const sigset_t set = StopSet();
  for (;;) {
    int sig = 0;
    if (sigwait(&set, &sig) == 0) Dispatch(sig);
  }
}

}  // namespace

void InitStopSignals() {
  bool expected = false;
  if (!g_watcher.compare_exchange_strong(expected, true)) return;
  // A signal the process was started ignoring (SIGINT in a shell's background job, nohup)
  // stays ignored, as in any program: it never reaches sigwait.
  const sigset_t set = StopSet();
  pthread_sigmask(SIG_BLOCK, &set, nullptr);  // this thread and every thread it starts from now on
  for (int sig : {SIGINT, SIGTERM}) {
    struct sigaction old;
    sigaction(sig, nullptr, &old);
    if (old.sa_handler == SIG_IGN) continue;
    struct sigaction sa;
    std::memset(&sa, 0, sizeof sa);
    sa.sa_handler = Dispatch;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = SA_RESTART;
    sigaction(sig, &sa, nullptr);
  }
  std::thread(Watch).detach();
}

void UnblockStopSignals() {
  const sigset_t set = StopSet();
  pthread_sigmask(SIG_UNBLOCK, &set, nullptr);
}

StopSignals::StopSignals(const std::string& command) {
  if (g_guards.load() > 0) {
    g_guards.fetch_add(1);  // nested guards share the first one's message and handlers
    return;
  }
  const std::string m = "\n" + command +
                        ": stopping: finishing the item in flight and saving what is done (send the signal again "
                        "to quit at once)\n";
  const size_t n = std::min(m.size(), sizeof g_message);
  std::memcpy(g_message, m.data(), n);
  g_message_len.store(n);
  if (!g_watcher.load()) {
    struct sigaction sa;
    std::memset(&sa, 0, sizeof sa);
    sa.sa_handler = OnSignal;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = SA_RESTART;
    sigaction(SIGINT, &sa, &g_old_int);
    sigaction(SIGTERM, &sa, &g_old_term);
  }
  g_guards.fetch_add(1);
}

StopSignals::~StopSignals() {
  if (g_guards.fetch_sub(1) > 1) return;
  if (!g_watcher.load()) {
    sigaction(SIGINT, &g_old_int, nullptr);
    sigaction(SIGTERM, &g_old_term, nullptr);
  }
}

bool StopRequested() { return g_signal.load() != 0; }
int StopSignal() { return g_signal.load(); }
int StopExitCode() { return g_signal.load() ? 128 + g_signal.load() : 0; }
const char* StopSignalName() {
  switch (g_signal.load()) {
    case SIGINT:
      return "SIGINT";
    case SIGTERM:
      return "SIGTERM";
    default:
      return "";
  }
}
void RequestStopForTest(int signal) { g_signal.store(signal); }

}  // namespace dedode::util
