// Test helpers that stop a command with a signal (the graceful-stop tests of the CLI).
#pragma once

#include <chrono>
#include <functional>
#include <string>

namespace dedode::test {

// Runs `cmd` in a child process of its own (test::SpawnShell: not a shell background job,
// which would ignore SIGINT), sends `sig` once `ready` holds for the log so far (or after
// 180 s), and returns the wait status.
int SignalWhen(const std::string& cmd, const std::string& log, int sig,
               const std::function<bool(const std::string&)>& ready);

// SignalWhen, ready `delay` after `marker` first appears in the log (the run is under way).
int SignalAfter(const std::string& cmd, const std::string& log, int sig, const std::string& marker,
                std::chrono::milliseconds delay);

}  // namespace dedode::test
