// LAPREG_PIXEL_LOOPS: compile a function once per instruction set (GCC's clones, chosen at load
// time), for the plain pixel loops that the compiler vectorises, which then run 16, 32 or 64
// bytes at a time. Their results must not depend on the instruction set: integer and byte
// loops, and float loops rounded once per value (compiled with -ffp-contract=off).
#pragma once

#if defined(__x86_64__) && defined(__GNUC__) && !defined(LAPREG_NO_SIMD_CLONES)
#define LAPREG_PIXEL_LOOPS __attribute__((target_clones("arch=x86-64-v4", "avx2", "default")))
#else
#define LAPREG_PIXEL_LOOPS
#endif
