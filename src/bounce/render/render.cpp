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
#include "bounce/geometry/intersect.hpp"

namespace bounce {

namespace {

// kernels/render.cl's structs, field for field.
struct Path {
    float thr[3];
    std::int32_t pixel;
};
static_assert(sizeof(Path) == 16);

// render_shade's counts of a work-item (16 paths): paths that go on, non-empty shadow rays, the
// lane mask of the first (bit 31: the pixels are stored, kernels/render.cl), and the offset of its
// paths in the compaction (set by the host).
struct ItemCounts {
    std::uint32_t live, shadows, mask, offset;
};
static_assert(sizeof(ItemCounts) == 16);

struct GpuMaterial {
    float albedo[3];
    std::int32_t checker;
    float checker_albedo[3];
    float checker_size;
    float highlight_strength;
    float highlight_exponent;
    std::int32_t fresnel;
    std::int32_t is_mirror;
    float mirror[3];
    float pad;
};
static_assert(sizeof(GpuMaterial) == 64 && offsetof(GpuMaterial, mirror) == 48);

struct GpuLight {
    std::int32_t type;
    float v[3];
    float intensity[3];
    float pad;
};
static_assert(sizeof(GpuLight) == 32);

struct Params {
    float cam_org[3];
    std::int32_t width;
    float cam_corner[3];
    std::int32_t height;
    float cam_du[3];
    std::int32_t sample;
    float cam_dv[3];
    std::int32_t strata;
    float cam_fwd[3];
    std::int32_t bg_type;
    float bg_color[3];
    std::int32_t env_width;
    float bg_zenith[3];
    std::int32_t env_height;
    float bg_horizon[3];
    float env_scale;
    float bg_ground[3];
    std::uint32_t seed_key;
    std::int32_t nlights;
    std::int32_t depth;
    std::int32_t max_depth;
    std::int32_t aov;
    std::int32_t shadows_inline;
};
static_assert(sizeof(Params) == 164 && offsetof(Params, seed_key) == 140 &&
              offsetof(Params, shadows_inline) == 160);

constexpr std::size_t kLanes = 16;  // paths a work-item of render.cl's kernels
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
    cl::Kernel camera_k, shade, finish;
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
            camera_k = cl::Kernel(program, "render_camera");
            shade = cl::Kernel(program, "render_shade");
            finish = cl::Kernel(program, "render_finish");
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

    // n work-items as whole work-groups of kLocal, one enqueue: the kernels return at once past
    // their paths (their bounds test). OpenCL 1.2 has no non-uniform work-groups; launching the
    // rest as work-groups of kLocal / 2, ..., 1 took up to six enqueues a kernel, each with
    // PoCL's fixed cost, at every depth.
    void launch(cl::Kernel& k, std::size_t n) {
        const std::size_t global = (n + kLocal - 1) / kLocal * kLocal;
        if (global)
            runtime->queue(0).enqueueNDRangeKernel(k, cl::NullRange, cl::NDRange(global),
                                                   cl::NDRange(kLocal));
    }
};

Renderer::Renderer(std::shared_ptr<Runtime> runtime, const RenderScene& scene)
    : impl_(std::make_unique<Impl>(std::move(runtime), scene)) {}

Renderer::~Renderer() = default;

double Renderer::bvh_build_seconds() const { return impl_->intersector.build_seconds(); }

RenderImage Renderer::render(const RenderOptions& options, RenderStats* stats_out) {
    RenderImage img;
    render(options, img, stats_out);
    return img;
}

void Renderer::render(const RenderOptions& options, RenderImage& img, RenderStats* stats_out) {
    Impl& I = *impl_;
    const RenderCamera& cam = I.camera;
    const int W = options.width > 0 ? options.width : cam.width;
    const int H = options.height > 0 ? options.height : cam.height;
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

    const auto t_start = Clock::now();
    RenderStats st;
    const std::size_t npix = std::size_t(W) * std::size_t(H);
    const std::size_t nl = I.nlights;
    const std::size_t chunk = std::min(npix, options.chunk_pixels);
    const auto& ctx = I.runtime->context();
    auto& q = I.runtime->queue(0);
    const bool fp64 = I.runtime->info().fp64;  // render_finish's partial sums are doubles

    // The camera frame in double, rounded once to float: pixel (x, y)'s image point is
    // corner + x du + y dv (docs/SCENES.md).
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

    Params P{};
    copy3(P.cam_org, cam.position);
    for (int i = 0; i < 3; ++i) {
        P.cam_corner[i] = float(f[i] - tw * r[i] + th * u[i]);
        P.cam_du[i] = float(2 * tw * r[i] / W);
        P.cam_dv[i] = float(-2 * th * u[i] / H);
        P.cam_fwd[i] = float(f[i]);
    }
    P.width = W;
    P.height = H;
    P.strata = int(std::floor(std::sqrt(double(options.spp))));
    while ((P.strata + 1) * (P.strata + 1) <= options.spp) ++P.strata;
    while (P.strata * P.strata > options.spp) --P.strata;
    const RenderBackground& bg = I.background;
    P.bg_type = bg.type == BackgroundType::constant ? 0 : bg.type == BackgroundType::sky ? 1 : 2;
    copy3(P.bg_color, bg.color);
    copy3(P.bg_zenith, bg.zenith);
    copy3(P.bg_horizon, bg.horizon);
    copy3(P.bg_ground, bg.ground);
    P.env_width = bg.env_width;
    P.env_height = bg.env_height;
    P.env_scale = bg.scale;
    P.seed_key = pcg(std::uint32_t(options.seed) ^ pcg(std::uint32_t(options.seed >> 32)));
    P.nlights = int(nl);
    P.max_depth = options.max_depth;
    P.aov = options.aov;
    // The shadow rays are traced in render_shade, unless a hook wants to see them as batches.
    const bool inline_shadows = !options.on_trace;
    P.shadows_inline = inline_shadows;

    Buffers& B = I.buf;
    cl::Buffer radiance;  // over img.rgb, set below
    const std::size_t chunk16 = round16(chunk);
    try {
        B.rays.reserve(ctx, chunk16);
        B.mrays.reserve(ctx, chunk16);
        B.hits.reserve(ctx, chunk16);
        for (auto& p : B.paths) p.reserve(ctx, chunk16);
        B.counts.reserve(ctx, chunk16 / kLanes);
        B.carried.reserve(ctx, chunk16 / kLanes);
        // The shadow batches' buffers, needed only where the shadow rays go as batches.
        const std::size_t slots = inline_shadows ? 0 : chunk16 * nl;
        B.slot_masks.reserve(ctx, slots / kLanes);
        B.srays.reserve(ctx, slots);
        B.socc.reserve(ctx, slots);
        B.scontrib.reserve(ctx, 3 * slots);
        B.params.reserve(ctx, 1);
        B.aov_z.reserve(ctx, options.aov ? npix : 1);
        B.aov_n.reserve(ctx, options.aov ? 3 * npix : 1);
        B.aov_b.reserve(ctx, options.aov ? npix : 1);
        // The kernels index the full image by pixel: radiance and AOVs cover all of it. The
        // radiance is the image's own memory and needs no clearing: depth 0 of sample 0 stores
        // every pixel's first value. Its buffer lives for this render only: no buffer outlives
        // the image's memory.
        img.width = W;
        img.height = H;
        img.rgb.resize(3 * npix);
        radiance = cl::Buffer(ctx, CL_MEM_READ_WRITE | CL_MEM_USE_HOST_PTR,
                              img.rgb.size() * sizeof(float), img.rgb.data());
    } catch (const cl::Error& e) {
        throw_cl_error(e, "allocating the render buffers");
    }
    st.setup = since(t_start);

    // render_shade's arguments that stay for the whole render (the rest: set per wavefront).
    try {
        cl::Kernel& k = I.shade;
        k.setArg(0, B.params.buffer);
        k.setArg(3, B.rays.buffer);
        k.setArg(4, B.hits.buffer);
        int a = 6;
        for (const cl::Buffer* b : {&I.materials, &I.prim_material, &I.lights, &I.env})
            k.setArg(a++, *b);
        I.intersector.set_surface_args(k, 10);
        a = 13;
        for (const cl::Buffer* b :
             {&radiance, &B.srays.buffer, &B.scontrib.buffer, &B.mrays.buffer,
              &B.counts.buffer, &B.aov_z.buffer, &B.aov_n.buffer, &B.aov_b.buffer})
            k.setArg(a++, *b);
        cl::Kernel& f = I.finish;
        f.setArg(0, B.params.buffer);
        a = 4;
        for (const cl::Buffer* b : {&B.socc.buffer, &B.scontrib.buffer, &B.counts.buffer})
            f.setArg(a++, *b);
        f.setArg(8, B.mrays.buffer);
        f.setArg(9, radiance);
        f.setArg(11, B.rays.buffer);
        f.setArg(12, B.slot_masks.buffer);
        f.setArg(13, B.carried.buffer);
        k.setArg(21, B.slot_masks.buffer);
        I.intersector.set_trace_args(k, 22);
        I.camera_k.setArg(0, B.params.buffer);
        I.camera_k.setArg(1, B.rays.buffer);
    } catch (const cl::Error& e) {
        throw_cl_error(e, "setting the render kernels' arguments");
    }

    const std::size_t chunks = (npix + chunk - 1) / chunk;
    const double total_steps = double(options.spp) * double(chunks) * double(options.max_depth + 1);
    double steps = 0;
    st.carried.resize(std::size_t(options.max_depth) + 1, 0.0);
    try {
        for (int s = 0; s < options.spp; ++s) {
            for (std::size_t c = 0; c < chunks; ++c) {
                const std::size_t first = c * chunk;
                const std::size_t count = std::min(chunk, npix - first);
                P.sample = s;
                P.depth = 0;
                auto t0 = Clock::now();
                B.params[0] = P;
                I.camera_k.setArg(2, cl_uint(first));
                I.camera_k.setArg(3, cl_uint(count));
                I.launch(I.camera_k, round16(count) / kLanes);
                q.finish();
                st.camera += since(t0);
                st.camera_rays += count;
                std::size_t n = count;
                int cur = 0;  // paths[cur]: the paths of the wavefront (from depth 1 on)
                st.carried[0] += double(count);
                for (int depth = 0; depth <= options.max_depth && n > 0; ++depth) {
                    const std::size_t n16 = round16(n), items = n16 / kLanes;
                    const std::span<const Ray> rs(B.rays.data(), n);
                    if (options.on_trace) options.on_trace(rs, TraceCall::closest);
                    t0 = Clock::now();
                    st.intersect_kernel +=
                        I.intersector
                            .intersect(rs, std::span<Hit>(B.hits.data(), n), Query::closest)
                            .kernel_seconds;
                    (depth == 0 ? st.camera_intersect : st.mirror_intersect) += since(t0);

                    t0 = Clock::now();
                    P.depth = depth;
                    B.params[0] = P;
                    I.shade.setArg(1, cl_uint(n));
                    I.shade.setArg(2, cl_uint(first));
                    I.shade.setArg(5, B.paths[cur].buffer);
                    I.launch(I.shade, items);
                    q.finish();
                    st.shade += since(t0);

                    // The live paths and shadow rays of each work-item; the compaction's offsets.
                    t0 = Clock::now();
                    std::uint32_t total = 0;
                    std::size_t traced = 0;
                    for (std::size_t w = 0; w < items; ++w) {
                        ItemCounts& ic = B.counts[w];
                        ic.offset = total;
                        total += ic.live;
                        traced += ic.shadows;
                    }
                    st.shadow_rays += traced;
                    st.shadow_slots += n16 * nl;
                    st.scan += since(t0);

                    if (nl > 0 && !inline_shadows) {
                        const std::span<const Ray> shadow(B.srays.data(), n16 * nl);
                        if (options.on_trace) options.on_trace(shadow, TraceCall::occluded);
                        t0 = Clock::now();
                        st.intersect_kernel +=
                            I.intersector
                                .occluded(shadow, std::span<std::uint8_t>(B.socc.data(), n16 * nl))
                                .kernel_seconds;
                        st.shadow_intersect += since(t0);
                    }
                    // The lights' contributions, and the live paths with their mirror rays moved
                    // to the front of paths[nxt] and rays (stable: in order).
                    const bool go_on = depth < options.max_depth && total > 0;
                    const int nxt = cur ^ 1;
                    if ((nl > 0 && !inline_shadows) || go_on) {
                        t0 = Clock::now();
                        I.finish.setArg(1, cl_uint(n));
                        I.finish.setArg(2, cl_uint(first));
                        I.finish.setArg(3, cl_int(go_on));
                        I.finish.setArg(7, B.paths[cur].buffer);
                        I.finish.setArg(10, B.paths[nxt].buffer);
                        I.launch(I.finish, items);
                        q.finish();
                        st.finish += since(t0);
                    }
                    steps += 1;
                    if (!go_on) break;
                    n = total;
                    cur = nxt;
                    st.mirror_rays += n;
                    // The energy carried on: render_finish's sums, one a work-item, in order.
                    double carried = 0;
                    for (std::size_t w = 0; w < items; ++w) {
                        float f;
                        std::memcpy(&f, &B.carried[w], sizeof f);
                        carried += fp64 ? B.carried[w] : double(f);
                    }
                    st.carried[std::size_t(depth) + 1] += carried;
                    // rays holds the mirror rays, paths[cur] their paths: go on.
                    if (options.progress)
                        options.progress(std::min(1.0, steps / total_steps), st.rays());
                }
                steps = double(s * chunks + c + 1) * double(options.max_depth + 1);
                if (options.progress)
                    options.progress(std::min(1.0, steps / total_steps), st.rays());
            }
        }
    } catch (const cl::Error& e) {
        throw_cl_error(e, "rendering");
    }

    const auto t_resolve = Clock::now();
    // The sums are the image's memory (mapped, for a device whose buffers are not host memory),
    // scaled in place only with several samples (x * 1 is x).
    try {
        void* mapped = q.enqueueMapBuffer(radiance, CL_TRUE, CL_MAP_READ | CL_MAP_WRITE, 0,
                                          img.rgb.size() * sizeof(float));
        if (options.spp > 1) {
            const float inv = 1.0f / float(options.spp);
            for (float& v : img.rgb) v *= inv;
        }
        q.enqueueUnmapMemObject(radiance, mapped);
        q.finish();
    } catch (const cl::Error& e) {
        throw_cl_error(e, "reading the rendered image");
    }
    if (options.aov) {
        img.depth.assign(B.aov_z.data(), B.aov_z.data() + npix);
        img.normal.assign(B.aov_n.data(), B.aov_n.data() + 3 * npix);
        img.bounces.assign(B.aov_b.data(), B.aov_b.data() + npix);
    }
    st.resolve = since(t_resolve);
    st.seconds = since(t_start);
    if (stats_out) *stats_out = st;
}

}  // namespace bounce
