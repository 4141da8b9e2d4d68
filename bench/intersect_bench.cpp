#include "intersect_bench.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <memory>

#include "bounce/core/cl.hpp"
#include "bounce/core/error.hpp"
#include "embree_peer.hpp"

namespace bounce::bench {

// ---------------------------------------------------------------------------------------------------
// Rays.

namespace {

struct D3 {
    double x = 0, y = 0, z = 0;
};
D3 d3(const float* p) { return {p[0], p[1], p[2]}; }
D3 d3(const Float3& p) { return {p[0], p[1], p[2]}; }
D3 operator-(D3 a, D3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
D3 operator+(D3 a, D3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
D3 operator*(double s, D3 a) { return {s * a.x, s * a.y, s * a.z}; }
double dot(D3 a, D3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
D3 cross(D3 a, D3 b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
double length(D3 a) { return std::sqrt(dot(a, a)); }
D3 normalize(D3 a) { return (1 / length(a)) * a; }
double max_abs(D3 a) { return std::max({std::fabs(a.x), std::fabs(a.y), std::fabs(a.z)}); }

constexpr int kTile = 4;
constexpr double kEps32 = 0x1p-24;  // unit roundoff of float32

}  // namespace

Pixel camera_ray_pixel(std::size_t i, int width, int height) {
    const std::size_t tiles_x = std::size_t((width + kTile - 1) / kTile);
    // Full tile rows first: each holds kTile rows of the image, laid out tile by tile.
    const std::size_t row_block = std::size_t(kTile) * std::size_t(width);
    const std::size_t band = i / row_block;  // which band of kTile image rows
    std::size_t r = i % row_block;
    const int band_rows = std::min(kTile, height - int(band) * kTile);
    // Within the band: tiles of kTile columns (the last one narrower), each band_rows tall.
    const std::size_t full_tile = std::size_t(kTile) * std::size_t(band_rows);
    std::size_t tx = r / full_tile;
    if (tx >= tiles_x - 1) tx = tiles_x - 1;  // the last, possibly narrower tile
    r -= tx * full_tile;
    const int tile_w = std::min(kTile, width - int(tx) * kTile);
    return {int(tx) * kTile + int(r % std::size_t(tile_w)),
            int(band) * kTile + int(r / std::size_t(tile_w))};
}

aligned_vector<Ray> camera_rays(const gen::Camera& cam, int width, int height) {
    const D3 eye = d3(cam.eye);
    const D3 forward = normalize(d3(cam.look_at) - eye);
    const D3 right = normalize(cross(forward, d3(cam.up)));
    const D3 up = cross(right, forward);
    const double tan_half = std::tan(double(cam.vfov_degrees) * M_PI / 360.0);
    const double aspect = double(width) / double(height);
    aligned_vector<Ray> rays;
    rays.reserve(std::size_t(width) * std::size_t(height));
    const float inf = std::numeric_limits<float>::infinity();
    for (int by = 0; by < height; by += kTile)
        for (int bx = 0; bx < width; bx += kTile)
            for (int y = by; y < std::min(by + kTile, height); ++y)
                for (int x = bx; x < std::min(bx + kTile, width); ++x) {
                    const double sx = (2 * (x + 0.5) / width - 1) * tan_half * aspect;
                    const double sy = (1 - 2 * (y + 0.5) / height) * tan_half;
                    const D3 d = normalize(forward + sx * right + sy * up);
                    rays.push_back({{cam.eye[0], cam.eye[1], cam.eye[2]},
                                    0.0f,
                                    {float(d.x), float(d.y), float(d.z)},
                                    inf});
                }
    return rays;
}

Secondary compact_secondary(std::span<const Ray> spawned, std::span<const Hit> primary_hits) {
    if (spawned.size() != primary_hits.size())
        throw std::invalid_argument("compact_secondary: one spawned ray per primary hit");
    Secondary s;
    for (std::size_t i = 0; i < spawned.size(); ++i) {
        if (primary_hits[i].prim < 0) continue;  // spawn_reflected left an empty ray
        s.rays.push_back(spawned[i]);
        s.from_prim.push_back(primary_hits[i].prim);
        s.primary.push_back(std::uint32_t(i));
    }
    return s;
}

// ---------------------------------------------------------------------------------------------------
// Agreement.

const char* hit_class_name(HitClass c) {
    switch (c) {
        case HitClass::agree:
            return "agree";
        case HitClass::tie:
            return "tie";
        case HitClass::silhouette:
            return "silhouette";
        case HitClass::self_hit:
            return "self-hit";
        case HitClass::t_differs:
            return "t-differs";
        case HitClass::other:
            return "other";
    }
    return "?";
}

bool grazes(const Scene& scene, std::int32_t prim, const Ray& ray) {
    const ShapeInfo& shape = scene.shape_of(prim);
    const D3 o = d3(ray.org), d = d3(ray.dir);
    const double band = kGrazeUlps * kEps32;
    switch (shape.type) {
        case ShapeType::sphere: {
            const Sphere& s = scene.spheres[shape.index];
            const D3 f = o - d3(s.center);
            const D3 u = normalize(d);
            const D3 perp = f - dot(f, u) * u;
            const double r2 = double(s.radius) * double(s.radius);
            const double cos2 = 1 - dot(perp, perp) / r2;
            return std::fabs(cos2) <= band * std::max(1.0, length(f) / double(s.radius));
        }
        case ShapeType::plane: {
            const Plane& p = scene.planes[shape.index];
            return std::fabs(dot(normalize(d), d3(p.normal))) <= band;
        }
        case ShapeType::mesh: {
            const TriangleMesh& m = scene.meshes[shape.index];
            const std::size_t tri = std::size_t(prim - m.first_prim);
            const float* pos = m.positions.data();
            const D3 p0 = d3(pos + 3 * m.indices[3 * tri]);
            const D3 p1 = d3(pos + 3 * m.indices[3 * tri + 1]);
            const D3 p2 = d3(pos + 3 * m.indices[3 * tri + 2]);
            // The watertight test decides in the plane perpendicular to the ray: it translates
            // the vertices to the ray's origin and projects them along the ray. There the ray is
            // the point 0, and edge (a, b) passes it at the distance
            // d.((a - o) x (b - o)) / |(b - a) x d| (d a unit vector), signed: > 0 on the
            // triangle's side. A grazing ray sees a thin sliver, so this distance, not the one in
            // the triangle's plane, is what rounding can flip.
            const D3 u = normalize(d);
            const D3 a[3] = {p0 - o, p1 - o, p2 - o};
            double w[3], len[3];
            for (int k = 0; k < 3; ++k) {
                const D3& x = a[k];
                const D3& y = a[(k + 1) % 3];
                w[k] = dot(u, cross(x, y));
                len[k] = length(cross(y - x, u));
            }
            const double sum = w[0] + w[1] + w[2];  // twice the projected area, signed
            if (sum == 0) return true;              // seen edge-on
            const double reach = band * std::max({max_abs(o), max_abs(p0), max_abs(p1), max_abs(p2),
                                                  max_abs(a[0]), max_abs(a[1]), max_abs(a[2])});
            double nearest = std::numeric_limits<double>::infinity();
            for (int k = 0; k < 3; ++k) {
                if (len[k] == 0) return true;                           // an edge along the ray
                const double dist = (sum > 0 ? w[k] : -w[k]) / len[k];  // < 0: outside
                if (dist < -reach) return false;  // well outside across this edge
                nearest = std::min(nearest, std::fabs(dist));
            }
            return nearest <= reach;
        }
    }
    return false;
}

namespace {

bool same_t(const Ray& ray, float a, float b) {
    const double scale =
        std::max({double(a), double(b), max_abs(d3(ray.org)) / length(d3(ray.dir))});
    return std::fabs(double(a) - double(b)) <= kAgreeRelT * scale;
}

}  // namespace

HitClass classify_hit(const Scene& scene, const Ray& ray, const Hit& a, const Hit& b,
                      std::int32_t from_prim) {
    const bool ha = a.prim >= 0, hb = b.prim >= 0;
    if (!ha && !hb) return HitClass::agree;
    if (ha && hb && a.prim == b.prim)
        return same_t(ray, a.t, b.t) ? HitClass::agree : HitClass::t_differs;
    if (ha && hb && same_t(ray, a.t, b.t)) return HitClass::tie;
    const Hit& nearer = !hb || (ha && a.t <= b.t) ? a : b;
    if (from_prim >= 0 && nearer.prim == from_prim) return HitClass::self_hit;
    return grazes(scene, nearer.prim, ray) ? HitClass::silhouette : HitClass::other;
}

std::size_t Agreement::disagreements() const {
    return rays - of(HitClass::agree) - of(HitClass::tie);
}

namespace {

// Counts ray i of class c with bounce's hit a and the peer's b.
void tally(Agreement& g, HitClass c, std::size_t i, const Ray& ray, const Hit& a, const Hit& b,
           std::size_t max_examples) {
    ++g.count[int(c)];
    if (c == HitClass::agree || c == HitClass::tie) return;
    if (a.prim >= 0 && b.prim < 0) ++g.bounce_hit_peer_missed;
    if (a.prim < 0 && b.prim >= 0) ++g.peer_hit_bounce_missed;
    if (c == HitClass::self_hit) {
        const bool bounce_nearer = b.prim < 0 || (a.prim >= 0 && a.t <= b.t);
        ++(bounce_nearer ? g.self_hit_bounce : g.self_hit_peer);
    }
    if (c == HitClass::other && g.examples.size() < max_examples)
        g.examples.push_back({i, ray, a, b});
}

}  // namespace

Agreement compare_hits(const Scene& scene, std::span<const Ray> rays, std::span<const Hit> a,
                       std::span<const Hit> b, std::span<const std::int32_t> from_prim,
                       std::size_t max_examples) {
    if (a.size() != rays.size() || b.size() != rays.size() ||
        (!from_prim.empty() && from_prim.size() != rays.size()))
        throw std::invalid_argument("compare_hits: one hit of each and one ray per index");
    Agreement g;
    g.rays = rays.size();
    for (std::size_t i = 0; i < rays.size(); ++i) {
        // Fast path: bit-identical outcomes need no geometry.
        if (a[i].prim == b[i].prim && (a[i].prim < 0 || a[i].t == b[i].t)) {
            ++g.count[int(HitClass::agree)];
            continue;
        }
        const std::int32_t from = from_prim.empty() ? -1 : from_prim[i];
        tally(g, classify_hit(scene, rays[i], a[i], b[i], from), i, rays[i], a[i], b[i],
              max_examples);
    }
    return g;
}

std::vector<std::size_t> differing_flags(std::span<const std::uint8_t> a,
                                         std::span<const std::uint8_t> b) {
    if (a.size() != b.size())
        throw std::invalid_argument("differing_flags: one flag of each a ray");
    std::vector<std::size_t> d;
    for (std::size_t i = 0; i < a.size(); ++i)
        if (a[i] != b[i]) d.push_back(i);
    return d;
}

Agreement compare_occlusion(const Scene& scene, std::span<const Ray> rays,
                            std::span<const std::size_t> differ, std::span<const Hit> a,
                            std::span<const Hit> b, std::span<const std::int32_t> from_prim,
                            std::size_t max_examples) {
    if (a.size() != differ.size() || b.size() != differ.size() ||
        (!from_prim.empty() && from_prim.size() != rays.size()))
        throw std::invalid_argument("compare_occlusion: one hit of each a differing ray");
    Agreement g;
    g.rays = rays.size();
    g.count[int(HitClass::agree)] = rays.size() - differ.size();
    for (std::size_t k = 0; k < differ.size(); ++k) {
        const std::size_t i = differ[k];
        const std::int32_t from = from_prim.empty() ? -1 : from_prim[i];
        HitClass c = classify_hit(scene, rays[i], a[k], b[k], from);
        if (c == HitClass::agree || c == HitClass::tie) c = HitClass::other;
        tally(g, c, i, rays[i], a[k], b[k], max_examples);
    }
    return g;
}

// ---------------------------------------------------------------------------------------------------
// The bench.

void check_options(const IntersectBenchOptions& opt) {
    std::vector<std::string> names = gen::bench_scene_names();
    for (const auto& m : mesh_scene_names()) names.push_back(m);
    for (const auto& s : opt.scenes)
        if (std::find(names.begin(), names.end(), s) == names.end()) {
            std::string list;
            for (const auto& n : names) list += (list.empty() ? "" : ", ") + n;
            bad_input("--scenes: unknown scene '" + s + "'; expected one of " + list +
                      " (--obj FILE for another mesh)");
        }
    for (const auto& f : opt.objs) {
        std::error_code ec;
        if (!std::filesystem::is_regular_file(f, ec))
            bad_input("--obj: " + f.string() + ": " +
                      (std::filesystem::exists(f, ec) ? "not a regular file" : "no such file"));
    }
    if (opt.width < 1 || opt.width > 16384) bad_input("--width: must be in [1, 16384]");
    if (opt.height < 1 || opt.height > 16384) bad_input("--height: must be in [1, 16384]");
    if (double(opt.width) * double(opt.height) > double(std::size_t(1) << 26))
        bad_input(
            "--width x --height: at most 2^26 rays (2 GiB of rays, 1 GiB of hits per tracer)");
    if (!(opt.timing.target_s > 0)) bad_input("--target-time: must be > 0 seconds");
}

std::vector<RayKind> ray_kinds(const IntersectBenchOptions& opt) {
    return opt.rays.empty() ? all_ray_kinds() : opt.rays;
}

std::string embree_config(const std::string& opencl_device) {
    const char* cpu = std::getenv("POCL_LLVM_CPU_NAME");
    const bool avx2_kernels = opencl_device.find("haswell") != std::string::npos ||
                              (cpu && std::string_view(cpu) == "haswell") ||
                              !__builtin_cpu_supports("avx512f");
    return avx2_kernels && __builtin_cpu_supports("avx2") ? "max_isa=avx2" : "";
}

namespace {
// Embree 3's ISA names from the least to the most capable.
constexpr std::string_view kIsas[] = {"sse2", "sse4.2", "avx", "avx2", "avx512"};
int isa_rank(std::string_view isa) {
    for (int i = 0; i < int(std::size(kIsas)); ++i)
        if (isa == kIsas[i]) return i;
    return -1;
}
std::string cpu_isa() {
    // Embree 3's AVX-512 ISA (avx512skx) needs F, DQ, CD, BW and VL.
    if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
        __builtin_cpu_supports("avx512cd") && __builtin_cpu_supports("avx512bw") &&
        __builtin_cpu_supports("avx512vl"))
        return "avx512";
    if (__builtin_cpu_supports("avx2")) return "avx2";
    if (__builtin_cpu_supports("avx")) return "avx";
    return __builtin_cpu_supports("sse4.2") ? "sse4.2" : "sse2";
}
}  // namespace

std::string embree_isa(const std::string& config) {
    const std::string best = cpu_isa();
    // "isa=X" or "max_isa=X": Embree uses X, or the CPU's best where that is less.
    const auto p = config.find("isa=");
    if (p == std::string::npos) return best;
    const std::string named = config.substr(p + 4, config.find(',', p) - (p + 4));
    return isa_rank(named) >= 0 && isa_rank(named) < isa_rank(best) ? named : best;
}

namespace {

double median_of(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return sorted_median(v);
}

std::size_t count_hits(std::span<const Hit> hits) {
    return std::size_t(
        std::count_if(hits.begin(), hits.end(), [](const Hit& h) { return h.prim >= 0; }));
}

// The timed calls of one kind: bounce's, Embree's packets and Embree's single rays (empty where
// not run).
struct Runs {
    std::function<IntersectStats()> bounce;
    std::function<void()> embree16, embree1;
};

// Times the runs interleaved into kr (bounce's wall time is what the rounds are timed by; the
// kernel time of the same calls is kept beside it, less the warm-up and the probe).
void time_kind(KindResult& kr, const Runs& r, const IntersectBenchOptions& opt) {
    std::vector<double> kernel, order;
    std::vector<std::function<double()>> runs{[&] {
        const IntersectStats s = r.bounce();
        kernel.push_back(s.kernel_seconds);
        order.push_back(s.order_seconds);
        kr.bounce_reordered = s.reordered;
        return s.wall_seconds;
    }};
    if (r.embree16) runs.push_back([&] { return wall_seconds(r.embree16); });
    if (r.embree1) runs.push_back([&] { return wall_seconds(r.embree1); });
    const std::vector<Timing> t = measure_interleaved(runs, opt.timing);
    kernel.erase(kernel.begin(), kernel.begin() + std::min<std::size_t>(2, kernel.size()));
    order.erase(order.begin(), order.begin() + std::min<std::size_t>(2, order.size()));
    kr.bounce_order_s = median_of(order);
    kr.bounce_e2e_s = t[0].median_s;
    kr.bounce_e2e_min_s = t[0].min_s;
    kr.bounce_kernel_s = median_of(kernel);
    kr.bounce_repeats = t[0].repeats;
    if (r.embree16) {
        kr.embree16_s = t[1].median_s;
        kr.embree16_min_s = t[1].min_s;
        kr.embree16_repeats = t[1].repeats;
    }
    if (r.embree1) {
        kr.embree1_s = t[2].median_s;
        kr.embree1_min_s = t[2].min_s;
        kr.embree1_repeats = t[2].repeats;
    }
}

void log_kind(const KindResult& kr, std::ostream& log) {
    char line[240];
    std::snprintf(line, sizeof line,
                  "  %-9s %9zu rays, %zu rounds: bounce %.1f Mrays/s kernel, %.1f end to end",
                  kr.kind.c_str(), kr.rays, kr.bounce_repeats, kr.bounce_kernel_mrays(),
                  kr.bounce_e2e_mrays());
    log << line;
    if (kr.embree16_s > 0) log << fmt("; Embree packets %.1f", kr.embree16_mrays());
    if (kr.embree1_s > 0) log << fmt(", single rays %.1f", kr.embree1_mrays());
    if (kr.seeded) log << " (seed " << kr.seed << ")";
    if (kr.bounce_reordered)
        log << fmt("; bounce sorted the rays (%.1f ms of its call)", kr.bounce_order_s * 1e3);
    log << "\n";
}

// Closest hits: times bounce, Embree's packets and Embree's single rays on the same rays,
// interleaved, and compares the hits. Returns bounce's hits.
aligned_vector<Hit> run_closest(KindResult& kr, Intersector& ix, const EmbreePeer* peer,
                                const Scene& scene, std::span<const Ray> rays,
                                std::span<const std::int32_t> from_prim, Coherence coherence,
                                const IntersectBenchOptions& opt, std::ostream& log) {
    kr.rays = rays.size();
    aligned_vector<Hit> hits(rays.size()), h16, h1;
    if (rays.empty()) return hits;
    Runs r{[&] { return ix.intersect(rays, hits, Query::closest); }, {}, {}};
    if (peer) {
        h16.resize(rays.size());
        r.embree16 = [&] { peer->intersect16(rays, h16, coherence); };
        if (opt.single_rays) {
            h1.resize(rays.size());
            r.embree1 = [&] { peer->intersect1(rays, h1, coherence); };
        }
    }
    time_kind(kr, r, opt);
    kr.bounce_hits = count_hits(hits);
    if (peer) {
        kr.peer_hits = count_hits(h16);
        kr.agreement = compare_hits(scene, rays, hits, h16, from_prim);
        kr.compared = true;
        if (opt.single_rays)
            kr.embree1_differs = compare_hits(scene, rays, h1, h16, from_prim, 0).disagreements();
    }
    log_kind(kr, log);
    return hits;
}

// Any hit: bounce's Intersector::occluded against Embree's rtcOccluded16 and rtcOccluded1. Where
// the flags differ, both tracers' closest hits on those rays classify the difference.
void run_shadow(KindResult& kr, Intersector& ix, const EmbreePeer* peer, const Scene& scene,
                std::span<const Ray> rays, std::span<const std::int32_t> from_prim,
                const IntersectBenchOptions& opt, std::ostream& log) {
    kr.occlusion = true;
    kr.rays = rays.size();
    if (rays.empty()) return;
    std::vector<std::uint8_t> flags(rays.size()), f16, f1;
    const auto count = [](const std::vector<std::uint8_t>& f) {
        return std::size_t(std::count(f.begin(), f.end(), std::uint8_t(1)));
    };
    Runs r{[&] { return ix.occluded(rays, flags); }, {}, {}};
    if (peer) {
        f16.resize(rays.size());
        r.embree16 = [&] { peer->occluded16(rays, f16, Coherence::incoherent); };
        if (opt.single_rays) {
            f1.resize(rays.size());
            r.embree1 = [&] { peer->occluded1(rays, f1, Coherence::incoherent); };
        }
    }
    time_kind(kr, r, opt);
    kr.bounce_hits = count(flags);
    if (peer) {
        kr.peer_hits = count(f16);
        const std::vector<std::size_t> differ = differing_flags(flags, f16);
        aligned_vector<Ray> sub(differ.size());
        for (std::size_t k = 0; k < differ.size(); ++k) sub[k] = rays[differ[k]];
        aligned_vector<Hit> hb(sub.size()), hp(sub.size());
        if (!sub.empty()) {
            ix.intersect(sub, hb, Query::closest);
            peer->intersect16(sub, hp, Coherence::incoherent);
        }
        kr.agreement = compare_occlusion(scene, rays, differ, hb, hp, from_prim);
        kr.compared = true;
        if (opt.single_rays) kr.embree1_differs = differing_flags(f1, f16).size();
    }
    log_kind(kr, log);
}

bool wants(const std::vector<RayKind>& kinds, RayKind k) {
    return std::find(kinds.begin(), kinds.end(), k) != kinds.end();
}

KindResult kind_result(RayKind k) {
    KindResult kr;
    kr.kind = ray_kind_name(k);
    return kr;
}

void run_scene(IntersectBenchReport& rep, Runtime& rt, const gen::BenchScene& bs,
               const std::string& source, const IntersectBenchOptions& opt, std::ostream& log) {
    const Scene& scene = bs.scene;
    SceneResult sr;
    sr.name = bs.name;
    sr.source = source;
    sr.primitives = scene.primitive_count();
    sr.spheres = scene.spheres.size();
    sr.triangles = scene.triangle_count();
    sr.width = opt.width;
    sr.height = opt.height;
    sr.box = scene_box(scene);
    sr.light = light_position(sr.box);
    log << "scene " << bs.name << ": " << sr.primitives << " primitives (" << sr.spheres
        << " spheres, " << sr.triangles << " triangles)\n";

    // Intersector shares ownership of its runtime; this one is the caller's, alive for the call.
    const std::shared_ptr<Runtime> shared(std::shared_ptr<Runtime>(), &rt);
    std::unique_ptr<Intersector> ix;
    sr.bounce_setup_s =
        wall_seconds([&] { ix = std::make_unique<Intersector>(shared, scene, opt.intersect); });
    sr.bounce_build_s = ix->build_seconds();
    sr.bvh_nodes = ix->bvh_nodes();
    sr.sah_cost = ix->bvh_stats().sah_cost;
    const Intersector::TraceArgs ta = ix->trace_args();
    sr.bvh_bytes = std::get<0>(ta.values).getInfo<CL_MEM_SIZE>() +
                   std::get<1>(ta.values).getInfo<CL_MEM_SIZE>();
    sr.bvh_bytes_per_prim = sr.primitives ? double(sr.bvh_bytes) / double(sr.primitives) : 0;
    sr.program_options = ix->program_options();
    log << "  bounce BVH: " << sr.bvh_nodes << " nodes, " << sr.bvh_bytes << " bytes, SAH cost "
        << sr.sah_cost << ", built in " << sr.bounce_build_s << " s\n";

    std::unique_ptr<EmbreePeer> peer;
    if (kHaveEmbree && opt.embree) {
        try {
            peer = std::make_unique<EmbreePeer>(scene, rep.embree_config);
            sr.embree_build_s = peer->build_seconds();
            log << "  Embree BVH: built in " << sr.embree_build_s << " s\n";
        } catch (const Error& e) {
            rep.skips.push_back({"embree " + bs.name, e.what()});
            log << "  skip embree: " << e.what() << "\n";
        }
    }

    const std::vector<RayKind> kinds = ray_kinds(opt);
    const bool from_hits = wants(kinds, RayKind::camera) || wants(kinds, RayKind::mirror) ||
                           wants(kinds, RayKind::diffuse) || wants(kinds, RayKind::shadow);
    const aligned_vector<Ray> camera =
        from_hits ? camera_rays(bs.camera, opt.width, opt.height) : aligned_vector<Ray>();
    aligned_vector<Hit> hits(camera.size());
    if (wants(kinds, RayKind::camera)) {
        KindResult k = kind_result(RayKind::camera);
        hits = run_closest(k, *ix, peer.get(), scene, camera, {}, Coherence::coherent, opt, log);
        sr.kinds.push_back(std::move(k));
    } else if (from_hits) {
        ix->intersect(camera, hits, Query::closest);
    }
    // The rays that leave the camera hits all start where spawn_reflected puts the mirror rays.
    Secondary mirror;
    std::vector<SurfacePoint> at;
    if (from_hits && kinds != std::vector<RayKind>{RayKind::camera}) {
        aligned_vector<Ray> spawned(camera.size());
        ix->spawn_reflected(camera, hits, spawned);
        mirror = compact_secondary(spawned, hits);
        at.resize(camera.size());
        ix->surface(camera, hits, at);
    }
    if (wants(kinds, RayKind::mirror)) {
        KindResult k = kind_result(RayKind::mirror);
        k.compacted = camera.size() - mirror.rays.size();
        run_closest(k, *ix, peer.get(), scene, mirror.rays, mirror.from_prim, Coherence::incoherent,
                    opt, log);
        sr.kinds.push_back(std::move(k));
    }
    if (wants(kinds, RayKind::diffuse)) {
        KindResult k = kind_result(RayKind::diffuse);
        k.seeded = true, k.seed = opt.ray_seed;
        k.compacted = camera.size() - mirror.rays.size();
        const aligned_vector<Ray> rays = diffuse_rays(mirror.rays, mirror.primary, at, k.seed);
        run_closest(k, *ix, peer.get(), scene, rays, mirror.from_prim, Coherence::incoherent, opt,
                    log);
        sr.kinds.push_back(std::move(k));
    }
    if (wants(kinds, RayKind::random)) {
        KindResult k = kind_result(RayKind::random);
        k.seeded = true, k.seed = opt.ray_seed;
        const aligned_vector<Ray> rays = random_rays(
            grown(sr.box, 0.1), std::size_t(opt.width) * std::size_t(opt.height), k.seed);
        run_closest(k, *ix, peer.get(), scene, rays, {}, Coherence::incoherent, opt, log);
        sr.kinds.push_back(std::move(k));
    }
    if (wants(kinds, RayKind::shadow)) {
        KindResult k = kind_result(RayKind::shadow);
        const ShadowRays sh = shadow_rays(mirror.rays, mirror.primary, at, sr.light);
        k.compacted = camera.size() - sh.rays.size();
        std::vector<std::int32_t> from(sh.kept.size());
        for (std::size_t i = 0; i < from.size(); ++i) from[i] = mirror.from_prim[sh.kept[i]];
        run_shadow(k, *ix, peer.get(), scene, sh.rays, from, opt, log);
        sr.kinds.push_back(std::move(k));
    }
    rep.scenes.push_back(std::move(sr));
}

IntersectBenchReport start_report(Runtime& rt, const IntersectBenchOptions& opt,
                                  std::ostream& log) {
    IntersectBenchReport rep;
    static_cast<RunInfo&>(rep) = run_info(rt.info());
    rep.options = opt;
    if (!kHaveEmbree) {
        rep.skips.push_back({"embree",
                             "bounce was built without Embree 3 (install libembree-dev and run "
                             "cmake again): no peer, no agreement"});
        log << "skip embree: " << rep.skips.back().reason << "\n";
    } else if (!opt.embree) {
        rep.skips.push_back({"embree", "not asked for (--no-embree)"});
    } else {
        rep.embree_config = embree_config(rep.device);
        rep.embree_isa = embree_isa(rep.embree_config);
        rep.embree = EmbreePeer::version(rep.embree_config);
        log << "embree: " << rep.embree << ", isa " << rep.embree_isa << " (rtcNewDevice(\""
            << rep.embree_config << "\"))\n";
        if (!opt.single_rays)
            rep.skips.push_back({"embree-single", "not asked for (--no-single-rays)"});
    }
    return rep;
}

void run_guarded(IntersectBenchReport& rep, const std::string& name, std::ostream& log,
                 const std::function<void()>& f) {
    try {
        f();
    } catch (const Error& e) {
        if (e.code() == Exit::bad_input) throw;
        rep.skips.push_back({name, e.what()});
        log << "skip " << name << ": " << e.what() << "\n";
    } catch (const cl::Error& e) {
        rep.skips.push_back({name, opencl_failure(e)});
        log << "skip " << name << ": " << rep.skips.back().reason << "\n";
    }
}

}  // namespace

IntersectBenchReport run_intersect_bench(Runtime& rt, const IntersectBenchOptions& opt,
                                         std::ostream& log) {
    check_options(opt);
    const CpuSample cpu0 = cpu_sample();
    IntersectBenchReport rep = start_report(rt, opt, log);
    const double aspect = double(opt.width) / double(opt.height);
    // The user's meshes are read first, so that a bad file stops the run before any timing.
    std::vector<gen::BenchScene> user;
    for (const auto& f : opt.objs)
        user.push_back(mesh_bench_scene(f.filename().string(), f, aspect));
    std::vector<std::string> names = opt.scenes;
    if (names.empty() && opt.objs.empty()) {
        names = gen::bench_scene_names();
        for (const auto& m : mesh_scene_names()) names.push_back(m);
    }
    const std::filesystem::path dir = opt.mesh_dir.empty() ? default_mesh_dir() : opt.mesh_dir;
    for (const auto& name : names) {
        const std::filesystem::path file = mesh_scene_file(name, dir);
        if (!file.empty()) {
            std::error_code ec;
            if (!std::filesystem::is_regular_file(file, ec)) {
                rep.skips.push_back({name, "no file " + file.string() +
                                               " (--mesh-dir DIR or BOUNCE_MESH_DIR=DIR: where "
                                               "the real meshes are)"});
                log << "skip " << name << ": " << rep.skips.back().reason << "\n";
                continue;
            }
            const gen::BenchScene bs = mesh_bench_scene(name, file, aspect);
            run_guarded(rep, name, log, [&] { run_scene(rep, rt, bs, file.string(), opt, log); });
            continue;
        }
        // One scene in memory at a time: mesh-2m alone holds about 100 MB of geometry per tracer.
        const gen::BenchScene bs = gen::bench_scene(name, opt.seed);
        run_guarded(rep, name, log, [&] { run_scene(rep, rt, bs, "generated", opt, log); });
    }
    for (std::size_t i = 0; i < user.size(); ++i)
        run_guarded(rep, user[i].name, log,
                    [&] { run_scene(rep, rt, user[i], opt.objs[i].string(), opt, log); });
    rep.other_cpu_fraction = other_cpu_fraction(cpu0, cpu_sample());
    return rep;
}

IntersectBenchReport run_intersect_bench(Runtime& rt, const IntersectBenchOptions& opt,
                                         std::span<const gen::BenchScene> scenes,
                                         std::ostream& log) {
    IntersectBenchOptions o = opt;
    o.scenes.clear();
    o.objs.clear();
    check_options(o);
    const CpuSample cpu0 = cpu_sample();
    IntersectBenchReport rep = start_report(rt, o, log);
    for (const auto& bs : scenes)
        run_guarded(rep, bs.name, log, [&] { run_scene(rep, rt, bs, "given", o, log); });
    rep.other_cpu_fraction = other_cpu_fraction(cpu0, cpu_sample());
    return rep;
}

// ---------------------------------------------------------------------------------------------------
// Output.

namespace {

std::string ratio_str(double r) { return r > 0 ? fmt("%.2f", r) : "-"; }
std::string mrays_str(double m) { return m > 0 ? fmt("%.1f", m) : "-"; }

}  // namespace

void print_intersect_bench(std::ostream& out, const IntersectBenchReport& rep) {
    const auto& o = rep.options;
    char line[512];
    print_run_header(out, "intersect", rep);
    out << "peer:          "
        << (rep.embree.empty()
                ? std::string("none")
                : rep.embree + ", isa " + rep.embree_isa + " (rtcNewDevice(\"" + rep.embree_config +
                      "\")); robust scene, high-quality build; rtcIntersect16 / rtcOccluded16 "
                      "packets and rtcIntersect1 / rtcOccluded1 single rays over " +
                      std::to_string(rep.threads) + " OpenMP threads, built " + rep.peer_build)
        << "\n"
        << "date:          " << rep.date << "\n"
        << "rays:          camera: " << o.width << "x" << o.height
        << " rays through the scene's camera in 4x4-pixel tiles (16 consecutive rays a tile); "
           "mirror: their mirror reflections (Intersector::spawn_reflected); diffuse: from the "
           "same origins, cosine-distributed about the normal; shadow: from the same origins "
           "toward a point light 1.5 extents above the box's centre, any hit, hits facing away "
           "from it left out; random: as many rays as camera ones, origins uniform in the scene's "
           "box grown by 10%, directions uniform (diffuse and random: seed "
        << o.ray_seed << "); the camera misses compacted out; the same float rays to every tracer\n"
        << "timing:        interleaved rounds (each round runs every tracer once, so that a "
           "passing load slows all alike) after a warm-up round, calibrated to "
        << fmt("%g", o.timing.target_s)
        << " s; medians, and best times; bounce kernel: profiling events of one "
           "Intersector::intersect call, e2e: its wall time (upload, kernels, download); Embree: "
           "wall time of one pass over all rays\n";
    print_other_load(out, rep,
                     "a descheduled thread holds up every parallel pass; compare the ratios "
                     "(x e16) only, or run again on an idle machine");
    out << "\n";

    out << "BVH builds\n";
    std::snprintf(line, sizeof line, "%-16s %9s %8s %9s  %10s %10s %9s %8s %8s  %s\n", "scene",
                  "prims", "spheres", "triangles", "bounce s", "setup s", "nodes", "B/prim", "SAH",
                  "Embree s");
    out << line;
    for (const auto& s : rep.scenes) {
        std::snprintf(line, sizeof line,
                      "%-16s %9zu %8zu %9zu  %10.4f %10.4f %9zu %8.1f %8.2f  %s\n", s.name.c_str(),
                      s.primitives, s.spheres, s.triangles, s.bounce_build_s, s.bounce_setup_s,
                      s.bvh_nodes, s.bvh_bytes_per_prim, s.sah_cost,
                      s.embree_build_s > 0 ? fmt("%.4f", s.embree_build_s).c_str() : "-");
        out << line;
    }
    out << "  bounce s: host BVH build (Intersector::build_seconds); setup s: the whole "
           "constructor (BVH, program, upload); B/prim: bytes of the 4-wide nodes and leaf "
           "blocks the traversal reads, per primitive (per triangle on meshes); SAH: the binary "
           "tree's SAH cost (bvh_stats); Embree s: rtcCommitScene\n\n";

    out << "Mrays/s (medians)\n";
    std::snprintf(line, sizeof line, "%-16s %-9s %9s %7s  %9s %9s  %9s %9s  %7s %7s %7s %7s\n",
                  "scene", "kind", "rays", "hit %", "bounce", "bounce", "embree-16", "embree-1",
                  "x e16", "x e16", "x e16", "x fast");
    out << line;
    std::snprintf(line, sizeof line, "%-16s %-9s %9s %7s  %9s %9s  %9s %9s  %7s %7s %7s %7s\n", "",
                  "", "", "", "kernel", "e2e", "", "", "kernel", "e2e", "best", "e2e");
    out << line;
    for (const auto& s : rep.scenes)
        for (const auto& k : s.kinds) {
            std::snprintf(
                line, sizeof line, "%-16s %-9s %9zu %7.1f  %9s %9s  %9s %9s  %7s %7s %7s %7s\n",
                s.name.c_str(), k.kind.c_str(), k.rays,
                k.rays ? 100.0 * double(k.bounce_hits) / double(k.rays) : 0.0,
                mrays_str(k.bounce_kernel_mrays()).c_str(), mrays_str(k.bounce_e2e_mrays()).c_str(),
                mrays_str(k.embree16_mrays()).c_str(), mrays_str(k.embree1_mrays()).c_str(),
                ratio_str(k.ratio_kernel()).c_str(), ratio_str(k.ratio_e2e()).c_str(),
                ratio_str(k.ratio_e2e_best()).c_str(), ratio_str(k.ratio_e2e_fastest()).c_str());
            out << line;
            if (k.compacted)
                out << "  (" << k.compacted
                    << (k.occlusion ? " camera rays that missed or whose hit faces away from the "
                                      "light left out)\n"
                                    : " camera rays that missed left out)\n");
        }
    out << "  x e16: bounce's Mrays/s over Embree's 16-wide packets on the same rays, from the "
           "medians (kernel, e2e) and from the best times (best, e2e); x fast: e2e over the "
           "faster of Embree's packets and single rays (medians); hit %: shadow rays occluded; the "
           "target is x fast >= 1.00 on every scene and kind\n\n";

    bool any = false;
    for (const auto& s : rep.scenes)
        for (const auto& k : s.kinds) any |= k.compared;
    if (any) {
        out << "Agreement with Embree's packets, ray by ray (t within " << fmt("%g", kAgreeRelT)
            << " relative; shadow: the occlusion flags, a difference classified from both "
               "tracers' closest hits; classes in docs/BENCHMARKS.md)\n";
        std::snprintf(line, sizeof line,
                      "%-16s %-9s %9s %9s %9s  %10s %7s %7s %9s %7s %8s  %8s %8s  %s\n", "scene",
                      "kind", "rays", "disagree", "ppm", "silhouette", "self-b", "self-e",
                      "t-differs", "other", "ties", "b-only", "e-only", "e1 vs e16");
        out << line;
        for (const auto& s : rep.scenes)
            for (const auto& k : s.kinds) {
                if (!k.compared) continue;
                const Agreement& g = k.agreement;
                std::snprintf(
                    line, sizeof line,
                    "%-16s %-9s %9zu %9zu %9.1f  %10zu %7zu %7zu %9zu %7zu %8zu  %8zu %8zu  %s\n",
                    s.name.c_str(), k.kind.c_str(), g.rays, g.disagreements(),
                    g.rays ? 1e6 * double(g.disagreements()) / double(g.rays) : 0.0,
                    g.of(HitClass::silhouette), g.self_hit_bounce, g.self_hit_peer,
                    g.of(HitClass::t_differs), g.of(HitClass::other), g.of(HitClass::tie),
                    g.bounce_hit_peer_missed, g.peer_hit_bounce_missed,
                    k.embree1_s > 0 ? std::to_string(k.embree1_differs).c_str() : "-");
                out << line;
            }
        out << "  disagree: rays whose hits differ (hit against miss, or another prim or t); "
               "silhouette: the nearer hit's prim is grazed within the rounding band;\n"
               "  self-b / self-e: a ray from a camera hit re-hit the prim it left, in bounce / in "
               "Embree; "
               "ties: different prims at the same t (shared edges), not counted as disagreements;\n"
               "  b-only / e-only: hit against miss (bounce hit, Embree missed / the reverse); "
               "e1 vs e16: Embree's single rays against its own packets.\n";
        for (const auto& s : rep.scenes)
            for (const auto& k : s.kinds)
                for (const auto& e : k.agreement.examples) {
                    std::snprintf(line, sizeof line,
                                  "  other: %s %s ray %zu org (%.9g %.9g %.9g) dir (%.9g %.9g "
                                  "%.9g): bounce prim %d t %.9g, Embree prim %d t %.9g\n",
                                  s.name.c_str(), k.kind.c_str(), e.ray, e.r.org[0], e.r.org[1],
                                  e.r.org[2], e.r.dir[0], e.r.dir[1], e.r.dir[2], e.bounce.prim,
                                  e.bounce.t, e.peer.prim, e.peer.t);
                    out << line;
                }
        out << "\n";
    }
    if (!rep.skips.empty()) {
        out << "skipped:\n";
        for (const auto& s : rep.skips) out << "  " << s.what << ": " << s.reason << "\n";
    }
}

namespace {

nlohmann::ordered_json ray_json(const Ray& r) {
    return {{"org", {r.org[0], r.org[1], r.org[2]}},
            {"dir", {r.dir[0], r.dir[1], r.dir[2]}},
            {"tmin", r.tmin},
            {"tmax",
             std::isinf(r.tmax) ? nlohmann::ordered_json("inf") : nlohmann::ordered_json(r.tmax)}};
}

nlohmann::ordered_json hit_json(const Hit& h) {
    return {{"prim", h.prim},
            {"t", std::isinf(h.t) ? nlohmann::ordered_json("inf") : nlohmann::ordered_json(h.t)}};
}

nlohmann::ordered_json or_null(double x) {
    return x > 0 ? nlohmann::ordered_json(x) : nlohmann::ordered_json(nullptr);
}

}  // namespace

nlohmann::ordered_json intersect_bench_json(const IntersectBenchReport& rep) {
    using json = nlohmann::ordered_json;
    const auto& o = rep.options;
    json j = run_json("intersect", rep);
    j["embree"] = rep.embree.empty() ? json(nullptr) : json(rep.embree);
    j["embree_isa"] = rep.embree.empty() ? json(nullptr) : json(rep.embree_isa);
    j["embree_config"] = rep.embree.empty() ? json(nullptr) : json(rep.embree_config);
    j["threads"] = rep.threads;
    j["date"] = rep.date;
    j["other_cpu_fraction"] = other_cpu_json(rep);
    json kinds = json::array(), objs = json::array();
    for (RayKind k : ray_kinds(o)) kinds.push_back(ray_kind_name(k));
    for (const auto& f : o.objs) objs.push_back(f.string());
    j["options"] = {{"scenes", o.scenes},
                    {"obj", objs},
                    {"mesh_dir", (o.mesh_dir.empty() ? default_mesh_dir() : o.mesh_dir).string()},
                    {"rays", kinds},
                    {"ray_seed", o.ray_seed},
                    {"width", o.width},
                    {"height", o.height},
                    {"target_time_s", o.timing.target_s},
                    {"min_repeats", o.timing.min_repeats},
                    {"max_repeats", o.timing.max_repeats},
                    {"embree", o.embree},
                    {"single_rays", o.single_rays},
                    {"seed", o.seed},
                    {"chunk_rays", o.intersect.chunk_rays},
                    {"leaf_size", o.intersect.leaf_size},
                    {"order", o.intersect.order == RayOrder::as_given   ? "as-given"
                              : o.intersect.order == RayOrder::coherent ? "coherent"
                                                                        : "automatic"}};
    j["tolerances"] = {{"agree_rel_t", kAgreeRelT}, {"graze_ulps", kGrazeUlps}};
    j["scenes"] = json::array();
    for (const auto& s : rep.scenes) {
        json x{{"name", s.name},
               {"source", s.source},
               {"primitives", s.primitives},
               {"spheres", s.spheres},
               {"triangles", s.triangles},
               {"width", s.width},
               {"height", s.height},
               {"bounce_build_s", s.bounce_build_s},
               {"bounce_setup_s", s.bounce_setup_s},
               {"bvh_nodes", s.bvh_nodes},
               {"bvh_bytes", s.bvh_bytes},
               {"bvh_bytes_per_primitive", s.bvh_bytes_per_prim},
               {"sah_cost", s.sah_cost},
               {"box", {{"lo", s.box.lo}, {"hi", s.box.hi}}},
               {"light", s.light},
               {"program_options", s.program_options},
               {"embree_build_s", or_null(s.embree_build_s)},
               {"kinds", json::array()}};
        for (const auto& k : s.kinds) {
            json y{{"kind", k.kind},
                   {"query", k.occlusion ? "occluded" : "closest"},
                   {"seed", k.seeded ? json(k.seed) : json(nullptr)},
                   {"rays", k.rays},
                   {"compacted", k.compacted},
                   {"bounce_hits", k.bounce_hits},
                   {"bounce_kernel_s", k.bounce_kernel_s},
                   {"bounce_kernel_mrays_per_s", k.bounce_kernel_mrays()},
                   {"bounce_end_to_end_s", k.bounce_e2e_s},
                   {"bounce_reordered", k.bounce_reordered},
                   {"bounce_order_s", k.bounce_order_s},
                   {"bounce_end_to_end_min_s", k.bounce_e2e_min_s},
                   {"bounce_end_to_end_mrays_per_s", k.bounce_e2e_mrays()},
                   {"bounce_repeats", k.bounce_repeats},
                   {"peers", json::array()}};
            // One Embree run in "peers"; the caller adds what its hits are checked by.
            auto peer = [&](const char* name, double s, double min_s, double mrays,
                            std::size_t repeats) {
                return json{{"name", name},         {"seconds", s},       {"min_seconds", min_s},
                            {"mrays_per_s", mrays}, {"repeats", repeats}, {"threads", rep.threads}};
            };
            if (k.embree16_s > 0) {
                json p = peer("embree-16", k.embree16_s, k.embree16_min_s, k.embree16_mrays(),
                              k.embree16_repeats);
                p["hits"] = k.peer_hits;
                y["peers"].push_back(p);
            }
            if (k.embree1_s > 0) {
                json p = peer("embree-1", k.embree1_s, k.embree1_min_s, k.embree1_mrays(),
                              k.embree1_repeats);
                p["differs_from_embree_16"] = k.embree1_differs;
                y["peers"].push_back(p);
            }
            y["vs_embree16_kernel"] = or_null(k.ratio_kernel());
            y["vs_embree16_end_to_end"] = or_null(k.ratio_e2e());
            y["vs_embree16_end_to_end_best"] = or_null(k.ratio_e2e_best());
            y["vs_embree_fastest_end_to_end"] = or_null(k.ratio_e2e_fastest());
            if (k.compared) {
                const Agreement& g = k.agreement;
                json cls = json::object();
                for (int c = 0; c < kHitClasses; ++c) cls[hit_class_name(HitClass(c))] = g.count[c];
                json ex = json::array();
                for (const auto& e : g.examples)
                    ex.push_back({{"ray", e.ray},
                                  {"r", ray_json(e.r)},
                                  {"bounce", hit_json(e.bounce)},
                                  {"embree", hit_json(e.peer)}});
                y["agreement"] = {{"against", "embree-16"},
                                  {"compares", k.occlusion ? "occlusion" : "closest_hits"},
                                  {"rays", g.rays},
                                  {"disagreements", g.disagreements()},
                                  {"classes", cls},
                                  {"bounce_hit_embree_missed", g.bounce_hit_peer_missed},
                                  {"embree_hit_bounce_missed", g.peer_hit_bounce_missed},
                                  {"self_hit_bounce", g.self_hit_bounce},
                                  {"self_hit_embree", g.self_hit_peer},
                                  {"other_examples", ex}};
            } else {
                y["agreement"] = nullptr;
            }
            x["kinds"].push_back(y);
        }
        j["scenes"].push_back(x);
    }
    j["skipped"] = json::array();
    for (const auto& s : rep.skips)
        j["skipped"].push_back({{"what", s.what}, {"reason", s.reason}});
    return j;
}

void write_intersect_bench_json(const std::filesystem::path& path,
                                const IntersectBenchReport& rep) {
    write_json_file(path, intersect_bench_json(rep));
}

}  // namespace bounce::bench
