// glibc malloc returns freed blocks above 128 KiB to the kernel at once; every new
// activation tensor (up to hundreds of MB here) is then page-faulted in again, which made
// inference spend most of its time in the kernel (measured: 3-7x slower 1x1 convolutions).
// KeepFreedMemory() raises the mmap and trim thresholds so freed tensors are reused.
#pragma once

namespace dedode::util {

// Call once at start-up (the dedode CLI does). Safe to call more than once.
void KeepFreedMemory();

// Peak resident set size of this process so far, in MiB.
double PeakRssMiB();

}  // namespace dedode::util
