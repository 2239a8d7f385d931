// The selective scan of Mamba (S6) on the CPU, forward and backward, for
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
//
// The backward (ms_scan_backward_f32) is that of y_t = Σ_n C_t h_t alone (D, z, the bias and
// softplus of Δ are the caller's, in autograd): per (batch, group) it recomputes each channel's
// states forward into a buffer, then runs the reverse recurrence
//   ḡ_t = gy_t C_t + exp(Δ_{t+1} A) ḡ_{t+1},
// giving du, dΔ, dB, dC (B and C shared by the group's channels, so one thread owns a group) and
// dA per batch item (summed by the caller).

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
  std::vector<float> hbuf(static_cast<size_t>(s.n), 0.f);  // the states, between positions in registers
  float* hs = hbuf.data();
  for (int64_t t = 0; t < s.L; ++t) {
    const float dt = s.delta[bd * s.L + t], du = dt * s.u[bd * s.L + t];
    const __m256 vdt = _mm256_set1_ps(dt), vdu = _mm256_set1_ps(du);
    __m256 acc = _mm256_setzero_ps();
    for (int64_t j = 0; j < nb; ++j) {
      const __m256 dA = exp256(_mm256_mul_ps(vdt, _mm256_loadu_ps(a + 8 * j)));
      const __m256 h = _mm256_fmadd_ps(dA, _mm256_loadu_ps(hs + 8 * j), _mm256_mul_ps(vdu, _mm256_loadu_ps(Bt + t * s.n + 8 * j)));
      _mm256_storeu_ps(hs + 8 * j, h);
      acc = _mm256_fmadd_ps(_mm256_loadu_ps(Ct + t * s.n + 8 * j), h, acc);
    }
    __m128 r = _mm_add_ps(_mm256_castps256_ps128(acc), _mm256_extractf128_ps(acc, 1));
    r = _mm_add_ps(r, _mm_movehl_ps(r, r));
    r = _mm_add_ss(r, _mm_shuffle_ps(r, r, 1));
    s.out[bd * s.L + t] = finish(s, bd, ch, t, _mm_cvtss_f32(r));
  }
  std::copy(hbuf.begin(), hbuf.end(), s.last + bd * s.n);
}

bool use_avx2(int64_t n) {
  static const bool cpu = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return cpu && n % 8 == 0;
}
#endif

// One channel's backward (see the file's comment): its states forward into H (L × n), then the
// reverse recurrence. gB, gC: the group's rows (accumulated); gA: the channel's row.
struct Channel {
  const float *a, *u, *dt, *Bt, *Ct, *gy;
  float *gu, *gdt, *gA, *gBt, *gCt;
};

void backward_channel_scalar(int64_t L, int64_t n, const Channel& c, float* H, float* gh, float* ga) {
  for (int64_t t = 0; t < L; ++t) {
    const float du = c.dt[t] * c.u[t];
    const float* hp = t ? H + (t - 1) * n : nullptr;
    float* h = H + t * n;
    for (int64_t k = 0; k < n; ++k) h[k] = (hp ? std::exp(c.dt[t] * c.a[k]) * hp[k] : 0.f) + du * c.Bt[t * n + k];
  }
  std::fill(gh, gh + n, 0.f);
  std::fill(ga, ga + n, 0.f);
  for (int64_t t = L - 1; t >= 0; --t) {
    const float g = c.gy[t], d = c.dt[t], uu = c.u[t];
    const float* h = H + t * n;
    const float* hp = t ? H + (t - 1) * n : nullptr;
    float sdt = 0.f, su = 0.f;
    for (int64_t k = 0; k < n; ++k) {
      c.gCt[t * n + k] += g * h[k];
      const float ghk = gh[k] + g * c.Ct[t * n + k];  // ∂/∂h_t
      const float e = std::exp(d * c.a[k]);
      const float gdA = hp ? ghk * hp[k] * e : 0.f;  // ∂/∂(Δ A) through exp
      sdt += gdA * c.a[k] + ghk * c.Bt[t * n + k] * uu;
      ga[k] += gdA * d;
      c.gBt[t * n + k] += ghk * d * uu;
      su += ghk * c.Bt[t * n + k];
      gh[k] = ghk * e;  // to h_{t-1}
    }
    c.gdt[t] = sdt;
    c.gu[t] = su * d;
  }
  std::copy(ga, ga + n, c.gA);
}

#ifdef MS_SCAN_AVX2
__attribute__((target("avx2,fma"))) inline float hsum256(__m256 v) {
  __m128 r = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
  r = _mm_add_ps(r, _mm_movehl_ps(r, r));
  return _mm_cvtss_f32(_mm_add_ss(r, _mm_shuffle_ps(r, r, 1)));
}

// the same, eight states per vector (n a multiple of 8)
__attribute__((target("avx2,fma"))) void backward_channel_avx2(int64_t L, int64_t n, const Channel& c, float* H,
                                                                float* gh, float* ga) {
  for (int64_t t = 0; t < L; ++t) {
    const __m256 vdt = _mm256_set1_ps(c.dt[t]), vdu = _mm256_set1_ps(c.dt[t] * c.u[t]);
    for (int64_t k = 0; k < n; k += 8) {
      const __m256 bu = _mm256_mul_ps(vdu, _mm256_loadu_ps(c.Bt + t * n + k));
      const __m256 h = t ? _mm256_fmadd_ps(exp256(_mm256_mul_ps(vdt, _mm256_loadu_ps(c.a + k))),
                                           _mm256_loadu_ps(H + (t - 1) * n + k), bu)
                         : bu;
      _mm256_storeu_ps(H + t * n + k, h);
    }
  }
  std::fill(gh, gh + n, 0.f);
  std::fill(ga, ga + n, 0.f);
  for (int64_t t = L - 1; t >= 0; --t) {
    const __m256 g = _mm256_set1_ps(c.gy[t]), d = _mm256_set1_ps(c.dt[t]), du = _mm256_set1_ps(c.dt[t] * c.u[t]);
    __m256 sdt = _mm256_setzero_ps(), su = _mm256_setzero_ps();
    for (int64_t k = 0; k < n; k += 8) {
      const __m256 h = _mm256_loadu_ps(H + t * n + k), a = _mm256_loadu_ps(c.a + k);
      const __m256 B = _mm256_loadu_ps(c.Bt + t * n + k);
      _mm256_storeu_ps(c.gCt + t * n + k, _mm256_fmadd_ps(g, h, _mm256_loadu_ps(c.gCt + t * n + k)));
      const __m256 ghk = _mm256_fmadd_ps(g, _mm256_loadu_ps(c.Ct + t * n + k), _mm256_loadu_ps(gh + k));
      const __m256 e = exp256(_mm256_mul_ps(d, a));
      const __m256 gdA = t ? _mm256_mul_ps(_mm256_mul_ps(ghk, _mm256_loadu_ps(H + (t - 1) * n + k)), e)
                           : _mm256_setzero_ps();
      sdt = _mm256_fmadd_ps(gdA, a, sdt);
      su = _mm256_fmadd_ps(ghk, B, su);
      _mm256_storeu_ps(ga + k, _mm256_fmadd_ps(gdA, d, _mm256_loadu_ps(ga + k)));
      _mm256_storeu_ps(c.gBt + t * n + k, _mm256_fmadd_ps(ghk, du, _mm256_loadu_ps(c.gBt + t * n + k)));
      _mm256_storeu_ps(gh + k, _mm256_mul_ps(ghk, e));
    }
    const float s_u = hsum256(su);
    c.gdt[t] = hsum256(sdt) + s_u * c.u[t];
    c.gu[t] = s_u * c.dt[t];
  }
  std::copy(ga, ga + n, c.gA);
}
#endif

void backward_group(const Scan& s, int64_t bi, int64_t grp, const float* gy, float* gu, float* gdt, float* gA,
                    float* gB, float* gC, std::vector<float>& H) {
  const int64_t n = s.n, L = s.L, per = s.d / s.g;
  const int64_t rows = (bi * s.g + grp) * L * n;
  H.resize(size_t(L * n));
  std::vector<float> gh(static_cast<size_t>(n)), ga(static_cast<size_t>(n));
  for (int64_t ch = grp * per; ch < (grp + 1) * per; ++ch) {
    const int64_t bd = bi * s.d + ch;
    const Channel c{s.A + ch * n, s.u + bd * L, s.delta + bd * L, s.B + rows, s.C + rows, gy + bd * L,
                    gu + bd * L, gdt + bd * L, gA + bd * n, gB + rows, gC + rows};
#ifdef MS_SCAN_AVX2
    if (use_avx2(n)) {
      backward_channel_avx2(L, n, c, H.data(), gh.data(), ga.data());
      continue;
    }
#endif
    backward_channel_scalar(L, n, c, H.data(), gh.data(), ga.data());
  }
}

}  // namespace

extern "C" {

int ms_scan_version() { return 2; }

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

// The backward of y = scan(u, Δ, A, B, C) without D and z: gy, gu, gdt (b, d, L); gA (b, d, n),
// per batch item; gB, gC (b, g, L, n), zero on entry (accumulated). u, delta (Δ), A, B, C as in
// the forward.
void ms_scan_backward_f32(const int64_t* dims, const float* u, const float* delta, const float* A, const float* B,
                          const float* C, const float* gy, float* gu, float* gdt, float* gA, float* gB, float* gC,
                          int threads) {
  const Scan s{dims[0], dims[1], dims[2], dims[3], dims[4], u, delta, A, B, C, nullptr, nullptr, nullptr, nullptr};
  ms::run_parallel(s.b * s.g, threads, [&](int64_t lo, int64_t hi) {
    std::vector<float> H;
    for (int64_t it = lo; it < hi; ++it) backward_group(s, it / s.g, it % s.g, gy, gu, gdt, gA, gB, gC, H);
  });
}
}
