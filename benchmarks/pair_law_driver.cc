// The compiled pair law (jaxdraw/engine/native/pair_law.cc) timed alone, outside XLA, on a state that
// benchmarks/dump_pair_state.py wrote: the law and the sums onto the disks, as one call of the step
// makes them, on 1 and 2 threads (OpenMP standing in for XLA's pool), interleaved round by round;
// median and least wall time per call and per list entry. Build and run:
//
//   g++ -O3 -march=native -fno-math-errno -fno-trapping-math -std=c++17 -fopenmp \
//       -I"$(python -c 'import jax; print(jax.ffi.include_dir())')" benchmarks/pair_law_driver.cc -o pair_law_driver
//   ./pair_law_driver out/pair_state_30k [calls per round]
#include "../jaxdraw/engine/native/pair_law.cc"

#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

template <typename V>
std::vector<V> load(const std::string& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::vector<V> v(size_t(in.tellg()) / sizeof(V));
  in.seekg(0);
  in.read(reinterpret_cast<char*>(v.data()), std::streamsize(v.size() * sizeof(V)));
  return v;
}

template <typename T>
void run(const std::string& d, double dt, int64_t n_materials, int64_t uniform, int calls) {
  auto x = load<T>(d + "/x.bin"), v = load<T>(d + "/v.bin"), w = load<T>(d + "/w.bin"), r = load<T>(d + "/r.bin"),
       mass = load<T>(d + "/mass.bin"), shear = load<T>(d + "/shear.bin"), roll = load<T>(d + "/roll.bin"),
       table = load<T>(d + "/table.bin"), mpr2 = load<T>(d + "/mpr2.bin");
  auto I = load<int32_t>(d + "/i.bin"), J = load<int32_t>(d + "/j.bin"), mat = load<int32_t>(d + "/mat.bin");
  const int64_t n = int64_t(r.size()), p = int64_t(I.size());
  std::vector<T> shear_out(p), roll_out(p), rows(4 * p), force(2 * n), torque(n), partial(3 * n);
  // The peer scene's law: one material, a normal dashpot, m_c from rho pi t R^2.
  Law<T> law{n, n_materials, uniform * n_materials + uniform, false, true, false, true, T(dt), mpr2[0],
             x.data(), v.data(), w.data(), r.data(), mass.data(), table.data(), mat.data(), I.data(), J.data(),
             shear.data(), roll.data(), shear_out.data(), roll_out.data(), p};
  const int thread_counts[2] = {1, 2};
  std::vector<double> times[2];
  for (int round = 0; round < 9; ++round)
    for (int q = 0; q < 2; ++q) {
      const int threads = thread_counts[q];
      auto for_each = [threads](int64_t count, auto body) {
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads)
        for (int64_t k = 0; k < count; ++k) body(k);
      };
      const auto t0 = std::chrono::steady_clock::now();
      for (int c = 0; c < calls; ++c)
        law_and_sums(law, threads, force.data(), torque.data(), partial.data(), rows.data(), for_each);
      times[q].push_back(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count() /
                         calls);
    }
  for (int q = 0; q < 2; ++q) {
    std::sort(times[q].begin(), times[q].end());
    const double median = times[q][times[q].size() / 2];
    std::printf("%ld disks, %ld entries, %zu-byte floats, %d thread(s): median %.1f us per call (%.2f ns per "
                "entry), least %.1f us\n", long(n), long(p), sizeof(T), thread_counts[q], median, median * 1e3 / p,
                times[q][0]);
  }
}

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s STATE_FOLDER [calls per round]\n", argv[0]);
    return 2;
  }
  const std::string d = argv[1];
  const int calls = argc > 2 ? std::atoi(argv[2]) : 20;
  std::ifstream layout(d + "/layout.txt");
  long n, p;
  std::string precision;
  double dt;
  int64_t n_materials, uniform;
  if (!(layout >> n >> p >> precision >> dt >> n_materials >> uniform)) {
    std::fprintf(stderr, "cannot read %s/layout.txt\n", d.c_str());
    return 2;
  }
  if (precision == "float64")
    run<double>(d, dt, n_materials, uniform, calls);
  else
    run<float>(d, dt, n_materials, uniform, calls);
  return 0;
}
