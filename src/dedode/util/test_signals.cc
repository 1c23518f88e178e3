#include "dedode/util/test_signals.h"

#include <signal.h>
#include <sys/wait.h>

#include <filesystem>
#include <thread>

#include "dedode/util/test_util.h"

namespace dedode::test {

int SignalWhen(const std::string& cmd, const std::string& log, int sig,
               const std::function<bool(const std::string&)>& ready) {
  const pid_t pid = SpawnShell(cmd, log);
  int status = 0;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(180);
  while (std::chrono::steady_clock::now() < deadline) {
    if (waitpid(pid, &status, WNOHANG) == pid) return status;  // finished before the signal
    if (std::filesystem::exists(log) && ready(ReadBytes(log))) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  kill(pid, sig);
  waitpid(pid, &status, 0);
  return status;
}

int SignalAfter(const std::string& cmd, const std::string& log, int sig, const std::string& marker,
                std::chrono::milliseconds delay) {
  auto seen = std::chrono::steady_clock::time_point::max();
  return SignalWhen(cmd, log, sig, [&](const std::string& text) {
    if (text.find(marker) == std::string::npos) return false;
    if (seen == std::chrono::steady_clock::time_point::max()) seen = std::chrono::steady_clock::now();
    return std::chrono::steady_clock::now() - seen > delay;
  });
}

}  // namespace dedode::test
