#include "bounce/render/render.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstring>
#include <memory>
#include <new>
#include <string>

#include "bounce/core/aligned.hpp"
#include "bounce/core/error.hpp"
#include "bounce/core/kernel_args.hpp"
#include "bounce/core/launch.hpp"
#include "bounce/geometry/intersect.hpp"
#include "shared/render_layout.h"

namespace bounce {

namespace {

// kernels/render.cl's structs and records (kernels/shared/render_layout.h).
using Path = ::rn_path;  // thr[3], pixel
static_assert(sizeof(Path) == 16);

// render_shade's counts of a work-item (16 paths): live, shadows, mask (bit 31, RN_COUNT_STORED:
// the pixels are stored), offset (set by the host).
using ItemCounts = ::rn_item_counts;
static_assert(sizeof(ItemCounts) == RN_COUNT_WORDS * 4);
static_assert(offsetof(ItemCounts, live) == RN_COUNT_LIVE * 4 &&
              offsetof(ItemCounts, shadows) == RN_COUNT_SHADOWS * 4 &&
              offsetof(ItemCounts, mask) == RN_COUNT_MASK * 4 &&
              offsetof(ItemCounts, offset) == RN_COUNT_OFFSET * 4);

using GpuMaterial = ::rn_material;
static_assert(sizeof(GpuMaterial) == RN_MATERIAL_WORDS * 4 && offsetof(GpuMaterial, mirror) == 48);

using GpuLight = ::rn_light;
static_assert(sizeof(GpuLight) == 32);

using Params = ::rn_params;
static_assert(sizeof(Params) == 164 && offsetof(Params, seed_key) == 140 &&
              offsetof(Params, shadows_inline) == 160);

constexpr std::size_t kLanes = BOUNCE_LANES;  // paths a work-item of render.cl's kernels
constexpr std::size_t kLocal = 64;  // work-items a work-group
std::size_t round16(std::size_t n) { return (n + kLanes - 1) / kLanes * kLanes; }

std::uint32_t pcg(std::uint32_t v) {
    const std::uint32_t state = v * 747796405u + 2891336453u;
    const std::uint32_t word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

void copy3(float* dst, const Float3& v) { dst[0] = v[0], dst[1] = v[1], dst[2] = v[2]; }

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

// Host memory the kernels use in place (CL_MEM_USE_HOST_PTR: no copies on a CPU device), kept
// across renders and grown on demand. Not value-initialized: every element is written before it
// is read, and zero-filling the ~600 MB of a 1080p frame would cost more than shading it.
template <class T>
struct Shared {
    struct Free {
        void operator()(T* p) const { ::operator delete[](p, std::align_val_t(4096)); }
    };
    std::unique_ptr<T[], Free> host;
    std::size_t size = 0;
    cl::Buffer buffer;
    void reserve(const cl::Context& context, std::size_t n) {
        n = std::max<std::size_t>(n, 1);
        if (n <= size) return;
        buffer = cl::Buffer();
        host.reset(static_cast<T*>(::operator new[](n * sizeof(T), std::align_val_t(4096))));
        size = n;
        buffer =
            cl::Buffer(context, CL_MEM_READ_WRITE | CL_MEM_USE_HOST_PTR, n * sizeof(T), host.get());
    }
    T* data() { return host.get(); }
    T& operator[](std::size_t i) { return host[i]; }
};

// The wavefront's buffers, one chunk of paths deep, rounded up to 16 paths (kernels/render.cl's
// header comment has the layouts).
struct Buffers {
    Shared<Ray> rays, mrays, srays;
    Shared<Hit> hits;
    Shared<std::uint8_t> socc;  // the shadow rays' occlusion flags (Intersector::occluded)
    Shared<Path> paths[2];
    Shared<ItemCounts> counts;
    Shared<std::uint32_t> slot_masks;  // nl a work-item, light-major
    // render_finish's partial sums of RenderStats::carried, one a work-item: a double, or with no
    // fp64 on the device a float in its first 4 bytes.
    Shared<double> carried;
    Shared<float> scontrib, aov_z, aov_n, aov_b;
    Shared<Params> params;
};

}  // namespace

struct Renderer::Impl {
    std::shared_ptr<Runtime> runtime;
    RenderCamera camera;
    std::size_t nlights = 0;
    RenderBackground background;  // without its texels, which live in `env`
    Intersector intersector;
    cl::Program program;
    cl::Kernel camera_kernel, shade_kernel, finish_kernel;
    cl::Buffer materials, prim_material, lights, env;
    Buffers buf;

    Impl(std::shared_ptr<Runtime> rt, const RenderScene& s)
        : runtime(rt),
          camera(s.camera),
          nlights(s.lights.size()),
          intersector(rt, s.shapes),
          // render.cl includes intersect.cl (surface16): built with the scene's options.
          program(rt->program("render", intersector.program_options())) {
        background.type = s.background.type;
        background.color = s.background.color;
        background.zenith = s.background.zenith;
        background.horizon = s.background.horizon;
        background.ground = s.background.ground;
        background.scale = s.background.scale;
        background.env_width = s.background.env_width;
        background.env_height = s.background.env_height;
        try {
            camera_kernel = cl::Kernel(program, "render_camera");
            shade_kernel = cl::Kernel(program, "render_shade");
            finish_kernel = cl::Kernel(program, "render_finish");
            const auto& ctx = runtime->context();
            constexpr cl_mem_flags ro = CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR;
            std::vector<GpuMaterial> mats;
            for (const auto& m : s.materials) {
                GpuMaterial g{};
                copy3(g.albedo, m.albedo);
                g.checker = m.checker;
                copy3(g.checker_albedo, m.checker_albedo);
                g.checker_size = m.checker_size;
                g.highlight_strength = m.highlight_strength;
                g.highlight_exponent = m.highlight_exponent;
                g.fresnel = m.fresnel;
                g.is_mirror = m.is_mirror();
                copy3(g.mirror, m.mirror);
                mats.push_back(g);
            }
            materials = cl::Buffer(ctx, ro, mats.size() * sizeof(GpuMaterial), mats.data());
            std::vector<std::int32_t> pm = s.primitive_materials();
            if (pm.empty()) pm.push_back(0);
            prim_material = cl::Buffer(ctx, ro, pm.size() * sizeof(std::int32_t), pm.data());
            std::vector<GpuLight> ls;
            for (const auto& l : s.lights) {
                GpuLight g{};
                g.type = l.type == LightType::point ? 0 : 1;
                copy3(g.v, l.type == LightType::point ? l.position : l.direction);
                copy3(g.intensity, l.intensity);
                ls.push_back(g);
            }
            if (ls.empty()) ls.push_back(GpuLight{});
            lights = cl::Buffer(ctx, ro, ls.size() * sizeof(GpuLight), ls.data());
            std::vector<float> texels = s.background.env_rgb;
            if (texels.empty()) texels.assign(3, 0.0f);
            // render.cl reads two texels as 8 floats: 2 past the last pair.
            texels.resize(texels.size() + 2, 0.0f);
            env = cl::Buffer(ctx, ro, texels.size() * sizeof(float), texels.data());
        } catch (const cl::Error& e) {
            throw_cl_error(e, "setting up the renderer");
        }
    }

    // Everything one render carries from stage to stage: the frame, the parameters its kernels
    // read (P), and the stages' timings.
    struct Frame {
        explicit Frame(const RenderOptions& o) : options(o) {}
        const RenderOptions& options;
        int width = 0, height = 0;
        std::size_t pixels = 0, chunk = 0;  // the image's, and a wavefront's at most
        // The shadow rays are traced in render_shade, unless a hook wants to see them as batches.
        bool inline_shadows = true;
        Params params{};
        cl::Buffer radiance;  // over the image's rgb, for this render only
        RenderStats stats;
        double steps = 0, total_steps = 0;  // progress: wavefront depths done, of the estimate
    };

    // The frame and its parameters: camera, background, sampling (before any device work).
    Frame begin_frame(const RenderOptions& options, int width, int height) const;
    // The wavefront's buffers for the frame's chunk, and the image's memory.
    void allocate(Frame& f, RenderImage& img);

    // The stages of one wavefront, in the order trace_paths runs them.
    void generate_camera_rays(Frame& f, int sample, std::size_t first, std::size_t count);
    void trace_closest(Frame& f, std::size_t n, int depth);
    void shade(Frame& f, std::size_t n, std::size_t first, int depth, const cl::Buffer& paths);
    std::size_t count_live(Frame& f, std::size_t n);
    void trace_shadow_rays(Frame& f, std::size_t n);
    void finish(Frame& f, std::size_t n, std::size_t first, bool compact, const cl::Buffer& paths,
                const cl::Buffer& out_paths);
    double carried_energy(std::size_t n) const;
    // One sample of pixels [first, first + count): the stages from the camera rays until every
    // path has ended or taken max_depth mirror bounces.
    void trace_paths(Frame& f, int sample, std::size_t first, std::size_t count);
    void report_progress(const Frame& f) const {
        if (f.options.progress)
            f.options.progress(std::min(1.0, f.steps / f.total_steps), f.stats.rays());
    }
    // The mean radiance (and the AOVs) into the image.
    void resolve(Frame& f, RenderImage& img);

    // Each kernel's arguments in its declaration order (kernels/render.cl).
    void bind_camera(std::size_t first, std::size_t count) {
        bind_args(camera_kernel, buf.params.buffer, buf.rays.buffer, cl_uint(first),
                  cl_uint(count));
    }
    void bind_shade(const Frame& f, std::size_t n, std::size_t first, const cl::Buffer& paths) {
        const Buffers& B = buf;
        bind_args(shade_kernel, B.params.buffer, cl_uint(n), cl_uint(first), B.rays.buffer,
                  B.hits.buffer, paths, materials, prim_material, lights, env,
                  intersector.surface_args(), f.radiance, B.srays.buffer, B.scontrib.buffer,
                  B.mrays.buffer, B.counts.buffer, B.aov_z.buffer, B.aov_n.buffer, B.aov_b.buffer,
                  B.slot_masks.buffer, intersector.trace_args());
    }
    void bind_finish(const Frame& f, std::size_t n, std::size_t first, bool compact,
                     const cl::Buffer& paths, const cl::Buffer& out_paths) {
        const Buffers& B = buf;
        bind_args(finish_kernel, B.params.buffer, cl_uint(n), cl_uint(first), cl_int(compact),
                  B.socc.buffer, B.scontrib.buffer, B.counts.buffer, paths, B.mrays.buffer,
                  f.radiance, out_paths, B.rays.buffer, B.slot_masks.buffer, B.carried.buffer);
    }

    // `items` work-items of `k` in work-groups of kLocal (whole ones: the kernels return at once
    // past their paths), one enqueue, on queue 0; waits for it.
    void run(cl::Kernel& k, std::size_t items) {
        enqueue_items(runtime->queue(0), k, items, kLocal, Bounds::tested);
        runtime->queue(0).finish();
    }
};

namespace {

// Throws Error(Exit::bad_input) for options out of range.
void check_options(const RenderOptions& options, int W, int H) {
    if (options.width < 0 || options.height < 0 || W > 16384 || H > 16384)
        bad_input("render: width and height must be in [1, 16384]");
    if (std::uint64_t(W) * std::uint64_t(H) > (std::uint64_t(1) << 26))
        bad_input("render: at most 2^26 pixels (" + std::to_string(W) + " x " + std::to_string(H) +
                  " asked)");
    if (options.spp < 1 || options.spp > 65536)
        bad_input("render: samples per pixel must be in [1, 65536]");
    if (options.max_depth < 0 || options.max_depth > 1000)
        bad_input("render: max depth must be in [0, 1000]");
    if (options.chunk_pixels < 1 || options.chunk_pixels > (std::size_t(1) << 26))
        bad_input("render: the chunk must be in [1, 2^26] pixels");
}

// The camera frame in double, rounded once to float: pixel (x, y)'s image point is
// corner + x du + y dv (docs/SCENES.md).
void set_camera(Params& P, const RenderCamera& cam, int W, int H) {
    double f[3], r[3], u[3];
    for (int i = 0; i < 3; ++i) f[i] = double(cam.look_at[i]) - double(cam.position[i]);
    auto normalize = [](double* v) {
        const double l = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        for (int i = 0; i < 3; ++i) v[i] /= l;
    };
    normalize(f);
    const double up[3] = {cam.up[0], cam.up[1], cam.up[2]};
    r[0] = f[1] * up[2] - f[2] * up[1], r[1] = f[2] * up[0] - f[0] * up[2],
    r[2] = f[0] * up[1] - f[1] * up[0];
    normalize(r);
    u[0] = r[1] * f[2] - r[2] * f[1], u[1] = r[2] * f[0] - r[0] * f[2],
    u[2] = r[0] * f[1] - r[1] * f[0];
    const double th = std::tan(double(cam.vfov_deg) * M_PI / 360.0);
    const double tw = th * double(W) / double(H);
    copy3(P.cam_org, cam.position);
    for (int i = 0; i < 3; ++i) {
        P.cam_corner[i] = float(f[i] - tw * r[i] + th * u[i]);
        P.cam_du[i] = float(2 * tw * r[i] / W);
        P.cam_dv[i] = float(-2 * th * u[i] / H);
        P.cam_fwd[i] = float(f[i]);
    }
    P.width = W;
    P.height = H;
}

void set_background(Params& P, const RenderBackground& bg) {
    P.bg_type = bg.type == BackgroundType::constant ? 0 : bg.type == BackgroundType::sky ? 1 : 2;
    copy3(P.bg_color, bg.color);
    copy3(P.bg_zenith, bg.zenith);
    copy3(P.bg_horizon, bg.horizon);
    copy3(P.bg_ground, bg.ground);
    P.env_width = bg.env_width;
    P.env_height = bg.env_height;
    P.env_scale = bg.scale;
}

}  // namespace

Renderer::Impl::Frame Renderer::Impl::begin_frame(const RenderOptions& options, int width,
                                                  int height) const {
    Frame f(options);
    f.width = width;
    f.height = height;
    f.pixels = std::size_t(width) * std::size_t(height);
    f.chunk = std::min(f.pixels, options.chunk_pixels);
    f.inline_shadows = !options.on_trace;
    Params& P = f.params;
    set_camera(P, camera, width, height);
    P.strata = int(std::floor(std::sqrt(double(options.spp))));
    while ((P.strata + 1) * (P.strata + 1) <= options.spp) ++P.strata;
    while (P.strata * P.strata > options.spp) --P.strata;
    set_background(P, background);
    P.seed_key = pcg(std::uint32_t(options.seed) ^ pcg(std::uint32_t(options.seed >> 32)));
    P.nlights = int(nlights);
    P.max_depth = options.max_depth;
    P.aov = options.aov;
    P.shadows_inline = f.inline_shadows;
    return f;
}

void Renderer::Impl::allocate(Frame& f, RenderImage& img) {
    Buffers& B = buf;
    const auto& ctx = runtime->context();
    const std::size_t chunk16 = round16(f.chunk), npix = f.pixels;
    const bool aov = f.options.aov;
    try {
        B.rays.reserve(ctx, chunk16);
        B.mrays.reserve(ctx, chunk16);
        B.hits.reserve(ctx, chunk16);
        for (auto& p : B.paths) p.reserve(ctx, chunk16);
        B.counts.reserve(ctx, chunk16 / kLanes);
        B.carried.reserve(ctx, chunk16 / kLanes);
        // The shadow batches' buffers, needed only where the shadow rays go as batches.
        const std::size_t slots = f.inline_shadows ? 0 : chunk16 * nlights;
        B.slot_masks.reserve(ctx, slots / kLanes);
        B.srays.reserve(ctx, slots);
        B.socc.reserve(ctx, slots);
        B.scontrib.reserve(ctx, 3 * slots);
        B.params.reserve(ctx, 1);
        B.aov_z.reserve(ctx, aov ? npix : 1);
        B.aov_n.reserve(ctx, aov ? 3 * npix : 1);
        B.aov_b.reserve(ctx, aov ? npix : 1);
        // The kernels index the full image by pixel: radiance and AOVs cover all of it. The
        // radiance is the image's own memory and needs no clearing: depth 0 of sample 0 stores
        // every pixel's first value. Its buffer lives for this render only: no buffer outlives
        // the image's memory.
        img.width = f.width;
        img.height = f.height;
        img.rgb.resize(3 * npix);
        f.radiance = cl::Buffer(ctx, CL_MEM_READ_WRITE | CL_MEM_USE_HOST_PTR,
                                img.rgb.size() * sizeof(float), img.rgb.data());
    } catch (const cl::Error& e) {
        throw_cl_error(e, "allocating the render buffers");
    }
}

// The camera rays of pixels [first, first + count) for `sample` (render_camera).
void Renderer::Impl::generate_camera_rays(Frame& f, int sample, std::size_t first,
                                          std::size_t count) {
    const auto t0 = Clock::now();
    f.params.sample = sample;
    f.params.depth = 0;
    buf.params[0] = f.params;
    bind_camera(first, count);
    run(camera_kernel, round16(count) / kLanes);
    f.stats.camera += since(t0);
    f.stats.camera_rays += count;
    f.stats.carried[0] += double(count);
}

// The closest hits of the wavefront's n rays: the camera rays at depth 0, then the mirror rays.
void Renderer::Impl::trace_closest(Frame& f, std::size_t n, int depth) {
    const std::span<const Ray> rays(buf.rays.data(), n);
    if (f.options.on_trace) f.options.on_trace(rays, TraceCall::closest);
    const auto t0 = Clock::now();
    f.stats.intersect_kernel +=
        intersector.intersect(rays, std::span<Hit>(buf.hits.data(), n), Query::closest)
            .kernel_seconds;
    (depth == 0 ? f.stats.camera_intersect : f.stats.mirror_intersect) += since(t0);
}

// render_shade over the n paths whose state is `paths`: surface points, the background for
// misses, each light's shadow ray (traced there unless they go as batches) and light, the
// mirror's throughput and reflected ray, and each work-item's counts.
void Renderer::Impl::shade(Frame& f, std::size_t n, std::size_t first, int depth,
                           const cl::Buffer& paths) {
    const auto t0 = Clock::now();
    f.params.depth = depth;
    buf.params[0] = f.params;
    bind_shade(f, n, first, paths);
    run(shade_kernel, round16(n) / kLanes);
    f.stats.shade += since(t0);
}

// The live paths and shadow rays of each work-item, summed on the host into the compaction's
// offsets; returns the paths that go on.
std::size_t Renderer::Impl::count_live(Frame& f, std::size_t n) {
    const auto t0 = Clock::now();
    const std::size_t n16 = round16(n), items = n16 / kLanes;
    std::uint32_t total = 0;
    std::size_t traced = 0;
    for (std::size_t w = 0; w < items; ++w) {
        ItemCounts& ic = buf.counts[w];
        ic.offset = total;
        total += ic.live;
        traced += ic.shadows;
    }
    f.stats.shadow_rays += traced;
    f.stats.shadow_slots += n16 * nlights;
    f.stats.scan += since(t0);
    return total;
}

// With RenderOptions::on_trace: the shadow rays of the n paths, one slot a path and light, as a
// batch of occlusion queries.
void Renderer::Impl::trace_shadow_rays(Frame& f, std::size_t n) {
    const std::size_t slots = round16(n) * nlights;
    const std::span<const Ray> shadow(buf.srays.data(), slots);
    if (f.options.on_trace) f.options.on_trace(shadow, TraceCall::occluded);
    const auto t0 = Clock::now();
    f.stats.intersect_kernel +=
        intersector.occluded(shadow, std::span<std::uint8_t>(buf.socc.data(), slots))
            .kernel_seconds;
    f.stats.shadow_intersect += since(t0);
}

// render_finish: the batched shadow rays' light added, and with `compact` the live paths with
// their mirror rays moved to the front of out_paths and the rays (stable: in order).
void Renderer::Impl::finish(Frame& f, std::size_t n, std::size_t first, bool compact,
                            const cl::Buffer& paths, const cl::Buffer& out_paths) {
    const auto t0 = Clock::now();
    bind_finish(f, n, first, compact, paths, out_paths);
    run(finish_kernel, round16(n) / kLanes);
    f.stats.finish += since(t0);
}

// The energy the n paths carry on: render_finish's sums, one a work-item, added in order.
double Renderer::Impl::carried_energy(std::size_t n) const {
    const bool fp64 = runtime->info().fp64;  // render_finish's partial sums are doubles
    double carried = 0;
    for (std::size_t w = 0; w < round16(n) / kLanes; ++w) {
        float f;
        std::memcpy(&f, &buf.carried.host[w], sizeof f);
        carried += fp64 ? buf.carried.host[w] : double(f);
    }
    return carried;
}

void Renderer::Impl::trace_paths(Frame& f, int sample, std::size_t first, std::size_t count) {
    const int max_depth = f.options.max_depth;
    const bool batched_shadows = nlights > 0 && !f.inline_shadows;
    generate_camera_rays(f, sample, first, count);
    std::size_t n = count;  // the wavefront's paths
    int cur = 0;            // buf.paths[cur]: their state (from depth 1 on)
    for (int depth = 0; depth <= max_depth && n > 0; ++depth) {
        trace_closest(f, n, depth);
        shade(f, n, first, depth, buf.paths[cur].buffer);
        const std::size_t live = count_live(f, n);
        if (batched_shadows) trace_shadow_rays(f, n);
        const bool go_on = depth < max_depth && live > 0;
        if (batched_shadows || go_on)
            finish(f, n, first, go_on, buf.paths[cur].buffer, buf.paths[cur ^ 1].buffer);
        f.steps += 1;
        if (!go_on) break;
        // buf.rays holds the mirror rays, buf.paths[cur] their paths: go on.
        f.stats.mirror_rays += live;
        f.stats.carried[std::size_t(depth) + 1] += carried_energy(n);
        n = live;
        cur ^= 1;
        report_progress(f);
    }
}

void Renderer::Impl::resolve(Frame& f, RenderImage& img) {
    const auto t0 = Clock::now();
    auto& q = runtime->queue(0);
    // The sums are the image's memory (mapped, for a device whose buffers are not host memory),
    // scaled in place only with several samples (x * 1 is x).
    try {
        void* mapped = q.enqueueMapBuffer(f.radiance, CL_TRUE, CL_MAP_READ | CL_MAP_WRITE, 0,
                                          img.rgb.size() * sizeof(float));
        if (f.options.spp > 1) {
            const float inv = 1.0f / float(f.options.spp);
            for (float& v : img.rgb) v *= inv;
        }
        q.enqueueUnmapMemObject(f.radiance, mapped);
        q.finish();
    } catch (const cl::Error& e) {
        throw_cl_error(e, "reading the rendered image");
    }
    if (f.options.aov) {
        const std::size_t npix = f.pixels;
        img.depth.assign(buf.aov_z.data(), buf.aov_z.data() + npix);
        img.normal.assign(buf.aov_n.data(), buf.aov_n.data() + 3 * npix);
        img.bounces.assign(buf.aov_b.data(), buf.aov_b.data() + npix);
    }
    f.stats.resolve = since(t0);
}

Renderer::Renderer(std::shared_ptr<Runtime> runtime, const RenderScene& scene)
    : impl_(std::make_unique<Impl>(std::move(runtime), scene)) {}

Renderer::~Renderer() = default;

double Renderer::bvh_build_seconds() const { return impl_->intersector.build_seconds(); }

RenderImage Renderer::render(const RenderOptions& options, RenderStats* stats_out) {
    RenderImage img;
    render(options, img, stats_out);
    return img;
}

// The wavefront renderer: every sample pass runs each chunk of pixels' paths through the stages
// (Impl::trace_paths), then the sums are resolved into the image.
void Renderer::render(const RenderOptions& options, RenderImage& img, RenderStats* stats_out) {
    Impl& I = *impl_;
    const int W = options.width > 0 ? options.width : I.camera.width;
    const int H = options.height > 0 ? options.height : I.camera.height;
    check_options(options, W, H);

    const auto t_start = Clock::now();
    Impl::Frame f = I.begin_frame(options, W, H);
    I.allocate(f, img);
    f.stats.setup = since(t_start);

    const std::size_t chunks = (f.pixels + f.chunk - 1) / f.chunk;
    f.total_steps = double(options.spp) * double(chunks) * double(options.max_depth + 1);
    f.stats.carried.resize(std::size_t(options.max_depth) + 1, 0.0);
    try {
        for (int s = 0; s < options.spp; ++s) {
            for (std::size_t c = 0; c < chunks; ++c) {
                const std::size_t first = c * f.chunk;
                I.trace_paths(f, s, first, std::min(f.chunk, f.pixels - first));
                f.steps = double(s * chunks + c + 1) * double(options.max_depth + 1);
                I.report_progress(f);
            }
        }
    } catch (const cl::Error& e) {
        throw_cl_error(e, "rendering");
    }
    I.resolve(f, img);
    f.stats.seconds = since(t_start);
    if (stats_out) *stats_out = f.stats;
}

}  // namespace bounce
