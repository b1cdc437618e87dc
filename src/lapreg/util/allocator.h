// Process-wide memory allocator settings for tensor-heavy work.
#pragma once

namespace lapreg {

/// Keeps freed blocks of up to 32 MB in the heap instead of returning them to the kernel.
///
/// A network step allocates and frees activations of a few MB each; with glibc's defaults they
/// are mapped and unmapped (or the heap trimmed) at every step, and touching fresh pages again
/// cost about 7 % of an agent evaluation in page faults (BENCHMARKS.md). Call once at the start
/// of main(), before threads start.
void KeepFreedMemoryInHeap();

}  // namespace lapreg
