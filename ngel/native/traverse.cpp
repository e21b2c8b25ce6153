// Ray / sparse-octree traversal (compiled with -ffp-contract=off so that the slab arithmetic is
// bit-identical to ngel.render.sampling.traverse_torch: same float32 operations in the same order).
#include "native.h"

#include <cmath>

namespace {

inline float safe_inv(float d) {
  const float tiny = 1e-12f;
  if (std::fabs(d) < tiny) d = d < 0 ? -tiny : tiny;
  return 1.0f / d;
}

inline void slab(const float* bmin, float size, const RayCursor& c, float* lo, float* hi) {
  float mn = -INFINITY, mx = INFINITY;
  for (int a = 0; a < 3; ++a) {
    float t0 = (bmin[a] - c.o[a]) * c.inv[a];
    float t1 = t0 + size * c.inv[a];
    float a0 = t0 < t1 ? t0 : t1, a1 = t0 < t1 ? t1 : t0;
    if (a == 0) { mn = a0; mx = a1; } else { mn = a0 > mn ? a0 : mn; mx = a1 < mx ? a1 : mx; }
  }
  *lo = mn > c.tn ? mn : c.tn;
  *hi = mx < c.tf ? mx : c.tf;
}

}  // namespace

void cursor_init(const Tree& tr, RayCursor& c, const float* o, const float* d, float tn, float tf) {
  for (int a = 0; a < 3; ++a) { c.o[a] = o[a]; c.inv[a] = safe_inv(d[a]); }
  c.mirror = (d[0] < 0 ? 1 : 0) | (d[1] < 0 ? 2 : 0) | (d[2] < 0 ? 4 : 0);
  c.tn = tn; c.tf = tf; c.sp = 0;
  // start level: every node there is a candidate, ordered by entry (ties keep index order)
  const int L = tr.start_level;
  const int64_t n = tr.n_nodes[L];
  int cand[RayCursor::kStack]; float clo[RayCursor::kStack], chi[RayCursor::kStack];
  int m = 0;
  for (int64_t i = 0; i < n && m < RayCursor::kStack; ++i) {
    float lo, hi;
    slab(tr.bmin[L] + 3 * i, tr.size[L], c, &lo, &hi);
    if (lo < hi) {  // insertion by entry
      int j = m++;
      while (j > 0 && clo[j - 1] > lo) { cand[j] = cand[j - 1]; clo[j] = clo[j - 1]; chi[j] = chi[j - 1]; --j; }
      cand[j] = (int)i; clo[j] = lo; chi[j] = hi;
    }
  }
  for (int j = m - 1; j >= 0; --j) {  // push back to front: the nearest ends on top
    c.node[c.sp] = cand[j]; c.level[c.sp] = (int8_t)L; c.lo[c.sp] = clo[j]; c.hi[c.sp] = chi[j]; ++c.sp;
  }
}

bool cursor_next(const Tree& tr, RayCursor& c, int64_t* voxel, float* t_in, float* t_out) {
  while (c.sp > 0) {
    --c.sp;
    const int l = c.level[c.sp];
    const int32_t node = c.node[c.sp];
    if (l == tr.depth) { *voxel = node; *t_in = c.lo[c.sp]; *t_out = c.hi[c.sp]; return true; }
    const int32_t* ch = tr.children[l] + 8 * (int64_t)node;
    const float* bm = tr.bmin[l + 1];
    const float size = tr.size[l + 1];
    for (int k = 7; k >= 0; --k) {  // children front to back: slot ^ mirror ascending
      const int32_t cc = ch[k ^ c.mirror];
      if (cc < 0) continue;
      float lo, hi;
      slab(bm + 3 * (int64_t)cc, size, c, &lo, &hi);
      if (lo < hi && c.sp < RayCursor::kStack) {
        c.node[c.sp] = cc; c.level[c.sp] = (int8_t)(l + 1); c.lo[c.sp] = lo; c.hi[c.sp] = hi; ++c.sp;
      }
    }
  }
  return false;
}

// ---------------------------------------------------------------------------- Morton codes
// The codes of ngel.octree.morton (x in the lowest bit, 21 bits per axis), integer-exact.
namespace {

inline uint64_t spread3(uint64_t v) {
  v &= 0x1FFFFFull;
  v = (v | (v << 32)) & 0x1F00000000FFFFull;
  v = (v | (v << 16)) & 0x1F0000FF0000FFull;
  v = (v | (v << 8)) & 0x100F00F00F00F00Full;
  v = (v | (v << 4)) & 0x10C30C30C30C30C3ull;
  v = (v | (v << 2)) & 0x1249249249249249ull;
  return v;
}

inline uint64_t compact3(uint64_t v) {
  v &= 0x1249249249249249ull;
  v = (v | (v >> 2)) & 0x10C30C30C30C30C3ull;
  v = (v | (v >> 4)) & 0x100F00F00F00F00Full;
  v = (v | (v >> 8)) & 0x1F0000FF0000FFull;
  v = (v | (v >> 16)) & 0x1F00000000FFFFull;
  v = (v | (v >> 32)) & 0x1FFFFFull;
  return v;
}

}  // namespace

extern "C" {

// codes (n,) of integer coordinates xyz (n, 3)
void ngel_morton_encode(int64_t n, const int64_t* xyz, int64_t* code) {
  for (int64_t i = 0; i < n; ++i) {
    const uint64_t* p = reinterpret_cast<const uint64_t*>(xyz + 3 * i);
    code[i] = (int64_t)(spread3(p[0]) | (spread3(p[1]) << 1) | (spread3(p[2]) << 2));
  }
}

// integer coordinates xyz (n, 3) of codes (n,)
void ngel_morton_decode(int64_t n, const int64_t* code, int64_t* xyz) {
  for (int64_t i = 0; i < n; ++i) {
    const uint64_t c = (uint64_t)code[i];
    xyz[3 * i] = (int64_t)compact3(c);
    xyz[3 * i + 1] = (int64_t)compact3(c >> 1);
    xyz[3 * i + 2] = (int64_t)compact3(c >> 2);
  }
}

}  // extern "C"
