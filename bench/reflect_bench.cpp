#include "reflect_bench.hpp"

#include <chrono>
#include <cmath>
#include <cstdint>
#include <ctime>
#include <iomanip>
#include <memory>

#include "bounce/aligned.hpp"
#include "bounce/reflect.hpp"

namespace bounce::bench {

namespace {

// Uniform random unit vectors from a counter-based hash: fast, parallel and reproducible.
void fill_unit_aos(aligned_vector<float>& v, std::uint64_t seed) {
    const std::size_t n = v.size() / 3;
#pragma omp parallel for schedule(static)
    for (std::size_t i = 0; i < n; ++i) {
        auto h = [&](std::uint64_t k) {
            std::uint64_t z = seed * 0x9E3779B97F4A7C15ULL + k;
            z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
            z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
            return double((z ^ (z >> 31)) >> 11) * 0x1p-53;
        };
        const double zc = 2 * h(2 * i) - 1, phi = 2 * M_PI * h(2 * i + 1);
        const double s = std::sqrt(std::max(0.0, 1 - zc * zc));
        v[3 * i] = float(s * std::cos(phi));
        v[3 * i + 1] = float(s * std::sin(phi));
        v[3 * i + 2] = float(zc);
    }
}

std::string now_utc() {
    std::time_t t = std::time(nullptr);
    char buf[32];
    std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
    return buf;
}

}  // namespace

ReflectBenchReport run_reflect_bench(Runtime& rt, const ReflectBenchOptions& opt,
                                     std::ostream& log) {
    ReflectBenchReport rep;
    rep.device =
        rt.info().name + " (" + rt.info().platform_name + ", " + rt.info().driver_version + ")";
    rep.build_options = build_options();
    rep.date = now_utc();

    std::vector<const ReflectVariant*> variants;
    for (const auto& v : reflect_variants()) {
        bool wanted = opt.variants.empty();
        for (const auto& w : opt.variants) wanted |= (w == v.name);
        if (!wanted) continue;
        if (v.needs_fp64 && !rt.info().fp64) {
            log << "skip " << v.name << ": the device has no cl_khr_fp64\n";
            continue;
        }
        variants.push_back(&v);
    }

    for (std::size_t rays : opt.sizes) {
        if (opt.peers) {
            log << "peer stream-triad, " << rays << " rays' worth of bytes\n";
            // Three arrays of 3 floats a ray: the same bytes as a reflect launch (D, N in; R out).
            auto triad = stream_triad(3 * rays, opt.timing);
            triad.rays = rays;
            rep.roofline_bytes_per_s =
                std::max(rep.roofline_bytes_per_s, triad.bytes / triad.seconds);
            rep.peers.push_back(triad);
            for (bool soa : {false, true}) {
                log << "peer " << (soa ? "cpp-openmp-soa" : "cpp-openmp-aos") << ", " << rays
                    << " rays\n";
                rep.peers.push_back(cpp_reflect(rays, soa, opt.timing));
            }
        }
        aligned_vector<float> d(3 * rays), n(3 * rays);
        fill_unit_aos(d, 1);
        fill_unit_aos(n, 2);
        for (const ReflectVariant* v : variants) {
            Reflector reflector(rt.shared_from_this(), v->name);
            for (Layout layout : {Layout::aos, Layout::soa}) {
                log << "kernel " << v->name << " " << layout_name(layout) << ", " << rays
                    << " rays\n";
                const std::size_t planes = layout == Layout::aos ? 1 : 3;
                const std::size_t bytes_per_plane = 3 * rays * sizeof(float) / planes;
                std::vector<cl::Buffer> bufs;
                auto& q = rt.queue(0);
                for (const auto* src : {&d, &n}) {
                    for (std::size_t p = 0; p < planes; ++p) {
                        bufs.emplace_back(rt.context(), CL_MEM_READ_WRITE, bytes_per_plane);
                        // AoS data for both: the kernel's speed does not depend on the values.
                        q.enqueueWriteBuffer(bufs.back(), CL_TRUE, 0, bytes_per_plane,
                                             src->data() + p * (bytes_per_plane / sizeof(float)));
                    }
                }
                for (std::size_t p = 0; p < planes; ++p)
                    bufs.emplace_back(rt.context(), CL_MEM_READ_WRITE, bytes_per_plane);
                auto t =
                    measure([&] { return reflector.run_resident(layout, bufs, rays); }, opt.timing);
                ReflectBenchResult r{std::string(v->name),
                                     std::string(layout_name(layout)),
                                     rays,
                                     t.median_s,
                                     0,
                                     t.repeats,
                                     36.0 * double(rays)};
                bufs.clear();
                // End to end: a streamed call from host memory, transfers included.
                aligned_vector<float> out(3 * rays);
                TimingOptions e2e = opt.timing;
                e2e.min_repeats = 3;
                if (layout == Layout::aos) {
                    r.end_to_end_s =
                        measure([&] { return reflector.reflect(d, n, out).wall_seconds; }, e2e)
                            .median_s;
                } else {
                    auto plane = [&](aligned_vector<float>& v, std::size_t k) {
                        return std::span<float>(v.data() + k * rays, rays);
                    };
                    ConstPlanes dp{plane(d, 0), plane(d, 1), plane(d, 2)};
                    ConstPlanes np{plane(n, 0), plane(n, 1), plane(n, 2)};
                    Planes op{plane(out, 0), plane(out, 1), plane(out, 2)};
                    r.end_to_end_s =
                        measure([&] { return reflector.reflect(dp, np, op).wall_seconds; }, e2e)
                            .median_s;
                }
                rep.results.push_back(r);
            }
        }
    }
    return rep;
}

void print_reflect_bench(std::ostream& out, const ReflectBenchReport& rep) {
    out << "device:        " << rep.device << "\n"
        << "build options: " << rep.build_options << "\n"
        << "date:          " << rep.date << "\n"
        << "roofline:      " << std::fixed << std::setprecision(1)
        << rep.roofline_bytes_per_s * 1e-9 << " GB/s (STREAM triad, all cores, same run)\n\n";
    out << std::left << std::setw(16) << "variant" << std::setw(7) << "layout" << std::right
        << std::setw(11) << "rays" << std::setw(12) << "Mrays/s" << std::setw(9) << "GB/s"
        << std::setw(11) << "%roofline" << std::setw(14) << "e2e Mrays/s" << std::setw(6) << "reps"
        << "\n";
    for (const auto& r : rep.results) {
        const double bw = r.bytes / r.kernel_s;
        out << std::left << std::setw(16) << r.variant << std::setw(7) << r.layout << std::right
            << std::setw(11) << r.rays << std::setw(12) << std::setprecision(1)
            << r.rays / r.kernel_s * 1e-6 << std::setw(9) << bw * 1e-9 << std::setw(10)
            << (rep.roofline_bytes_per_s > 0 ? 100 * bw / rep.roofline_bytes_per_s : 0) << "%"
            << std::setw(14) << (r.end_to_end_s > 0 ? r.rays / r.end_to_end_s * 1e-6 : 0)
            << std::setw(6) << r.repeats << "\n";
    }
    if (!rep.peers.empty()) {
        out << "\npeers (same run):\n";
        for (const auto& p : rep.peers)
            out << "  " << std::left << std::setw(16) << p.name << std::right << std::setw(11)
                << p.rays << std::setw(12) << std::setprecision(1) << p.rays / p.seconds * 1e-6
                << " Mrays/s" << std::setw(9) << p.bytes / p.seconds * 1e-9 << " GB/s  ("
                << p.threads << " threads, " << p.repeats << " reps)\n";
    }
}

}  // namespace bounce::bench
