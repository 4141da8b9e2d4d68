// The host side of launching kernels: arguments bound in declaration order with their count
// checked against the kernel's (src/bounce/core/kernel_args.hpp), and the work-group size of
// IntersectOptions honoured by every intersect kernel without changing a result.
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include "bounce/core/aligned.hpp"
#include "bounce/core/error.hpp"
#include "bounce/core/kernel_args.hpp"
#include "bounce/geometry/intersect.hpp"
#include "bounce/geometry/scene.hpp"
#include "bounce/geometry/scene_gen.hpp"
#include "support.hpp"

using bounce::Error;
using bounce::Exit;

TEST_CASE("a kernel bound with the wrong number of arguments fails naming it and both counts",
          "[launch][kernel_args]") {
    auto rt = bounce::test::runtime();
    cl::Program program = rt->program("reflect");
    cl::Kernel k(program, "reflect_f32_aos");          // d, n, r
    cl::Kernel tail(program, "reflect_f32_aos_tail");  // d, n, r, first, count
    const cl::Buffer b = rt->buffer(CL_MEM_READ_WRITE, 4096);
    CHECK_NOTHROW(bounce::bind_args(k, b, b, b));
    CHECK_NOTHROW(bounce::bind_args(k, bounce::arg_group(b, b), b));  // a group expands in place
    CHECK_NOTHROW(
        bounce::bind_args(tail, std::vector<cl::Buffer>{b, b, b}, cl_uint(0), cl_uint(1)));

    auto expect_fault = [](auto bind, const char* counts) {
        try {
            bind();
            FAIL("no error");
        } catch (const Error& e) {
            INFO(e.what());
            CHECK(e.code() == Exit::device_fault);
            CHECK_THAT(e.what(), Catch::Contains("reflect_f32_aos") && Catch::Contains(counts));
        }
    };
    expect_fault([&] { bounce::bind_args(k, b, b); }, "declares 3 arguments, but the host binds 2");
    expect_fault([&] { bounce::bind_args(k, b, b, b, cl_uint(7)); },
                 "declares 3 arguments, but the host binds 4");
    expect_fault(
        [&] {
            bounce::bind_args(k, std::vector<cl::Buffer>{b, b, b}, bounce::arg_group(b));
        },
        "declares 3 arguments, but the host binds 4");
    expect_fault([&] { bounce::bind_args(tail, b, b, b, cl_uint(0)); },
                 "declares 5 arguments, but the host binds 4");
}

TEST_CASE("IntersectOptions::local_size: every kernel honours it, with the same results",
          "[launch][intersect]") {
    // Spheres, a plane and a mesh: every primitive's code, in every kernel of intersect.cl.
    bounce::Scene scene = bounce::gen::spheres(10, 1);
    scene.add_plane({0, -1.5f, 0}, {0, 1, 0});
    scene.add_mesh(bounce::gen::torus_mesh(24, 12));
    // A partial packet, and a partial work-group at every size; from around the scene to its
    // middle, most of them hitting.
    const std::size_t count = 5003;
    std::mt19937_64 rng(bounce::test::seed());
    INFO(bounce::test::seed_text());
    std::uniform_real_distribution<float> u(-1, 1);
    bounce::aligned_vector<bounce::Ray> rays(count);
    for (auto& r : rays) {
        const float o[3] = {8 * u(rng), 8 * u(rng), 8 * u(rng)};
        const float t[3] = {u(rng), u(rng), u(rng)};
        r = {{o[0], o[1], o[2]},
             0,
             {t[0] - o[0], t[1] - o[1], t[2] - o[2]},
             std::numeric_limits<float>::infinity()};
    }

    struct Results {
        std::vector<bounce::Hit> closest, any;
        std::vector<std::uint8_t> occluded;
        std::vector<bounce::SurfacePoint> surface;
        std::vector<bounce::Ray> spawned;
    };
    auto run = [&](std::size_t local) {
        bounce::IntersectOptions opt;
        opt.local_size = local;
        opt.chunk_rays = 1024;  // several chunks, the last one short
        bounce::Intersector isect(bounce::test::runtime(), scene, opt);
        Results r;
        r.closest.resize(count), r.any.resize(count), r.occluded.resize(count);
        r.surface.resize(count), r.spawned.resize(count);
        isect.intersect(rays, r.closest);
        isect.intersect(rays, r.any, bounce::Query::any);
        isect.occluded(rays, r.occluded);
        isect.surface(rays, r.closest, r.surface);
        isect.spawn_reflected(rays, r.closest, r.spawned);
        return r;
    };
    auto same = [](const auto& a, const auto& b) {
        return a.size() == b.size() &&
               std::memcmp(a.data(), b.data(), a.size() * sizeof(a[0])) == 0;
    };
    const Results want = run(bounce::IntersectOptions{}.local_size);
    std::size_t hits = 0;
    for (const bounce::Hit& h : want.closest) hits += h.prim >= 0;
    CHECK(hits > count / 2);
    for (std::size_t local : {3, 32}) {
        INFO("work-groups of " << local << " work-items");
        const Results got = run(local);
        CHECK(same(got.closest, want.closest));
        CHECK(same(got.any, want.any));
        CHECK(same(got.occluded, want.occluded));
        CHECK(same(got.surface, want.surface));
        CHECK(same(got.spawned, want.spawned));
    }
}
