// Host wrapper of kernels/intersect.cl: batch closest-hit and any-hit queries of rays against a
// scene's spheres, planes and triangles through a BVH, and the robust secondary rays spawned from
// the hits.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>

#include "bounce/geometry/bvh.hpp"
#include "bounce/core/kernel_args.hpp"
#include "bounce/core/runtime.hpp"
#include "bounce/geometry/scene.hpp"

namespace bounce {

// A ray: points org + t dir for t in [tmin, tmax]. An empty interval (tmax < tmin, or a NaN
// anywhere) is a miss. Spheres and planes take every finite t of the interval, tmin included; a
// triangle takes a hit at t > tmin + dt, dt the rounding bound of its plane's t in double (about
// 1e-16 t on a well-shaped triangle: docs/ACCURACY.md §15.3), so that a ray spawned off a surface
// never finds it again while a ray from anywhere near a surface does. 32 bytes, as the kernels
// read it.
struct Ray {
    float org[3];
    float tmin;
    float dir[3];
    float tmax;
};
static_assert(sizeof(Ray) == 32);

// A hit: t = +inf and prim = -1 for a miss. For a triangle (u, v) are the barycentric weights of
// its second and third vertex; for a sphere and a plane, see docs/SCENES.md. 16 bytes, the layout
// of the .npy structured dtype [('t','<f4'), ('prim','<i4'), ('u','<f4'), ('v','<f4')].
struct Hit {
    float t;
    std::int32_t prim;
    float u, v;
};
static_assert(sizeof(Hit) == 16);

// What is known at a hit after the traversal: the point, the geometric unit normal (facing
// against the ray), and a per-axis bound on the point's floating-point error (pbrt-v4's pError).
struct SurfacePoint {
    float p[3];
    float u;
    float n[3];
    float v;
    float err[3];
    std::int32_t prim;  // -1: the ray missed and the rest is unspecified
};
static_assert(sizeof(SurfacePoint) == 48);

enum class Query { closest, any };

// The order in which a call traces its rays. The kernels trace 16 consecutive rays together (a
// packet sharing every node fetch and test), which pays where they are coherent: camera rays in
// tiles, their mirror rays. For other batches (diffuse and random directions, origins anywhere)
// the call can sort the rays by a coherence key (src/bounce/geometry/ray_order.hpp: direction
// octant, the direction's quarter of it, then the Morton code of the origin's cell in the batch's
// origin box), trace them in that order, and scatter the results back in input order. A ray's
// closest hit (equal t: the smaller prim id wins) and its occlusion flag do not depend on the
// order: every lane's box and primitive tests are its own arithmetic, and the tests compare the
// results bit for bit on random, diffuse, camera and shuffled batches. One corner is known to
// depend on the packet: a lane is tested against the leaves its packet enters, and the
// watertight triangle test can accept a triangle that touches a box face the lane's own slab test
// missed (rays with a direction component of exactly 0 and the hit on that face). For Query::any
// the hit or miss is the same, but which of a ray's hits is reported depends on its packet's other
// rays, so `automatic` leaves any-hit batches as given. Sorting takes host memory for up to 2^20
// rays at a time (larger batches are sorted 2^20 rays after 2^20 rays), kept by the Intersector
// for its next call: 64 bytes a ray for intersect (the sort's key and index pairs, twice; the
// sorted rays; their hits), 49 for occluded, 65 once both have run.
enum class RayOrder {
    automatic,  // sort where the batch's packets are not coherent already (packets_coherent)
    as_given,   // trace the rays in the caller's order
    coherent,   // always sort (Query::any too)
};

struct IntersectOptions {
    // Rays per device chunk, two chunks in flight (src/bounce/core/stream.hpp). A device out of
    // memory halves it, down to 1024 rays, and runs the rays not yet done again
    // (IntersectStats::retries).
    std::size_t chunk_rays = std::size_t(1) << 20;
    // Most primitives per BVH leaf. 8: with the triangle leaves' shared vertices
    // (kernels/geometry/triangle.cl BOUNCE_LEAF_VERTICES) larger leaves pay, 0-10% faster than 4 on
    // the bench's triangle scenes (measured), within 3% either way on its sphere scenes.
    std::size_t leaf_size = 8;
    std::size_t local_size = 8;  // work-items (16 rays each) a work-group, in every kernel
    RayOrder order = RayOrder::automatic;  // of intersect() and occluded()
};

struct IntersectStats {
    std::size_t rays = 0;
    std::size_t hits = 0;  // rays that hit something
    std::size_t chunks = 0;
    std::size_t retries = 0;     // halvings of the chunk after the device ran out of memory
    std::size_t chunk_rays = 0;  // the chunk the call finished with
    double kernel_seconds = 0;   // sum of the kernels' profiling times
    double wall_seconds = 0;    // the whole call, transfers included
    bool reordered = false;     // the rays were traced in coherent order (IntersectOptions::order)
    double order_seconds = 0;   // of wall_seconds, the sort, gather and scatter
};

// One call at a time: intersect() and occluded() keep their sort buffers in the Intersector (and
// the kernels read them in place), so threads that share one must serialise their calls, or
// each use an Intersector of its own.
class Intersector {
  public:
    // Builds the BVH on the host and the program specialised to the scene's primitive types, and
    // uploads the scene once.
    Intersector(std::shared_ptr<Runtime> runtime, const Scene& scene, IntersectOptions options = {});
    ~Intersector();
    Intersector(const Intersector&) = delete;
    Intersector& operator=(const Intersector&) = delete;

    IntersectStats intersect(std::span<const Ray> rays, std::span<Hit> hits,
                             Query query = Query::closest);

    // The any-hit query as one flag a ray (Embree's rtcOccluded): occluded[i] = 1 where
    // intersect(..., Query::any) gives ray i a hit (prim >= 0), else 0, from the same traversal,
    // without the hit record: what a shadow ray needs, in 1 byte instead of 16. stats.hits counts
    // the occluded rays.
    IntersectStats occluded(std::span<const Ray> rays, std::span<std::uint8_t> occluded);

    // The hit point, normal and error bound of each hit (prim = -1 where the ray missed).
    void surface(std::span<const Ray> rays, std::span<const Hit> hits, std::span<SurfacePoint> out);

    // For each hit, the mirror-reflected ray R = D - 2(D.N)N leaving the hit point, its origin
    // offset along N by the point's error bound (pbrt-v4's OffsetRayOrigin), with tmin = 0 and
    // tmax = +inf. Rays that missed get an empty ray (tmin = 0, tmax = -1).
    void spawn_reflected(std::span<const Ray> rays, std::span<const Hit> hits, std::span<Ray> out);

    // For a kernel that computes surface points with surface16 (kernels/geometry/surface.cl; its
    // program built from a source including the geometry files, with program_options()): the scene
    // buffers surface16 reads (records, planes, slots), as a group that bind_args
    // (src/bounce/core/kernel_args.hpp) sets where it stands in the kernel's arguments. The
    // renderer's shading kernel (kernels/render.cl) uses it.
    using SurfaceArgs = ArgGroup<cl::Buffer, cl::Buffer, cl::Buffer>;
    SurfaceArgs surface_args() const;
    // For a kernel that also traces packets with trace_packet (kernels/geometry/traverse.cl) (the renderer's
    // shadow rays): the traversal's nodes, leaf records, root and plane count (the planes are
    // surface_args()' second).
    using TraceArgs = ArgGroup<cl::Buffer, cl::Buffer, cl_uint, cl_uint>;
    TraceArgs trace_args() const;

    // The same over buffers already on the device (for the bench: no transfers timed). `rays`
    // holds `count` Rays, `hits` room for `count` Hits. Returns the kernel seconds.
    double intersect_resident(const cl::Buffer& rays, const cl::Buffer& hits, std::size_t count,
                              Query query = Query::closest);

    double build_seconds() const;        // host BVH build, seconds
    const BvhStats& bvh_stats() const;   // nodes, leaves, depth, SAH cost of the BVH
    std::size_t bvh_nodes() const;
    std::string program_options() const;  // the -D options this scene's program was built with
    Runtime& runtime();

  private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

}  // namespace bounce
