// The hits of every scene of `bounce bench intersect`, for scripts/compare-commits.sh: the bench's
// generated scenes traced with its own camera rays and their mirror rays, through the library's
// public API only, written as raw arrays (one file per scene and query) that the script compares
// byte for byte between two builds. Compiled against each build's libbounce.a and
// libbounce_bench.a; the headers are picked by what the commit has (folders by concept, or the
// older flat layout).
//
// usage: dump_hits OUT_DIR [WIDTH HEIGHT [SCENE...]]   (default 1920 1080, every bench scene)
// writes OUT_DIR/SCENE.KIND.bin for KIND in
//   primary.closest, primary.any    Hit records of the camera rays
//   primary.occluded                one byte a camera ray
//   primary.surface                 SurfacePoint of each camera hit (all zero but prim for a miss)
//   secondary.rays                  the mirror rays of the camera hits (spawn_reflected, compacted
//                                   as the bench does)
//   secondary.closest, secondary.any
#if __has_include("bounce/geometry/intersect.hpp")
#include "bounce/core/runtime.hpp"
#include "bounce/geometry/intersect.hpp"
#include "bounce/geometry/scene_gen.hpp"
#else
#include "bounce/intersect.hpp"
#include "bounce/runtime.hpp"
#include "bounce/scene_gen.hpp"
#endif
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <span>
#include <string>
#include <vector>

#include "intersect_bench.hpp"

namespace {

template <class T>
void write_array(const std::filesystem::path& path, std::span<const T> data) {
    std::ofstream out(path, std::ios::binary);
    out.write(reinterpret_cast<const char*>(data.data()), std::streamsize(data.size_bytes()));
    if (!out) throw std::runtime_error("cannot write " + path.string());
}

std::size_t count_hits(std::span<const bounce::Hit> hits) {
    std::size_t n = 0;
    for (const auto& h : hits) n += h.prim >= 0;
    return n;
}

void dump_scene(const std::shared_ptr<bounce::Runtime>& rt, const std::string& name, int width,
                int height, const std::filesystem::path& dir) {
    using namespace bounce;
    const gen::BenchScene bs = gen::bench_scene(name);
    Intersector ix(rt, bs.scene);
    const auto file = [&](const char* kind) { return dir / (name + "." + kind + ".bin"); };

    const aligned_vector<Ray> primary = bench::camera_rays(bs.camera, width, height);
    aligned_vector<Hit> closest(primary.size()), any(primary.size());
    ix.intersect(primary, closest, Query::closest);
    ix.intersect(primary, any, Query::any);
    std::vector<std::uint8_t> occluded(primary.size());
    ix.occluded(primary, occluded);
    std::vector<SurfacePoint> surface(primary.size(), SurfacePoint{});
    ix.surface(primary, closest, surface);
    for (auto& s : surface)
        if (s.prim < 0) s = SurfacePoint{{}, 0, {}, 0, {}, -1};  // the rest is unspecified
    write_array<Hit>(file("primary.closest"), closest);
    write_array<Hit>(file("primary.any"), any);
    write_array<std::uint8_t>(file("primary.occluded"), occluded);
    write_array<SurfacePoint>(file("primary.surface"), surface);

    aligned_vector<Ray> spawned(primary.size());
    ix.spawn_reflected(primary, closest, spawned);
    const bench::Secondary sec = bench::compact_secondary(spawned, closest);
    aligned_vector<Hit> sec_closest(sec.rays.size()), sec_any(sec.rays.size());
    ix.intersect(sec.rays, sec_closest, Query::closest);
    ix.intersect(sec.rays, sec_any, Query::any);
    write_array<Ray>(file("secondary.rays"), sec.rays);
    write_array<Hit>(file("secondary.closest"), sec_closest);
    write_array<Hit>(file("secondary.any"), sec_any);

    std::printf("%s: %zu camera rays, %zu hits (any %zu); %zu mirror rays, %zu hits (any %zu)\n",
                name.c_str(), primary.size(), count_hits(closest), count_hits(any), sec.rays.size(),
                count_hits(sec_closest), count_hits(sec_any));
}

}  // namespace

int main(int argc, char** argv) try {
    if (argc != 2 && argc < 4) {
        std::fprintf(stderr, "usage: %s OUT_DIR [WIDTH HEIGHT [SCENE...]]\n", argv[0]);
        return 2;
    }
    const std::filesystem::path dir = argv[1];
    const int width = argc > 2 ? std::atoi(argv[2]) : 1920,
              height = argc > 3 ? std::atoi(argv[3]) : 1080;
    std::vector<std::string> names(argv + std::min(argc, 4), argv + argc);
    if (names.empty()) names = bounce::gen::bench_scene_names();
    std::filesystem::create_directories(dir);
    const auto rt = bounce::Runtime::open();
    for (const auto& name : names) dump_scene(rt, name, width, height, dir);
    return 0;
} catch (const std::exception& e) {
    std::fprintf(stderr, "dump_hits: %s\n", e.what());
    return 1;
}
