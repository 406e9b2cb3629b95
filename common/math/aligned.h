// 64-byte-aligned vectors for every buffer the numerics touch.
//
// Why: Eigen (and the compiler's vectoriser) peel loops by the runtime
// alignment of the data, which changes the order of floating-point sums. With
// every buffer 64-byte aligned, each layer's address modulo 64 is fixed by the
// genome layout, so the same inputs give bit-identical results in any process
// and any allocation.
#ifndef MLIN_COMMON_MATH_ALIGNED_H_
#define MLIN_COMMON_MATH_ALIGNED_H_

#include <cstddef>
#include <new>
#include <vector>

namespace mlin {

template <typename T>
struct AlignedAllocator {
  using value_type = T;
  static constexpr std::size_t kAlignment = 64;
  AlignedAllocator() = default;
  template <typename U>
  AlignedAllocator(const AlignedAllocator<U>&) {}
  T* allocate(std::size_t n) {
    return static_cast<T*>(
        ::operator new (n * sizeof(T), std::align_val_t{kAlignment}));
  }
  void deallocate(T* p, std::size_t) {
    ::operator delete (p, std::align_val_t{kAlignment});
  }
  template <typename U>
  bool operator==(const AlignedAllocator<U>&) const {
    return true;
  }
  template <typename U>
  bool operator!=(const AlignedAllocator<U>&) const {
    return false;
  }
};

template <typename T>
using AlignedVector = std::vector<T, AlignedAllocator<T>>;
using FloatVector = AlignedVector<float>;

}  // namespace mlin

#endif  // MLIN_COMMON_MATH_ALIGNED_H_
