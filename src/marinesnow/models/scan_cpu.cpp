// The selective scan of Mamba (S6) on the CPU, forward only (inference), for
// marinesnow.models.scan's "native" back end (loaded with ctypes; see native.py). The
// recurrence as written, one position at a time, per (batch, channel), in float32:
//
//   h_t = exp(Δ_t A) · h_{t-1} + Δ_t B_t u_t,   y_t = Σ_n C_t h_t + D u_t,   out_t = y_t · silu(z_t)
//
// with Δ given (the caller applies the bias and softplus, vectorised, beforehand: one scalar
// softplus per position was most of the time here).
//
// B and C come transposed, (b, g, L, n), so that a position's states are contiguous: with AVX2
// (and n a multiple of 8) eight states are one vector and exp is a vectorised polynomial
// (Cephes' expf, within 2 ulp); otherwise std::exp, one state at a time. Threads split the
// (batch, channel) pairs.

#include <cmath>
#include <cstdint>
#include <vector>

#include "native_parallel.h"

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define MS_SCAN_AVX2 1
#endif

namespace {

struct Scan {
  int64_t b, d, L, n, g;
  const float *u, *delta, *A, *B, *C, *D, *z;
  float *out, *last;
};

inline float finish(const Scan& s, int64_t bd, int64_t ch, int64_t t, float y) {
  const float uu = s.u[bd * s.L + t];
  if (s.D) y += s.D[ch] * uu;
  if (s.z) {
    const float zz = s.z[bd * s.L + t];
    y *= zz / (1.f + std::exp(-zz));
  }
  return y;
}

void scan_scalar(const Scan& s, int64_t bd) {
  const int64_t bi = bd / s.d, ch = bd % s.d, grp = ch / (s.d / s.g);
  const float* a = s.A + ch * s.n;
  const float* Bt = s.B + (bi * s.g + grp) * s.L * s.n;
  const float* Ct = s.C + (bi * s.g + grp) * s.L * s.n;
  std::vector<float> h(size_t(s.n), 0.f);
  for (int64_t t = 0; t < s.L; ++t) {
    const float dt = s.delta[bd * s.L + t], du = dt * s.u[bd * s.L + t];
    float y = 0.f;
    for (int64_t k = 0; k < s.n; ++k) {
      h[k] = std::exp(dt * a[k]) * h[k] + du * Bt[t * s.n + k];
      y += Ct[t * s.n + k] * h[k];
    }
    s.out[bd * s.L + t] = finish(s, bd, ch, t, y);
  }
  std::copy(h.begin(), h.end(), s.last + bd * s.n);
}

#ifdef MS_SCAN_AVX2
__attribute__((target("avx2,fma"))) inline __m256 exp256(__m256 x) {
  // Cephes expf: x = k·ln2 + r, |r| ≤ ln2/2, e^r by a degree-6 polynomial, times 2^k
  x = _mm256_min_ps(_mm256_max_ps(x, _mm256_set1_ps(-87.3365f)), _mm256_set1_ps(88.3762626647949f));
  __m256 k = _mm256_floor_ps(_mm256_fmadd_ps(x, _mm256_set1_ps(1.44269504088896341f), _mm256_set1_ps(0.5f)));
  x = _mm256_fnmadd_ps(k, _mm256_set1_ps(0.693359375f), x);
  x = _mm256_fnmadd_ps(k, _mm256_set1_ps(-2.12194440e-4f), x);
  __m256 p = _mm256_set1_ps(1.9875691500E-4f);
  p = _mm256_fmadd_ps(p, x, _mm256_set1_ps(1.3981999507E-3f));
  p = _mm256_fmadd_ps(p, x, _mm256_set1_ps(8.3334519073E-3f));
  p = _mm256_fmadd_ps(p, x, _mm256_set1_ps(4.1665795894E-2f));
  p = _mm256_fmadd_ps(p, x, _mm256_set1_ps(1.6666665459E-1f));
  p = _mm256_fmadd_ps(p, x, _mm256_set1_ps(5.0000001201E-1f));
  p = _mm256_fmadd_ps(p, _mm256_mul_ps(x, x), _mm256_add_ps(x, _mm256_set1_ps(1.f)));
  const __m256i e = _mm256_slli_epi32(_mm256_add_epi32(_mm256_cvtps_epi32(k), _mm256_set1_epi32(127)), 23);
  return _mm256_mul_ps(p, _mm256_castsi256_ps(e));
}

__attribute__((target("avx2,fma"))) void scan_avx2(const Scan& s, int64_t bd) {
  const int64_t bi = bd / s.d, ch = bd % s.d, grp = ch / (s.d / s.g), nb = s.n / 8;
  const float* a = s.A + ch * s.n;
  const float* Bt = s.B + (bi * s.g + grp) * s.L * s.n;
  const float* Ct = s.C + (bi * s.g + grp) * s.L * s.n;
  std::vector<__m256> h(static_cast<size_t>(nb), _mm256_setzero_ps()), av(static_cast<size_t>(nb));
  for (int64_t j = 0; j < nb; ++j) av[j] = _mm256_loadu_ps(a + 8 * j);
  for (int64_t t = 0; t < s.L; ++t) {
    const float dt = s.delta[bd * s.L + t], du = dt * s.u[bd * s.L + t];
    const __m256 vdt = _mm256_set1_ps(dt), vdu = _mm256_set1_ps(du);
    __m256 acc = _mm256_setzero_ps();
    for (int64_t j = 0; j < nb; ++j) {
      const __m256 dA = exp256(_mm256_mul_ps(vdt, av[j]));
      h[j] = _mm256_fmadd_ps(dA, h[j], _mm256_mul_ps(vdu, _mm256_loadu_ps(Bt + t * s.n + 8 * j)));
      acc = _mm256_fmadd_ps(_mm256_loadu_ps(Ct + t * s.n + 8 * j), h[j], acc);
    }
    __m128 r = _mm_add_ps(_mm256_castps256_ps128(acc), _mm256_extractf128_ps(acc, 1));
    r = _mm_add_ps(r, _mm_movehl_ps(r, r));
    r = _mm_add_ss(r, _mm_shuffle_ps(r, r, 1));
    s.out[bd * s.L + t] = finish(s, bd, ch, t, _mm_cvtss_f32(r));
  }
  for (int64_t j = 0; j < nb; ++j) _mm256_storeu_ps(s.last + bd * s.n + 8 * j, h[j]);
}

bool use_avx2(int64_t n) {
  static const bool cpu = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return cpu && n % 8 == 0;
}
#endif

}  // namespace

extern "C" {

int ms_scan_version() { return 1; }

// dims: b, d, L, n, g. u, delta (Δ itself), z, out (b, d, L); A (d, n); B, C (b, g, L, n);
// D (d,); last (b, d, n). D and z may be null. All contiguous float32.
void ms_scan_forward_f32(const int64_t* dims, const float* u, const float* delta, const float* A, const float* B,
                         const float* C, const float* D, const float* z, float* out, float* last, int threads) {
  const Scan s{dims[0], dims[1], dims[2], dims[3], dims[4], u, delta, A, B, C, D, z, out, last};
  ms::run_parallel(s.b * s.d, threads, [&](int64_t lo, int64_t hi) {
    for (int64_t bd = lo; bd < hi; ++bd) {
#ifdef MS_SCAN_AVX2
      if (use_avx2(s.n)) {
        scan_avx2(s, bd);
        continue;
      }
#endif
      scan_scalar(s, bd);
    }
  });
}
}
