// The two ways Reflector moves data give the same bits: chunks copied through device buffers, and
// kernels run in place on the caller's aligned memory (CPU devices). Both against one single
// launch.
#include <cstring>
#include <random>

#include "bounce/core/aligned.hpp"
#include "bounce/reflect/reflect.hpp"
#include "support.hpp"

namespace {

using bounce::aligned_vector;

void fill(aligned_vector<float>& v, std::mt19937_64& rng) {
    std::normal_distribution<float> g;
    for (auto& x : v) x = g(rng);
}

bool same_bits(const float* a, const float* b, std::size_t n) {
    return n == 0 || std::memcmp(a, b, n * 4) == 0;  // memcmp's pointers must not be null
}

}  // namespace

TEST_CASE("copied and in-place streaming agree bit for bit with one launch",
          "[reflect][chunking]") {
    auto rt = bounce::test::runtime();
    const auto variant = GENERATE(as<std::string>{}, "f32", "f32-normalize");
    const std::size_t chunk = 1024;  // a multiple of 32 rays: every chunk stays 128-byte aligned
    const std::size_t rays = GENERATE(0, 1, 7, 1023, 1024, 1025, 3 * 1024 + 5);
    const std::uint64_t seed = bounce::test::seed();
    INFO("variant " << variant << ", rays " << rays << ", seed " << seed);
    std::mt19937_64 rng(seed);
    aligned_vector<float> d(3 * rays + 1), n(3 * rays + 1);
    fill(d, rng);
    fill(n, rng);

    bounce::ReflectOptions one_launch;
    one_launch.chunk_rays = rays + 1;
    one_launch.zero_copy = false;
    bounce::ReflectOptions chunked;
    chunked.chunk_rays = chunk;

    SECTION("AoS") {
        aligned_vector<float> want(3 * rays), in_place(3 * rays), copied(3 * rays + 1);
        bounce::Reflector(rt, variant, one_launch)
            .reflect({d.data(), 3 * rays}, {n.data(), 3 * rays}, want);
        auto s = bounce::Reflector(rt, variant, chunked)
                     .reflect({d.data(), 3 * rays}, {n.data(), 3 * rays}, in_place);
        CHECK(s.zero_copy == (rays > 0 && rt->info().host_unified_memory));
        CHECK(same_bits(want.data(), in_place.data(), 3 * rays));
        // One float off the alignment: the copy path must take over and give the same bits.
        auto c = bounce::Reflector(rt, variant, chunked)
                     .reflect({d.data() + 1, 3 * rays}, {n.data() + 1, 3 * rays},
                              {copied.data() + 1, 3 * rays});
        CHECK_FALSE(c.zero_copy);
        aligned_vector<float> want_shifted(3 * rays);
        bounce::Reflector(rt, variant, one_launch)
            .reflect({d.data() + 1, 3 * rays}, {n.data() + 1, 3 * rays}, want_shifted);
        CHECK(same_bits(want_shifted.data(), copied.data() + 1, 3 * rays));
        CHECK(s.chunks == (rays + chunk - 1) / chunk);
    }
    SECTION("SoA") {
        auto planes = [&](aligned_vector<float>& v) {
            return bounce::Planes{
                {v.data(), rays}, {v.data() + rays, rays}, {v.data() + 2 * rays, rays}};
        };
        auto cplanes = [&](aligned_vector<float>& v) {
            auto p = planes(v);
            return bounce::ConstPlanes{p.x, p.y, p.z};
        };
        aligned_vector<float> want(3 * rays), got(3 * rays);
        bounce::Reflector(rt, variant, one_launch).reflect(cplanes(d), cplanes(n), planes(want));
        auto s =
            bounce::Reflector(rt, variant, chunked).reflect(cplanes(d), cplanes(n), planes(got));
        // Planes 2 and 3 start at rays*4 bytes: in place only when that keeps them aligned.
        CHECK(s.zero_copy == (rays > 0 && rt->info().host_unified_memory && rays * 4 % 128 == 0));
        CHECK(same_bits(want.data(), got.data(), 3 * rays));
    }
}

TEST_CASE("a chunk reflected in place may be its own input", "[reflect][chunking]") {
    auto rt = bounce::test::runtime();
    const std::size_t rays = 5000;
    std::mt19937_64 rng(bounce::test::seed());
    aligned_vector<float> d(3 * rays), n(3 * rays), want(3 * rays);
    fill(d, rng);
    fill(n, rng);
    bounce::ReflectOptions opt;
    opt.chunk_rays = 1024;
    bounce::Reflector r(rt, "f32", opt);
    r.reflect(d, n, want);
    r.reflect(d, n, d);  // out == dirs: allowed, each chunk reads before it writes
    CHECK(same_bits(want.data(), d.data(), 3 * rays));
}
