/* The vector type and operations of the kernels, for the instruction set the build targets
 * (AVX-512F, AVX2 + FMA, SSE, NEON or plain C): included by fold.c and gemm_fold.c.
 *
 * VLOAD / VSTORE unaligned, VLOADA aligned (64 bytes), VMAX, VMIN, VMUL, VSET (broadcast),
 * VFMA(a, b, c) = a b + c (fused where the instruction set has it: not with SSE or plain C),
 * VANY_GT1(v): whether any lane is > 1. VW lanes of float.
 */
#ifndef PSE_SIMD_H
#define PSE_SIMD_H
#include <stdint.h>
#define __MM_MALLOC_H /* immintrin.h without its malloc helpers: there is no C library here */

#if defined(_WIN32)
#define EXPORT __declspec(dllexport)
#else
#define EXPORT __attribute__((visibility("default")))
#endif

#define BIG 3.402823466e38f
#if defined(__AVX512F__)
#include <immintrin.h>
typedef __m512 vf;
#define VW 16
#define VLOAD _mm512_loadu_ps
#define VLOADA _mm512_load_ps
#define VSTORE _mm512_storeu_ps
#define VMAX _mm512_max_ps
#define VMIN _mm512_min_ps
#define VMUL _mm512_mul_ps
#define VSET _mm512_set1_ps
#define VFMA(a, b, c) _mm512_fmadd_ps(a, b, c)
#define VANY_GT1(v) (_mm512_cmp_ps_mask(v, _mm512_set1_ps(1.0f), _CMP_GT_OQ) != 0)
#elif defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
typedef __m256 vf;
#define VW 8
#define VLOAD _mm256_loadu_ps
#define VLOADA _mm256_load_ps
#define VSTORE _mm256_storeu_ps
#define VMAX _mm256_max_ps
#define VMIN _mm256_min_ps
#define VMUL _mm256_mul_ps
#define VSET _mm256_set1_ps
#define VFMA(a, b, c) _mm256_fmadd_ps(a, b, c)
#define VANY_GT1(v) (_mm256_movemask_ps(_mm256_cmp_ps(v, _mm256_set1_ps(1.0f), _CMP_GT_OQ)) != 0)
#elif defined(__SSE2__)
#include <immintrin.h>
typedef __m128 vf;
#define VW 4
#define VLOAD _mm_loadu_ps
#define VLOADA _mm_load_ps
#define VSTORE _mm_storeu_ps
#define VMAX _mm_max_ps
#define VMIN _mm_min_ps
#define VMUL _mm_mul_ps
#define VSET _mm_set1_ps
#define VFMA(a, b, c) _mm_add_ps(_mm_mul_ps(a, b), c)
#define VANY_GT1(v) (_mm_movemask_ps(_mm_cmpgt_ps(v, _mm_set1_ps(1.0f))) != 0)
#elif defined(__ARM_NEON)
#include <arm_neon.h>
typedef float32x4_t vf;
#define VW 4
#define VLOAD vld1q_f32
#define VLOADA vld1q_f32
#define VSTORE vst1q_f32
#define VMAX vmaxq_f32
#define VMIN vminq_f32
#define VMUL vmulq_f32
#define VSET vdupq_n_f32
#define VFMA(a, b, c) vfmaq_f32(c, a, b)
#define VANY_GT1(v) (vmaxvq_u32(vcgtq_f32(v, vdupq_n_f32(1.0f))) != 0)
#else /* plain C */
typedef float vf;
#define VW 1
static inline vf VLOAD(const float *p) { return *p; }
#define VLOADA VLOAD
static inline void VSTORE(float *p, vf v) { *p = v; }
static inline vf VMAX(vf a, vf b) { return a > b ? a : b; }
static inline vf VMIN(vf a, vf b) { return a < b ? a : b; }
static inline vf VMUL(vf a, vf b) { return a * b; }
static inline vf VSET(float a) { return a; }
#define VFMA(a, b, c) ((a) * (b) + (c))
#define VANY_GT1(v) ((v) > 1.0f)
#endif

static inline float mx(float a, float b) { return a > b ? a : b; }
static inline float mn(float a, float b) { return a < b ? a : b; }
#endif
