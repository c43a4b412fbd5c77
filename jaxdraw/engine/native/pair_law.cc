// The disk-pair contact law of jaxdraw.engine.contact / interactions as one compiled loop, called from
// jaxdraw.engine.native_pairs through XLA's FFI (CPU). The same arithmetic, entry by entry, as
// interactions.pair_contact_forces (the formulas, their sources and units are in contact.py), and the
// forces summed onto the disks as interactions.pair_forces_on_disks does.
//
// Two passes, each split over XLA's intra-op thread pool:
//   1. the law of every list entry up to the last filled one (chunks of the list, whole vectors of 16
//      entries): the new shear force and rolling moment, and the entry's force and moments, into a
//      scratch row [fx, fy, torque on i, torque on j]; the empty entries after them get zero histories;
//   2. the sums onto the disks, in two pieces: the list is cut at the middle of the entries before its
//      last filled one (so the cut does not move when the list's capacity does), and each piece
//      adds its rows onto the disks in list order, into sums of its own; the two pieces' sums are then
//      added, disk by disk. Every disk's force is thus (its first piece's sum) + (its second piece's),
//      each in list order, however many threads there are, so results do not depend on how the work
//      was split.
// A thread that finds its chunk taken moves on; the calling thread takes whatever nobody has started, so
// the call finishes even where the pool lends no thread.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <memory>
#include <thread>
#include <type_traits>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

struct Work {
  std::atomic<int64_t> next{0};
  std::atomic<int64_t> done{0};
};

// Run body(k) for k in [0, count) on the calling thread and up to `helpers` threads of the pool.
template <typename Body>
void parallel_for(ffi::ThreadPool& pool, int64_t helpers, int64_t count, Body body) {
  if (count <= 0) return;
  if (helpers <= 0 || count == 1) {
    for (int64_t k = 0; k < count; ++k) body(k);
    return;
  }
  auto work = std::make_shared<Work>();
  // A helper that starts after every chunk was taken returns at once; it never touches `body`'s data then.
  auto run = [work, count, body]() {
    for (int64_t k = work->next.fetch_add(1); k < count; k = work->next.fetch_add(1)) {
      body(k);
      work->done.fetch_add(1, std::memory_order_release);
    }
  };
  for (int64_t h = 0; h < std::min(helpers, count - 1); ++h) {
    auto task = run;
    pool.Schedule(std::move(task));
  }
  run();
  while (work->done.load(std::memory_order_acquire) < count) std::this_thread::yield();
}

template <typename T>
struct Law {
  int64_t n, m, uniform_index;
  bool rolling, normal_dashpot, shear_dashpot, mass_per_r2_given;
  T dt, mass_per_r2;
  // No other output overlaps an input: __restrict__ lets the compiler keep loop invariants in registers.
  const T *__restrict__ x, *__restrict__ v, *__restrict__ w, *__restrict__ r, *__restrict__ mass,
      *__restrict__ table;
  const int32_t *__restrict__ mat, *__restrict__ ci, *__restrict__ cj;
  // The histories may be written in place (shear_out == shear, roll_out == roll: native_pairs aliases
  // them): entry k's new value is written after its old one is read, and no other entry's is touched.
  const T *shear, *roll;
  T *shear_out, *roll_out;
  int64_t p;  // entries in the list

  // The two components of row k of an [N, 2] array. In float32 as one 64-bit load, which the
  // compiler turns into one gather of 64-bit elements for both: half the elements of two gathers.
  static void pair_at(const T* __restrict__ a, int32_t k, T& first, T& second) {
    if constexpr (std::is_same_v<T, float>) {
      uint64_t bits;
      std::memcpy(&bits, a + 2 * int64_t(k), sizeof bits);
      const uint32_t lo = uint32_t(bits), hi = uint32_t(bits >> 32);
      std::memcpy(&first, &lo, sizeof lo);
      std::memcpy(&second, &hi, sizeof hi);
    } else {
      first = a[2 * int64_t(k)];
      second = a[2 * int64_t(k) + 1];
    }
  }

  static T clip(T a, T lo, T hi) { return std::min(std::max(a, lo), hi); }
  static T safe_sqrt(T a) { return a > 0 ? std::sqrt(a > 0 ? a : T(1)) : T(0); }

  // The law of entries [a, b), their rows [fx, fy, torque on i, torque on j] into out[4 (k - a) ...].
  // Written without branches (every value computed, then kept or zeroed
  // where the entry is not touching), so that the compiler can run several entries per instruction.
  template <bool Uniform, bool Rolling, bool NormalDashpot, bool ShearDashpot, bool MassPerR2>
  void entries(int64_t a, int64_t b, T* __restrict__ out) const {
    const int32_t n32 = int32_t(n), stride = int32_t(m * m), m32 = int32_t(m);
    // One material: its properties are the same for every entry, so they are read once.
    const int32_t q0 = Uniform ? int32_t(uniform_index) : 0;
#pragma GCC ivdep
    for (int64_t k = a; k < b; ++k) {
      // 32-bit indices: a vector gather then takes twice the entries of one with 64-bit indices.
      const int32_t j_raw = cj[k];
      const bool valid = j_raw < n32;
      const int32_t i = std::min(ci[k], n32 - 1), j = std::min(j_raw, n32 - 1);
      T xi, yi, xj, yj;
      pair_at(x, i, xi, yi);
      pair_at(x, j, xj, yj);
      const T dx = xj - xi, dy = yj - yi;
      const T d2 = dx * dx + dy * dy;
      const T d = d2 > 0 ? std::sqrt(d2 > 0 ? d2 : T(1)) : T(0);
      const T inv = d > 0 ? T(1) / (d > 0 ? d : T(1)) : T(0);
      const T nx = dx * inv, ny = dy * inv;
      const T ri = r[i], rj = r[j];
      const T overlap = valid ? ri + rj - d : T(0);
      const bool touching = overlap > 0;
      const T arm_i = ri - T(0.5) * overlap, arm_j = rj - T(0.5) * overlap;
      T vxi, vyi, vxj, vyj;
      pair_at(v, i, vxi, vyi);
      pair_at(v, j, vxj, vyj);
      const T dvx = vxj - vxi, dvy = vyj - vyi;
      const T wi = w[i], wj = w[j];
      const T v_n = dvx * nx + dvy * ny;
      const T v_t = (dvy * nx - dvx * ny) - (wi * arm_i + wj * arm_j);
      const int32_t q = Uniform ? q0 : mat[i] * m32 + mat[j];
      const T kn = table[q], ks = table[stride + q], mu = table[2 * stride + q];
      const T normal_linear = touching ? kn * overlap : T(0);
      const T trial = shear[k] + ks * v_t * dt;
      const T limit = mu * normal_linear;
      const bool sliding = std::abs(trial) > limit;
      const T new_shear = touching ? clip(trial, -limit, limit) : T(0);
      T fn = normal_linear, fs = new_shear;
      if constexpr (NormalDashpot || ShearDashpot) {
        T m_c;
        if constexpr (MassPerR2) {
          const T ri2 = ri * ri, rj2 = rj * rj;
          m_c = (mass_per_r2 * ri2 * rj2) / (ri2 + rj2 > 0 ? ri2 + rj2 : T(1));
        } else {
          const T mi = mass[i], mj = mass[j];
          m_c = mi * mj / (mi + mj > 0 ? mi + mj : T(1));
        }
        if constexpr (NormalDashpot) {
          const T c_n = 2 * table[4 * stride + q] * safe_sqrt(m_c * kn);
          fn = fn + (touching ? -c_n * v_n : T(0));
        }
        if constexpr (ShearDashpot) {
          const T c_s = 2 * table[5 * stride + q] * safe_sqrt(m_c * ks);
          fs = fs + ((touching & !sliding) ? c_s * v_t : T(0));
        }
      }
      T ti = arm_i * fs, tj = arm_j * fs, new_roll = 0;
      if constexpr (Rolling) {
        const T rbar = ri * rj / (ri + rj > 0 ? ri + rj : T(1));
        const T kr = ks * (rbar * rbar);
        const T trial_m = roll[k] - kr * (wi - wj) * dt;
        const T limit_m = table[3 * stride + q] * rbar * normal_linear;
        new_roll = touching ? clip(trial_m, -limit_m, limit_m) : T(0);
        ti = ti + new_roll;
        tj = tj - new_roll;
      }
      shear_out[k] = new_shear;
      roll_out[k] = new_roll;
      T* o = out + 4 * (k - a);
      o[0] = -fn * nx - fs * ny;
      o[1] = -fn * ny + fs * nx;
      o[2] = ti;
      o[3] = tj;
    }
  }

  // entries() with the scene's switches as compile-time constants (each combination its own loop).
  void run(int64_t a, int64_t b, T* out) const {
    // The mass rule matters only where there is a dashpot.
    const bool mpr2 = mass_per_r2_given && (normal_dashpot || shear_dashpot);
    const int which = (uniform_index >= 0 ? 16 : 0) | (rolling ? 8 : 0) | (normal_dashpot ? 4 : 0) |
                      (shear_dashpot ? 2 : 0) | (mpr2 ? 1 : 0);
    switch (which) {
#define JAXDRAW_CASE(c) \
  case c: entries<(c & 16) != 0, (c & 8) != 0, (c & 4) != 0, (c & 2) != 0, (c & 1) != 0>(a, b, out); break;
#define JAXDRAW_CASES(u) \
  JAXDRAW_CASE(u + 0) JAXDRAW_CASE(u + 2) JAXDRAW_CASE(u + 3) JAXDRAW_CASE(u + 4) JAXDRAW_CASE(u + 5) \
  JAXDRAW_CASE(u + 6) JAXDRAW_CASE(u + 7) JAXDRAW_CASE(u + 8) JAXDRAW_CASE(u + 10) JAXDRAW_CASE(u + 11) \
  JAXDRAW_CASE(u + 12) JAXDRAW_CASE(u + 13) JAXDRAW_CASE(u + 14) JAXDRAW_CASE(u + 15)
      JAXDRAW_CASES(0) JAXDRAW_CASES(16)
#undef JAXDRAW_CASES
#undef JAXDRAW_CASE
    }
  }
};

// The law and the sums onto the disks (file comment). force [N, 2] and torque [N] receive the result;
// rows [P, 4] receives the law of every entry up to the last filled one (and up to 15 empty ones after
// it), split over all the threads; partial [N, 3] holds the second piece's sums.
// for_each(count, body) runs body(k) for k in [0, count), on up to `threads` threads.
template <typename T, typename ForEach>
void law_and_sums(const Law<T>& law, int64_t threads, T* __restrict__ force, T* __restrict__ torque,
                  T* __restrict__ partial, T* __restrict__ rows, ForEach for_each) {
  const int64_t n = law.n, p = law.p;
  const int32_t* __restrict__ I = law.ci;
  const int32_t* __restrict__ J = law.cj;
  // Every entry from `filled` on is empty (found from the end, so that it holds for any list): its law
  // gives no force, and zero shear and rolling history (what entries() gives an empty entry), so it is
  // not run there. The sums' cut is the middle of [0, filled), so it does not move with the capacity.
  int64_t filled = p;
  while (filled > 0 && J[filled - 1] >= n) --filled;
  const int64_t cut = filled / 2;
  // The law runs on whole vectors of 16 entries, each chunk of the list a whole number of them (but
  // the last, where the list ends). g++ compiles a loop too short for its vectorised body as other
  // code, whose fused multiply-adds may round otherwise: measured, on a list of 240 entries, 13 of
  // them filled, the law of those 13 alone changed 5 of the 588 numbers it returns by a rounding.
  const int64_t used = std::min(p, (filled + 15) / 16 * 16);
  const int64_t chunks = threads == 1 || used < 4096 ? 1 : 4 * threads;
  for_each(chunks, [&law, used, chunks, rows](int64_t c) {
    const int64_t a = used * c / chunks / 16 * 16;
    const int64_t b = c + 1 == chunks ? used : used * (c + 1) / chunks / 16 * 16;
    law.run(a, b, rows + 4 * a);
  });
  std::fill(law.shear_out + used, law.shear_out + p, T(0));
  std::fill(law.roll_out + used, law.roll_out + p, T(0));
  // Piece 0 ([0, cut)) sums into force and torque, piece 1 ([cut, filled)) into partial.
  for_each(2, [&, cut, filled](int64_t piece) {
    const int64_t a = piece == 0 ? 0 : cut, b = piece == 0 ? cut : filled;
    T* __restrict__ fx = piece == 0 ? force : partial;
    T* __restrict__ tq = piece == 0 ? torque : partial + 2 * n;
    std::fill(fx, fx + 2 * n, T(0));
    std::fill(tq, tq + n, T(0));
    for (int64_t k = a; k < b; ++k) {
      const int64_t i = I[k], j = J[k];
      if (j >= n || i >= n) continue;  // an empty entry
      const T* q = rows + 4 * k;
      fx[2 * i] += q[0];
      fx[2 * i + 1] += q[1];
      tq[i] += q[2];
      fx[2 * j] -= q[0];
      fx[2 * j + 1] -= q[1];
      tq[j] += q[3];
    }
  });
  // force += piece 1's sums, disk by disk.
  const int64_t parts = std::min<int64_t>(threads, 2);
  for_each(parts, [=](int64_t c) {
    const int64_t a = n * c / parts, b = n * (c + 1) / parts;
    for (int64_t d = 2 * a; d < 2 * b; ++d) force[d] += partial[d];
    for (int64_t d = a; d < b; ++d) torque[d] += partial[2 * n + d];
  });
}

template <ffi::DataType D>
ffi::Error PairLaw(ffi::ThreadPool pool, ffi::Buffer<D> pos, ffi::Buffer<D> vel, ffi::Buffer<D> omega,
                   ffi::Buffer<D> radius, ffi::Buffer<D> mass, ffi::Buffer<D> mass_per_r2,
                   ffi::Buffer<ffi::S32> material, ffi::Buffer<D> table, ffi::Buffer<ffi::S32> ci,
                   ffi::Buffer<ffi::S32> cj, ffi::Buffer<D> shear, ffi::Buffer<D> roll, double dt,
                   int64_t n_materials, int64_t uniform_index, bool rolling, bool normal_dashpot, bool shear_dashpot,
                   bool mass_per_r2_given, int64_t max_threads, ffi::ResultBuffer<D> force,
                   ffi::ResultBuffer<D> torque, ffi::ResultBuffer<D> shear_out, ffi::ResultBuffer<D> roll_out,
                   ffi::ResultBuffer<D> partial, ffi::ResultBuffer<D> rows) {
  using T = ffi::NativeType<D>;
  const int64_t n = radius.element_count(), p = ci.element_count();
  if (n == 0) return ffi::Error::Success();
  Law<T> law{n, n_materials, uniform_index, rolling, normal_dashpot, shear_dashpot, mass_per_r2_given,
             T(dt), mass_per_r2.typed_data()[0], pos.typed_data(), vel.typed_data(), omega.typed_data(),
             radius.typed_data(), mass.typed_data(), table.typed_data(), material.typed_data(),
             ci.typed_data(), cj.typed_data(), shear.typed_data(), roll.typed_data(),
             shear_out->typed_data(), roll_out->typed_data(), p};
  int64_t threads = std::max<int64_t>(1, std::min<int64_t>(pool.num_threads(), max_threads));
  // Below a few thousand entries a second thread costs more than it saves (law_and_sums also counts
  // the filled entries alone).
  if (p < 4096) threads = 1;
  law_and_sums(law, threads, force->typed_data(), torque->typed_data(), partial->typed_data(), rows->typed_data(),
               [&pool, threads](int64_t count, auto body) {
                 parallel_for(pool, threads - 1, count, body);
               });
  return ffi::Error::Success();
}

template <ffi::DataType D>
constexpr auto Binding() {
  return ffi::Ffi::Bind()
      .Ctx<ffi::ThreadPool>()
      .template Arg<ffi::Buffer<D>>()  // position [N, 2]
      .template Arg<ffi::Buffer<D>>()  // velocity [N, 2]
      .template Arg<ffi::Buffer<D>>()  // angular velocity [N]
      .template Arg<ffi::Buffer<D>>()  // radius [N]
      .template Arg<ffi::Buffer<D>>()  // mass [N]
      .template Arg<ffi::Buffer<D>>()  // rho pi t [1] (used where mass_per_r2_given)
      .template Arg<ffi::Buffer<ffi::S32>>()  // material [N]
      .template Arg<ffi::Buffer<D>>()  // pair table [6, M * M]: kn, ks, friction, rolling resistance, beta_n, beta_s
      .template Arg<ffi::Buffer<ffi::S32>>()  // i [P]
      .template Arg<ffi::Buffer<ffi::S32>>()  // j [P]
      .template Arg<ffi::Buffer<D>>()  // shear force [P]
      .template Arg<ffi::Buffer<D>>()  // rolling moment [P]
      .template Attr<double>("dt")
      .template Attr<int64_t>("n_materials")
      .template Attr<int64_t>("uniform_index")
      .template Attr<bool>("rolling")
      .template Attr<bool>("normal_dashpot")
      .template Attr<bool>("shear_dashpot")
      .template Attr<bool>("mass_per_r2_given")
      .template Attr<int64_t>("max_threads")
      .template Ret<ffi::Buffer<D>>()   // force [N, 2]
      .template Ret<ffi::Buffer<D>>()   // torque [N]
      .template Ret<ffi::Buffer<D>>()   // new shear force [P]
      .template Ret<ffi::Buffer<D>>()   // new rolling moment [P]
      .template Ret<ffi::Buffer<D>>()   // scratch [N, 3]: the second piece's sums
      .template Ret<ffi::Buffer<D>>();  // scratch [P, 4]: the law's rows
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdrawPairLawF32, PairLaw<ffi::F32>, Binding<ffi::F32>());
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdrawPairLawF64, PairLaw<ffi::F64>, Binding<ffi::F64>());
