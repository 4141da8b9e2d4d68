#include "bounce/geometry/intersect.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <new>
#include <sstream>
#include <string>
#include <thread>
#include <type_traits>
#include <vector>

#include "bounce/core/error.hpp"
#include "bounce/core/launch.hpp"
#include "bounce/core/stream.hpp"
#include "bounce/geometry/ray_order.hpp"
#include "shared/intersect_layout.h"

namespace bounce {

namespace {

// The record layouts kernels/intersect.cl reads (kernels/shared/intersect_layout.h).
// Records hold 12 floats where spheres are in the BVH, 10 (no type word) in triangle-only scenes.
constexpr std::size_t kRecordFloats = BOUNCE_RECORD_FLOATS;
constexpr std::size_t kTriangleRecordFloats = BOUNCE_TRIANGLE_RECORD_FLOATS;
constexpr std::size_t kPlaneFloats = BOUNCE_PLANE_FLOATS;
constexpr std::uint32_t kPlaneBit = BOUNCE_PLANE_BIT;
constexpr int kTypeSphere = BOUNCE_TYPE_SPHERE, kTypeTriangle = BOUNCE_TYPE_TRIANGLE;
constexpr std::size_t kRaysPerItem = BOUNCE_LANES;
static_assert(sizeof(Ray) == BOUNCE_RAY_FLOATS * 4 && sizeof(Hit) == BOUNCE_HIT_FLOATS * 4);
static_assert(sizeof(SurfacePoint) == BOUNCE_SURFACE_FLOATS * 4);
// Words of a record and a plane that the filling below writes by index.
static_assert(BOUNCE_RECORD_PRIM == 9 && BOUNCE_RECORD_TYPE == 10 && BOUNCE_PLANE_PRIM == 12);
static_assert(kTriangleRecordFloats == BOUNCE_RECORD_PRIM + 1);
// A leaf block's vertex offsets 3 i are bytes (shared_vertex_leaves).
static_assert(3 * (BOUNCE_LEAF_MAX_VERTICES - 1) < 256);
// The smallest chunk a device out of memory halves down to (a multiple of kRaysPerItem).
constexpr std::size_t kMinChunkRays = 1024;

float int_bits(std::int32_t i) {
    float f;
    std::memcpy(&f, &i, 4);
    return f;
}

// Duff, Burgess, Christensen, Hery, Kensler, Liani, Villemin, "Building an Orthonormal Basis,
// Revisited", JCGT 6(1), 2017: the basis (b1, b2) of the plane with unit normal n, in double.
void duff_basis(const Float3& nf, double b1[3], double b2[3]) {
    const double nx = nf[0], ny = nf[1], nz = nf[2];
    const double s = std::copysign(1.0, nz);
    const double a = -1.0 / (s + nz);
    const double b = nx * ny * a;
    b1[0] = 1 + s * nx * nx * a, b1[1] = s * b, b1[2] = -s * nx;
    b2[0] = b, b2[1] = s + ny * ny * a, b2[2] = -ny;
}

// Triangle-only programs read their leaves as blocks of shared vertices (kernels/intersect.cl,
// "leaves"), built here from the 10-float records: per leaf, the number m of its distinct vertices
// (equal bits: a vertex's coordinates in the ray's frame depend on nothing else, so the tests see
// the same bits), one word per triangle holding its vertices' offsets 3 i into the vertex list
// (bytes 0, 1, 2), the m vertices (xyz), then the triangles' prim ids, in slot order; padded to
// 4 floats. The wide nodes' leaf references are rewritten to name their block, in units of 4
// floats, instead of the first slot. Returns the blocks; `node_floats` and `root` are rewritten.
std::vector<float> shared_vertex_leaves(const std::vector<float>& records,
                                        std::vector<float>& node_floats, std::uint32_t& root) {
    constexpr std::size_t rf = kTriangleRecordFloats;
    std::vector<std::uint32_t*> refs;  // every non-empty leaf reference
    std::uint32_t* words = reinterpret_cast<std::uint32_t*>(node_floats.data());
    for (std::size_t i = 0; i < node_floats.size(); i += 32)
        for (int c = 0; c < 4; ++c)
            if (bvh_is_leaf(words[i + 24 + c]) && bvh_leaf_count(words[i + 24 + c]))
                refs.push_back(&words[i + 24 + c]);
    if (bvh_is_leaf(root) && bvh_leaf_count(root)) refs.push_back(&root);
    // In slot order, so that the blocks keep the records' locality.
    std::sort(refs.begin(), refs.end(), [](const std::uint32_t* a, const std::uint32_t* b) {
        return bvh_leaf_first(*a) < bvh_leaf_first(*b);
    });
    std::vector<float> out;
    out.reserve(records.size());
    for (std::uint32_t* ref : refs) {
        const std::uint32_t first = bvh_leaf_first(*ref), n = bvh_leaf_count(*ref);
        std::vector<std::array<std::uint32_t, 3>> verts;  // distinct vertices, as bits
        std::vector<std::uint32_t> index_words(n);
        for (std::uint32_t k = 0; k < n; ++k) {
            const float* r = &records[(first + k) * rf];
            for (int c = 0; c < 3; ++c) {
                std::array<std::uint32_t, 3> v;
                std::memcpy(v.data(), r + 3 * c, sizeof(v));
                std::size_t j = std::find(verts.begin(), verts.end(), v) - verts.begin();
                if (j == verts.size()) verts.push_back(v);
                index_words[k] |= std::uint32_t(3 * j) << (8 * c);
            }
        }
        const std::size_t start = out.size();
        if (start / 4 > kLeafFirstMask)
            bad_input("intersect: the scene's triangle leaves take more than " +
                      std::to_string((std::size_t(kLeafFirstMask) + 1) * 16) + " bytes");
        out.push_back(int_bits(std::int32_t(verts.size())));
        for (std::uint32_t w : index_words) out.push_back(int_bits(std::int32_t(w)));
        for (const auto& v : verts)
            for (std::uint32_t b : v) out.push_back(int_bits(std::int32_t(b)));
        for (std::uint32_t k = 0; k < n; ++k) out.push_back(records[(first + k) * rf + 9]);
        out.resize((out.size() + 3) / 4 * 4, 0.0f);
        *ref = bvh_leaf_ref(std::uint32_t(start / 4), n);
    }
    return out;
}

// The kernels look a hit's primitive up by its id: every id must be the scene's, or -1.
void check_hits(std::span<const Hit> hits, const std::vector<std::uint32_t>& slots,
                const char* what) {
    for (std::size_t i = 0; i < hits.size(); ++i) {
        const std::int32_t p = hits[i].prim;
        if (p < -1 ||
            (p >= 0 && (std::size_t(p) >= slots.size() || slots[std::size_t(p)] == 0xffff'ffffu)))
            bad_input(std::string(what) + ": hit " + std::to_string(i) + " names primitive " +
                      std::to_string(p) + ", which the scene does not have");
    }
}

// Coherent order (IntersectOptions::order): batches of fewer rays are traced as given (a few
// packets gain nothing worth a sort), larger ones sorted in segments of at most kOrderSegment rays
// (the bound on the sort's memory, intersect.hpp).
constexpr std::size_t kOrderMinRays = 4096;
constexpr std::size_t kOrderSegment = std::size_t(1) << 20;
// Threads of the sort, gather and scatter: one a hardware thread, at most 4 (each parallel step
// starts its threads; a sort has about 5 steps). On the idle 2-core bench machine 2 threads took
// the order's time for 1M random rays from 40-70 ms to 21-24 ms (teapot and Sponza, 2026-12-22);
// under a load of 9-14 other processes they were no faster than 1.
constexpr unsigned kOrderMaxThreads = 4;

// A growable array of T on page boundaries, so that the streaming driver runs its chunks in place
// (src/bounce/core/stream.hpp); uninitialised.
template <class T>
class PageArray {
  public:
    std::span<T> span(std::size_t n) {
        if (n > capacity_) {
            p_.reset(static_cast<T*>(::operator new(n * sizeof(T), std::align_val_t(4096))));
            capacity_ = n;
        }
        return {p_.get(), n};
    }

  private:
    struct Free {
        void operator()(T* p) const { ::operator delete(p, std::align_val_t(4096)); }
    };
    std::unique_ptr<T, Free> p_;
    std::size_t capacity_ = 0;
};

}  // namespace

struct Intersector::Impl {
    std::shared_ptr<Runtime> runtime;
    IntersectOptions options;
    Bvh bvh;
    Bvh4 wide;  // what the kernel traverses (bvh.hpp)
    std::vector<float> records, planes;
    std::vector<std::uint32_t> slots;
    // Triangle-only programs traverse shared-vertex leaf blocks (shared_vertex_leaves) through
    // nodes whose leaf references name them; the others the records and wide.root.
    bool vertex_leaves = false;
    std::uint32_t root = 0;
    std::size_t plane_count = 0;
    std::string defines;
    cl::Program program;
    cl::Buffer nodes_buf, records_buf, planes_buf, slots_buf, leaves_buf;
    // The coherent order's work space, kept for the next call (in_order).
    CoherentOrder order;
    PageArray<Ray> sorted_rays;
    PageArray<Hit> sorted_hits;
    PageArray<std::uint8_t> sorted_flags;

    // A buffer holding `v` (one dummy element when empty: OpenCL has no empty buffers).
    template <class T>
    cl::Buffer upload(const std::vector<T>& v) {
        const std::size_t bytes = std::max<std::size_t>(sizeof(T), v.size() * sizeof(T));
        cl::Buffer b(runtime->context(), CL_MEM_READ_ONLY, bytes);
        if (!v.empty())
            runtime->queue(0).enqueueWriteBuffer(b, CL_TRUE, 0, v.size() * sizeof(T), v.data());
        return b;
    }

    // The buffers surface16 (kernels/geometry/surface.cl) reads, and trace_packet's (the planes
    // are in both: the traversal's kernels take them between the root and the plane count).
    SurfaceArgs surface_args() const { return arg_group(records_buf, planes_buf, slots_buf); }
    TraceArgs trace_args() const {
        return arg_group(nodes_buf, vertex_leaves ? leaves_buf : records_buf, cl_uint(root),
                         cl_uint(plane_count));
    }

    // Work-items (16 rays each) of `count` rays in work-groups of options.local_size; every
    // kernel of intersect.cl tests its bounds.
    std::vector<cl::Event> enqueue(cl::CommandQueue& q, const cl::Kernel& k, std::size_t count) {
        return enqueue_items(q, k, (count + kRaysPerItem - 1) / kRaysPerItem, options.local_size,
                             Bounds::tested);
    }

    // `kernel` (intersect_closest, intersect_any or intersect_occluded: the same arguments, with
    // one flag byte a ray in `out` for the last) over `count` rays of device buffers on queue q.
    std::vector<cl::Event> launch_traversal(cl::CommandQueue& q, const char* kernel,
                                            const cl::Buffer& rays, const cl::Buffer& out,
                                            std::size_t count) {
        cl::Kernel k(program, kernel);
        bind_args(k, rays, out, cl_uint(count), nodes_buf, vertex_leaves ? leaves_buf : records_buf,
                  cl_uint(root), planes_buf, cl_uint(plane_count), slots_buf);
        return enqueue(q, k, count);
    }
    static const char* traversal_kernel(Query query) {
        return query == Query::closest ? "intersect_closest" : "intersect_any";
    }

    // `name` (surface or spawn_reflected: 16 hits a work-item with surface16) over `count` rays
    // and hits of device buffers on queue q.
    std::vector<cl::Event> launch_per_ray(cl::CommandQueue& q, const char* name,
                                          const cl::Buffer& rays, const cl::Buffer& hits,
                                          const cl::Buffer& out, std::size_t count) {
        cl::Kernel k(program, name);
        bind_args(k, rays, hits, cl_uint(count), surface_args(), out);
        return enqueue(q, k, count);
    }

    // Streams a kernel that maps each (ray, hit) to one output record (surface, spawn_reflected).
    template <class Out>
    void stream_per_hit(const char* name, std::span<const Ray> rays, std::span<const Hit> hits,
                        std::span<Out> out) {
        if (hits.size() != rays.size() || out.size() != rays.size())
            bad_input(std::string(name) + ": rays, hits and output must be of one length");
        check_hits(hits, slots, name);
        const StreamPlanes planes{{{rays.data(), sizeof(Ray)}, {hits.data(), sizeof(Hit)}},
                                  {{out.data(), sizeof(Out)}}};
        stream(planes, rays.size(),
               [&](cl::CommandQueue& q, const std::vector<cl::Buffer>& b, std::size_t n) {
                   return launch_per_ray(q, name, b[0], b[1], b[2], n);
               });
    }

    // Streams `count` rays through the streaming driver (src/bounce/core/stream.hpp): `launch`
    // enqueues one chunk's kernel over its buffers (the in planes, then the out plane). Chunks
    // are halved in whole packets of 16 rays, so that every packet holds the same rays and the
    // hits are the same bit for bit, down to kMinChunkRays.
    template <class Launch>
    IntersectStats stream(StreamPlanes planes, std::size_t count, Launch launch) {
        const auto t0 = std::chrono::steady_clock::now();
        IntersectStats stats;
        stats.rays = count;
        StreamOptions so;
        so.chunk_rays = options.chunk_rays;
        so.min_chunk_rays = kMinChunkRays;
        so.granule = kRaysPerItem;
        StreamCalls calls;
        calls.launch = [&](cl::CommandQueue& q, const std::vector<cl::Buffer>& b, std::size_t n) {
            return launch(q, b, n);
        };
        calls.describe = [&](std::size_t chunk, bool out_of_memory) {
            return out_of_memory ? "intersecting " + std::to_string(count) + " rays in chunks of " +
                                       std::to_string(chunk) + " rays"
                                 : std::string("running kernels/intersect.cl");
        };
        record_stream(stream_batch(*runtime, planes, count, so, calls), t0, stats);
        return stats;
    }

    // `trace(rays, out)` (a stream over one span of rays and their results) in the order
    // options.order asks for: as given, or sorted by the coherence key segment by segment with the
    // results scattered back into `out` in input order. `any_record`: the results depend on the
    // packets' make-up (Query::any), so that `automatic` traces as given.
    template <class Out, class Trace>
    IntersectStats in_order(std::span<const Ray> rays, std::span<Out> out, bool any_record,
                            Trace trace) {
        const auto t0 = std::chrono::steady_clock::now();
        const bool sort = options.order == RayOrder::coherent ||
                          (options.order == RayOrder::automatic && !any_record &&
                           rays.size() >= kOrderMinRays && !packets_coherent(rays));
        if (!sort) {
            IntersectStats stats = trace(rays, out);
            stats.wall_seconds = seconds_since(t0);
            return stats;
        }
        IntersectStats total;
        total.rays = rays.size();
        total.reordered = true;
        double traced = 0;
        const RayKeySpec key = default_ray_key();
        for (std::size_t first = 0; first < rays.size(); first += kOrderSegment) {
            const auto seg = rays.subspan(first, std::min(kOrderSegment, rays.size() - first));
            order.sort(
                seg, key,
                std::min(kOrderMaxThreads, std::max(1u, std::thread::hardware_concurrency())));
            const std::span<Ray> sorted = sorted_rays.span(seg.size());
            std::span<Out> sorted_out;
            if constexpr (std::is_same_v<Out, Hit>)
                sorted_out = sorted_hits.span(seg.size());
            else
                sorted_out = sorted_flags.span(seg.size());
            order.gather(seg, sorted);
            const IntersectStats s = trace(std::span<const Ray>(sorted), sorted_out);
            order.scatter<Out>(sorted_out, out.subspan(first, seg.size()));
            total.chunks += s.chunks;
            total.retries += s.retries;
            total.chunk_rays = s.chunk_rays;
            total.kernel_seconds += s.kernel_seconds;
            traced += s.wall_seconds;
        }
        total.wall_seconds = seconds_since(t0);
        total.order_seconds = std::max(0.0, total.wall_seconds - traced);
        return total;
    }
    static double seconds_since(std::chrono::steady_clock::time_point t0) {
        return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    }
};

Intersector::Intersector(std::shared_ptr<Runtime> runtime, const Scene& scene,
                         IntersectOptions options)
    : impl_(std::make_unique<Impl>()) {
    Impl& m = *impl_;
    m.runtime = std::move(runtime);
    m.options = options;
    if (options.chunk_rays < kRaysPerItem) bad_input("intersect: chunk_rays must be at least 16");
    if (options.local_size == 0) bad_input("intersect: local_size must be positive");
    m.options.chunk_rays = options.chunk_rays / kRaysPerItem * kRaysPerItem;

    // Finite primitives: spheres, then every mesh's triangles; each with its float box.
    struct Source {
        int type;
        std::uint32_t index, tri;  // sphere index, or mesh index and triangle
    };
    std::vector<Source> src;
    std::vector<Box3f> boxes;
    std::int64_t max_prim = -1;
    auto note_prim = [&](std::int64_t prim, const std::string& what) {
        if (prim < 0 || prim >= std::numeric_limits<std::int32_t>::max())
            bad_input("intersect: " + what + " has no valid primitive id (" + std::to_string(prim) +
                      ")");
        max_prim = std::max(max_prim, prim);
    };
    for (std::size_t i = 0; i < scene.spheres.size(); ++i) {
        const Sphere& s = scene.spheres[i];
        note_prim(s.prim, "sphere " + std::to_string(i));
        double lo[3], hi[3];
        for (int a = 0; a < 3; ++a)
            lo[a] = double(s.center[a]) - s.radius, hi[a] = double(s.center[a]) + s.radius;
        boxes.push_back(outward_box(lo, hi));
        src.push_back({kTypeSphere, std::uint32_t(i), 0});
    }
    for (std::size_t mi = 0; mi < scene.meshes.size(); ++mi) {
        const TriangleMesh& mesh = scene.meshes[mi];
        const std::size_t nt = mesh.triangle_count(), nv = mesh.positions.size() / 3;
        if (nt)
            note_prim(std::int64_t(mesh.first_prim) + std::int64_t(nt) - 1,
                      "mesh " + std::to_string(mi));
        if (nt) note_prim(mesh.first_prim, "mesh " + std::to_string(mi));
        for (std::size_t t = 0; t < nt; ++t) {
            Box3f b{{INFINITY, INFINITY, INFINITY}, {-INFINITY, -INFINITY, -INFINITY}};
            for (int c = 0; c < 3; ++c) {
                const std::uint32_t vi = mesh.indices[3 * t + c];
                if (vi >= nv)
                    bad_input("intersect: mesh " + std::to_string(mi) + " triangle " +
                              std::to_string(t) + " has vertex index " + std::to_string(vi) +
                              " >= " + std::to_string(nv));
                for (int a = 0; a < 3; ++a) {
                    const float x = mesh.positions[3 * vi + a];
                    b.lo[a] = std::min(b.lo[a], x), b.hi[a] = std::max(b.hi[a], x);
                }
            }
            boxes.push_back(b);
            src.push_back({kTypeTriangle, std::uint32_t(mi), std::uint32_t(t)});
        }
    }
    for (std::size_t i = 0; i < scene.planes.size(); ++i)
        note_prim(scene.planes[i].prim, "plane " + std::to_string(i));

    BvhOptions bo;
    bo.leaf_size = options.leaf_size;
    m.bvh = build_bvh(boxes, bo);
    {
        // The kernel traverses the 4-wide collapse; its time counts as build time.
        const auto t0 = std::chrono::steady_clock::now();
        m.wide = collapse_bvh4(m.bvh);
        m.bvh.stats.build_seconds +=
            std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    }

    m.slots.assign(std::size_t(max_prim + 1), 0xffff'ffffu);
    const std::size_t record_floats = scene.spheres.empty() ? kTriangleRecordFloats : kRecordFloats;
    m.records.assign(src.size() * record_floats, 0.0f);
    for (std::size_t k = 0; k < src.size(); ++k) {
        const Source& s = src[m.bvh.order[k]];
        float* r = &m.records[k * record_floats];
        std::int32_t prim;
        if (s.type == kTypeSphere) {
            const Sphere& sp = scene.spheres[s.index];
            r[0] = sp.center[0], r[1] = sp.center[1], r[2] = sp.center[2], r[3] = sp.radius;
            prim = sp.prim;
        } else {
            const TriangleMesh& mesh = scene.meshes[s.index];
            for (int c = 0; c < 3; ++c)
                for (int a = 0; a < 3; ++a)
                    r[3 * c + a] = mesh.positions[3 * mesh.indices[3 * s.tri + c] + a];
            prim = mesh.first_prim + std::int32_t(s.tri);
        }
        r[9] = int_bits(prim);
        if (record_floats > 10) r[10] = int_bits(s.type);
        m.slots[std::size_t(prim)] = std::uint32_t(k);
    }
    m.plane_count = scene.planes.size();
    m.planes.assign(m.plane_count * kPlaneFloats, 0.0f);
    for (std::size_t i = 0; i < m.plane_count; ++i) {
        const Plane& pl = scene.planes[i];
        float* r = &m.planes[i * kPlaneFloats];
        double b1[3], b2[3];
        duff_basis(pl.normal, b1, b2);
        for (int a = 0; a < 3; ++a) {
            r[a] = pl.point[a], r[3 + a] = pl.normal[a];
            r[6 + a] = float(b1[a]), r[9 + a] = float(b2[a]);
        }
        r[12] = int_bits(pl.prim);
        const Float3 anchor = plane_anchor(pl);
        for (int a = 0; a < 3; ++a) r[BOUNCE_PLANE_ANCHOR + a] = anchor[a];
        const std::array<float, 2> offset = plane_offset(pl);
        r[BOUNCE_PLANE_OFFSET] = offset[0], r[BOUNCE_PLANE_OFFSET + 1] = offset[1];
        m.slots[std::size_t(pl.prim)] = kPlaneBit | std::uint32_t(i);
    }

    bool spheres = !scene.spheres.empty(), triangles = false;
    for (const auto& mesh : scene.meshes) triangles = triangles || mesh.triangle_count() > 0;
    if (spheres) m.defines += "-DBOUNCE_HAS_SPHERES ";
    if (triangles) m.defines += "-DBOUNCE_HAS_TRIANGLES ";
    if (m.plane_count) m.defines += "-DBOUNCE_HAS_PLANES ";
    if (!m.defines.empty()) m.defines.pop_back();
    try {
        m.program = m.runtime->program("intersect", m.defines);
        std::vector<float> node_floats(m.wide.nodes.size() * 32);
        if (!m.wide.nodes.empty())
            std::memcpy(node_floats.data(), m.wide.nodes.data(),
                        node_floats.size() * sizeof(float));
        m.root = m.wide.root;
        // kernels/geometry/triangle.cl BOUNCE_LEAF_VERTICES: programs with triangles and no
        // spheres.
        m.vertex_leaves = triangles && !spheres;
        if (m.vertex_leaves) {
            // The kernel's leaf layout, as the 4-wide collapse: its time counts as build time.
            const auto t0 = std::chrono::steady_clock::now();
            std::vector<float> leaves = shared_vertex_leaves(m.records, node_floats, m.root);
            m.bvh.stats.build_seconds +=
                std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
            m.leaves_buf = m.upload(leaves);
        }
        m.nodes_buf = m.upload(node_floats);
        m.records_buf = m.upload(m.records);
        m.planes_buf = m.upload(m.planes);
        m.slots_buf = m.upload(m.slots);
    } catch (const cl::Error& e) {
        throw_cl_error(e, "uploading the scene for kernels/intersect.cl");
    }
}

Intersector::~Intersector() = default;

IntersectStats Intersector::intersect(std::span<const Ray> rays, std::span<Hit> hits, Query query) {
    if (hits.size() != rays.size())
        bad_input("intersect: " + std::to_string(rays.size()) + " rays but room for " +
                  std::to_string(hits.size()) + " hits");
    Impl& m = *impl_;
    IntersectStats stats =
        m.in_order(rays, hits, query == Query::any, [&](std::span<const Ray> r, std::span<Hit> h) {
            return m.stream(
                {{{r.data(), sizeof(Ray)}}, {{h.data(), sizeof(Hit)}}}, r.size(),
                [&](cl::CommandQueue& q, const std::vector<cl::Buffer>& b, std::size_t n) {
                    return m.launch_traversal(q, Impl::traversal_kernel(query), b[0], b[1], n);
                });
        });
    for (const Hit& h : hits) stats.hits += h.prim >= 0;
    return stats;
}

IntersectStats Intersector::occluded(std::span<const Ray> rays, std::span<std::uint8_t> occluded) {
    if (occluded.size() != rays.size())
        bad_input("occluded: " + std::to_string(rays.size()) + " rays but room for " +
                  std::to_string(occluded.size()) + " flags");
    Impl& m = *impl_;
    IntersectStats stats =
        m.in_order(rays, occluded, false, [&](std::span<const Ray> r, std::span<std::uint8_t> f) {
            return m.stream(
                {{{r.data(), sizeof(Ray)}}, {{f.data(), 1}}}, r.size(),
                [&](cl::CommandQueue& q, const std::vector<cl::Buffer>& b, std::size_t n) {
                    return m.launch_traversal(q, "intersect_occluded", b[0], b[1], n);
                });
        });
    for (const std::uint8_t f : occluded) stats.hits += f;
    return stats;
}

double Intersector::intersect_resident(const cl::Buffer& rays, const cl::Buffer& hits,
                                       std::size_t count, Query query) {
    if (count == 0) return 0;
    try {
        auto& q = impl_->runtime->queue(0);
        const auto events =
            impl_->launch_traversal(q, Impl::traversal_kernel(query), rays, hits, count);
        q.finish();
        return event_seconds(events.at(0));
    } catch (const cl::Error& e) {
        throw_cl_error(e, "running intersect on resident buffers");
    }
}

void Intersector::surface(std::span<const Ray> rays, std::span<const Hit> hits,
                          std::span<SurfacePoint> out) {
    impl_->stream_per_hit("surface", rays, hits, out);
}

void Intersector::spawn_reflected(std::span<const Ray> rays, std::span<const Hit> hits,
                                  std::span<Ray> out) {
    impl_->stream_per_hit("spawn_reflected", rays, hits, out);
}

Intersector::SurfaceArgs Intersector::surface_args() const { return impl_->surface_args(); }
Intersector::TraceArgs Intersector::trace_args() const { return impl_->trace_args(); }

double Intersector::build_seconds() const { return impl_->bvh.stats.build_seconds; }
const BvhStats& Intersector::bvh_stats() const { return impl_->bvh.stats; }
std::size_t Intersector::bvh_nodes() const { return impl_->bvh.nodes.size(); }
std::string Intersector::program_options() const { return impl_->defines; }
Runtime& Intersector::runtime() { return *impl_->runtime; }

}  // namespace bounce
