// Bandwidth of a two-array triad (b[i] = a[i] * s + b[i], float, OpenMP over every core) against its
// footprint, 2 MB to 1 GB in all: where the caches end on this machine. Best of repeats.
// Build and run from the repository root:
//   g++ -O3 -march=native -fopenmp bench/probes/cache_triad.cpp -o /tmp/cache_triad && /tmp/cache_triad
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <vector>

int main() {
    for (std::size_t mb : {1, 2, 4, 8, 16, 32, 64, 128, 256, 512}) {  // per array
        const std::size_t n = mb * 1024 * 1024 / sizeof(float);
        std::vector<float> a(n, 1.0f), b(n, 2.0f);
        double best = 1e9;
        const int reps = std::max<int>(3, int(2048 / mb));
        for (int r = 0; r < reps; ++r) {
            const auto t0 = std::chrono::steady_clock::now();
#pragma omp parallel for schedule(static)
            for (std::size_t i = 0; i < n; ++i) b[i] = a[i] * 1.0001f + b[i];
            best = std::min(best, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
        }
        // Two reads and one write a float, STREAM's way (no write-allocate traffic counted).
        std::printf("%4zu MB in all: %6.1f GB/s\n", 2 * mb, 3.0 * double(n) * sizeof(float) / best / 1e9);
    }
}
