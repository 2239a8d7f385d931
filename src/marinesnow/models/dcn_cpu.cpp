// The sampling half of a modulated deformable convolution (DCNv2) on the CPU, forward and
// backward, for marinesnow.models.deform (loaded with ctypes; see native.py).
//
// Forward: cols[b, c·K + k, p] = m · bilinear(x[b, c], y, x) at tap k of output pixel p, for
// the channels c of offset group g, with (y, x) = (oy·sh − ph + i·dh + Δy, ox·sw − pw + j·dw + Δx)
// and m the tap's mask (1 without one); neighbours outside the image read zero, a sample at or
// beyond one pixel outside reads zero (torchvision.ops.deform_conv2d's rule, and grid_sample's
// with zero padding and align_corners=True). The matrix product with the weight stays in
// PyTorch (MKL); this replaces grid_sample, the mask multiply and the grid construction, and
// computes the four bilinear weights once per tap for all the group's channels.
//
// Backward: from grad_cols, the gradients of x (scattered), of the offsets and of the mask.
// Threads split the work so that no two write the same element: the forward by rows of taps,
// the backward by batch item (or (item, offset group) when there are fewer items than
// threads). std::thread, not OpenMP, so it never meets a second OpenMP runtime beside PyTorch's.
//
// Inference has a third entry (forward_raw): the forward straight from the offset convolution's
// raw output in any memory order, with the mask's sigmoid taken here (and, given a bound b > 0,
// the offsets bounded to b·tanh(Δ / b), as ModulatedDeformConv2d.max_offset has them).
//
// Plain C ABI, one entry per dtype; every array is contiguous unless its strides are passed.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <thread>
#include <type_traits>
#include <vector>

#include "native_parallel.h"

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define MS_HAVE_AVX2_PATH 1
#endif

namespace {

using ms::run_parallel;

struct Geometry {
  int64_t B, C, H, W, G, kh, kw, sh, sw, ph, pw, dh, dw, oh, ow;
  int64_t K() const { return kh * kw; }
  int64_t P() const { return oh * ow; }
  int64_t Cg() const { return C / G; }
};

// The input is read from a copy in channels-last order with a one-pixel zero border, so that
// the four neighbours of any sample that is inside are in the copy (the border supplies the zeros
// of neighbours outside the image) and a group's channels of one neighbour are contiguous.
//
// One row of output pixels of one tap is done in two passes. First, per pixel: the copy's index
// of the top-left neighbour and the four bilinear weights with the mask folded in (all 0, index
// 0, for a sample at or beyond one pixel outside, or NaN), and for the backward the fractional
// parts; with AVX2 eight pixels at a time where the CPU has it. Then per pixel the group's
// channels, four short contiguous reads.
template <typename T>
struct Row {
  std::vector<int32_t> base;
  std::vector<T> w00, w01, w10, w11, ly, lx, in;
  Row(int64_t n, bool grads)
      : base(n), w00(n), w01(n), w10(n), w11(n), ly(grads ? n : 0), lx(grads ? n : 0), in(grads ? n : 0) {}
};

struct Pad {  // the padded copy's strides, in elements
  int64_t C, Wp, Hp;
  int64_t row() const { return Wp * C; }
  int64_t image() const { return Hp * Wp * C; }
};

template <typename T, bool Grads>
inline void locate_scalar(const Geometry& g, const Pad& pd, int64_t from, T by, T bx, const T* dy, const T* dx,
                          const T* mrow, Row<T>& r) {
  const T Hf = T(g.H), Wf = T(g.W), sw = T(g.sw);
  for (int64_t ox = from; ox < g.ow; ++ox) {
    const T y = by + dy[ox], x = bx + T(ox) * sw + dx[ox];
    const T m = mrow ? mrow[ox] : T(1);
    const bool in = (y > T(-1)) && (y < Hf) && (x > T(-1)) && (x < Wf);
    const T yc = in ? y : T(0), xc = in ? x : T(0);
    const T fy = std::floor(yc), fx = std::floor(xc);
    const T ly = yc - fy, lx = xc - fx, hy = T(1) - ly, hx = T(1) - lx;
    const T mi = in ? m : T(0);
    r.base[ox] = in ? int32_t((int64_t(fy) + 1) * pd.row() + (int64_t(fx) + 1) * pd.C) : 0;
    r.w00[ox] = hy * hx * mi;
    r.w01[ox] = hy * lx * mi;
    r.w10[ox] = ly * hx * mi;
    r.w11[ox] = ly * lx * mi;
    if constexpr (Grads) {
      r.ly[ox] = ly;
      r.lx[ox] = lx;
      r.in[ox] = in ? T(1) : T(0);
    }
  }
}

#ifdef MS_HAVE_AVX2_PATH

template <bool Grads>
__attribute__((target("avx2,fma"))) int64_t locate_avx2(const Geometry& g, const Pad& pd, float by, float bx,
                                                        const float* dy, const float* dx, const float* mrow,
                                                        Row<float>& r) {
  const __m256 one = _mm256_set1_ps(1.f), minus1 = _mm256_set1_ps(-1.f);
  const __m256 Hf = _mm256_set1_ps(float(g.H)), Wf = _mm256_set1_ps(float(g.W)), sw = _mm256_set1_ps(float(g.sw));
  const __m256 lane = _mm256_setr_ps(0, 1, 2, 3, 4, 5, 6, 7);
  const __m256i rowstride = _mm256_set1_epi32(int32_t(pd.row())), cstride = _mm256_set1_epi32(int32_t(pd.C));
  const __m256i ione = _mm256_set1_epi32(1);
  int64_t ox = 0;
  for (; ox + 8 <= g.ow; ox += 8) {
    const __m256 xs = _mm256_add_ps(_mm256_set1_ps(bx), _mm256_mul_ps(_mm256_add_ps(_mm256_set1_ps(float(ox)), lane), sw));
    const __m256 y = _mm256_add_ps(_mm256_set1_ps(by), _mm256_loadu_ps(dy + ox));
    const __m256 x = _mm256_add_ps(xs, _mm256_loadu_ps(dx + ox));
    const __m256 m = mrow ? _mm256_loadu_ps(mrow + ox) : one;
    const __m256 in = _mm256_and_ps(_mm256_and_ps(_mm256_cmp_ps(y, minus1, _CMP_GT_OQ), _mm256_cmp_ps(y, Hf, _CMP_LT_OQ)),
                                    _mm256_and_ps(_mm256_cmp_ps(x, minus1, _CMP_GT_OQ), _mm256_cmp_ps(x, Wf, _CMP_LT_OQ)));
    const __m256 yc = _mm256_and_ps(y, in), xc = _mm256_and_ps(x, in);
    const __m256 fy = _mm256_floor_ps(yc), fx = _mm256_floor_ps(xc);
    const __m256 ly = _mm256_sub_ps(yc, fy), lx = _mm256_sub_ps(xc, fx);
    const __m256 hy = _mm256_sub_ps(one, ly), hx = _mm256_sub_ps(one, lx);
    const __m256 mi = _mm256_and_ps(m, in);
    const __m256i iy = _mm256_add_epi32(_mm256_cvttps_epi32(fy), ione), ix = _mm256_add_epi32(_mm256_cvttps_epi32(fx), ione);
    const __m256i base = _mm256_add_epi32(_mm256_mullo_epi32(iy, rowstride), _mm256_mullo_epi32(ix, cstride));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(r.base.data() + ox), _mm256_and_si256(base, _mm256_castps_si256(in)));
    _mm256_storeu_ps(r.w00.data() + ox, _mm256_mul_ps(_mm256_mul_ps(hy, hx), mi));
    _mm256_storeu_ps(r.w01.data() + ox, _mm256_mul_ps(_mm256_mul_ps(hy, lx), mi));
    _mm256_storeu_ps(r.w10.data() + ox, _mm256_mul_ps(_mm256_mul_ps(ly, hx), mi));
    _mm256_storeu_ps(r.w11.data() + ox, _mm256_mul_ps(_mm256_mul_ps(ly, lx), mi));
    if constexpr (Grads) {
      _mm256_storeu_ps(r.ly.data() + ox, ly);
      _mm256_storeu_ps(r.lx.data() + ox, lx);
      _mm256_storeu_ps(r.in.data() + ox, _mm256_and_ps(one, in));
    }
  }
  return ox;  // the scalar loop does the rest of the row
}

bool cpu_has_avx2() {
  static const bool yes = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return yes;
}

__attribute__((target("avx2,fma"))) int64_t sigmoid_avx2(float* v, int64_t n) {
  const __m256 one = _mm256_set1_ps(1.f), lo = _mm256_set1_ps(-88.f), hi = _mm256_set1_ps(88.f);
  const __m256 log2e = _mm256_set1_ps(1.44269504088896341f), c1 = _mm256_set1_ps(0.693359375f),
               c2 = _mm256_set1_ps(-2.12194440e-4f);
  const float p[6] = {1.9875691500e-4f, 1.3981999507e-3f, 8.3334519073e-3f, 4.1665795894e-2f, 1.6666665459e-1f,
                      5.0000001201e-1f};
  int64_t i = 0;
  for (; i + 8 <= n; i += 8) {
    const __m256 x = _mm256_min_ps(_mm256_max_ps(_mm256_sub_ps(_mm256_setzero_ps(), _mm256_loadu_ps(v + i)), lo), hi);
    const __m256 fx = _mm256_round_ps(_mm256_mul_ps(x, log2e), _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
    const __m256 r = _mm256_fnmadd_ps(fx, c2, _mm256_fnmadd_ps(fx, c1, x));  // x - fx·ln2, in two parts
    __m256 y = _mm256_set1_ps(p[0]);
    for (int k = 1; k < 6; ++k) y = _mm256_fmadd_ps(y, r, _mm256_set1_ps(p[k]));
    y = _mm256_fmadd_ps(y, _mm256_mul_ps(r, r), _mm256_add_ps(r, one));  // e^r
    const __m256i e = _mm256_slli_epi32(_mm256_add_epi32(_mm256_cvtps_epi32(fx), _mm256_set1_epi32(127)), 23);
    const __m256 ex = _mm256_mul_ps(y, _mm256_castsi256_ps(e));  // e^x = e^r · 2^fx
    _mm256_storeu_ps(v + i, _mm256_div_ps(one, _mm256_add_ps(one, ex)));
  }
  return i;
}
#endif

template <typename T, bool Grads>
inline void locate_row(const Geometry& g, const Pad& pd, int64_t oy, int64_t i, int64_t j, const T* dy, const T* dx,
                       const T* mrow, Row<T>& r) {
  const T by = T(oy * g.sh - g.ph + i * g.dh), bx = T(-g.pw + j * g.dw);
  int64_t from = 0;
#ifdef MS_HAVE_AVX2_PATH
  if constexpr (std::is_same_v<T, float>)
    if (cpu_has_avx2()) from = locate_avx2<Grads>(g, pd, by, bx, dy, dx, mrow, r);
#endif
  locate_scalar<T, Grads>(g, pd, from, by, bx, dy, dx, mrow, r);
}

// The padded channels-last copy of x (B, C, H, W), in either memory order (strides in elements),
// into a buffer of the calling thread that is kept from call to call: a fresh one each call
// was paid for in page faults (the model calls this ~20 times a frame).
template <typename T>
const T* padded_copy(const Geometry& g, const Pad& pd, const T* x, const int64_t* xs, int threads) {
  static thread_local std::vector<T> xp;
  if (xp.size() < size_t(g.B * pd.image())) xp.resize(size_t(g.B * pd.image()));
  T* out = xp.data();
  run_parallel(g.B * pd.Hp, threads, [&](int64_t lo, int64_t hi) {
    for (int64_t bh = lo; bh < hi; ++bh) {
      const int64_t b = bh / pd.Hp, hp = bh % pd.Hp;
      T* dst = out + b * pd.image() + hp * pd.row();
      if (hp == 0 || hp == pd.Hp - 1) {  // the border rows
        std::fill(dst, dst + pd.row(), T(0));
        continue;
      }
      std::fill(dst, dst + pd.C, T(0));  // the border columns
      std::fill(dst + (pd.Wp - 1) * pd.C, dst + pd.row(), T(0));
      dst += pd.C;
      const T* src = x + b * xs[0] + (hp - 1) * xs[2];
      if (xs[1] == 1 && xs[3] == g.C) {  // already channels-last: one row copy
        std::copy(src, src + g.W * g.C, dst);
      } else {
        for (int64_t w = 0; w < g.W; ++w)
          for (int64_t c = 0; c < g.C; ++c) dst[w * g.C + c] = src[c * xs[1] + w * xs[3]];
      }
    }
  });
  return out;
}

// The per-pixel channel loops, with the group's channel count a compile-time constant where it
// is one of the usual ones (so that the compiler unrolls and vectorises them), else a runtime one.
template <typename T, int CG>
struct Channels {
  static void sample(int64_t cg, const T* p, int64_t C, int64_t R, T w00, T w01, T w10, T w11, T* o, int64_t ostride) {
    const int64_t n = CG > 0 ? CG : cg;
    for (int64_t c = 0; c < n; ++c)
      o[c * ostride] = w00 * p[c] + w01 * p[C + c] + w10 * p[R + c] + w11 * p[R + C + c];
  }
  // the gradients of one sample: returns Σ_c g_c ∂/∂y, ∂/∂x and the unmasked value; scatters into gp
  static void grad(int64_t cg, const T* p, T* gp, int64_t C, int64_t R, T ly, T lx, T w00, T w01, T w10, T w11,
                   const T* gc, int64_t gstride, T& sy, T& sx, T& sv) {
    const int64_t n = CG > 0 ? CG : cg;
    const T hy = T(1) - ly, hx = T(1) - lx;
    T ay = 0, ax = 0, av = 0;
    for (int64_t c = 0; c < n; ++c) {
      const T gv = gc[c * gstride];
      const T v00 = p[c], v01 = p[C + c], v10 = p[R + c], v11 = p[R + C + c];
      ay += gv * (hx * (v10 - v00) + lx * (v11 - v01));
      ax += gv * (hy * (v01 - v00) + ly * (v11 - v10));
      av += gv * (hy * (hx * v00 + lx * v01) + ly * (hx * v10 + lx * v11));
      gp[c] += gv * w00;
      gp[C + c] += gv * w01;
      gp[R + c] += gv * w10;
      gp[R + C + c] += gv * w11;
    }
    sy = ay, sx = ax, sv = av;
  }
};

#ifdef MS_HAVE_AVX2_PATH
// float with 4 or 2 channels per group (the tiny and paper presets): the group's channels of a
// neighbour are one SSE vector (SSE2 is part of x86-64, so no dispatch), the four neighbours
// four loads and the sample a vector of its channels; the compiler does not find this itself.
template <int CG>
struct SseChannels {
  static_assert(CG == 2 || CG == 4);
  static inline __m128 load(const float* p) {
    if constexpr (CG == 4) return _mm_loadu_ps(p);
    else return _mm_castpd_ps(_mm_load_sd(reinterpret_cast<const double*>(p)));
  }
  static inline void store(float* p, __m128 v) {
    if constexpr (CG == 4) _mm_storeu_ps(p, v);
    else _mm_store_sd(reinterpret_cast<double*>(p), _mm_castps_pd(v));
  }
  static inline float hsum(__m128 v) {  // the sum of the CG lanes
    if constexpr (CG == 4) v = _mm_add_ps(v, _mm_movehl_ps(v, v));
    return _mm_cvtss_f32(_mm_add_ss(v, _mm_shuffle_ps(v, v, 1)));
  }
  static inline __m128 strided(const float* g, int64_t stride) {  // g[0], g[stride], ...
    if constexpr (CG == 4) return _mm_setr_ps(g[0], g[stride], g[2 * stride], g[3 * stride]);
    else return _mm_setr_ps(g[0], g[stride], 0.f, 0.f);
  }
  static void sample(int64_t, const float* p, int64_t C, int64_t R, float w00, float w01, float w10, float w11,
                     float* o, int64_t ostride) {
    __m128 v = _mm_mul_ps(_mm_set1_ps(w00), load(p));
    v = _mm_add_ps(v, _mm_mul_ps(_mm_set1_ps(w01), load(p + C)));
    v = _mm_add_ps(v, _mm_mul_ps(_mm_set1_ps(w10), load(p + R)));
    v = _mm_add_ps(v, _mm_mul_ps(_mm_set1_ps(w11), load(p + R + C)));
    o[0] = _mm_cvtss_f32(v);
    o[ostride] = _mm_cvtss_f32(_mm_shuffle_ps(v, v, 1));
    if constexpr (CG == 4) {
      o[2 * ostride] = _mm_cvtss_f32(_mm_shuffle_ps(v, v, 2));
      o[3 * ostride] = _mm_cvtss_f32(_mm_shuffle_ps(v, v, 3));
    }
  }
  static void grad(int64_t, const float* p, float* gp, int64_t C, int64_t R, float ly, float lx, float w00, float w01,
                   float w10, float w11, const float* gc, int64_t gstride, float& sy, float& sx, float& sv) {
    const __m128 g = strided(gc, gstride);
    const __m128 v00 = load(p), v01 = load(p + C), v10 = load(p + R), v11 = load(p + R + C);
    const __m128 Ly = _mm_set1_ps(ly), Lx = _mm_set1_ps(lx);
    const __m128 Hy = _mm_set1_ps(1.f - ly), Hx = _mm_set1_ps(1.f - lx);
    const __m128 dy = _mm_add_ps(_mm_mul_ps(Hx, _mm_sub_ps(v10, v00)), _mm_mul_ps(Lx, _mm_sub_ps(v11, v01)));
    const __m128 dx = _mm_add_ps(_mm_mul_ps(Hy, _mm_sub_ps(v01, v00)), _mm_mul_ps(Ly, _mm_sub_ps(v11, v10)));
    const __m128 top = _mm_add_ps(_mm_mul_ps(Hx, v00), _mm_mul_ps(Lx, v01));
    const __m128 bot = _mm_add_ps(_mm_mul_ps(Hx, v10), _mm_mul_ps(Lx, v11));
    const __m128 val = _mm_add_ps(_mm_mul_ps(Hy, top), _mm_mul_ps(Ly, bot));
    sy = hsum(_mm_mul_ps(g, dy));
    sx = hsum(_mm_mul_ps(g, dx));
    sv = hsum(_mm_mul_ps(g, val));
    store(gp, _mm_add_ps(load(gp), _mm_mul_ps(g, _mm_set1_ps(w00))));
    store(gp + C, _mm_add_ps(load(gp + C), _mm_mul_ps(g, _mm_set1_ps(w01))));
    store(gp + R, _mm_add_ps(load(gp + R), _mm_mul_ps(g, _mm_set1_ps(w10))));
    store(gp + R + C, _mm_add_ps(load(gp + R + C), _mm_mul_ps(g, _mm_set1_ps(w11))));
  }
};
template <>
struct Channels<float, 4> : SseChannels<4> {};
template <>
struct Channels<float, 2> : SseChannels<2> {};
#endif

template <typename T, int CG>
void forward_cg(const Geometry& g, const T* x, const int64_t* xs, const T* off, const T* mask, T* cols, int threads) {
  const int64_t K = g.K(), P = g.P(), Cg = g.Cg(), n = g.ow;
  const Pad pd{g.C, g.W + 2, g.H + 2};
  const T* xp = padded_copy(g, pd, x, xs, threads);
  // one work item = one row of output pixels of one tap of one offset group of one item
  run_parallel(g.B * g.G * K * g.oh, threads, [&](int64_t lo, int64_t hi) {
    Row<T> r(n, false);
    for (int64_t item = lo; item < hi; ++item) {
      const int64_t oy = item % g.oh, k = (item / g.oh) % K, bg = item / (g.oh * K);
      const int64_t b = bg / g.G, grp = bg % g.G;
      const T* dy = off + (bg * K + k) * 2 * P + oy * g.ow;
      locate_row<T, false>(g, pd, oy, k / g.kw, k % g.kw, dy, dy + P, mask ? mask + (bg * K + k) * P + oy * g.ow : nullptr, r);
      const T* img = xp + b * pd.image() + grp * Cg;
      T* o = cols + ((b * g.C + grp * Cg) * K + k) * P + oy * g.ow;
      for (int64_t ox = 0; ox < n; ++ox)
        Channels<T, CG>::sample(Cg, img + r.base[ox], pd.C, pd.row(), r.w00[ox], r.w01[ox], r.w10[ox], r.w11[ox], o + ox, K * P);
    }
  });
}

// The logistic function in place over n values; with AVX2 eight at a time, exp by range
// reduction to [-ln2/2, ln2/2] and a degree-6 polynomial (Cephes' expf, ~1 ulp), so it stays within
// float rounding of torch.sigmoid.
template <typename T>
void sigmoid_inplace(T* v, int64_t n) {
  int64_t i = 0;
#ifdef MS_HAVE_AVX2_PATH
  if constexpr (std::is_same_v<T, float>)
    if (cpu_has_avx2()) i = sigmoid_avx2(v, n);
#endif
  for (; i < n; ++i) v[i] = T(1) / (T(1) + std::exp(-v[i]));
}

// The forward from the raw output of the offset convolution, in any memory order (strides rs,
// in elements): channels 2(grp·K + k) and 2(grp·K + k) + 1 are a tap's Δy and Δx, channel
// 2·G·K + grp·K + k its mask logit, of which the sigmoid is taken here. For inference: it saves
// the split, the sigmoid pass and, for a channels-last convolution (oneDNN's fast layout for
// these 8 -> 54 channel convolutions), the copy back to NCHW. One work item = one row of output
// pixels of one item: the raw row is first transposed into one contiguous row per channel.
template <typename T, int CG>
void forward_raw_cg(const Geometry& g, const T* x, const int64_t* xs, const T* raw, const int64_t* rs, T* cols,
                    T bound, int threads) {
  const int64_t K = g.K(), P = g.P(), Cg = g.Cg(), n = g.ow, GK = g.G * K, R = 3 * GK;
  const Pad pd{g.C, g.W + 2, g.H + 2};
  const T* xp = padded_copy(g, pd, x, xs, threads);
  run_parallel(g.B * g.oh, threads, [&](int64_t lo, int64_t hi) {
    Row<T> r(n, false);
    std::vector<T> rows(R * n);  // rows[c·n + ox] = raw[b, c, oy, ox]
    for (int64_t item = lo; item < hi; ++item) {
      const int64_t oy = item % g.oh, b = item / g.oh;
      const T* src = raw + b * rs[0] + oy * rs[2];
      for (int64_t ox = 0; ox < n; ++ox)
        for (int64_t c = 0; c < R; ++c) rows[c * n + ox] = src[c * rs[1] + ox * rs[3]];
      sigmoid_inplace(rows.data() + 2 * GK * n, GK * n);
      if (bound > T(0)) {  // b·tanh(Δ / b) = b·(2·sigmoid(2Δ / b) − 1), on the vectorised sigmoid
        T* d = rows.data();
        for (int64_t i = 0; i < 2 * GK * n; ++i) d[i] *= T(2) / bound;
        sigmoid_inplace(d, 2 * GK * n);
        for (int64_t i = 0; i < 2 * GK * n; ++i) d[i] = bound * (T(2) * d[i] - T(1));
      }
      for (int64_t grp = 0; grp < g.G; ++grp) {
        const T* img = xp + b * pd.image() + grp * Cg;
        for (int64_t k = 0; k < K; ++k) {
          const T* dy = rows.data() + 2 * (grp * K + k) * n;
          locate_row<T, false>(g, pd, oy, k / g.kw, k % g.kw, dy, dy + n, rows.data() + (2 * GK + grp * K + k) * n, r);
          T* o = cols + ((b * g.C + grp * Cg) * K + k) * P + oy * g.ow;
          for (int64_t ox = 0; ox < n; ++ox)
            Channels<T, CG>::sample(Cg, img + r.base[ox], pd.C, pd.row(), r.w00[ox], r.w01[ox], r.w10[ox], r.w11[ox],
                                    o + ox, K * P);
        }
      }
    }
  });
}

template <typename T, int CG>
void backward_cg(const Geometry& g, const T* x, const int64_t* xs, const T* off, const T* mask, const T* gcols, T* gx,
                 const int64_t* gxs, T* goff, T* gmask, int threads) {
  const int64_t K = g.K(), P = g.P(), Cg = g.Cg(), n = g.ow;
  const Pad pd{g.C, g.W + 2, g.H + 2};
  const T* xp = padded_copy(g, pd, x, xs, threads);
  static thread_local std::vector<T> gpad;  // the gradient of the padded copy (kept, as the copy is)
  gpad.assign(size_t(g.B * pd.image()), T(0));
  T* gp = gpad.data();
  // one work item = one batch item (or, with fewer items than threads, one (item, offset group)):
  // no two items write the same element
  const bool by_group = g.B < threads;
  run_parallel(by_group ? g.B * g.G : g.B, threads, [&](int64_t lo, int64_t hi) {
    Row<T> r(n, true);
    for (int64_t it = lo; it < hi; ++it) {
      const int64_t b = by_group ? it / g.G : it;
      const int64_t g_lo = by_group ? it % g.G : 0, g_hi = by_group ? g_lo + 1 : g.G;
      for (int64_t grp = g_lo; grp < g_hi; ++grp) {
        const int64_t bg = b * g.G + grp;
        const T* img = xp + b * pd.image() + grp * Cg;
        T* gimg = gp + b * pd.image() + grp * Cg;
        for (int64_t k = 0; k < K; ++k) {
          for (int64_t oy = 0; oy < g.oh; ++oy) {
            const int64_t row = oy * g.ow;
            const T* dy = off + (bg * K + k) * 2 * P + row;
            const T* mrow = mask ? mask + (bg * K + k) * P + row : nullptr;
            locate_row<T, true>(g, pd, oy, k / g.kw, k % g.kw, dy, dy + P, mrow, r);
            const T* gc = gcols + ((b * g.C + grp * Cg) * K + k) * P + row;
            T* gdy = goff + (bg * K + k) * 2 * P + row;
            T* gdx = gdy + P;
            T* gm = gmask ? gmask + (bg * K + k) * P + row : nullptr;
            for (int64_t ox = 0; ox < n; ++ox) {
              T sy, sx, sv;
              Channels<T, CG>::grad(Cg, img + r.base[ox], gimg + r.base[ox], pd.C, pd.row(), r.ly[ox], r.lx[ox],
                                    r.w00[ox], r.w01[ox], r.w10[ox], r.w11[ox], gc + ox, K * P, sy, sx, sv);
              const T mi = mrow ? mrow[ox] * r.in[ox] : r.in[ox];  // 0 for a sample outside
              gdy[ox] = mi * sy;
              gdx[ox] = mi * sx;
              if (gm) gm[ox] = r.in[ox] * sv;
            }
          }
        }
      }
    }
  });
  // the interior of the padded gradient is the input's gradient
  run_parallel(g.B * g.H, threads, [&](int64_t lo, int64_t hi) {
    for (int64_t bh = lo; bh < hi; ++bh) {
      const int64_t b = bh / g.H, h = bh % g.H;
      const T* src = gp + b * pd.image() + (h + 1) * pd.row() + pd.C;
      T* dst = gx + b * gxs[0] + h * gxs[2];
      for (int64_t w = 0; w < g.W; ++w)
        for (int64_t c = 0; c < g.C; ++c) dst[c * gxs[1] + w * gxs[3]] = src[w * g.C + c];
    }
  });
}

template <typename T>
void forward(const Geometry& g, const T* x, const int64_t* xs, const T* off, const T* mask, T* cols, int threads) {
  switch (g.Cg()) {
    case 1: return forward_cg<T, 1>(g, x, xs, off, mask, cols, threads);
    case 2: return forward_cg<T, 2>(g, x, xs, off, mask, cols, threads);
    case 4: return forward_cg<T, 4>(g, x, xs, off, mask, cols, threads);
    case 8: return forward_cg<T, 8>(g, x, xs, off, mask, cols, threads);
    default: return forward_cg<T, 0>(g, x, xs, off, mask, cols, threads);
  }
}

template <typename T>
void forward_raw(const Geometry& g, const T* x, const int64_t* xs, const T* raw, const int64_t* rs, T* cols, T bound,
                 int threads) {
  switch (g.Cg()) {
    case 1: return forward_raw_cg<T, 1>(g, x, xs, raw, rs, cols, bound, threads);
    case 2: return forward_raw_cg<T, 2>(g, x, xs, raw, rs, cols, bound, threads);
    case 4: return forward_raw_cg<T, 4>(g, x, xs, raw, rs, cols, bound, threads);
    case 8: return forward_raw_cg<T, 8>(g, x, xs, raw, rs, cols, bound, threads);
    default: return forward_raw_cg<T, 0>(g, x, xs, raw, rs, cols, bound, threads);
  }
}

template <typename T>
void backward(const Geometry& g, const T* x, const int64_t* xs, const T* off, const T* mask, const T* gcols, T* gx,
              const int64_t* gxs, T* goff, T* gmask, int threads) {
  switch (g.Cg()) {
    case 1: return backward_cg<T, 1>(g, x, xs, off, mask, gcols, gx, gxs, goff, gmask, threads);
    case 2: return backward_cg<T, 2>(g, x, xs, off, mask, gcols, gx, gxs, goff, gmask, threads);
    case 4: return backward_cg<T, 4>(g, x, xs, off, mask, gcols, gx, gxs, goff, gmask, threads);
    case 8: return backward_cg<T, 8>(g, x, xs, off, mask, gcols, gx, gxs, goff, gmask, threads);
    default: return backward_cg<T, 0>(g, x, xs, off, mask, gcols, gx, gxs, goff, gmask, threads);
  }
}

Geometry geometry(const int64_t* d) {
  return Geometry{d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7], d[8], d[9], d[10], d[11], d[12], d[13], d[14]};
}

}  // namespace

extern "C" {

// dims: B, C, H, W, G, kh, kw, sh, sw, ph, pw, dh, dw, oh, ow; xs: x's four strides in elements
// (NCHW or channels-last, or any other). offset, mask and cols are contiguous; mask may be
// null (DCNv1). cols is (B, C·K, P) with row c·K + k.
int ms_dcn_version() { return 4; }

void ms_dcn_forward_f32(const int64_t* dims, const float* x, const int64_t* xs, const float* off, const float* mask,
                        float* cols, int threads) {
  forward<float>(geometry(dims), x, xs, off, mask, cols, threads);
}
void ms_dcn_forward_f64(const int64_t* dims, const double* x, const int64_t* xs, const double* off,
                        const double* mask, double* cols, int threads) {
  forward<double>(geometry(dims), x, xs, off, mask, cols, threads);
}
// From the offset convolution's raw output (B, 3·G·K, oh, ow), strides rs in elements: Δy, Δx
// and mask logits as forward_raw_cg reads them, the offsets bounded where bound > 0; no gradients.
void ms_dcn_forward_raw_f32(const int64_t* dims, const float* x, const int64_t* xs, const float* raw,
                            const int64_t* rs, float* cols, double bound, int threads) {
  forward_raw<float>(geometry(dims), x, xs, raw, rs, cols, float(bound), threads);
}
void ms_dcn_forward_raw_f64(const int64_t* dims, const double* x, const int64_t* xs, const double* raw,
                            const int64_t* rs, double* cols, double bound, int threads) {
  forward_raw<double>(geometry(dims), x, xs, raw, rs, cols, bound, threads);
}
// gx (strides gxs) and goff are written in full, gmask too (null without a mask).
void ms_dcn_backward_f32(const int64_t* dims, const float* x, const int64_t* xs, const float* off, const float* mask,
                         const float* gcols, float* gx, const int64_t* gxs, float* goff, float* gmask, int threads) {
  backward<float>(geometry(dims), x, xs, off, mask, gcols, gx, gxs, goff, gmask, threads);
}
void ms_dcn_backward_f64(const int64_t* dims, const double* x, const int64_t* xs, const double* off,
                         const double* mask, const double* gcols, double* gx, const int64_t* gxs, double* goff,
                         double* gmask, int threads) {
  backward<double>(geometry(dims), x, xs, off, mask, gcols, gx, gxs, goff, gmask, threads);
}
}
