#include "dedode/util/interrupt.h"

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstring>

namespace dedode::util {

namespace {

std::atomic<int> g_signal{0};
char g_message[256];  // written by the handler with write(2): async-signal-safe
size_t g_message_len = 0;
struct sigaction g_old_int, g_old_term;
std::atomic<int> g_guards{0};

void OnSignal(int sig) {
  int expected = 0;
  if (!g_signal.compare_exchange_strong(expected, sig)) _exit(128 + expected);  // the second one: now
  if (g_message_len) {
    const ssize_t ignored = write(STDERR_FILENO, g_message, g_message_len);
    (void)ignored;
  }
}

}  // namespace

StopSignals::StopSignals(const std::string& command) {
  if (g_guards.fetch_add(1) > 0) return;  // nested guards share the first one's handlers
  const std::string m = "\n" + command +
                        ": stopping: finishing the item in flight and saving what is done (send the signal again "
                        "to quit at once)\n";
  g_message_len = std::min(m.size(), sizeof g_message);
  std::memcpy(g_message, m.data(), g_message_len);
  struct sigaction sa;
  std::memset(&sa, 0, sizeof sa);
  sa.sa_handler = OnSignal;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = SA_RESTART;
  sigaction(SIGINT, &sa, &g_old_int);
  sigaction(SIGTERM, &sa, &g_old_term);
}

StopSignals::~StopSignals() {
  if (g_guards.fetch_sub(1) > 1) return;
  sigaction(SIGINT, &g_old_int, nullptr);
  sigaction(SIGTERM, &g_old_term, nullptr);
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
