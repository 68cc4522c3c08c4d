// The presort's order-preserving key and stable radix sort (presort.hpp) against
// std::stable_sort, on fresh random doubles (negative, positive, repeated), for lists on both
// sides of the digit width's switch (65536 keys).
#include <gtest/gtest.h>

#include <algorithm>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "mesh/presort.hpp"

namespace cube3::mesh::detail {
namespace {

TEST(Presort, RadixOrderIsAStableSortByKey) {
  std::random_device rd;
  const unsigned seed = rd();
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> U(-1e3, 1e3);
  for (const size_t n : {size_t(0), size_t(1), size_t(17), size_t(5000), size_t(65535), size_t(65536), size_t(90000)}) {
    std::vector<double> v(n);
    for (auto& x : v) x = rng() % 4 == 0 ? double(int(U(rng)) % 7) : U(rng);  // some repeated
    std::vector<uint64_t> keys(n);
    for (size_t i = 0; i < n; ++i) keys[i] = sort_key(v[i]);
    std::vector<int32_t> want(n);
    std::iota(want.begin(), want.end(), 0);
    std::stable_sort(want.begin(), want.end(), [&](int32_t a, int32_t b) { return v[size_t(a)] < v[size_t(b)]; });
    EXPECT_EQ(radix_order(keys), want) << "n = " << n;
  }
}

TEST(Presort, SortKeyKeepsTheOrderOfDoubles) {
  const std::vector<double> v = {-1e300, -2.5, -1e-300, -0.0, 0.0, 1e-300, 3.0, 1e300};
  for (size_t i = 0; i + 1 < v.size(); ++i) EXPECT_LE(sort_key(v[i]), sort_key(v[i + 1])) << v[i];
  EXPECT_LT(sort_key(-2.5), sort_key(-1e-300));
  EXPECT_LT(sort_key(1e-300), sort_key(3.0));
}

}  // namespace
}  // namespace cube3::mesh::detail
