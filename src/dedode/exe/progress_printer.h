// Progress lines on stderr for the long-running subcommands: redrawn in place ("\r") on a
// terminal, one line every 10 s (and at the end) when stderr is a file or pipe.
#pragma once

#include <cstdint>
#include <string>

namespace dedode::exe {

class ProgressPrinter {
 public:
  explicit ProgressPrinter(std::string label);
  void Update(int64_t done, int64_t total, double elapsed_s, const std::string& extra);
  void Finish();  // ends a redrawn line

 private:
  std::string label_;
  bool tty_;
  bool open_line_ = false;
  double last_print_s_ = -1e9;
};

}  // namespace dedode::exe
