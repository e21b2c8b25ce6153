// Fused per-sample kernels: trilinear multi-level interpolation of corner features + the decoder
// MLPs (forward only), and whole-ray rendering with early termination. Plain C ABI (ctypes).
#include "native.h"

#include <cmath>
#include <cstring>
#ifdef __AVX__
#include <immintrin.h>
#endif

namespace {

constexpr int kMaxWidth = 128;   // widest layer supported (the Python side checks)
// 1: every layer dense and every sigmoid a libm call (the arithmetic of ABI version 2, which the
// fast paths reproduce bit for bit; set by ngel_set_reference, for the tests that check that)
int g_reference = 0;
constexpr int kMaxBlock = 64;    // samples per voxel hit supported

struct Mlp {
  int n_layers;
  const int64_t* dims;        // (n_layers + 1,)
  const float* const* wt;     // layer l: (dims[l], dims[l+1]) transposed weight (in-major)
  const float* const* w;      // layer l: (dims[l+1], dims[l]) weight as nn.Linear stores it
  const float* const* b;      // layer l: (dims[l+1],)
  int x_off, ldx;             // the first layer reads x[s * ldx + x_off ...] (a channel slice of z)
  bool finite;                // every weight of the layers after the first is finite (sparse inputs may be skipped)
};

typedef float v8 __attribute__((vector_size(32)));  // GCC vector extension (AVX2 where available)

inline v8 ld8(const float* p) { v8 r; __builtin_memcpy(&r, p, sizeof(r)); return r; }
inline void st8(float* p, v8 v) { __builtin_memcpy(p, &v, sizeof(v)); }
inline v8 relu8(v8 v) { const v8 z = {}; return v > z ? v : z; }
inline v8 bcast(float x) { return v8{x, x, x, x, x, x, x, x}; }  // one vbroadcastss (v8{} + x would add 0 first)
inline float min_f(float a, float b) { return a < b ? a : b; }  // std::fmin for a not NaN (a NaN gives b, as fmin): inlined
// a * b + c as -ffp-contract=fast compiles it where FMA exists (one rounding), else two roundings
#ifdef __FMA__
inline float fma_f(float a, float b, float c) { return __builtin_fmaf(a, b, c); }
#else
inline float fma_f(float a, float b, float c) { return a * b + c; }
#endif
// std::fmin(std::fmax(x, 0), 1) (a NaN gives 0, as fmax; -0 gives +0, as glibc's fmaxf): inlined, no libm calls
inline float clamp01(float x) { x = x > 0.f ? x : 0.f; return x < 1.f ? x : 1.f; }

typedef int vi8 __attribute__((vector_size(32)));

// bit j set where some row p < P of x (rows ldx floats apart) has x[p][j] != 0 as a bit pattern (j < 8)
template <int P>
inline unsigned nonzero_bits(const float* x, int ldx) {
  vi8 any = (vi8)ld8(x);
#pragma GCC unroll 16
  for (int p = 1; p < P; ++p) any |= (vi8)ld8(x + p * ldx);
  const vi8 nz = any != vi8{};
#ifdef __AVX__
  return (unsigned)__builtin_ia32_movmskps256((v8)nz);
#else
  unsigned bits = 0;
  for (int j = 0; j < 8; ++j) bits |= (unsigned)(nz[j] & 1) << j;
  return bits;
#endif
}

// kSetBits.v[m]: the positions of the set bits of m (< 256), ascending, then zeros
struct SetBits {
  alignas(32) int v[256][8];
  constexpr SetBits() : v() {
    for (int m = 0; m < 256; ++m) {
      int k = 0;
      for (int j = 0; j < 8; ++j)
        if (m >> j & 1) v[m][k++] = j;
    }
  }
};
constexpr SetBits kSetBits{};

inline void copy_row(float* dst, const float* src, int n) {  // n floats (whole vectors where n % 8 == 0)
  if (n % 8 == 0) {
    for (int i = 0; i < n; i += 8) st8(dst + i, ld8(src + i));
  } else {
    for (int i = 0; i < n; ++i) dst[i] = src[i];
  }
}


// y (P, 8 NV) = relu?(x (P, in) @ wt (in, 8 NV) + b) for P samples (P * NV accumulators in
// registers: independent FMA chains hide the latency); each output is b + sum_i x_i w_i in order i.
// Sparse (x >= 0, a ReLU's output, in % 8 == 0, wt finite): the inputs i where every one of the P
// samples has x_i = 0 are skipped: fma(0, w, a) = a for finite w (but for the sign of a zero a,
// which the next ReLU or the final sigmoid drops), so every output is the same float
template <int NV, int P, bool Sparse = false>
inline void layer_rows(int in, int ldx, const float* x0, const float* wt, const float* b, float* y, bool relu) {
  constexpr int O = 8 * NV;
  v8 a[P][NV];
#pragma GCC unroll 16
  for (int p = 0; p < P; ++p)
#pragma GCC unroll 16
    for (int q = 0; q < NV; ++q) a[p][q] = ld8(b + 8 * q);
  alignas(32) int idx[kMaxWidth + 8];  // the inputs summed, ascending
  int n = 0;
  if (Sparse) {  // branch-free compaction (a bit loop mispredicts): 8 slots written, popcount kept
    for (int i0 = 0; i0 < in; i0 += 8) {
      const unsigned bits = nonzero_bits<P>(x0 + i0, ldx);
      vi8 sel;
      __builtin_memcpy(&sel, kSetBits.v[bits], sizeof(sel));
      sel += i0;
      __builtin_memcpy(idx + n, &sel, sizeof(sel));
      n += __builtin_popcount(bits);
    }
  }
  for (int j = 0; j < (Sparse ? n : in); ++j) {
    const int i = Sparse ? idx[j] : j;
    const float* wi = wt + i * O;
#pragma GCC unroll 16
    for (int p = 0; p < P; ++p) {
      const v8 u = bcast(x0[p * ldx + i]);
#pragma GCC unroll 16
      for (int q = 0; q < NV; ++q) a[p][q] += u * ld8(wi + 8 * q);
    }
  }
#pragma GCC unroll 16
  for (int p = 0; p < P; ++p)
#pragma GCC unroll 16
    for (int q = 0; q < NV; ++q) st8(y + p * O + 8 * q, relu ? relu8(a[p][q]) : a[p][q]);
}

// y (S, 8 NV) = relu?(x (S, in) @ wt (in, 8 NV) + b), P samples at a time, the rest one by one
template <int NV, int P, bool Sparse = false>
inline void layer_fixed(int S, int in, int ldx, const float* x, const float* wt, const float* b, float* y, bool relu) {
  constexpr int O = 8 * NV;
  int s = 0;
  for (; s + P <= S; s += P) layer_rows<NV, P, Sparse>(in, ldx, x + s * ldx, wt, b, y + s * O, relu);
  for (; s < S; ++s) layer_rows<NV, 1, Sparse>(in, ldx, x + s * ldx, wt, b, y + s * O, relu);
}

// 32 outputs (NV = 4): blocks of 3 samples (12 chains: the 4-cycle FMA latency is not the bound,
// as it is with 8), the rest in blocks of 2 (S = 3k + 1 as 3(k - 1) + 2 + 2), so no sample runs alone
template <bool Sparse = false>
inline void layer_32(int S, int in, int ldx, const float* x, const float* wt, const float* b, float* y, bool relu) {
  if (Sparse) {  // blocks of 2 (8 chains: 12 accumulators, 4 weight vectors and u would not fit in 16 registers)
    int s = 0;
    for (; s + 2 <= S; s += 2) layer_rows<4, 2, true>(in, ldx, x + s * ldx, wt, b, y + s * 32, relu);
    if (s < S) layer_rows<4, 1, true>(in, ldx, x + s * ldx, wt, b, y + s * 32, relu);
    return;
  }
  int n3 = S / 3;
  if (S % 3 == 1 && n3 > 0) --n3;
  int s = 0;
  for (int j = 0; j < n3; ++j, s += 3) layer_rows<4, 3, Sparse>(in, ldx, x + s * ldx, wt, b, y + s * 32, relu);
  for (; s + 2 <= S; s += 2) layer_rows<4, 2, Sparse>(in, ldx, x + s * ldx, wt, b, y + s * 32, relu);
  if (s < S) layer_rows<4, 1, Sparse>(in, ldx, x + s * ldx, wt, b, y + s * 32, relu);
}

inline float hsum8(v8 v) {
  float r = 0.f;
  float t[8];
  st8(t, v);
  r = ((t[0] + t[1]) + (t[2] + t[3])) + ((t[4] + t[5]) + (t[6] + t[7]));
  return r;
}

// narrow output (out < 8), in = 8 NI: per sample and output a dot product over NI vectors, its
// 8 lanes summed as hsum8 sums them (with AVX: 8 samples' sums at once, by the same pairs)
template <int NI>
inline void layer_narrow(int S, int ldx, int out, const float* x, const float* w, const float* b, float* y, bool relu) {
  constexpr int IN = 8 * NI;
  int s = 0;
#ifdef __AVX__
  for (; s + 8 <= S; s += 8) {
    for (int j = 0; j < out; ++j) {
      const float* wj = w + j * IN;
      __m256 a[8];
#pragma GCC unroll 8
      for (int p = 0; p < 8; ++p) {
        const float* xs = x + (s + p) * ldx;
        v8 acc = ld8(xs) * ld8(wj);
#pragma GCC unroll 16
        for (int q = 1; q < NI; ++q) acc += ld8(xs + 8 * q) * ld8(wj + 8 * q);
        a[p] = (__m256)acc;
      }
      // lane sums ((t0 + t1) + (t2 + t3)) + ((t4 + t5) + (t6 + t7)) of the 8 samples
      const __m256 g0 = _mm256_hadd_ps(_mm256_hadd_ps(a[0], a[1]), _mm256_hadd_ps(a[2], a[3]));
      const __m256 g1 = _mm256_hadd_ps(_mm256_hadd_ps(a[4], a[5]), _mm256_hadd_ps(a[6], a[7]));
      const __m128 r0 = _mm_add_ps(_mm256_castps256_ps128(g0), _mm256_extractf128_ps(g0, 1));
      const __m128 r1 = _mm_add_ps(_mm256_castps256_ps128(g1), _mm256_extractf128_ps(g1, 1));
      alignas(32) float v[8];
      _mm256_store_ps(v, _mm256_add_ps(_mm256_set_m128(r1, r0), _mm256_set1_ps(b[j])));
      for (int p = 0; p < 8; ++p) y[(s + p) * out + j] = relu && v[p] < 0.f ? 0.f : v[p];
    }
  }
#endif
  for (; s < S; ++s) {
    const float* xs = x + s * ldx;
    v8 xv[NI];
#pragma GCC unroll 16
    for (int q = 0; q < NI; ++q) xv[q] = ld8(xs + 8 * q);
    for (int j = 0; j < out; ++j) {
      const float* wj = w + j * IN;
      v8 acc = xv[0] * ld8(wj);
#pragma GCC unroll 16
      for (int q = 1; q < NI; ++q) acc += xv[q] * ld8(wj + 8 * q);
      const float v = hsum8(acc) + b[j];
      y[s * out + j] = relu && v < 0.f ? 0.f : v;
    }
  }
}

inline void layer_generic(int S, int in, int ldx, int out, const float* x, const float* w, const float* wt, const float* b,
                          float* y, bool relu) {
  if (out < 8) {  // narrow output: dot products over the input
    for (int s = 0; s < S; ++s) {
      const float* xs = x + s * ldx;
      for (int j = 0; j < out; ++j) {
        const float* wj = w + j * in;
        float acc = 0.f;
        for (int i = 0; i < in; ++i) acc += xs[i] * wj[i];
        acc += b[j];
        y[s * out + j] = relu && acc < 0.f ? 0.f : acc;
      }
    }
    return;
  }
  for (int s = 0; s < S; ++s) {
    float* ys = y + s * out;
    for (int j = 0; j < out; ++j) ys[j] = b[j];
    const float* xs = x + s * ldx;
    for (int i = 0; i < in; ++i) {
      const float xi = xs[i];
      const float* wi = wt + i * out;
      for (int j = 0; j < out; ++j) ys[j] += xi * wi[j];
    }
    if (relu) for (int j = 0; j < out; ++j) ys[j] = ys[j] > 0.f ? ys[j] : 0.f;
  }
}

// y (S, o) = relu?(x (S, in) @ wt + b) with wt (in, o) and w (o, in) the same weight in both layouts;
// sparse: x is a ReLU's output and wt finite (layer_rows skips the inputs that are 0 in a whole block)
inline void layer(int S, int in, int o, const float* x, const float* wt, const float* w, const float* b, float* y, bool relu,
                  int ldx = 0, bool sparse = false) {
  if (ldx == 0) ldx = in;  // x rows: ldx floats apart (the first layer reads a slice of z)
  sparse = sparse && in % 8 == 0 && !g_reference;
  if (o == 32) (sparse ? layer_32<true> : layer_32<false>)(S, in, ldx, x, wt, b, y, relu);
  else if (o == 64) (sparse ? layer_fixed<8, 1, true> : layer_fixed<8, 1, false>)(S, in, ldx, x, wt, b, y, relu);
  else if (o == 16) (sparse ? layer_fixed<2, 4, true> : layer_fixed<2, 4, false>)(S, in, ldx, x, wt, b, y, relu);
  else if (o == 8) (sparse ? layer_fixed<1, 8, true> : layer_fixed<1, 8, false>)(S, in, ldx, x, wt, b, y, relu);
  else if (o < 8 && in == 32) layer_narrow<4>(S, ldx, o, x, w, b, y, relu);
  else if (o < 8 && in == 64) layer_narrow<8>(S, ldx, o, x, w, b, y, relu);
  else if (o < 8 && in == 16) layer_narrow<2>(S, ldx, o, x, w, b, y, relu);
  else if (o < 8 && in == 8) layer_narrow<1>(S, ldx, o, x, w, b, y, relu);
  else layer_generic(S, in, ldx, o, x, w, wt, b, y, relu);
}

// x (S, dims[0]) -> out (S, dims[n]) before the final sigmoid
inline void mlp_block(const Mlp& m, int S, const float* x, float* out) {
  alignas(64) float buf[2][kMaxBlock * kMaxWidth];
  const float* cur = x + m.x_off;
  for (int l = 0; l < m.n_layers; ++l) {
    const int in = (int)m.dims[l], o = (int)m.dims[l + 1];
    const bool last = l == m.n_layers - 1;
    float* y = last ? out : buf[l & 1];
    layer(S, in, o, cur, m.wt[l], m.w[l], m.b[l], y, !last, l ? in : m.ldx, l > 0 && m.finite);
    cur = y;
  }
}

inline float sigmoid(float x) { return 1.0f / (1.0f + std::exp(-x)); }

// y[i] = sigmoid(x[i]) for i < n, the same floats as sigmoid(): eight at a time where the vector
// expf below reproduces the libm's bit for bit (checked once per process on a spread of inputs),
// else (or for the tail, and for |x| in the libm's special-case range) one by one
void sigmoid_n(const float* x, float* y, int n);

#if defined(__AVX2__) && defined(__FMA__)
// glibc's expf (sysdeps/ieee754/flt-32/e_expf.c, the FMA build that x86-64 CPUs with FMA run:
// 2^(k/32) from a 32-entry table times a cubic in double) for 4 lanes; lanes in its special-case
// range (|x| >~ 88, inf, NaN) are flagged in *special and left to the scalar call
alignas(32) const uint64_t kExp2fTab[32] = {
    0x3ff0000000000000, 0x3fefd9b0d3158574, 0x3fefb5586cf9890f, 0x3fef9301d0125b51, 0x3fef72b83c7d517b,
    0x3fef54873168b9aa, 0x3fef387a6e756238, 0x3fef1e9df51fdee1, 0x3fef06fe0a31b715, 0x3feef1a7373aa9cb,
    0x3feedea64c123422, 0x3feece086061892d, 0x3feebfdad5362a27, 0x3feeb42b569d4f82, 0x3feeab07dd485429,
    0x3feea47eb03a5585, 0x3feea09e667f3bcd, 0x3fee9f75e8ec5f74, 0x3feea11473eb0187, 0x3feea589994cce13,
    0x3feeace5422aa0db, 0x3feeb737b0cdc5e5, 0x3feec49182a3f090, 0x3feed503b23e255d, 0x3feee89f995ad3ad,
    0x3feeff76f2fb5e47, 0x3fef199bdd85529c, 0x3fef3720dcef9069, 0x3fef5818dcfba487, 0x3fef7c97337b9b5f,
    0x3fefa4afa2a490da, 0x3fefd0765b6e4540};

inline __m256d as_pd(uint64_t u) { double d; __builtin_memcpy(&d, &u, 8); return _mm256_set1_pd(d); }

inline __m128 expf4(__m128 x) {
  const __m256d inv_ln2_n = as_pd(0x40471547652b82feull), shift = as_pd(0x4338000000000000ull);
  const __m256d c0 = as_pd(0x3ebc6af84b912394ull), c1 = as_pd(0x3f2ebfce50fac4f3ull), c2 = as_pd(0x3f962e42ff0c52d6ull);
  const __m256d xd = _mm256_cvtps_pd(x);
  const __m256d z = _mm256_fmadd_pd(inv_ln2_n, xd, shift);
  const __m256i ki = _mm256_castpd_si256(z);
  const __m256d kd = _mm256_sub_pd(z, shift);
  const __m256d r = _mm256_fmsub_pd(inv_ln2_n, xd, kd);
  const __m256i tab = _mm256_i64gather_epi64((const long long*)kExp2fTab, _mm256_and_si256(ki, _mm256_set1_epi64x(31)), 8);
  const __m256d sc = _mm256_castsi256_pd(_mm256_add_epi64(tab, _mm256_slli_epi64(ki, 47)));
  const __m256d p = _mm256_fmadd_pd(c0, r, c1);
  const __m256d r2 = _mm256_mul_pd(r, r);
  __m256d q = _mm256_fmadd_pd(r, c2, _mm256_set1_pd(1.0));
  q = _mm256_fmadd_pd(p, r2, q);
  return _mm256_cvtpd_ps(_mm256_mul_pd(q, sc));
}

inline void sigmoid8(const float* x, float* y) {
  const __m256 nx = _mm256_xor_ps(_mm256_loadu_ps(x), _mm256_set1_ps(-0.0f));
  const __m256 e = _mm256_set_m128(expf4(_mm256_extractf128_ps(nx, 1)), expf4(_mm256_castps256_ps128(nx)));
  const __m256 one = _mm256_set1_ps(1.0f);
  _mm256_storeu_ps(y, _mm256_div_ps(one, _mm256_add_ps(one, e)));
}

// lanes outside glibc's main path ((bits >> 20) & 0x7ff > 0x42a): those get the scalar call
inline bool special8(const float* x) {
  const __m256i top = _mm256_and_si256(_mm256_srli_epi32(_mm256_castps_si256(_mm256_loadu_ps(x)), 20), _mm256_set1_epi32(0x7ff));
  return !_mm256_testz_si256(_mm256_cmpgt_epi32(top, _mm256_set1_epi32(0x42a)), _mm256_set1_epi32(-1));
}

bool vector_sigmoid_ok() {  // the vector path against the scalar one (libm) on 2^20 + 2 inputs
  alignas(32) float x[8], a[8];
  for (uint32_t i = 0; i < (1u << 17); ++i) {
    for (int j = 0; j < 8; ++j) {
      const uint32_t u = (i * 8 + j) * 4093u;  // a spread over every exponent and both signs
      __builtin_memcpy(&x[j], &u, 4);
      if ((i * 8 + j) % 2 == 0) x[j] = (float)((int)(i * 8 + j) - (1 << 19)) * (100.0f / (1 << 19));  // dense in [-100, 100]
    }
    if (special8(x)) continue;
    sigmoid8(x, a);
    for (int j = 0; j < 8; ++j) {
      const float b = sigmoid(x[j]);
      if (__builtin_memcmp(&a[j], &b, 4) != 0) return false;
    }
  }
  return true;
}

void sigmoid_n(const float* x, float* y, int n) {
  static const bool ok = vector_sigmoid_ok();  // thread-safe one-time initialisation
  int i = 0;
  if (ok && !g_reference)
    for (; i + 8 <= n; i += 8) {
      if (special8(x + i)) for (int j = 0; j < 8; ++j) y[i + j] = sigmoid(x[i + j]);
      else sigmoid8(x + i, y + i);
    }
  for (; i < n; ++i) y[i] = sigmoid(x[i]);
}
#else
void sigmoid_n(const float* x, float* y, int n) { for (int i = 0; i < n; ++i) y[i] = sigmoid(x[i]); }
#endif

struct Feat {
  int n_levels, dim;
  const float* weight;     // (N_corners, dim)
  const int64_t* rows;     // (N_vox, 8 * n_levels)
  const float* sub;        // (N_vox, n_levels, 3)
};

// cache prefetches (no effect on results): voxel v's corner-row entries, and the feature rows
// (of `table`: the features or their gradient, both (N_corners, dim)) its corners name
inline void prefetch_rows(const Feat& f, int64_t v) {
  const int64_t* rows = f.rows + v * 8 * f.n_levels;
  for (int c = 0; c < 8 * f.n_levels; c += 8) __builtin_prefetch(rows + c);
}
inline void prefetch_corners(const Feat& f, int64_t v, const float* table) {
  const int64_t* rows = f.rows + v * 8 * f.n_levels;
  for (int c = 0; c < 8 * f.n_levels; ++c) __builtin_prefetch(table + rows[c] * f.dim);
}

// D = 8: one corner feature row is one v8; the voxel's 8 corners stay in registers. The corner
// weights are computed 8 samples at a time (the same float operations per sample as one by one)
inline void interp8(const Feat& f, int64_t v, int S, const float* ux, const float* uy, const float* uz, float* z) {
  const int64_t* rows = f.rows + v * 8 * f.n_levels;
  const float* sub = f.sub + v * 3 * f.n_levels;
  const bool multi = f.n_levels > 1;
  const int SV = (S + 7) & ~7;
  alignas(32) float p[3][kMaxBlock];  // u, padded to whole vectors (the pad lanes' weights are not used)
  for (int s = 0; s < SV; ++s) {
    p[0][s] = s < S ? ux[s] : 0.f; p[1][s] = s < S ? uy[s] : 0.f; p[2][s] = s < S ? uz[s] : 0.f;
  }
  alignas(32) float wc[8][kMaxBlock];  // corner c's weight per sample
  const v8 one = bcast(1.0f);
  for (int j = 0; j < f.n_levels; ++j) {
    v8 fc[8];
#pragma GCC unroll 8
    for (int c = 0; c < 8; ++c) fc[c] = ld8(f.weight + rows[8 * j + c] * 8);
    const v8 scale = bcast(1.0f / (float)(1 << j));
    const v8 sx = bcast(sub[3 * j]), sy = bcast(sub[3 * j + 1]), sz = bcast(sub[3 * j + 2]);
    for (int s0 = 0; s0 < SV; s0 += 8) {
      v8 x1 = ld8(p[0] + s0), y1 = ld8(p[1] + s0), z1 = ld8(p[2] + s0);
      if (multi) { x1 = (sx + x1) * scale; y1 = (sy + y1) * scale; z1 = (sz + z1) * scale; }
      const v8 x0 = one - x1, y0 = one - y1, z0 = one - z1;
      const v8 a0 = x0 * y0, a1 = x0 * y1, a2 = x1 * y0, a3 = x1 * y1;
      st8(wc[0] + s0, a0 * z0); st8(wc[1] + s0, a0 * z1); st8(wc[2] + s0, a1 * z0); st8(wc[3] + s0, a1 * z1);
      st8(wc[4] + s0, a2 * z0); st8(wc[5] + s0, a2 * z1); st8(wc[6] + s0, a3 * z0); st8(wc[7] + s0, a3 * z1);
    }
    for (int s = 0; s < S; ++s) {
      v8 acc = j ? ld8(z + 8 * s) : v8{};
      acc += wc[0][s] * fc[0]; acc += wc[1][s] * fc[1]; acc += wc[2][s] * fc[2]; acc += wc[3][s] * fc[3];
      acc += wc[4][s] * fc[4]; acc += wc[5][s] * fc[5]; acc += wc[6][s] * fc[6]; acc += wc[7][s] * fc[7];
      st8(z + 8 * s, acc);
    }
  }
}

// z (S, dim) at local coords u (3 separate arrays of S) of finest voxel v
inline void interp_block(const Feat& f, int64_t v, int S, const float* ux, const float* uy, const float* uz, float* z) {
  if (f.dim == 8) return interp8(f, v, S, ux, uy, uz, z);
  const int D = f.dim;
  std::memset(z, 0, sizeof(float) * S * D);
  const int64_t* rows = f.rows + v * 8 * f.n_levels;
  const float* sub = f.sub + v * 3 * f.n_levels;
  for (int j = 0; j < f.n_levels; ++j) {
    const float scale = 1.0f / (float)(1 << j);
    for (int s = 0; s < S; ++s) {
      float x1 = ux[s], y1 = uy[s], z1 = uz[s];
      if (f.n_levels > 1) { x1 = (sub[3 * j] + x1) * scale; y1 = (sub[3 * j + 1] + y1) * scale; z1 = (sub[3 * j + 2] + z1) * scale; }
      const float x0 = 1 - x1, y0 = 1 - y1, z0 = 1 - z1;
      const float a[4] = {x0 * y0, x0 * y1, x1 * y0, x1 * y1};
      for (int c = 0; c < 8; ++c) {
        const float wc = a[c >> 1] * ((c & 1) ? z1 : z0);
        const float* fr = f.weight + rows[8 * j + c] * D;
        for (int d = 0; d < D; ++d) z[s * D + d] += wc * fr[d];
      }
    }
  }
}

}  // namespace

struct MlpArgs {  // mirrored by ctypes in ngel/native/ops.py
  int64_t n_layers;
  const int64_t* dims;
  const float* wt[16];
  const float* w[16];
  const float* b[16];
  int64_t x_off, ldx;
};

struct FeatArgs {
  int64_t n_levels, dim;
  const float* weight;
  const int64_t* rows;
  const float* sub;
};

struct TreeArgs {
  int64_t depth, start_level;
  const int64_t* n_nodes;
  const int32_t* children[32];
  const float* bmin[33];
  const float* size;
};

namespace {
Mlp to_mlp(const MlpArgs& a) {
  bool finite = true;
  for (int64_t l = 1; l < a.n_layers; ++l)
    for (int64_t i = 0; i < a.dims[l] * a.dims[l + 1]; ++i) finite = finite && std::isfinite(a.wt[l][i]);
  return Mlp{(int)a.n_layers, a.dims, a.wt, a.w, a.b, (int)a.x_off, (int)a.ldx, finite};
}
Feat to_feat(const FeatArgs& a) { return Feat{(int)a.n_levels, (int)a.dim, a.weight, a.rows, a.sub}; }
Tree to_tree(const TreeArgs& a) { return Tree{(int)a.depth, (int)a.start_level, a.n_nodes, a.children, a.bmin, a.size}; }
}  // namespace

extern "C" {

int ngel_abi_version() { return 3; }

// on != 0: the reference arithmetic (dense layers, libm sigmoids) until called again with 0
void ngel_set_reference(int64_t on) { g_reference = on != 0; }

// y (n,) = sigmoid(x (n,)) as the kernels compute it (the vector path where it serves)
void ngel_sigmoid(int64_t n, const float* x, float* y) {
  for (int64_t i = 0; i < n; i += 1 << 20) sigmoid_n(x + i, y + i, (int)(n - i < (1 << 20) ? n - i : 1 << 20));
}

// All finest voxels crossed by rays [t_near, t_far] (ray-grouped, front to back). Writes at most
// cap hits; returns the number of hits (> cap: nothing past cap was written, call again).
int64_t ngel_traverse(const TreeArgs* ta, int64_t n, const float* o, const float* d, const float* tn, const float* tf,
                      int64_t cap, int64_t* ray_out, int64_t* vox_out, float* tin_out, float* tout_out) {
  const Tree tr = to_tree(*ta);
  int64_t h = 0;
  RayCursor c;
  for (int64_t r = 0; r < n; ++r) {
    cursor_init(tr, c, o + 3 * r, d + 3 * r, tn[r], tf[r]);
    int64_t v; float a, b;
    while (cursor_next(tr, c, &v, &a, &b)) {
      if (h < cap) { ray_out[h] = r; vox_out[h] = v; tin_out[h] = a; tout_out[h] = b; }
      ++h;
    }
  }
  return h;
}

// Occupancy (H * K,) of K samples in each of H hits: voxel (H,), u (H, 3, K) local coordinates.
void ngel_occupancy(const FeatArgs* fa, const MlpArgs* ma, int64_t H, int64_t K, const int64_t* voxel, const float* u,
                    float* occ) {
  const Feat f = to_feat(*fa);
  const Mlp m = to_mlp(*ma);
  alignas(64) float z[kMaxBlock * kMaxWidth];
  float o[kMaxBlock * 8];
  for (int64_t h = 0; h < H; ++h) {
    const float* uh = u + h * 3 * K;
    interp_block(f, voxel[h], (int)K, uh, uh + K, uh + 2 * K, z);
    mlp_block(m, (int)K, z, o);
    sigmoid_n(o, occ + h * K, (int)K);
  }
}

// ngel_occupancy over ray-grouped hits (hit_ray (H,) non-decreasing) with early termination: once
// a ray's transmittance prod (1 - o) is below min_transmittance after a hit, its later hits are
// not decoded and get occupancy 0 (their weights are below min_transmittance whatever they are).
void ngel_occupancy_stop(const FeatArgs* fa, const MlpArgs* ma, int64_t H, int64_t K, const int64_t* voxel,
                         const float* u, const int64_t* hit_ray, float min_transmittance, float* occ) {
  const Feat f = to_feat(*fa);
  const Mlp m = to_mlp(*ma);
  const double log_min = min_transmittance > 0 ? std::log((double)min_transmittance) : -INFINITY;
  const float clamp_hi = (float)(1.0 - 1e-6);
  alignas(64) float z[kMaxBlock * kMaxWidth];
  float o[kMaxBlock * 8];
  double log_t = 0.0;
  for (int64_t h = 0; h < H; ++h) {
    if (h == 0 || hit_ray[h] != hit_ray[h - 1]) log_t = 0.0;
    if (log_t <= log_min) {
      for (int64_t k = 0; k < K; ++k) occ[h * K + k] = 0.f;
      continue;
    }
    const float* uh = u + h * 3 * K;
    interp_block(f, voxel[h], (int)K, uh, uh + K, uh + 2 * K, z);
    mlp_block(m, (int)K, z, o);
    sigmoid_n(o, o, (int)K);
    for (int64_t k = 0; k < K; ++k) {
      const float oo = o[k];
      occ[h * K + k] = oo;
      log_t += (double)std::log1p(-min_f(oo, clamp_hi));
    }
  }
}

// Whole-ray rendering (no grad): traversal of [near, far], K stratum-midpoint samples per voxel
// hit, occupancy as alpha, colour decoded where the weight exceeds min_weight, the ray stops after
// the hit where its transmittance falls below min_transmittance (0: never).
// Outputs per ray: depth, acc, rgb (3), var_sum (sum o(1-o)), n_dec (samples decoded).
void ngel_render(const TreeArgs* ta, const FeatArgs* fa, const MlpArgs* occ_a, const MlpArgs* col_a, int64_t n,
                 const float* o, const float* d, float near, float far, int64_t K, float voxel_size_inv,
                 float min_transmittance, float min_weight, float* depth, float* acc, float* rgb, float* var_sum,
                 int64_t* n_dec) {
  const Tree tr = to_tree(*ta);
  const Feat f = to_feat(*fa);
  const Mlp mo = to_mlp(*occ_a), mc = to_mlp(*col_a);
  const double t_min = min_transmittance > 0 ? (double)min_transmittance : -1.0;  // stop once T <= t_min
  const float clamp_hi = (float)(1.0 - 1e-6);
  const float* bmin_f = tr.bmin[tr.depth];
  alignas(64) float z[kMaxBlock * kMaxWidth];
  alignas(64) float zc[kMaxBlock * kMaxWidth];
  float oc[kMaxBlock], so[kMaxBlock], cc[kMaxBlock * 8], wk[kMaxBlock], ux[kMaxBlock], uy[kMaxBlock], uz[kMaxBlock], ts[kMaxBlock];
  float frac[kMaxBlock];  // stratum midpoints in [0, 1]
  for (int k = 0; k < K; ++k) frac[k] = ((float)k + 0.5f) / (float)K;
  RayCursor c;
  for (int64_t r = 0; r < n; ++r) {
    const float* ro = o + 3 * r;
    const float* rd = d + 3 * r;
    cursor_init(tr, c, ro, rd, near, far);
    double trans = 1.0;  // transmittance, a running product in double
    float dep = 0.f, ac = 0.f, vs = 0.f, cr = 0.f, cg = 0.f, cb = 0.f;
    int64_t nd = 0;
    int64_t v; float t_in, t_out;
    while (trans > t_min && cursor_next(tr, c, &v, &t_in, &t_out)) {
      const float* vm = bmin_f + 3 * v;
      const float ax = (ro[0] - vm[0]) * voxel_size_inv, ay = (ro[1] - vm[1]) * voxel_size_inv, az = (ro[2] - vm[2]) * voxel_size_inv;
      const float bx = rd[0] * voxel_size_inv, by = rd[1] * voxel_size_inv, bz = rd[2] * voxel_size_inv;
      for (int k = 0; k < K; ++k) {
        const float t = t_in + frac[k] * (t_out - t_in);
        ts[k] = t;
        ux[k] = clamp01(ax + bx * t);
        uy[k] = clamp01(ay + by * t);
        uz[k] = clamp01(az + bz * t);
      }
      interp_block(f, v, (int)K, ux, uy, uz, z);
      mlp_block(mo, (int)K, z, oc);
      sigmoid_n(oc, so, (int)K);
      int nk = 0;
      for (int k = 0; k < K; ++k) {
        const float oo = so[k];
        const float w = (float)trans * oo;
        trans *= 1.0 - (double)min_f(oo, clamp_hi);
        dep += w * ts[k];
        ac += w;
        vs += oo * (1 - oo);
        if (w > min_weight) {  // colour only where the weight matters
          copy_row(zc + nk * f.dim, z + k * f.dim, f.dim);
          wk[nk++] = w;
        }
      }
      if (nk) {
        mlp_block(mc, nk, zc, cc);
        sigmoid_n(cc, cc, 3 * nk);
        for (int q = 0; q < nk; ++q) {  // fused as GCC contracts the sum of earlier versions (sigmoid inline)
          cr = fma_f(wk[q], cc[3 * q], cr); cg = fma_f(wk[q], cc[3 * q + 1], cg); cb = fma_f(wk[q], cc[3 * q + 2], cb);
        }
      }
      nd += K;
    }
    depth[r] = dep; acc[r] = ac; var_sum[r] = vs; n_dec[r] = nd;
    rgb[3 * r] = cr; rgb[3 * r + 1] = cg; rgb[3 * r + 2] = cb;
  }
}

}  // extern "C"

// ---------------------------------------------------------------------------- training decode
namespace {

constexpr int kB = 32;  // samples per block in the training kernels (32: half the weight-gradient loads and
                        // stores of 16; ~2 % of an iteration at M = 1000, one thread)
constexpr int kBiasChunk = 16;  // bias gradients are summed in chunks of this many samples
alignas(64) const float kZeros[kMaxWidth] = {};

// forward of a block of B samples keeping every layer's output: acts + l * kB * kMaxWidth is (B, dims[l+1])
inline void mlp_forward_keep(const Mlp& m, int B, const float* x, float* acts) {
  const float* cur = x + m.x_off;
  for (int l = 0; l < m.n_layers; ++l) {
    float* y = acts + l * kB * kMaxWidth;
    layer(B, (int)m.dims[l], (int)m.dims[l + 1], cur, m.wt[l], m.w[l], m.b[l], y, l < m.n_layers - 1,
          l ? (int)m.dims[l] : m.ldx, l > 0 && m.finite);
    cur = y;
  }
}

// gW (o, 8 NV) += sum_b g (B, o)[b, j] x (B, 8 NV)[b]; JB rows of gW stay in registers. gb (o) +=
// sum_b g[b, j], summed per kBiasChunk samples (the rounding of the blocks of 16 samples of earlier
// versions, whatever kB is)
template <int NV, int JB>
inline void outer_fixed(int B, int o, int ldg, const float* g, const float* x, int ldx, float* gW, float* gb) {
  constexpr int I = 8 * NV;
  int j = 0;
  for (; j + JB <= o; j += JB) {
    v8 a[JB][NV];
    float sb[JB];
#pragma GCC unroll 16
    for (int r = 0; r < JB; ++r) {
      sb[r] = 0.f;
#pragma GCC unroll 16
      for (int q = 0; q < NV; ++q) a[r][q] = ld8(gW + (j + r) * I + 8 * q);
    }
    for (int b0 = 0; b0 < B; b0 += kBiasChunk) {
      const int b1 = B - b0 < kBiasChunk ? B : b0 + kBiasChunk;
      for (int b = b0; b < b1; ++b) {
        v8 xv[NV];
#pragma GCC unroll 16
        for (int q = 0; q < NV; ++q) xv[q] = ld8(x + b * ldx + 8 * q);
#pragma GCC unroll 16
        for (int r = 0; r < JB; ++r) {
          const float gj = g[b * ldg + j + r];
          sb[r] += gj;
          const v8 gv = bcast(gj);
#pragma GCC unroll 16
          for (int q = 0; q < NV; ++q) a[r][q] += gv * xv[q];
        }
      }
#pragma GCC unroll 16
      for (int r = 0; r < JB; ++r) { gb[j + r] += sb[r]; sb[r] = 0.f; }
    }
#pragma GCC unroll 16
    for (int r = 0; r < JB; ++r)
#pragma GCC unroll 16
      for (int q = 0; q < NV; ++q) st8(gW + (j + r) * I + 8 * q, a[r][q]);
  }
  if (JB > 1 && j < o) outer_fixed<NV, 1>(B, o - j, ldg, g + j, x, ldx, gW + j * I, gb + j);
}

inline void outer(int B, int o, int in, const float* g, const float* x, int ldx, float* gW, float* gb) {
  if (in == 32) return outer_fixed<4, 2>(B, o, o, g, x, ldx, gW, gb);
  if (in == 8) return outer_fixed<1, 8>(B, o, o, g, x, ldx, gW, gb);
  if (in == 16) return outer_fixed<2, 4>(B, o, o, g, x, ldx, gW, gb);
  if (in == 64) return outer_fixed<8, 1>(B, o, o, g, x, ldx, gW, gb);
  for (int j = 0; j < o; ++j)
    for (int b = 0; b < B; ++b) {
      const float gj = g[b * o + j];
      gb[j] += gj;
      for (int i = 0; i < in; ++i) gW[j * in + i] += gj * x[b * ldx + i];
    }
}

// backward of one MLP for B kept samples with stored activations (layer l's output rows at act[l],
// contiguous (B, dims[l+1])); g_out (B, dims[n]) w.r.t. the pre-sigmoid output; accumulates the
// parameter gradients into gp, writes g_x (B, dims[0])
inline void mlp_backward_stored(const Mlp& m, int B, const float* x, const float* const* act, const float* g_out,
                                float* gp, float* g_x) {
  alignas(64) float gbuf[2][kB * kMaxWidth];
  const int n = m.n_layers;
  int64_t off[17];
  off[0] = 0;
  for (int l = 0; l < n; ++l) off[l + 1] = off[l] + m.dims[l + 1] * m.dims[l] + m.dims[l + 1];
  const float* g = g_out;
  for (int l = n - 1; l >= 0; --l) {
    const int in = (int)m.dims[l], o = (int)m.dims[l + 1];
    const float* xin = l ? act[l - 1] : x + m.x_off;
    float* gW = gp + off[l];
    outer(B, o, in, g, xin, l ? in : m.ldx, gW, gW + (int64_t)o * in);
    if (l == 0 && g_x == nullptr) break;
    float* gx = l ? gbuf[l & 1] : g_x;
    layer(B, o, in, g, m.w[l], m.wt[l], kZeros, gx, false);
    if (l) for (int q = 0; q < B * in; ++q) gx[q] = xin[q] > 0.f ? gx[q] : 0.f;
    g = gx;
  }
}

// backward of one MLP for a block: g_out (B, dims[n]) w.r.t. the pre-sigmoid output; accumulates
// the parameter gradients into gp (per layer gW (out, in) then gb (out)); writes g_x (B, dims[0]);
// acts + l * kB * kMaxWidth is layer l's output (B, dims[l+1]) (mlp_forward_keep)
inline void mlp_backward(const Mlp& m, int B, const float* x, const float* acts, const float* g_out, float* gp, float* g_x) {
  const float* act[16];
  for (int l = 0; l + 1 < m.n_layers; ++l) act[l] = acts + l * kB * kMaxWidth;
  mlp_backward_stored(m, B, x, act, g_out, gp, g_x);
}

// trilinear weights of all levels for one sample: w (n_levels * 8)
inline void corner_weights(const Feat& f, int64_t v, float ux, float uy, float uz, float* w) {
  const float* sub = f.sub + v * 3 * f.n_levels;
  for (int j = 0; j < f.n_levels; ++j) {
    float x1 = ux, y1 = uy, z1 = uz;
    if (f.n_levels > 1) {
      const float scale = 1.0f / (float)(1 << j);
      x1 = (sub[3 * j] + x1) * scale; y1 = (sub[3 * j + 1] + y1) * scale; z1 = (sub[3 * j + 2] + z1) * scale;
    }
    const float x0 = 1 - x1, y0 = 1 - y1, z0 = 1 - z1;
    const float a[4] = {x0 * y0, x0 * y1, x1 * y0, x1 * y1};
    for (int q = 0; q < 4; ++q) { w[8 * j + 2 * q] = a[q] * z0; w[8 * j + 2 * q + 1] = a[q] * z1; }
  }
}

}  // namespace

extern "C" {

// Per sample s (voxel[s], local coords u (S, 3)): z = interpolation, occ = sigmoid(f_occ(z)),
// rgb = sigmoid(f_col(z)); z (S, D) is written for the backward pass.
void ngel_decode_fwd(const FeatArgs* fa, const MlpArgs* occ_a, const MlpArgs* col_a, int64_t S, const int64_t* voxel,
                     const float* u, float* occ, float* rgb, float* z) {
  const Feat f = to_feat(*fa);
  const Mlp mo = to_mlp(*occ_a), mc = to_mlp(*col_a);
  const int D = f.dim;
  alignas(64) float oo[kB * 8], cc[kB * 8];
  for (int64_t s0 = 0; s0 < S; s0 += kB) {
    const int B = (int)(S - s0 < kB ? S - s0 : kB);
    float* zb = z + s0 * D;
    for (int b = 0; b < B; ++b) {
      const float* us = u + 3 * (s0 + b);
      interp_block(f, voxel[s0 + b], 1, us, us + 1, us + 2, zb + b * D);
    }
    mlp_block(mo, B, zb, oo);
    mlp_block(mc, B, zb, cc);
    sigmoid_n(oo, occ + s0, B);
    sigmoid_n(cc, rgb + 3 * s0, 3 * B);
  }
}

// Backward of ngel_decode_fwd: g_occ (S,), g_rgb (S, 3) -> accumulates into g_feat (N_corners, D)
// and the flat parameter gradients of both MLPs (per layer gW (out, in), gb (out)).
void ngel_decode_bwd(const FeatArgs* fa, const MlpArgs* occ_a, const MlpArgs* col_a, int64_t S, const int64_t* voxel,
                     const float* u, const float* z, const float* occ, const float* rgb, const float* g_occ,
                     const float* g_rgb, float* g_feat, float* gp_occ, float* gp_col) {
  const Feat f = to_feat(*fa);
  const Mlp mo = to_mlp(*occ_a), mc = to_mlp(*col_a);
  const int D = f.dim;
  const int nl = mo.n_layers > mc.n_layers ? mo.n_layers : mc.n_layers;
  float* acts = new float[(size_t)nl * kB * kMaxWidth];
  alignas(64) float gz[kB * kMaxWidth], gz2[kB * kMaxWidth], go[kB * 8];
  float w[8 * 8];
  for (int64_t s0 = 0; s0 < S; s0 += kB) {
    const int B = (int)(S - s0 < kB ? S - s0 : kB);
    const float* zb = z + s0 * D;
    for (int b = 0; b < B; ++b) { const float o = occ[s0 + b]; go[b] = g_occ[s0 + b] * o * (1 - o); }
    mlp_forward_keep(mo, B, zb, acts);
    mlp_backward(mo, B, zb, acts, go, gp_occ, gz);
    for (int q = 0; q < 3 * B; ++q) { const float r = rgb[3 * s0 + q]; go[q] = g_rgb[3 * s0 + q] * r * (1 - r); }
    mlp_forward_keep(mc, B, zb, acts);
    mlp_backward(mc, B, zb, acts, go, gp_col, gz2);
    for (int b = 0; b < B; ++b) {
      const int64_t v = voxel[s0 + b];
      const float* us = u + 3 * (s0 + b);
      corner_weights(f, v, us[0], us[1], us[2], w);
      const int64_t* rows = f.rows + v * 8 * f.n_levels;
      float gs[kMaxWidth];  // dL/dz: each MLP's input gradient at its channel slice
      for (int d = 0; d < D; ++d) gs[d] = 0.f;
      const int n1 = (int)mo.dims[0], n2 = (int)mc.dims[0];
      for (int d = 0; d < n1; ++d) gs[mo.x_off + d] += gz[b * n1 + d];
      for (int d = 0; d < n2; ++d) gs[mc.x_off + d] += gz2[b * n2 + d];
      for (int q = 0; q < 8 * f.n_levels; ++q) {
        float* gf = g_feat + rows[q] * D;
        const float wq = w[q];
        for (int d = 0; d < D; ++d) gf[d] += wq * gs[d];
      }
    }
  }
  delete[] acts;
}

}  // extern "C"

// ---------------------------------------------------------------------------- fused training render
// One training render of ray-grouped voxel hits (forward and backward), fused per ray: the no-grad
// occupancy pass decides per sample whether its weight w = T o exceeds eps (T the exclusive
// transmittance, in double, as ngel_occupancy_stop), keeps z and the occupancy MLP's hidden
// activations of the kept samples, decodes colour for them only (activations kept), and composites
// depth / acc / colour per ray (the render of ngel.render.volume.render_packed_skip). The backward
// goes through the kept samples only (their occupancy, including its effect on the transmittance of
// every later sample, and their colour), with the stored activations (nothing recomputed).
namespace {

struct Kept {  // per kept sample, compacted (capacity cap): z (cap, D); hidden layer l of MLP m: (cap, width)
  int64_t* idx;      // sample index h * K + k within the part
  float* z;
  float* ao;         // occupancy MLP hidden activations, layer l at ao + cap * off_o[l]
  float* ac;         // colour MLP hidden activations, layer l at ac + cap * off_c[l]
  float* occ;        // o of the kept sample
  float* rgb;        // (cap, 3) colour
  float* tr;         // T (exclusive transmittance) of the kept sample
};

inline void hidden_offsets(const Mlp& m, int64_t* off) {  // off[l]: floats of the hidden layers before l
  off[0] = 0;
  for (int l = 0; l + 1 < m.n_layers; ++l) off[l + 1] = off[l] + m.dims[l + 1];
}

// forward of S <= kMaxBlock samples; hidden layer l's output at buf[l] (S, dims[l+1]); out (S, dims[n])
inline void mlp_forward_layers(const Mlp& m, int S, const float* x, float (*buf)[kMaxBlock * kMaxWidth], float* out) {
  const float* cur = x + m.x_off;
  for (int l = 0; l < m.n_layers; ++l) {
    const bool last = l == m.n_layers - 1;
    float* y = last ? out : buf[l];
    layer(S, (int)m.dims[l], (int)m.dims[l + 1], cur, m.wt[l], m.w[l], m.b[l], y, !last, l ? (int)m.dims[l] : m.ldx,
          l > 0 && m.finite);
    cur = y;
  }
}

}  // namespace

extern "C" {

// Forward over one part of ray-grouped hits (hit_ray (H,) non-decreasing; per-ray outputs indexed by
// hit_ray, zero on entry; parts hold whole rays): u (H, 3, K), t (H, K). eps > 0: a sample is kept when its weight exceeds eps, and a ray's hits after
// its transmittance falls below eps are not decoded (occupancy 0); eps <= 0: every sample is kept.
// Writes occ_all, tr_all (H * K,), the kept samples (capacity cap >= H * K: hidden layer l of an MLP at
// k_a + cap * (widths of the layers before l)) and per ray depth, acc, rgb (3),
// var_sum (sum o (1 - o)). Returns the number kept.
int64_t ngel_train_fwd(const FeatArgs* fa, const MlpArgs* occ_a, const MlpArgs* col_a, int64_t H, int64_t K,
                       const int64_t* voxel, const float* u, const float* t, const int64_t* hit_ray, float eps, int64_t cap, float* occ_all, float* tr_all, int64_t* k_idx, float* k_z, float* k_ao,
                       float* k_ac, float* k_occ, float* k_rgb, float* k_tr, float* depth, float* acc, float* rgb,
                       float* var_sum) {
  const Feat f = to_feat(*fa);
  const Mlp mo = to_mlp(*occ_a), mc = to_mlp(*col_a);
  const int D = f.dim;
  int64_t off_o[17], off_c[17];
  hidden_offsets(mo, off_o);
  hidden_offsets(mc, off_c);
  const bool keep_all = !(eps > 0);
  const double t_min = keep_all ? -1.0 : (double)eps;  // a ray stops once T <= t_min
  const float clamp_hi = (float)(1.0 - 1e-6);
  alignas(64) static thread_local float z_tls[kMaxBlock * kMaxWidth];
  alignas(64) static thread_local float buf_tls[16][kMaxBlock * kMaxWidth];
  float* const z = z_tls;  // the thread-local addresses looked up once (each use would call __tls_get_addr)
  float (*const buf)[kMaxBlock * kMaxWidth] = buf_tls;
  float o[kMaxBlock * 8];
  int64_t nk = 0;
  double tr = 1.0;  // transmittance, a running product in double
  for (int64_t h = 0; h < H; ++h) {
    if (h == 0 || hit_ray[h] != hit_ray[h - 1]) tr = 1.0;
    const int64_t r = hit_ray[h];
    if (h + 2 < H) prefetch_rows(f, voxel[h + 2]);
    if (h + 1 < H) prefetch_corners(f, voxel[h + 1], f.weight);
    if (tr <= t_min) {
      for (int64_t k = 0; k < K; ++k) { occ_all[h * K + k] = 0.f; tr_all[h * K + k] = (float)tr; }
      continue;
    }
    const float* uh = u + h * 3 * K;
    interp_block(f, voxel[h], (int)K, uh, uh + K, uh + 2 * K, z);
    mlp_forward_layers(mo, (int)K, z, buf, o);
    sigmoid_n(o, o, (int)K);
    for (int64_t k = 0; k < K; ++k) {
      const int64_t s = h * K + k;
      const float oo = o[k];
      const float T = (float)tr;
      const float w = T * oo;
      occ_all[s] = oo;
      tr_all[s] = T;
      tr *= 1.0 - (double)min_f(oo, clamp_hi);
      depth[r] += w * t[s];
      acc[r] += w;
      var_sum[r] += oo * (1 - oo);
      if (keep_all || w > eps) {
        k_idx[nk] = s;
        copy_row(k_z + nk * D, z + k * D, D);
        for (int l = 0; l + 1 < mo.n_layers; ++l) {
          const int wd = (int)mo.dims[l + 1];
          copy_row(k_ao + cap * off_o[l] + nk * wd, buf[l] + k * wd, wd);
        }
        k_occ[nk] = oo;
        k_tr[nk] = T;
        ++nk;
      }
    }
  }
  // colour of the kept samples (blocks of kMaxBlock), activations kept
  float cc[kMaxBlock * 8];
  for (int64_t s0 = 0; s0 < nk; s0 += kMaxBlock) {
    const int B = (int)(nk - s0 < kMaxBlock ? nk - s0 : kMaxBlock);
    mlp_forward_layers(mc, B, k_z + s0 * D, buf, cc);
    for (int l = 0; l + 1 < mc.n_layers; ++l) {
      const int wd = (int)mc.dims[l + 1];
      std::memcpy(k_ac + cap * off_c[l] + s0 * wd, buf[l], sizeof(float) * wd * B);
    }
    sigmoid_n(cc, cc, 3 * B);
    for (int b = 0; b < B; ++b) {
      const int64_t q = s0 + b;
      const int64_t r = hit_ray[k_idx[q] / K];
      const float w = k_tr[q] * k_occ[q];
      for (int c = 0; c < 3; ++c) {
        const float cv = cc[3 * b + c];
        k_rgb[3 * q + c] = cv;
        rgb[3 * r + c] = fma_f(w, cv, rgb[3 * r + c]);  // as earlier versions compiled w * cv + rgb
      }
    }
  }
  return nk;
}

// Backward of ngel_train_fwd for one part: g_depth, g_acc (R,), g_rgb (R, 3) -> accumulates into
// g_feat (N_corners, D) and the flat parameter gradients of both MLPs (per layer gW (out, in), gb (out)).
void ngel_train_bwd(const FeatArgs* fa, const MlpArgs* occ_a, const MlpArgs* col_a, int64_t H, int64_t K,
                    const int64_t* voxel, const float* u, const float* t, const int64_t* hit_ray, const float* occ_all, const float* tr_all, int64_t cap, int64_t nk, const int64_t* k_idx, const float* k_z,
                    const float* k_ao, const float* k_ac, const float* k_occ, const float* k_rgb, const float* g_depth,
                    const float* g_acc, const float* g_rgb, float* g_feat, float* gp_occ, float* gp_col) {
  const Feat f = to_feat(*fa);
  const Mlp mo = to_mlp(*occ_a), mc = to_mlp(*col_a);
  const int D = f.dim;
  const float clamp_hi = (float)(1.0 - 1e-6);
  int64_t off_o[17], off_c[17];
  hidden_offsets(mo, off_o);
  hidden_offsets(mc, off_c);
  // 1. composite backward, per ray from back to front: g wrt the kept samples' o and colour
  float* g_o = new float[nk > 0 ? nk : 1];
  float* g_c = new float[nk > 0 ? 3 * nk : 1];
  int64_t q = nk - 1;  // kept samples are in sample order: walk them backwards with the samples
  int64_t h_end = H;
  while (h_end > 0) {
    int64_t h_beg = h_end - 1;
    while (h_beg > 0 && hit_ray[h_beg - 1] == hit_ray[h_end - 1]) --h_beg;
    const int64_t r = hit_ray[h_beg];
    const float gd = g_depth[r], ga = g_acc[r], gr = g_rgb[3 * r], gg = g_rgb[3 * r + 1], gb = g_rgb[3 * r + 2];
    double suffix = 0.0;  // sum over later samples i of w_i G_i
    for (int64_t s = h_end * K - 1; s >= h_beg * K; --s) {
      const float oo = occ_all[s], w = tr_all[s] * oo;
      float G = gd * t[s] + ga;
      const bool kept = q >= 0 && k_idx[q] == s;
      if (kept) {
        const float* c = k_rgb + 3 * q;
        G += gr * c[0] + gg * c[1] + gb * c[2];
        const float dt = oo <= clamp_hi ? (float)(suffix / (1.0 - (double)oo)) : 0.f;
        g_o[q] = (tr_all[s] * G - dt) * oo * (1 - oo);  // w.r.t. the pre-sigmoid logit
        g_c[3 * q] = w * gr * c[0] * (1 - c[0]);
        g_c[3 * q + 1] = w * gg * c[1] * (1 - c[1]);
        g_c[3 * q + 2] = w * gb * c[2] * (1 - c[2]);
        --q;
      }
      suffix += (double)w * G;
    }
    h_end = h_beg;
  }
  // 2. both MLPs' backward over blocks of kept samples, then the corner scatter
  alignas(64) float gz[kB * kMaxWidth], gz2[kB * kMaxWidth];
  float cw[8 * 8];
  const float* act_o[16];
  const float* act_c[16];
  for (int64_t s0 = 0; s0 < nk; s0 += kB) {
    const int B = (int)(nk - s0 < kB ? nk - s0 : kB);
    const float* zb = k_z + s0 * D;
    int64_t prev = -1;
    for (int b = 0; b < B; ++b) {  // the block's gradient rows, fetched while the MLPs run
      const int64_t h = k_idx[s0 + b] / K;
      if (h != prev) prefetch_corners(f, voxel[h], g_feat);
      prev = h;
    }
    for (int l = 0; l + 1 < mo.n_layers; ++l) act_o[l] = k_ao + cap * off_o[l] + s0 * mo.dims[l + 1];
    for (int l = 0; l + 1 < mc.n_layers; ++l) act_c[l] = k_ac + cap * off_c[l] + s0 * mc.dims[l + 1];
    mlp_backward_stored(mo, B, zb, act_o, g_o + s0, gp_occ, gz);
    mlp_backward_stored(mc, B, zb, act_c, g_c + 3 * s0, gp_col, gz2);
    const int n1 = (int)mo.dims[0], n2 = (int)mc.dims[0];
    for (int b = 0; b < B; ++b) {
      const int64_t s = k_idx[s0 + b], h = s / K, k = s % K;
      const int64_t v = voxel[h];
      const float* uh = u + h * 3 * K;
      corner_weights(f, v, uh[k], uh[K + k], uh[2 * K + k], cw);
      const int64_t* rows = f.rows + v * 8 * f.n_levels;
      float gs[kMaxWidth];
      for (int d = 0; d < D; ++d) gs[d] = 0.f;
      for (int d = 0; d < n1; ++d) gs[mo.x_off + d] += gz[b * n1 + d];
      for (int d = 0; d < n2; ++d) gs[mc.x_off + d] += gz2[b * n2 + d];
      if (D == 8) {
        const v8 g8 = ld8(gs);
        for (int c = 0; c < 8 * f.n_levels; ++c) {
          float* gf = g_feat + rows[c] * 8;
          st8(gf, ld8(gf) + cw[c] * g8);
        }
      } else {
        for (int c = 0; c < 8 * f.n_levels; ++c) {
          float* gf = g_feat + rows[c] * D;
          const float wq = cw[c];
          for (int d = 0; d < D; ++d) gf[d] += wq * gs[d];
        }
      }
    }
  }
  delete[] g_o;
  delete[] g_c;
}

}  // extern "C"
