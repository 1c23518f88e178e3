#include "dedode/util/interrupt.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

namespace dedode::util {
namespace {

TEST(StopSignals, FirstSignalIsRecordedSecondExitsAtOnce) {
  // In a child: the guard's handlers, the recorded stop and the second signal's exit code.
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    StopSignals guard("test");
    if (StopRequested()) _exit(10);
    raise(SIGTERM);
    if (!StopRequested() || StopSignal() != SIGTERM || StopExitCode() != 143) _exit(11);
    kill(getpid(), SIGINT);  // the second: _exit(128 + the first signal)
    // ThreadSanitizer runs handlers at its next interceptor: give it a few.
    for (int i = 0; i < 100; ++i) usleep(1000);
    _exit(12);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFEXITED(status)) << "killed by signal " << (WIFSIGNALED(status) ? WTERMSIG(status) : 0);
  EXPECT_EQ(WEXITSTATUS(status), 143);
}

TEST(StopSignals, HandlersAreRestoredAndNamesAreKnown) {
  struct sigaction before, during, after;
  sigaction(SIGINT, nullptr, &before);
  {
    StopSignals guard("test");
    sigaction(SIGINT, nullptr, &during);
    EXPECT_NE(during.sa_handler, before.sa_handler);
  }
  sigaction(SIGINT, nullptr, &after);
  EXPECT_EQ(after.sa_handler, before.sa_handler);
  RequestStopForTest(SIGINT);
  EXPECT_STREQ(StopSignalName(), "SIGINT");
  EXPECT_EQ(StopExitCode(), 130);
  RequestStopForTest(0);
  EXPECT_FALSE(StopRequested());
  EXPECT_EQ(StopExitCode(), 0);
}

}  // namespace
}  // namespace dedode::util
