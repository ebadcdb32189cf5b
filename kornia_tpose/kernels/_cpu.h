/*
 * What the x86-64 CPU the process runs on supports: the run-time dispatch of the native
 * kernels of kornia_tpose.kernels (GCC's and Clang's __builtin_cpu_supports). On other
 * CPUs and compilers nothing is supported and the kernels' Python wrappers take the
 * PyTorch paths.
 */
#ifndef KORNIA_TPOSE_CPU_H
#define KORNIA_TPOSE_CPU_H

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
static inline int
cpu_has_avx2_fma(void)
{
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
}

static inline int
cpu_has_avx512f(void)
{
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx512f");
}
#else
static inline int
cpu_has_avx2_fma(void)
{
    return 0;
}

static inline int
cpu_has_avx512f(void)
{
    return 0;
}
#endif

#endif
