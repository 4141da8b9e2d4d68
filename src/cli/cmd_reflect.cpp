// `bounce reflect`: reflect directions about normals read from .npy or OpenEXR files, or, with no
// files, a generated buffer (the README's first command), printing speed and the error against long
// double.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <optional>

#include "bounce/accuracy/accuracy.hpp"
#include "bounce/core/aligned.hpp"
#include "bounce/core/error.hpp"
#include "bounce/io/atomic_file.hpp"
#include "bounce/io/exr_io.hpp"
#include "bounce/core/limits.hpp"
#include "bounce/io/npy.hpp"
#include "bounce/reference/reference.hpp"
#include "bounce/reflect/reflect.hpp"
#include "bounce/reflect/unit_vectors.hpp"
#include "commands.hpp"
#include "first_run.hpp"

namespace bounce::cli {

namespace {

namespace fs = std::filesystem;

struct ReflectArgs {
    std::string dirs, normals, output;
    std::string variant = "f32";
    std::string layout = "aos";
    std::string device;
    std::string dir_layer = "D", normal_layer = "N";
    double rays = 1 << 24;
    std::uint64_t seed = 1;
    std::size_t chunk = std::size_t(1) << 20;
    bool error = false;
    bool half = false;
    ResourceLimits limits;
};

// Where a reflect is: rays done before the current reflect() call, and rays in all.
struct Progress {
    std::size_t base = 0, total = 0;
    std::string output;  // "" for a generated buffer
};

// The reflector's per-chunk callback: the cancel check, and a progress line where wanted.
void on_chunk(const Progress& p, std::size_t done, std::size_t rays) {
    const std::size_t all = p.total ? p.total : rays, now = p.base + done;
    const double pct = all ? 100.0 * double(now) / double(all) : 100;
    if (interrupt_signal()) {
        std::ostringstream how;
        how << "after " << now << " of " << all << " rays (" << std::fixed << std::setprecision(0)
            << pct << "%)" << output_note(p.output);
        check_interrupt("reflect", how.str());
    }
    if (progress_wanted())
        std::fprintf(stderr, "reflect %3.0f%%  %zu of %zu rays %s", pct, now, all, progress_end());
}

enum class Format { npy, exr };

Format format_of(const std::string& path, const char* option) {
    std::string ext = fs::path(path).extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(),
                   [](unsigned char c) { return std::tolower(c); });
    if (ext == ".npy") return Format::npy;
    if (ext == ".exr") return Format::exr;
    bad_input(std::string(option) + " " + path + ": unknown file type '" + ext +
              "'; expected .npy (float32, shape (n, 3)) or .exr");
}

// Error of R against the formula evaluated in long double from the same float inputs, over all
// rays.
struct ErrorSummary {
    long double max_ulp = 0, max_angle_deg = 0;
    std::size_t finite_rays = 0;
    double bound_ulp = 0, bound_angle_deg = 0;  // the variant's headline bounds (docs/ACCURACY.md)
    const char* unit = "ulp(|D|)";              // accuracy::error_unit() of the variant's model
};

ErrorSummary measure_error(const ReflectVariant& v, std::span<const float> d,
                           std::span<const float> n, std::span<const float> r) {
    ErrorSummary e;
    const auto model = accuracy::model_for(v.name);
    if (!model) return e;  // no derived reference for this variant
    const std::size_t rays = d.size() / 3;
#pragma omp parallel
    {
        ErrorSummary local;
#pragma omp for schedule(static) nowait
        for (std::size_t i = 0; i < rays; ++i) {
            const accuracy::V3f df{d[3 * i], d[3 * i + 1], d[3 * i + 2]};
            const accuracy::V3f nf{n[3 * i], n[3 * i + 1], n[3 * i + 2]};
            const accuracy::V3f rf{r[3 * i], r[3 * i + 1], r[3 * i + 2]};
            if (!ref::finite(df) || !ref::finite(nf) || !ref::finite(rf)) continue;
            if (!accuracy::in_contract(*model, df, nf)) continue;  // oct32: no defined encoding
            const accuracy::V3l want = accuracy::exact_reflect(*model, df, nf), got(rf);
            const long double ulp = accuracy::unit_size(*model, df);
            for (long double err : {got.x - want.x, got.y - want.y, got.z - want.z})
                local.max_ulp = std::max(local.max_ulp, std::fabs(err) / ulp);
            if (ref::length(want) > 0)
                local.max_angle_deg = std::max(local.max_angle_deg, ref::angle_deg(got, want));
            ++local.finite_rays;
        }
#pragma omp critical
        {
            e.max_ulp = std::max(e.max_ulp, local.max_ulp);
            e.max_angle_deg = std::max(e.max_angle_deg, local.max_angle_deg);
            e.finite_rays += local.finite_rays;
        }
    }
    e.bound_ulp = accuracy::component_bound_ulp(*model);
    e.unit = accuracy::error_unit(*model);
    e.bound_angle_deg = accuracy::angle_bound_deg(*model);
    return e;
}

void print_stats(const std::string& what, const Reflector& r, const ReflectStats& s) {
    std::cout << "reflect: " << s.rays << " rays" << what << ", variant " << r.variant().name
              << " on " << r.runtime().info().name << "\n"
              << std::fixed << std::setprecision(4) << "  time " << s.wall_seconds
              << " s end to end (" << (s.zero_copy ? "in place" : "copied in chunks")
              << "), kernels " << s.kernel_seconds << " s\n"
              << std::setprecision(1) << "  "
              << (s.wall_seconds > 0 ? s.rays / s.wall_seconds * 1e-6 : 0)
              << " Mrays/s end to end, "
              << (s.kernel_seconds > 0 ? s.rays / s.kernel_seconds * 1e-6 : 0)
              << " Mrays/s in the kernels\n"
              << "  non-finite rays: " << s.non_finite << "\n";
    if (s.retries)
        std::cout << "  the device ran out of memory: " << s.retries
                  << " chunk halvings, finished in chunks of " << s.chunk_rays << " rays\n";
}

void print_error(const ErrorSummary& e) {
    std::cout << "  error against the exact reflection (long double) over " << e.finite_rays
              << " finite rays: max " << std::fixed << std::setprecision(2) << double(e.max_ulp)
              << " " << e.unit << " (bound " << e.bound_ulp << "), max angle " << std::scientific
              << std::setprecision(2) << double(e.max_angle_deg) << " deg (bound "
              << e.bound_angle_deg << ")" << std::defaultfloat << "\n";
}

// The reflect program built, and the variant's kernel of this layout launched once on a work-group
// of rays, before the timed work. Through a Reflector of its own without the progress callback:
// the progress lines and the cancel check are the work's.
void build_kernels(const std::shared_ptr<Runtime>& runtime, const ReflectArgs& a,
                   ReflectOptions opt, bool soa) {
    KernelBuildStep build(*runtime, "reflect.cl");
    opt.progress = {};
    Reflector first(runtime, a.variant, opt);
    const std::size_t rays = opt.local_size;
    aligned_vector<float> d(3 * rays), n(3 * rays), r(3 * rays);
    fill_unit_vectors(d, rays, soa ? 1 : 3, soa ? rays : 1, 0);
    fill_unit_vectors(n, rays, soa ? 1 : 3, soa ? rays : 1, 1);
    if (soa)
        first.reflect(
            ConstPlanes{{d.data(), rays}, {d.data() + rays, rays}, {d.data() + 2 * rays, rays}},
            ConstPlanes{{n.data(), rays}, {n.data() + rays, rays}, {n.data() + 2 * rays, rays}},
            Planes{{r.data(), rays}, {r.data() + rays, rays}, {r.data() + 2 * rays, rays}});
    else
        first.reflect(d, n, r);
    build.done();
}

int run_generated(const ReflectArgs& a, ReflectOptions opt) {
    if (!(a.rays >= 1 && a.rays <= 1e9)) bad_input("--rays must be between 1 and 1e9");
    const std::size_t rays = std::size_t(a.rays);
    // D, N and R, and for SoA their planes too.
    check_buffer("reflect: " + std::to_string(rays) + " generated rays (" + a.layout + ")",
                 std::uint64_t(rays) * 36 * (a.layout == "aos" ? 1 : 2), a.limits);
    const auto runtime = Runtime::open(a.device);
    build_kernels(runtime, a, opt, a.layout == "soa");
    Reflector reflector(runtime, a.variant, opt);
    aligned_vector<float> d(3 * rays), n(3 * rays), r(3 * rays);
    fill_unit_vectors(d, rays, 3, 1, 2 * a.seed);  // uniform unit D and N alike
    fill_unit_vectors(n, rays, 3, 1, 2 * a.seed + 1);
    ReflectStats s;
    if (a.layout == "aos") {
        reflector.reflect(d, n, r);  // warm-up: faults the pages in
        s = reflector.reflect(d, n, r);
    } else {
        // The same rays as planes: x of every ray, then y, then z.
        aligned_vector<float> dp(3 * rays), np(3 * rays), rp(3 * rays);
        for (std::size_t i = 0; i < rays; ++i)
            for (int c = 0; c < 3; ++c)
                dp[c * rays + i] = d[3 * i + c], np[c * rays + i] = n[3 * i + c];
        auto planes = [rays](aligned_vector<float>& v) {
            return Planes{{v.data(), rays}, {v.data() + rays, rays}, {v.data() + 2 * rays, rays}};
        };
        auto cplanes = [&](aligned_vector<float>& v) {
            auto p = planes(v);
            return ConstPlanes{p.x, p.y, p.z};
        };
        reflector.reflect(cplanes(dp), cplanes(np), planes(rp));
        s = reflector.reflect(cplanes(dp), cplanes(np), planes(rp));
        for (std::size_t i = 0; i < rays; ++i)
            for (int c = 0; c < 3; ++c) r[3 * i + c] = rp[c * rays + i];
    }
    std::ostringstream what;
    what << " (generated uniform unit D and N, seed " << a.seed << ", " << a.layout << ")";
    progress_clear();
    print_stats(what.str(), reflector, s);
    print_error(measure_error(reflector.variant(), d, n, r));
    return 0;
}

int run_npy(const ReflectArgs& a, Reflector& reflector, Progress& progress) {
    MappedNpy d = open_npy_f32(a.dirs, 3);
    MappedNpy n = open_npy_f32(a.normals, 3);
    if (d.rows() != n.rows())
        bad_input("--normals " + a.normals + " holds " + std::to_string(n.rows()) +
                  " rays but --dirs " + a.dirs + " holds " + std::to_string(d.rows()) +
                  "; expected the same number");
    NpyWriter out(a.output, d.rows(), 3);
    progress.total = d.rows();
    // Blocks of rays through the reflector, each released afterwards: resident memory stays bounded
    // however large the files are.
    const std::size_t block = std::max<std::size_t>(a.chunk, std::size_t(1) << 22);
    ReflectStats total;
    ErrorSummary err;
    for (std::size_t first = 0; first < d.rows(); first += block) {
        const std::size_t count = std::min(block, d.rows() - first);
        auto ds = d.floats().subspan(3 * first, 3 * count),
             ns = n.floats().subspan(3 * first, 3 * count);
        auto rs = out.floats().subspan(3 * first, 3 * count);
        progress.base = first;
        ReflectStats s = reflector.reflect(ds, ns, rs);
        if (a.error) {
            ErrorSummary e = measure_error(reflector.variant(), ds, ns, rs);
            err.max_ulp = std::max(err.max_ulp, e.max_ulp);
            err.max_angle_deg = std::max(err.max_angle_deg, e.max_angle_deg);
            err.finite_rays += e.finite_rays;
            err.bound_ulp = e.bound_ulp, err.bound_angle_deg = e.bound_angle_deg, err.unit = e.unit;
        }
        total.rays += s.rays;
        total.non_finite += s.non_finite;
        total.chunks += s.chunks;
        total.retries += s.retries;
        total.chunk_rays = s.chunk_rays;
        total.kernel_seconds += s.kernel_seconds;
        total.wall_seconds += s.wall_seconds;
        total.zero_copy = s.zero_copy || total.zero_copy;
        d.release(first, count);
        n.release(first, count);
        out.release(first, count);
    }
    // A file shortened within its last page reads zeros rather than faulting: compare sizes.
    d.require_unchanged();
    n.require_unchanged();
    check_interrupt("reflect", "before writing" + output_note(a.output));
    out.commit();
    progress_clear();
    print_stats(" (" + a.dirs + ", " + a.normals + " -> " + a.output + ")", reflector, total);
    if (a.error) print_error(err);
    return 0;
}

int run_exr(const ReflectArgs& a, Reflector& reflector) {
    ExrVectors d = read_exr_vectors(a.dirs, a.dir_layer, a.limits);
    // D, N and R are held at once.
    check_buffer("reflect: D, N and R of " + std::to_string(d.width) + " x " +
                     std::to_string(d.height) + " pixels",
                 3 * std::uint64_t(d.xyz.size()) * sizeof(float), a.limits);
    ExrVectors n = read_exr_vectors(a.normals, a.normal_layer, a.limits);
    if (d.width != n.width || d.height != n.height)
        bad_input("--normals " + a.normals + " is " + std::to_string(n.width) + "x" +
                  std::to_string(n.height) + " but --dirs " + a.dirs + " is " +
                  std::to_string(d.width) + "x" + std::to_string(d.height) +
                  "; expected the same size");
    std::vector<float> r(d.xyz.size());
    ReflectStats s = reflector.reflect(d.xyz, n.xyz, r);
    ExrWriteOptions wo;
    wo.pixel = a.half ? ExrPixel::half : ExrPixel::float32;
    check_interrupt("reflect", "before writing" + output_note(a.output));
    write_exr_vectors(a.output, "R", d.width, d.height, r, wo);
    progress_clear();
    print_stats(" (" + a.dirs + " layer " + a.dir_layer + ", " + a.normals + " layer " +
                    a.normal_layer + " -> " + a.output + " layer R)",
                reflector, s);
    if (a.error) print_error(measure_error(reflector.variant(), d.xyz, n.xyz, r));
    return 0;
}

}  // namespace

Command add_reflect(CLI::App& app) {
    auto* cmd =
        app.add_subcommand("reflect",
                           "Reflect directions about normals, R = D - 2(D.N)N. With no files: a "
                           "generated buffer of unit "
                           "vectors, timed, and its error against the long double formula.");
    auto a = std::make_shared<ReflectArgs>();
    cmd->add_option("--dirs", a->dirs,
                    "Directions D: .npy float32 (n, 3), or .exr (layer --dir-layer)");
    cmd->add_option("--normals", a->normals,
                    "Normals N: .npy float32 (n, 3), or .exr (layer --normal-layer)");
    cmd->add_option("-o,--output", a->output, "Output R: .npy float32 (n, 3), or .exr (layer R)");
    std::vector<std::string> names;
    for (const auto& v : reflect_variants()) names.emplace_back(v.name);
    cmd->add_option("--variant", a->variant, "Kernel variant")
        ->check(CLI::IsMember(names))
        ->capture_default_str();
    cmd->add_option("--device", a->device,
                    "Device index or name substring (default: $BOUNCE_DEVICE, first CPU)");
    cmd->add_option("--dir-layer", a->dir_layer, "EXR layer of D (channels <layer>.X, .Y, .Z)")
        ->capture_default_str();
    cmd->add_option("--normal-layer", a->normal_layer, "EXR layer of N")->capture_default_str();
    cmd->add_flag("--half", a->half, "Write EXR output as half floats (default: float)");
    cmd->add_option("--rays", a->rays, "Generated rays (no files)")->capture_default_str();
    cmd->add_option("--seed", a->seed, "Seed of the generated rays")
        ->check(non_negative())
        ->capture_default_str();
    cmd->add_option("--layout", a->layout, "Layout of the generated rays")
        ->check(CLI::IsMember({"aos", "soa"}))
        ->capture_default_str();
    cmd->add_option("--chunk", a->chunk, "Rays per device chunk")
        ->check(CLI::Range(std::size_t(1), std::size_t(1) << 28))
        ->capture_default_str();
    cmd->add_flag("--error", a->error,
                  "Also measure the error against long double for file inputs");
    add_limit_options(*cmd, a->limits);
    return {
        cmd, [a] {
            auto progress = std::make_shared<Progress>();
            ReflectOptions opt;
            opt.chunk_rays = a->chunk;
            opt.progress = [progress](std::size_t done, std::size_t rays) {
                on_chunk(*progress, done, rays);
            };
            const int given = !a->dirs.empty() + !a->normals.empty() + !a->output.empty();
            if (given == 0) return run_generated(*a, opt);
            if (given != 3)
                bad_input(
                    "reflect: --dirs, --normals and -o go together (or none, for a generated "
                    "buffer)");
            const Format fd = format_of(a->dirs, "--dirs"), fn = format_of(a->normals, "--normals"),
                         fo = format_of(a->output, "-o");
            if (fd != fn || fd != fo)
                bad_input(
                    "reflect: --dirs, --normals and -o must be of one format (all .npy or all "
                    ".exr)");
            progress->output = a->output;
            check_output_target(a->output);  // before the work, not only once it is done
            const auto runtime = Runtime::open(a->device);
            build_kernels(runtime, *a, opt, false);
            Reflector reflector(runtime, a->variant, opt);
            return fd == Format::npy ? run_npy(*a, reflector, *progress) : run_exr(*a, reflector);
        }};
}

}  // namespace bounce::cli
