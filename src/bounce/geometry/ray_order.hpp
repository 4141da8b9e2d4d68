// Coherence ordering of ray batches for the packet kernels (kernels/intersect.cl traces 16
// consecutive rays a work-item): a sort key a ray, the permutation that sorts a batch by it, the
// gather and scatter through that permutation, and a cheap estimate of whether a batch's
// consecutive rays are already coherent. Intersector uses them (IntersectOptions::order).
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "bounce/geometry/intersect.hpp"

namespace bounce {

// The bits of a sort key below the direction octant (the top 3 bits), most significant first:
// each entry names a coordinate, and its k-th occurrence is that coordinate's k-th bit from the
// top. Coordinates: origin x, y, z quantized in the batch's origin box, and the direction's
// octahedral coordinates |dx| / |d|_1, |dy| / |d|_1 within its octant.
enum class KeyCoord : std::uint8_t { ox, oy, oz, da, db };
struct RayKeySpec {
    std::vector<KeyCoord> bits;  // at most 29
};
// The key Intersector sorts by: below the octant, 1 bit of each direction coordinate (4 cells an
// octant), then the origin's Morton code (9 bits an axis). Of five keys measured end to end
// (Intersector::intersect with the sort, on the teapot, the Stanford bunny and Sponza, 1M random
// and 1M diffuse rays each) the fastest: 2.26x the rays as given (geometric mean), against 2.00x
// to 2.24x for the others (those below; and 2 bits of the origin's code, 2 of each direction
// coordinate, then 6 of the origin's).
RayKeySpec default_ray_key();
// Keys of other shapes, for measurements: the origin's Morton code alone (9 bits an axis); 2 bits
// of each direction coordinate and then the origin's Morton code (7 bits an axis); the origin and
// direction coordinates interleaved (5 bits each).
RayKeySpec origin_ray_key();
RayKeySpec direction_then_origin_ray_key();
RayKeySpec interleaved_ray_key();

// The permutation that orders a batch of rays by a key (RayKeySpec), the gather of the rays into
// that order and the scatter of their results back into input order. Its work space (16 bytes a
// ray) is kept from one sort to the next.
class CoherentOrder {
  public:
    // Sorts `rays` by `spec`'s key, stable (equal keys keep their input order), on up to `threads`
    // threads (0: the hardware's). The origins are quantized in the box of a sample of up to 4096
    // of them (those outside go to the nearest cell); non-finite coordinates get some valid key.
    // Only the key's top bits that the batch's size can tell apart are sorted by: 22 for a
    // million rays.
    void sort(std::span<const Ray> rays, const RayKeySpec& spec, unsigned threads = 0);
    std::size_t size() const { return pairs_.size(); }
    // The input index of sorted position i.
    std::uint32_t index(std::size_t i) const { return std::uint32_t(pairs_[i]); }
    // out[i] = in[index(i)], over the sorted batch's size.
    void gather(std::span<const Ray> in, std::span<Ray> out) const;
    // out[index(i)] = in[i].
    template <class T>
    void scatter(std::span<const T> in, std::span<T> out) const;

  private:
    std::vector<std::uint64_t> pairs_, temp_;  // key << 32 | input index
    unsigned threads_ = 1;
};

// Whether the batch's consecutive groups of 16 rays (the kernels' packets) are mostly coherent
// already: in a sample of up to 1024 groups, at least half have their origins within 1/16 of the
// sample's origin box on every axis, whatever their directions. Camera rays in tiles, their
// mirror and diffuse rays are; rays from scattered origins (random rays) are not.
bool packets_coherent(std::span<const Ray> rays);

}  // namespace bounce
