#include "dedode/exe/progress_printer.h"

#include <unistd.h>

#include <iostream>

#include "dedode/util/progress.h"

namespace dedode::exe {

ProgressPrinter::ProgressPrinter(std::string label) : label_(std::move(label)), tty_(::isatty(2) == 1) {}

void ProgressPrinter::Update(int64_t done, int64_t total, double elapsed, const std::string& extra) {
  const std::string line = label_ + " " + util::ProgressLine(done, total, elapsed, extra);
  if (tty_) {
    std::cerr << "\r" << line << "\033[K" << std::flush;
    open_line_ = true;
  } else if (elapsed - last_print_s_ >= 10 || done == total) {
    std::cerr << line << "\n";
    last_print_s_ = elapsed;
  }
}

void ProgressPrinter::Finish() {
  if (open_line_) std::cerr << "\n";
  open_line_ = false;
}

}  // namespace dedode::exe
