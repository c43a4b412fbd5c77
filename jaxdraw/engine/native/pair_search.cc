// The Verlet search for disk pairs of jaxdraw.engine.neighbors.particle_pairs, and the match of the new
// list's pairs with the old list's (jaxdraw.engine.neighbors.carry_history), as one compiled call through
// XLA's FFI (CPU), called from jaxdraw.engine.native_lists. The same list, entry for entry:
//
// * cells: a disk's cell is floor((x - origin) / cell) in each direction, clipped to the grid, in a grid
//   padded by one empty cell on each side; a cell holds its `cell_capacity` lowest alive disk ids, in
//   increasing order (more is an overflow, reported);
// * the half stencil: a disk looks in its own cell (partners of higher id) and in four of its eight
//   neighbour cells, (1, 0), (-1, 1), (0, 1), (1, 1), so that every pair is met once; a candidate is a
//   pair where |x_b - x_a|^2 < (R_a + R_b + skin)^2;
// * the list: (lower id, higher id), in the order the disks (by id) and their candidates (own cell, then
//   the four cells, each in its member order) are met, the first `capacity` of them; the rest are empty
//   entries (N, N), and a list too small is an overflow;
// * the match: for each new entry, the old entry of the same pair, or none; the history itself is then
//   gathered in jax.numpy (native_lists), so that its derivatives are those of a gather.
//
// The work is linear in the disks and the entries: a counting pass puts the disks in their cells, and the
// old list is grouped by its first disk with a second one.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

struct GridLayout {
  double origin_x, origin_y, cell_size;
  int64_t nx, ny, cell_capacity;
};

// The distance test rounds as the jax.numpy search does, |d|^2 = dx dx + dy dy without a fused
// multiply-add (which would round once where it rounds twice): a pair at the edge of reach is then kept
// or left alike by both searches.
#pragma GCC push_options
#pragma GCC optimize("fp-contract=off")

// The search and the match (file comment). x [N, 2], r, alive [N]; the old list oi, oj [p_old]; out_i,
// out_j, src [capacity]; counts [3]: overflow bits, fullest cell, pairs found.
template <typename T>
void search(int64_t n, const T* __restrict__ x, const T* __restrict__ r, const bool* __restrict__ on,
            int64_t p_old, const int32_t* __restrict__ oi, const int32_t* __restrict__ oj, const GridLayout& g,
            double skin, int32_t cell_overflow_bit, int32_t particle_overflow_bit, int64_t capacity,
            int32_t* __restrict__ out_i, int32_t* __restrict__ out_j, int32_t* __restrict__ src,
            int32_t* __restrict__ counts) {
  const int32_t n32 = int32_t(n);
  const int64_t nx = g.nx, ny = g.ny, px = nx + 2, py = ny + 2, cells = px * py, C = g.cell_capacity;

  // Reused between calls (one set per thread that calls): no allocation in a run's steady state.
  thread_local std::vector<int32_t> cell_of, members, filled, start, bucket;
  cell_of.resize(n);
  members.assign(cells * C, n32);
  filled.assign(cells, 0);
  const T ox = T(g.origin_x), oy = T(g.origin_y), cs = T(g.cell_size);
  int32_t fullest = 0;
  bool cell_overflow = false;
  // floor((x - origin) / cell) clipped to [0, cells - 1] (before the conversion, which a position far
  // outside the grid would overflow; a position that is not a number takes the first cell).
  auto column = [cs](T at, T origin, int64_t count) {
    const T f = std::floor((at - origin) / cs);
    return f >= T(0) ? (f < T(count - 1) ? int64_t(f) : count - 1) : int64_t(0);
  };
  // The cells first, in a loop of its own that the compiler vectorises; then the members, in id order.
  for (int64_t a = 0; a < n; ++a)
    cell_of[a] = int32_t(column(x[2 * a], ox, nx) + 1 + px * (column(x[2 * a + 1], oy, ny) + 1));
  for (int64_t a = 0; a < n; ++a) {
    if (!on[a]) continue;
    const int32_t c = cell_of[a];
    const int32_t k = filled[c]++;
    if (k < C) members[c * C + k] = int32_t(a);
    fullest = std::max(fullest, k + 1);
    cell_overflow |= k >= C;
  }

  // The old list grouped by its first disk, each group in list order.
  start.assign(n + 2, 0);
  for (int64_t e = 0; e < p_old; ++e)
    if (oj[e] < n32 && oi[e] < n32) ++start[oi[e] + 2];
  for (int64_t a = 2; a < n + 2; ++a) start[a] += start[a - 1];
  bucket.resize(std::max<int64_t>(p_old, 1));
  for (int64_t e = 0; e < p_old; ++e)
    if (oj[e] < n32 && oi[e] < n32) bucket[start[oi[e] + 1]++] = int32_t(e);
  // start[a] .. start[a + 1]: the old entries whose first disk is a.

  const T sk = T(skin);
  const int64_t forward[4] = {1, -1 + px, px, 1 + px};
  int64_t found = 0;
  // A disk's candidates, then those within reach: kept by advancing a count rather than by branching
  // (whether a slot is filled, or a pair within reach, is close to a coin toss; mispredicted branches
  // would cost more than the arithmetic).
  thread_local std::vector<int32_t> candidates, near;
  candidates.resize(5 * C);
  near.resize(5 * C);
  int32_t* __restrict__ cand = candidates.data();
  int32_t* __restrict__ hit = near.data();
  for (int32_t a = 0; a < n32; ++a) {
    if (!on[a]) continue;
    const int64_t c = cell_of[a];
    int64_t count = 0;
    const int32_t* own = &members[c * C];
    for (int64_t s = 0; s < C; ++s) {
      cand[count] = own[s];
      count += (own[s] < n32) & (own[s] > a);
    }
    for (int64_t f = 0; f < 4; ++f) {
      const int32_t* other = &members[(c + forward[f]) * C];
      for (int64_t s = 0; s < C; ++s) {
        cand[count] = other[s];
        count += other[s] < n32;
      }
    }
    const T xa = x[2 * a], ya = x[2 * a + 1], ra = r[a];
    int64_t hits = 0;
    for (int64_t q = 0; q < count; ++q) {
      const int32_t b = cand[q];
      const T dx = x[2 * b] - xa, dy = x[2 * b + 1] - ya;
      const T cut = ra + r[b] + sk;  // (R_a + R_b) + skin, as the jax.numpy search rounds it
      hit[hits] = b;
      hits += dx * dx + dy * dy < cut * cut;
    }
    for (int64_t q = 0; q < hits; ++q, ++found) {
      if (found >= capacity) continue;
      const int32_t b = hit[q], lo = std::min(a, b), hi = std::max(a, b);
      out_i[found] = lo;
      out_j[found] = hi;
      int32_t from = int32_t(p_old);
      for (int32_t e = start[lo]; e < start[lo + 1]; ++e)
        if (oj[bucket[e]] == hi) {
          from = bucket[e];
          break;
        }
      src[found] = from;
    }
  }
  for (int64_t e = std::min(found, capacity); e < capacity; ++e) {
    out_i[e] = n32;
    out_j[e] = n32;
    src[e] = int32_t(p_old);
  }
  counts[0] = (cell_overflow ? cell_overflow_bit : 0) | (found > capacity ? particle_overflow_bit : 0);
  counts[1] = fullest;
  counts[2] = int32_t(std::min<int64_t>(found, INT32_MAX));
}

#pragma GCC pop_options

template <ffi::DataType D>
ffi::Error PairSearch(ffi::Buffer<D> pos, ffi::Buffer<D> radius, ffi::Buffer<ffi::PRED> alive,
                      ffi::Buffer<ffi::S32> old_i, ffi::Buffer<ffi::S32> old_j, double origin_x, double origin_y,
                      double cell_size, int64_t nx, int64_t ny, int64_t cell_capacity, double skin,
                      int64_t cell_overflow_bit, int64_t particle_overflow_bit,
                      ffi::ResultBuffer<ffi::S32> new_i, ffi::ResultBuffer<ffi::S32> new_j,
                      ffi::ResultBuffer<ffi::S32> source, ffi::ResultBuffer<ffi::S32> counts) {
  const GridLayout g{origin_x, origin_y, cell_size, nx, ny, cell_capacity};
  search(radius.element_count(), pos.typed_data(), radius.typed_data(), alive.typed_data(), old_i.element_count(),
         old_i.typed_data(), old_j.typed_data(), g, skin, int32_t(cell_overflow_bit), int32_t(particle_overflow_bit),
         new_i->element_count(), new_i->typed_data(), new_j->typed_data(), source->typed_data(),
         counts->typed_data());
  return ffi::Error::Success();
}

template <ffi::DataType D>
constexpr auto Binding() {
  return ffi::Ffi::Bind()
      .template Arg<ffi::Buffer<D>>()            // position [N, 2]
      .template Arg<ffi::Buffer<D>>()            // radius [N]
      .template Arg<ffi::Buffer<ffi::PRED>>()    // alive [N]
      .template Arg<ffi::Buffer<ffi::S32>>()     // old list's i [P_old]
      .template Arg<ffi::Buffer<ffi::S32>>()     // old list's j [P_old]
      .template Attr<double>("origin_x")
      .template Attr<double>("origin_y")
      .template Attr<double>("cell_size")
      .template Attr<int64_t>("nx")
      .template Attr<int64_t>("ny")
      .template Attr<int64_t>("cell_capacity")
      .template Attr<double>("skin")
      .template Attr<int64_t>("cell_overflow_bit")
      .template Attr<int64_t>("particle_overflow_bit")
      .template Ret<ffi::Buffer<ffi::S32>>()     // i [P]
      .template Ret<ffi::Buffer<ffi::S32>>()     // j [P]
      .template Ret<ffi::Buffer<ffi::S32>>()     // the old entry of the same pair [P], P_old where none
      .template Ret<ffi::Buffer<ffi::S32>>();    // [3]: overflow bits, fullest cell, pairs found
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdrawPairSearchF32, PairSearch<ffi::F32>, Binding<ffi::F32>());
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdrawPairSearchF64, PairSearch<ffi::F64>, Binding<ffi::F64>());
