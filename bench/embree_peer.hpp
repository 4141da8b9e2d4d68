// The Embree 3 peer of `bounce bench intersect`: the same scene in an Embree scene (robust, high
// quality build), tracing the same rays as bounce::Intersector from the same float data, with
// 16-wide packets (rtcIntersect16, rtcOccluded16) and with single rays (rtcIntersect1,
// rtcOccluded1), over all cores (OpenMP), its hits written in bounce's Hit form with bounce's
// primitive ids.
//
// Embree is an optional dependency of the bench only: this header needs no Embree header, and
// embree_peer.cpp is compiled only when CMake found Embree 3 (BOUNCE_HAVE_EMBREE); elsewhere
// kHaveEmbree is false and the inline definitions at the end stand in: the constructor throws, so
// no other member is ever reached.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>

#include "bounce/core/error.hpp"
#include "bounce/geometry/intersect.hpp"
#include "bounce/geometry/scene.hpp"

namespace bounce::bench {

#ifdef BOUNCE_HAVE_EMBREE
inline constexpr bool kHaveEmbree = true;
#else
inline constexpr bool kHaveEmbree = false;
#endif

// Coherent rays (a camera's, in tile order) set Embree's coherent-context hint; incoherent ones
// (reflected rays) the incoherent hint. The hint changes how Embree traverses, never its hits.
enum class Coherence { coherent, incoherent };

class EmbreePeer {
  public:
    // Builds the scene: spheres as RTC_GEOMETRY_TYPE_SPHERE_POINT (one geometry), each mesh as an
    // RTC_GEOMETRY_TYPE_TRIANGLE geometry, planes as a user geometry (Embree has no infinite
    // plane); RTC_SCENE_FLAG_ROBUST and RTC_BUILD_QUALITY_HIGH, on a device created with
    // `config` (rtcNewDevice's configuration string: "isa=avx2" keeps Embree to AVX2; "" lets it
    // pick the best ISA of the CPU). Throws Error(Exit::device_fault) with Embree's error when a
    // call fails.
    explicit EmbreePeer(const Scene& scene, const std::string& config = "");
    ~EmbreePeer();
    EmbreePeer(const EmbreePeer&) = delete;
    EmbreePeer& operator=(const EmbreePeer&) = delete;

    // Closest hits, as bounce reports them: t = +inf and prim = -1 for a miss; (u, v) are
    // Embree's (for triangles the same barycentrics as bounce's; for spheres Embree gives 0).
    // Packets: 16 consecutive rays a packet (the last one masked), each packet transposed into
    // an RTCRayHit16 on the stack and its hits written back, in the loop that is timed.
    void intersect16(std::span<const Ray> rays, std::span<Hit> hits, Coherence c) const;
    void intersect1(std::span<const Ray> rays, std::span<Hit> hits, Coherence c) const;
    // Any hit: occluded[i] = 1 where ray i meets anything in [tmin, tmax], else 0 (the same
    // packets and single rays as above).
    void occluded16(std::span<const Ray> rays, std::span<std::uint8_t> occluded, Coherence c) const;
    void occluded1(std::span<const Ray> rays, std::span<std::uint8_t> occluded, Coherence c) const;

    double build_seconds() const;  // wall time of rtcCommitScene (Embree builds with TBB)
    int threads() const;           // OpenMP threads of the trace loops

    // "Embree 3.13.5" and what a device created with `config` reports (tasking system, native
    // 16-wide packets).
    static std::string version(const std::string& config = "");

  private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

#ifndef BOUNCE_HAVE_EMBREE
struct EmbreePeer::Impl {};
inline EmbreePeer::EmbreePeer(const Scene&, const std::string&) {
    throw Error(Exit::device_fault, "bounce was built without Embree 3: no Embree peer");
}
inline EmbreePeer::~EmbreePeer() = default;
inline void EmbreePeer::intersect16(std::span<const Ray>, std::span<Hit>, Coherence) const {}
inline void EmbreePeer::intersect1(std::span<const Ray>, std::span<Hit>, Coherence) const {}
inline void EmbreePeer::occluded16(std::span<const Ray>, std::span<std::uint8_t>, Coherence) const {
}
inline void EmbreePeer::occluded1(std::span<const Ray>, std::span<std::uint8_t>, Coherence) const {}
inline double EmbreePeer::build_seconds() const { return 0; }
inline int EmbreePeer::threads() const { return 0; }
inline std::string EmbreePeer::version(const std::string&) { return ""; }
#endif

}  // namespace bounce::bench
