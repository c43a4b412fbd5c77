// The machine's memory bandwidth, STREAM's triad a = b + 3 c over three 256 MiB arrays of doubles, on 1 and
// 2 threads, best of 5 (24 bytes counted per element: the write's read-for-ownership is not counted).
// For the limit of the compiled pair law at sizes whose list outgrows the caches (benchmarks/README.md).
//
//   g++ -O3 -march=native -fopenmp benchmarks/memory_triad.cc -o memory_triad && ./memory_triad
#include <chrono>
#include <cstdio>
#include <vector>
#include <algorithm>
int main() {
  const long n = 1L << 25;  // 32M doubles, 256 MiB per array
  std::vector<double> a(n, 1), b(n, 2), c(n, 3);
  for (int threads : {1, 2}) {
    double best = 0;
    for (int rep = 0; rep < 5; ++rep) {
      auto t0 = std::chrono::steady_clock::now();
#pragma omp parallel for num_threads(threads)
      for (long k = 0; k < n; ++k) a[k] = b[k] + 3.0 * c[k];
      double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      best = std::max(best, 24.0 * n / s / 1e9);
    }
    printf("triad, %d thread(s): %.1f GB/s (best of 5, counting 24 bytes per element)\n", threads, best);
  }
}
