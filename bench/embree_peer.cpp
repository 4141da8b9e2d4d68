// The Embree 3 peer (embree_peer.hpp). Compiled only when CMake found Embree 3, with -O3
// -march=native like the other peers (bench/CMakeLists.txt).
#include "embree_peer.hpp"

#include <embree3/rtcore.h>
#include <omp.h>
#include <pmmintrin.h>
#include <xmmintrin.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

#include "bounce/core/error.hpp"

namespace bounce::bench {

namespace {

const char* rtc_error_name(RTCError e) {
    switch (e) {
        case RTC_ERROR_NONE:
            return "RTC_ERROR_NONE";
        case RTC_ERROR_UNKNOWN:
            return "RTC_ERROR_UNKNOWN";
        case RTC_ERROR_INVALID_ARGUMENT:
            return "RTC_ERROR_INVALID_ARGUMENT";
        case RTC_ERROR_INVALID_OPERATION:
            return "RTC_ERROR_INVALID_OPERATION";
        case RTC_ERROR_OUT_OF_MEMORY:
            return "RTC_ERROR_OUT_OF_MEMORY";
        case RTC_ERROR_UNSUPPORTED_CPU:
            return "RTC_ERROR_UNSUPPORTED_CPU";
        case RTC_ERROR_CANCELLED:
            return "RTC_ERROR_CANCELLED";
    }
    return "unknown RTCError";
}

void check(RTCDevice device, const char* call) {
    if (const RTCError e = rtcGetDeviceError(device); e != RTC_ERROR_NONE)
        throw Error(Exit::device_fault,
                    std::string("Embree peer: ") + call + " failed: " + rtc_error_name(e));
}

// An infinite plane as Embree user geometry. Its bounds must be finite for Embree's builder; the
// box reaches 1e15 from the plane's point, far beyond any bench scene, and keeps the surface
// areas of the SAH (1e30) finite in float.
struct PlaneGeom {
    const Plane* planes = nullptr;
    unsigned geom_id = 0;
};
constexpr float kPlaneReach = 1e15f;

void plane_bounds(const RTCBoundsFunctionArguments* args) {
    const auto* g = static_cast<const PlaneGeom*>(args->geometryUserPtr);
    const Plane& p = g->planes[args->primID];
    RTCBounds* b = args->bounds_o;
    b->lower_x = p.point[0] - kPlaneReach, b->upper_x = p.point[0] + kPlaneReach;
    b->lower_y = p.point[1] - kPlaneReach, b->upper_y = p.point[1] + kPlaneReach;
    b->lower_z = p.point[2] - kPlaneReach, b->upper_z = p.point[2] + kPlaneReach;
}

// The plane's t along lane i of a ray packet, or NaN where it is outside the ray's interval.
float plane_t(const Plane& p, RTCRayN* ray, unsigned N, unsigned i) {
    const float ox = RTCRayN_org_x(ray, N, i), oy = RTCRayN_org_y(ray, N, i),
                oz = RTCRayN_org_z(ray, N, i);
    const float dx = RTCRayN_dir_x(ray, N, i), dy = RTCRayN_dir_y(ray, N, i),
                dz = RTCRayN_dir_z(ray, N, i);
    const float dn = dx * p.normal[0] + dy * p.normal[1] + dz * p.normal[2];
    const float pn = (p.point[0] - ox) * p.normal[0] + (p.point[1] - oy) * p.normal[1] +
                     (p.point[2] - oz) * p.normal[2];
    const float t = pn / dn;
    return t >= RTCRayN_tnear(ray, N, i) && t < RTCRayN_tfar(ray, N, i)
               ? t
               : std::numeric_limits<float>::quiet_NaN();
}

void plane_intersect(const RTCIntersectFunctionNArguments* args) {
    const auto* g = static_cast<const PlaneGeom*>(args->geometryUserPtr);
    const Plane& p = g->planes[args->primID];
    RTCRayHitN* rh = args->rayhit;
    RTCRayN* ray = RTCRayHitN_RayN(rh, args->N);
    RTCHitN* hit = RTCRayHitN_HitN(rh, args->N);
    const unsigned N = args->N;
    for (unsigned i = 0; i < N; ++i) {
        if (args->valid[i] != -1) continue;
        const float t = plane_t(p, ray, N, i);
        if (std::isnan(t)) continue;
        RTCRayN_tfar(ray, N, i) = t;
        RTCHitN_Ng_x(hit, N, i) = p.normal[0];
        RTCHitN_Ng_y(hit, N, i) = p.normal[1];
        RTCHitN_Ng_z(hit, N, i) = p.normal[2];
        RTCHitN_u(hit, N, i) = 0;
        RTCHitN_v(hit, N, i) = 0;
        RTCHitN_primID(hit, N, i) = args->primID;
        RTCHitN_geomID(hit, N, i) = args->geomID;
        RTCHitN_instID(hit, N, i, 0) = args->context->instID[0];
    }
}

// rtcOccluded's: an occluded lane gets tfar = -inf.
void plane_occluded(const RTCOccludedFunctionNArguments* args) {
    const auto* g = static_cast<const PlaneGeom*>(args->geometryUserPtr);
    const Plane& p = g->planes[args->primID];
    const unsigned N = args->N;
    for (unsigned i = 0; i < N; ++i)
        if (args->valid[i] == -1 && !std::isnan(plane_t(p, args->ray, N, i)))
            RTCRayN_tfar(args->ray, N, i) = -std::numeric_limits<float>::infinity();
}

}  // namespace

struct EmbreePeer::Impl {
    RTCDevice device = nullptr;
    RTCScene scene = nullptr;
    double build_s = 0;
    PlaneGeom plane_geom;
    // Per Embree geometry id: the bounce prim of its primitive 0 (meshes: ids are consecutive),
    // or, for the spheres and the planes, a table from Embree's primID to bounce's prim.
    std::vector<std::int32_t> first_prim;
    std::vector<const std::vector<std::int32_t>*> prim_table;
    std::vector<std::int32_t> sphere_prims, plane_prims;

    std::int32_t prim(unsigned geom, unsigned id) const {
        const auto* table = prim_table[geom];
        return table ? (*table)[id] : first_prim[geom] + std::int32_t(id);
    }

    ~Impl() {
        if (scene) rtcReleaseScene(scene);
        if (device) rtcReleaseDevice(device);
    }
};

EmbreePeer::EmbreePeer(const Scene& s, const std::string& config)
    : impl_(std::make_unique<Impl>()) {
    Impl& m = *impl_;
    m.device = rtcNewDevice(config.empty() ? nullptr : config.c_str());
    if (!m.device)
        throw Error(Exit::device_fault, std::string("Embree peer: rtcNewDevice failed: ") +
                                            rtc_error_name(rtcGetDeviceError(nullptr)));
    m.scene = rtcNewScene(m.device);
    rtcSetSceneFlags(m.scene, RTC_SCENE_FLAG_ROBUST);
    rtcSetSceneBuildQuality(m.scene, RTC_BUILD_QUALITY_HIGH);
    check(m.device, "rtcNewScene");

    auto attach = [&](RTCGeometry g, std::int32_t first, const std::vector<std::int32_t>* table) {
        rtcSetGeometryBuildQuality(g, RTC_BUILD_QUALITY_HIGH);
        rtcCommitGeometry(g);
        const unsigned id = rtcAttachGeometry(m.scene, g);
        rtcReleaseGeometry(g);
        check(m.device, "rtcAttachGeometry");
        if (m.first_prim.size() <= id) m.first_prim.resize(id + 1), m.prim_table.resize(id + 1);
        m.first_prim[id] = first;
        m.prim_table[id] = table;
        return id;
    };

    if (!s.spheres.empty()) {
        RTCGeometry g = rtcNewGeometry(m.device, RTC_GEOMETRY_TYPE_SPHERE_POINT);
        auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(
            g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT4, 4 * sizeof(float), s.spheres.size()));
        check(m.device, "rtcSetNewGeometryBuffer (spheres)");
        for (std::size_t i = 0; i < s.spheres.size(); ++i) {
            const Sphere& sp = s.spheres[i];
            v[4 * i + 0] = sp.center[0], v[4 * i + 1] = sp.center[1];
            v[4 * i + 2] = sp.center[2], v[4 * i + 3] = sp.radius;
            m.sphere_prims.push_back(sp.prim);
        }
        attach(g, 0, &m.sphere_prims);
    }
    for (const TriangleMesh& mesh : s.meshes) {
        if (mesh.triangle_count() == 0) continue;
        RTCGeometry g = rtcNewGeometry(m.device, RTC_GEOMETRY_TYPE_TRIANGLE);
        const std::size_t nv = mesh.positions.size() / 3;
        // Embree's own buffers: it pads them for its 16-byte vector loads.
        void* v = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                          3 * sizeof(float), nv);
        void* ix = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                           3 * sizeof(std::uint32_t), mesh.triangle_count());
        check(m.device, "rtcSetNewGeometryBuffer (mesh)");
        std::memcpy(v, mesh.positions.data(), nv * 3 * sizeof(float));
        std::memcpy(ix, mesh.indices.data(), mesh.indices.size() * sizeof(std::uint32_t));
        attach(g, mesh.first_prim, nullptr);
    }
    if (!s.planes.empty()) {
        RTCGeometry g = rtcNewGeometry(m.device, RTC_GEOMETRY_TYPE_USER);
        rtcSetGeometryUserPrimitiveCount(g, unsigned(s.planes.size()));
        m.plane_geom.planes = s.planes.data();
        rtcSetGeometryUserData(g, &m.plane_geom);
        rtcSetGeometryBoundsFunction(g, plane_bounds, nullptr);
        rtcSetGeometryIntersectFunction(g, plane_intersect);
        rtcSetGeometryOccludedFunction(g, plane_occluded);
        for (const Plane& p : s.planes) m.plane_prims.push_back(p.prim);
        check(m.device, "rtcNewGeometry (planes)");
        m.plane_geom.geom_id = attach(g, 0, &m.plane_prims);
    }
    const auto t0 = std::chrono::steady_clock::now();
    rtcCommitScene(m.scene);
    m.build_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    check(m.device, "rtcCommitScene");
}

EmbreePeer::~EmbreePeer() = default;

double EmbreePeer::build_seconds() const { return impl_->build_s; }

int EmbreePeer::threads() const { return omp_get_max_threads(); }

namespace {

// Embree's closest hit as bounce reports hits.
template <class Prim>
inline Hit to_hit(float tfar, unsigned geom, unsigned prim, float u, float v, const Prim& map) {
    if (geom == RTC_INVALID_GEOMETRY_ID)
        return {std::numeric_limits<float>::infinity(), -1, 0.0f, 0.0f};
    return {tfar, map(geom, prim), u, v};
}

// Embree asks its callers to trace with flush-to-zero and denormals-are-zero set (its manual,
// "Performance Recommendations"); the trace loops set both in every thread and restore them after,
// so that no other code of the process runs with them.
struct FlushDenormals {
    unsigned saved = _mm_getcsr();
    FlushDenormals() {
        _MM_SET_FLUSH_ZERO_MODE(_MM_FLUSH_ZERO_ON);
        _MM_SET_DENORMALS_ZERO_MODE(_MM_DENORMALS_ZERO_ON);
    }
    ~FlushDenormals() { _mm_setcsr(saved); }
    FlushDenormals(const FlushDenormals&) = delete;
    FlushDenormals& operator=(const FlushDenormals&) = delete;
};

void init_context(RTCIntersectContext& ctx, Coherence c) {
    rtcInitIntersectContext(&ctx);
    ctx.flags = c == Coherence::coherent ? RTC_INTERSECT_CONTEXT_FLAG_COHERENT
                                         : RTC_INTERSECT_CONTEXT_FLAG_INCOHERENT;
}

}  // namespace

namespace {

// Packet p of `rays` (16 consecutive rays, the last packet masked) as an RTCRay16.
void load16(RTCRay16& r, int* valid, const Ray* in, std::size_t base, std::size_t n) {
    for (int k = 0; k < 16; ++k) {
        const std::size_t i = base + k;
        valid[k] = i < n ? -1 : 0;
        const Ray& x = in[i < n ? i : n - 1];
        r.org_x[k] = x.org[0], r.org_y[k] = x.org[1], r.org_z[k] = x.org[2];
        r.dir_x[k] = x.dir[0], r.dir_y[k] = x.dir[1], r.dir_z[k] = x.dir[2];
        r.tnear[k] = x.tmin, r.tfar[k] = x.tmax;
        r.time[k] = 0, r.mask[k] = ~0u, r.id[k] = unsigned(k);
        r.flags[k] = 0;
    }
}

RTCRay rtc_ray(const Ray& x) {
    RTCRay r;
    r.org_x = x.org[0], r.org_y = x.org[1], r.org_z = x.org[2];
    r.dir_x = x.dir[0], r.dir_y = x.dir[1], r.dir_z = x.dir[2];
    r.tnear = x.tmin, r.tfar = x.tmax;
    r.time = 0, r.mask = ~0u, r.id = 0, r.flags = 0;
    return r;
}

// Runs trace(packet p, ctx, the packet's first ray) over the packets of n rays on all threads,
// with Embree's floating-point modes, and a context with the coherence hint.
template <class Trace>
void for_packets(std::size_t n, Coherence c, Trace trace) {
    const std::ptrdiff_t packets = std::ptrdiff_t((n + 15) / 16);
#pragma omp parallel
    {
        const FlushDenormals ftz;
        RTCIntersectContext ctx;
        init_context(ctx, c);
#pragma omp for schedule(dynamic, 16)
        for (std::ptrdiff_t p = 0; p < packets; ++p) trace(ctx, std::size_t(p) * 16);
    }
}

// The same one ray at a time.
template <class Trace>
void for_rays(std::size_t n, Coherence c, Trace trace) {
#pragma omp parallel
    {
        const FlushDenormals ftz;
        RTCIntersectContext ctx;
        init_context(ctx, c);
#pragma omp for schedule(dynamic, 256)
        for (std::ptrdiff_t i = 0; i < std::ptrdiff_t(n); ++i) trace(ctx, std::size_t(i));
    }
}

}  // namespace

void EmbreePeer::intersect16(std::span<const Ray> rays, std::span<Hit> hits, Coherence c) const {
    const Impl& m = *impl_;
    auto map = [&](unsigned g, unsigned p) { return m.prim(g, p); };
    const Ray* in = rays.data();
    Hit* out = hits.data();
    const std::size_t n = std::min(rays.size(), hits.size());
    for_packets(n, c, [&](RTCIntersectContext& ctx, std::size_t base) {
        alignas(64) RTCRayHit16 rh;
        alignas(64) int valid[16];
        load16(rh.ray, valid, in, base, n);
        for (int k = 0; k < 16; ++k) {
            rh.hit.geomID[k] = RTC_INVALID_GEOMETRY_ID;
            rh.hit.instID[0][k] = RTC_INVALID_GEOMETRY_ID;
        }
        rtcIntersect16(valid, m.scene, &ctx, &rh);
        for (int k = 0; k < 16; ++k) {
            const std::size_t i = base + k;
            if (i >= n) break;
            out[i] = to_hit(rh.ray.tfar[k], rh.hit.geomID[k], rh.hit.primID[k], rh.hit.u[k],
                            rh.hit.v[k], map);
        }
    });
}

void EmbreePeer::intersect1(std::span<const Ray> rays, std::span<Hit> hits, Coherence c) const {
    const Impl& m = *impl_;
    auto map = [&](unsigned g, unsigned p) { return m.prim(g, p); };
    const Ray* in = rays.data();
    Hit* out = hits.data();
    for_rays(std::min(rays.size(), hits.size()), c, [&](RTCIntersectContext& ctx, std::size_t i) {
        RTCRayHit rh;
        rh.ray = rtc_ray(in[i]);
        rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
        rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
        rtcIntersect1(m.scene, &ctx, &rh);
        out[i] = to_hit(rh.ray.tfar, rh.hit.geomID, rh.hit.primID, rh.hit.u, rh.hit.v, map);
    });
}

// rtcOccluded sets tfar to -inf for a ray that meets anything.
void EmbreePeer::occluded16(std::span<const Ray> rays, std::span<std::uint8_t> occluded,
                            Coherence c) const {
    const Impl& m = *impl_;
    const Ray* in = rays.data();
    std::uint8_t* out = occluded.data();
    const std::size_t n = std::min(rays.size(), occluded.size());
    for_packets(n, c, [&](RTCIntersectContext& ctx, std::size_t base) {
        alignas(64) RTCRay16 r;
        alignas(64) int valid[16];
        load16(r, valid, in, base, n);
        rtcOccluded16(valid, m.scene, &ctx, &r);
        for (int k = 0; k < 16 && base + k < n; ++k)
            out[base + k] = r.tfar[k] == -std::numeric_limits<float>::infinity();
    });
}

void EmbreePeer::occluded1(std::span<const Ray> rays, std::span<std::uint8_t> occluded,
                           Coherence c) const {
    const Impl& m = *impl_;
    const Ray* in = rays.data();
    std::uint8_t* out = occluded.data();
    for_rays(std::min(rays.size(), occluded.size()), c,
             [&](RTCIntersectContext& ctx, std::size_t i) {
                 RTCRay r = rtc_ray(in[i]);
                 rtcOccluded1(m.scene, &ctx, &r);
                 out[i] = r.tfar == -std::numeric_limits<float>::infinity();
             });
}

std::string EmbreePeer::version(const std::string& config) {
    std::string v = "Embree " + std::to_string(RTC_VERSION_MAJOR) + "." +
                    std::to_string(RTC_VERSION_MINOR) + "." + std::to_string(RTC_VERSION_PATCH);
    if (RTCDevice d = rtcNewDevice(config.empty() ? nullptr : config.c_str())) {
        const long long tasking = rtcGetDeviceProperty(d, RTC_DEVICE_PROPERTY_TASKING_SYSTEM);
        v += tasking == 1 ? ", TBB tasking" : tasking == 0 ? ", internal tasking" : ", PPL tasking";
        v += rtcGetDeviceProperty(d, RTC_DEVICE_PROPERTY_NATIVE_RAY16_SUPPORTED)
                 ? ", native 16-wide packets"
                 : ", 16-wide packets emulated";
        rtcReleaseDevice(d);
    }
    return v;
}

}  // namespace bounce::bench
