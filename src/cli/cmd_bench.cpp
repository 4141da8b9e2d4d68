// `bounce bench reflect`, `bounce bench intersect` and `bounce bench render`: the benchmarks of
// bench/reflect_bench.cpp, bench/intersect_bench.cpp and bench/render_bench.cpp, on any OpenCL
// device.
#include <iostream>
#include <map>

#include "bounce/core/error.hpp"
#include "bounce/geometry/scene_gen.hpp"
#include "bounce/io/atomic_file.hpp"
#include "bounce/reflect/reflect.hpp"
#include "commands.hpp"
#include "intersect_bench.hpp"
#include "plot.hpp"
#include "reflect_bench.hpp"
#include "render_bench.hpp"

namespace bounce::cli {

namespace {

// Writes the report to `path` with `write` when a path was given (its rename is left to the run's
// OutputSet).
template <class Report, class Write>
void write_if_asked(const std::string& path, const Report& report, Write write) {
    if (!path.empty()) write(path, report);
}

// Publishes the run's outputs and names them.
void commit_outputs(OutputSet& outputs, const std::vector<std::string>& paths) {
    outputs.commit();
    for (const auto& path : paths)
        if (!path.empty()) std::cerr << "wrote " << path << "\n";
}

// The checked options run on the device asked for: the tables on stdout, the progress on stderr,
// the JSON where asked.
template <class Options, class RunBench, class Print, class WriteJson>
int run_bench(const std::string& device, const Options& options, const std::string& json,
              RunBench run, Print print, WriteJson write_json) {
    bench::check_options(options);
    OutputSet outputs({{"--json", json}});
    auto rt = Runtime::open(device);
    const auto report = run(*rt, options);
    print(std::cout, report);
    write_if_asked(json, report, write_json);
    commit_outputs(outputs, {json});
    return 0;
}

// `bounce bench intersect`: registered on `bench`; returns what runs it.
Run add_bench_intersect(CLI::App& bench) {
    auto* cmd = bench.add_subcommand(
        "intersect",
        "Camera, mirror, diffuse, random and shadow rays on the bench scenes and real meshes, "
        "traced by bounce beside Embree 3 (16-wide packets and single rays) on the same rays in "
        "the same run, with BVH build times and sizes and every disagreeing ray classified");
    struct Opts {
        std::string device;
        bench::IntersectBenchOptions bench;
        bool no_embree = false, no_single = false;
        std::string json, rays;
    };
    auto o = std::make_shared<Opts>();
    o->bench.timing.target_s = 0.5;
    std::string names, kinds;
    for (const auto& n : gen::bench_scene_names()) names += (names.empty() ? "" : ", ") + n;
    for (const auto& n : bench::mesh_scene_names()) names += ", " + n;
    for (const auto k : bench::all_ray_kinds())
        kinds += (kinds.empty() ? "" : ",") + std::string(bench::ray_kind_name(k));
    cmd->add_option("--device", o->device,
                    "Device index or name substring (default: $BOUNCE_DEVICE, first CPU)");
    cmd->add_option("--scenes", o->bench.scenes,
                    "Scenes to trace: " + names +
                        " (default: all, or none with --obj; a real mesh whose file is absent is "
                        "skipped with the reason)");
    cmd->add_option("--obj", o->bench.objs, "A Wavefront OBJ mesh to trace too (repeatable)")
        ->type_name("FILE");
    cmd->add_option("--mesh-dir", o->bench.mesh_dir,
                    "Where teapot.obj, stanford-bunny.obj and sponza-dabrovic.obj are")
        ->default_str("$BOUNCE_MESH_DIR, else ../shared/meshes")
        ->type_name("DIR");
    cmd->add_option("--rays", o->rays, "Ray kinds, comma-separated: " + kinds + " (default: all)")
        ->type_name("KINDS");
    cmd->add_option("--ray-seed", o->bench.ray_seed, "Seed of the diffuse and the random rays")
        ->capture_default_str();
    cmd->add_option("--width", o->bench.width, "Image width in pixels (rays per row)")
        ->capture_default_str();
    cmd->add_option("--height", o->bench.height, "Image height in pixels")->capture_default_str();
    cmd->add_option("--target-time", o->bench.timing.target_s,
                    "Seconds of interleaved rounds per measurement")
        ->capture_default_str();
    cmd->add_option("--seed", o->bench.seed, "Seed of the generated scenes")
        ->check(non_negative())
        ->capture_default_str();
    cmd->add_option("--leaf-size", o->bench.intersect.leaf_size, "Most primitives per BVH leaf")
        ->check(CLI::Range(1, 64))
        ->capture_default_str();
    cmd->add_option("--order", o->bench.intersect.order,
                    "bounce's ray order: automatic (sort incoherent batches by a coherence key), "
                    "as-given, coherent (always sort)")
        ->transform(CLI::CheckedTransformer(
            std::map<std::string, RayOrder>{{"automatic", RayOrder::automatic},
                                            {"as-given", RayOrder::as_given},
                                            {"coherent", RayOrder::coherent}},
            CLI::ignore_case))
        ->default_str("automatic");
    cmd->add_flag("--no-embree", o->no_embree, "Skip the Embree peer (no ratios, no agreement)");
    cmd->add_flag("--no-single-rays", o->no_single,
                  "Skip Embree's single rays (rtcIntersect1), keep its packets");
    cmd->add_option("--json", o->json, "Write every figure as JSON to FILE")->type_name("FILE");
    return [o] {
        if (!o->rays.empty()) o->bench.rays = bench::parse_ray_kinds(o->rays);
        o->bench.embree = !o->no_embree;
        o->bench.single_rays = !o->no_single;
        return run_bench(
            o->device, o->bench, o->json,
            [](Runtime& rt, const auto& opt) {
                return bench::run_intersect_bench(rt, opt, std::cerr);
            },
            bench::print_intersect_bench, bench::write_intersect_bench_json);
    };
}

// `bounce bench render`: registered on `bench`; returns what runs it.
Run add_bench_render(CLI::App& bench) {
    auto* cmd = bench.add_subcommand(
        "render",
        "Seconds a frame and Mrays/s of the renderer on each scene of scenes/, the time of each "
        "stage, and the same rays traced alone by the intersector in the same run (the ratio)");
    struct Opts {
        std::string device;
        bench::RenderBenchOptions bench;
        std::string json;
    };
    auto o = std::make_shared<Opts>();
    cmd->add_option("--device", o->device,
                    "Device index or name substring (default: $BOUNCE_DEVICE, first CPU)");
    cmd->add_option("--scenes", o->bench.scenes,
                    "Scene names of --scene-dir (default, hall, ...) or scene files (default: "
                    "every *.json of --scene-dir)");
    cmd->add_option("--scene-dir", o->bench.scene_dir, "Where named scenes are")
        ->default_str(bench::default_scene_dir().string());
    cmd->add_option("--width", o->bench.width, "Image width in pixels")->capture_default_str();
    cmd->add_option("--height", o->bench.height, "Image height in pixels")->capture_default_str();
    cmd->add_option("--spp", o->bench.spp, "Samples per pixel")->capture_default_str();
    cmd->add_option("--max-depth", o->bench.max_depth, "Mirror bounces")->capture_default_str();
    cmd->add_option("--seed", o->bench.seed, "Seed of the samples")
        ->check(non_negative())
        ->capture_default_str();
    cmd->add_option("--repeats", o->bench.repeats, "Timed frames after the warm-up frame")
        ->capture_default_str();
    cmd->add_option("--target-time", o->bench.target_s,
                    "Seconds of timed frames per scene instead of --repeats (3 to 100 frames)");
    cmd->add_option("--trace-repeats", o->bench.trace_repeats,
                    "Calls per batch of the intersect-alone peer (their median)")
        ->capture_default_str();
    cmd->add_option("--json", o->json, "Write every figure as JSON to FILE")->type_name("FILE");
    return [o] {
        return run_bench(
            o->device, o->bench, o->json,
            [](Runtime& rt, const auto& opt) {
                return bench::run_render_bench(rt, opt, std::cerr);
            },
            bench::print_render_bench, bench::write_render_bench_json);
    };
}

}  // namespace

Command add_bench(CLI::App& app) {
    auto* bench =
        app.add_subcommand("bench", "Benchmarks, each beside its peers measured in the same run");
    bench->require_subcommand(1);
    // `bench` runs the one subcommand that the parse selected.
    Run intersect_run = add_bench_intersect(*bench);
    CLI::App* intersect_app = bench->get_subcommand("intersect");
    Run render_run = add_bench_render(*bench);
    CLI::App* render_app = bench->get_subcommand("render");
    auto* reflect = bench->add_subcommand(
        "reflect",
        "Speed against error of every reflect variant and layout over batch sizes, beside STREAM "
        "triad, a C++ OpenMP loop and NumPy measured in the same run");
    struct Opts {
        std::string device;
        std::vector<double> sizes;
        std::vector<std::string> variants, layouts;
        double target = 0.3;
        bool no_peers = false, no_numpy = false;
        double accuracy_rays = double(std::size_t(1) << 20);
        std::uint64_t seed = bench::ReflectBenchOptions{}.seed;
        std::string json, plot;
    };
    auto o = std::make_shared<Opts>();
    reflect->add_option("--device", o->device,
                        "Device index or name substring (default: $BOUNCE_DEVICE, first CPU)");
    reflect
        ->add_option("--sizes", o->sizes,
                     "Batch sizes in rays (1e8 is opt-in: 3.6 GB of buffers; a size that does not "
                     "fit the device or the host is skipped with the reason)")
        ->default_str("1e3 1e4 1e5 1e6 1e7 16777216");
    reflect->add_option("--variant", o->variants, "Variants to time (default: all)");
    reflect->add_option("--layout", o->layouts, "Layouts to time: aos, soa (default: both)")
        ->check(CLI::IsMember({"aos", "soa"}));
    reflect->add_option("--target-time", o->target, "Seconds of repeats per measurement")
        ->check(CLI::PositiveNumber)
        ->capture_default_str();
    reflect->add_flag("--no-peers", o->no_peers,
                      "Skip the peers (STREAM triad, C++ loop, NumPy): no roofline, no crossover");
    reflect->add_flag("--no-numpy", o->no_numpy, "Skip the NumPy peer");
    reflect
        ->add_option("--accuracy-rays", o->accuracy_rays,
                     "Seeded random unit rays the error is measured on, once per variant and "
                     "layout (0: no error columns)")
        ->default_str("1048576");
    reflect->add_option("--seed", o->seed, "Seed of the error inputs")
        ->check(non_negative())
        ->capture_default_str();
    reflect->add_option("--json", o->json, "Write every figure as JSON to FILE")->type_name("FILE");
    reflect
        ->add_option("--plot", o->plot,
                     "Write speed against error as SVG to FILE (at 16777216 rays, or the largest "
                     "size run)")
        ->type_name("FILE.svg");
    return {bench, [o, intersect_app, intersect_run, render_app, render_run] {
                if (intersect_app->parsed()) return intersect_run();
                if (render_app->parsed()) return render_run();
                bench::ReflectBenchOptions opt;
                if (!o->sizes.empty()) {
                    opt.sizes.clear();
                    for (double s : o->sizes) {
                        if (!(s >= 1 && s <= 4e9))
                            bad_input("--sizes: each size must be in [1, 4e9] rays");
                        opt.sizes.push_back(std::size_t(s));
                    }
                }
                opt.variants = o->variants;
                for (const auto& v : o->variants) find_reflect_variant(v);
                if (!o->layouts.empty()) {
                    opt.layouts.clear();
                    for (const auto& l : o->layouts)
                        opt.layouts.push_back(l == "aos" ? Layout::aos : Layout::soa);
                }
                opt.timing.target_s = o->target;
                opt.peers = !o->no_peers;
                opt.numpy = !o->no_numpy;
                if (!(o->accuracy_rays >= 0 && o->accuracy_rays <= 1e9))
                    bad_input("--accuracy-rays: must be in [0, 1e9]");
                opt.accuracy_rays = std::size_t(o->accuracy_rays);
                if (opt.accuracy_rays == 0) opt.grazing_rays = 0;
                opt.seed = o->seed;
                if (!o->plot.empty() && opt.accuracy_rays == 0)
                    bad_input("--plot: the plot needs the error measurement (--accuracy-rays > 0)");
                OutputSet outputs({{"--json", o->json}, {"--plot", o->plot}});
                auto rt = Runtime::open(o->device);
                auto report = bench::run_reflect_bench(*rt, opt, std::cerr);
                bench::print_reflect_bench(std::cout, report);
                write_if_asked(o->json, report, bench::write_reflect_bench_json);
                write_if_asked(o->plot, report, bench::write_speed_error_svg);
                commit_outputs(outputs, {o->json, o->plot});
                return 0;
            }};
}

}  // namespace bounce::cli
