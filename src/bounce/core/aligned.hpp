// Host memory that the reflect wrapper can hand to a CPU device without copies: page-aligned, so
// that every chunk of whole work-groups starts on the device's base address alignment (128 bytes on
// PoCL).
#pragma once

#include <cstddef>
#include <new>
#include <vector>

namespace bounce {

template <class T, std::size_t Align = 4096>
struct AlignedAllocator {
    using value_type = T;
    AlignedAllocator() = default;
    template <class U>
    AlignedAllocator(const AlignedAllocator<U, Align>&) {}
    template <class U>
    struct rebind {
        using other = AlignedAllocator<U, Align>;
    };
    T* allocate(std::size_t n) {
        return static_cast<T*>(::operator new(n * sizeof(T), std::align_val_t(Align)));
    }
    void deallocate(T* p, std::size_t) { ::operator delete(p, std::align_val_t(Align)); }
    friend bool operator==(const AlignedAllocator&, const AlignedAllocator&) { return true; }
};

template <class T>
using aligned_vector = std::vector<T, AlignedAllocator<T>>;

}  // namespace bounce
