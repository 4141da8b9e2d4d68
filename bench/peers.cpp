#include "peers.hpp"

#include <immintrin.h>
#include <omp.h>

#include <cmath>
#include <memory>
#include <random>
#include <stdexcept>

#include "bounce/reference/reference.hpp"

namespace bounce::bench {

namespace {

// Page-aligned, first touched by the threads that will use each part (so pages land evenly).
struct FloatArray {
    explicit FloatArray(std::size_t n)
        : n(n),
          p(static_cast<float*>(
              std::aligned_alloc(4096, (n * sizeof(float) + 4095) / 4096 * 4096))) {
        if (!p) throw std::bad_alloc();
#pragma omp parallel for schedule(static)
        for (std::size_t i = 0; i < n; ++i) p[i] = 0.0f;
    }
    ~FloatArray() { std::free(p); }
    FloatArray(const FloatArray&) = delete;
    FloatArray& operator=(const FloatArray&) = delete;
    std::size_t n;
    float* p;
};

void fill_unit(float* x, float* y, float* z, std::size_t stride, std::size_t n, unsigned seed) {
    std::mt19937 rng(seed);
    std::normal_distribution<float> g;
    for (std::size_t i = 0; i < n; ++i) {
        float a = g(rng), b = g(rng), c = g(rng);
        float s = 1.0f / std::sqrt(a * a + b * b + c * c);
        x[i * stride] = a * s, y[i * stride] = b * s, z[i * stride] = c * s;
    }
}

}  // namespace

bool have_streaming_triad() {
#if defined(__AVX512F__) || defined(__AVX__)
    return true;
#else
    return false;
#endif
}

PeerResult stream_triad(std::size_t elements, const TimingOptions& opt, bool streaming) {
    if (streaming && !have_streaming_triad())
        throw std::logic_error("stream_triad: no streaming stores in this build");
    FloatArray a(elements), b(elements), c(elements);
#pragma omp parallel for schedule(static)
    for (std::size_t i = 0; i < elements; ++i) b.p[i] = 1.0f, c.p[i] = 2.0f;
    const float s = 3.0f;
    float* __restrict pa = a.p;
    const float* __restrict pb = b.p;
    const float* __restrict pc = c.p;
    auto t = measure(
        [&] {
            return wall_seconds([&] {
                if (!streaming) {
#pragma omp parallel for simd schedule(static)
                    for (std::size_t i = 0; i < elements; ++i) pa[i] = pb[i] + s * pc[i];
                    return;
                }
#if defined(__AVX512F__) || defined(__AVX__)
#if defined(__AVX512F__)
                constexpr std::size_t w = 16;  // the arrays are page-aligned: every block is too
                const __m512 vs = _mm512_set1_ps(s);
#else
                constexpr std::size_t w = 8;
                const __m256 vs = _mm256_set1_ps(s);
#endif
                const std::size_t blocks = elements / w;
                // Each thread fences its own streaming stores before the region ends.
#pragma omp parallel
                {
#pragma omp for schedule(static)
                    for (std::size_t k = 0; k < blocks; ++k) {
#if defined(__AVX512F__)
                        _mm512_stream_ps(
                            pa + w * k,
                            _mm512_add_ps(_mm512_load_ps(pb + w * k),
                                          _mm512_mul_ps(vs, _mm512_load_ps(pc + w * k))));
#else
                        _mm256_stream_ps(
                            pa + w * k,
                            _mm256_add_ps(_mm256_load_ps(pb + w * k),
                                          _mm256_mul_ps(vs, _mm256_load_ps(pc + w * k))));
#endif
                    }
                    _mm_sfence();
                }
                for (std::size_t i = blocks * w; i < elements; ++i) pa[i] = pb[i] + s * pc[i];
#endif
            });
        },
        opt);
    return {streaming ? "stream-triad-nt" : "stream-triad",
            elements,
            t.median_s,
            3.0 * sizeof(float) * elements,
            t.repeats,
            omp_get_max_threads(),
            ""};
}

namespace {

using V = ref::Vec3<float>;

// The scalar formula over packed xyz (aos) or three planes of `rays` floats (soa), all cores.
void reflect_aos(const float* __restrict pd, const float* __restrict pn, float* __restrict pr,
                 std::size_t rays) {
#pragma omp parallel for simd schedule(static)
    for (std::size_t i = 0; i < rays; ++i) {
        V o = ref::reflect(V{pd[3 * i], pd[3 * i + 1], pd[3 * i + 2]},
                           V{pn[3 * i], pn[3 * i + 1], pn[3 * i + 2]});
        pr[3 * i] = o.x, pr[3 * i + 1] = o.y, pr[3 * i + 2] = o.z;
    }
}

void reflect_soa(const float* __restrict pd, const float* __restrict pn, float* __restrict pr,
                 std::size_t rays) {
#pragma omp parallel for simd schedule(static)
    for (std::size_t i = 0; i < rays; ++i) {
        V o = ref::reflect(V{pd[i], pd[i + rays], pd[i + 2 * rays]},
                           V{pn[i], pn[i + rays], pn[i + 2 * rays]});
        pr[i] = o.x, pr[i + rays] = o.y, pr[i + 2 * rays] = o.z;
    }
}

}  // namespace

PeerResult cpp_reflect(std::size_t rays, bool soa, const TimingOptions& opt) {
    FloatArray d(3 * rays), n(3 * rays), r(3 * rays);
    // Planes x|y|z for soa, interleaved xyz for aos.
    const std::size_t stride = soa ? 1 : 3, plane = soa ? rays : 1;
    fill_unit(d.p, d.p + plane, d.p + 2 * plane, stride, rays, 1);
    fill_unit(n.p, n.p + plane, n.p + 2 * plane, stride, rays, 2);
    auto once = [&] { (soa ? reflect_soa : reflect_aos)(d.p, n.p, r.p, rays); };
    auto t = measure([&] { return wall_seconds(once); }, opt);
    return {soa ? "cpp-openmp-soa" : "cpp-openmp-aos",
            rays,
            t.median_s,
            36.0 * rays,
            t.repeats,
            omp_get_max_threads(),
            ""};
}

void cpp_reflect_batch(std::span<const float> d, std::span<const float> n, std::span<float> r) {
    if (n.size() != d.size() || r.size() != d.size() || d.size() % 3 != 0)
        throw std::invalid_argument("cpp_reflect_batch: d, n and r must hold the same 3n floats");
    reflect_aos(d.data(), n.data(), r.data(), d.size() / 3);
}

std::string peer_build() {
#if defined(__clang__)
    const char* compiler = "clang ";
#else
    const char* compiler = "g++ ";
#endif
    return compiler + std::string(__VERSION__) + ", -O3 -march=native -fopenmp";
}

}  // namespace bounce::bench
