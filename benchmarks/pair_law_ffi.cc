// benchmarks/ab_ffi_pair.py: a linear spring-dashpot contact with Coulomb friction between disks, summed
// onto the disks, as one hand-written loop called through XLA's FFI (the same arithmetic as its jax.numpy twin).
#include <cmath>
#include <cstdint>
#include <cstring>
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

static ffi::Error PairImpl(ffi::Buffer<ffi::F32> pos, ffi::Buffer<ffi::F32> vel, ffi::Buffer<ffi::F32> omega,
                           ffi::Buffer<ffi::F32> radius, ffi::Buffer<ffi::S32> pi, ffi::Buffer<ffi::S32> pj,
                           ffi::Buffer<ffi::F32> shear, float kn, float ks, float gn, float mu, float dt,
                           ffi::ResultBuffer<ffi::F32> force, ffi::ResultBuffer<ffi::F32> torque,
                           ffi::ResultBuffer<ffi::F32> shear_out) {
  const int64_t n = radius.element_count();
  const int64_t p = pi.element_count();
  const float* x = pos.typed_data();
  const float* v = vel.typed_data();
  const float* w = omega.typed_data();
  const float* r = radius.typed_data();
  const int32_t* I = pi.typed_data();
  const int32_t* J = pj.typed_data();
  const float* s0 = shear.typed_data();
  float* f = force->typed_data();
  float* tq = torque->typed_data();
  float* s1 = shear_out->typed_data();
  std::memset(f, 0, sizeof(float) * 2 * n);
  std::memset(tq, 0, sizeof(float) * n);
  for (int64_t k = 0; k < p; ++k) {
    const int32_t i = I[k], j = J[k];
    s1[k] = 0.0f;
    if (j >= n) continue;
    const float dx = x[2 * j] - x[2 * i], dy = x[2 * j + 1] - x[2 * i + 1];
    const float d2 = dx * dx + dy * dy, rs = r[i] + r[j];
    if (d2 >= rs * rs) continue;
    const float d = std::sqrt(d2), nx = dx / d, ny = dy / d, tx = -ny, ty = nx;
    const float spin = w[j] * r[j] + w[i] * r[i];
    const float rx = v[2 * j] - v[2 * i] - spin * tx, ry = v[2 * j + 1] - v[2 * i + 1] - spin * ty;
    const float vn = rx * nx + ry * ny, vt = rx * tx + ry * ty;
    const float fn = std::fmax(kn * (rs - d) - gn * vn, 0.0f);
    const float cap = mu * fn;
    const float s = std::fmin(std::fmax(s0[k] - ks * vt * dt, -cap), cap);
    s1[k] = s;
    const float Fx = fn * nx + s * tx, Fy = fn * ny + s * ty;
    f[2 * i] -= Fx; f[2 * i + 1] -= Fy; f[2 * j] += Fx; f[2 * j + 1] += Fy;
    tq[i] -= r[i] * s; tq[j] -= r[j] * s;
  }
  return ffi::Error::Success();
}

XLA_FFI_DEFINE_HANDLER_SYMBOL(PairLaw, PairImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::S32>>()
                                  .Arg<ffi::Buffer<ffi::S32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Attr<float>("kn")
                                  .Attr<float>("ks")
                                  .Attr<float>("gn")
                                  .Attr<float>("mu")
                                  .Attr<float>("dt")
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>());
