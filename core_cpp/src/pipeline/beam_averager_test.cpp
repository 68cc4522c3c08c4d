// Beam averager [Cube-3 §3.2-3.3]: the perspective averaging between the Fast Bus and
// the 2DSB. Weights of each averaged word sum to one, the output is their weighted
// sum within integer rounding, constant data stay exact, and the cell coordinates put
// cell centres on integers.
#include "pipeline/beam_averager.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "pipeline/fastbus.hpp"

using namespace cube3::sim;

TEST(BeamAverager, WeightsSumToOneAndTheOutputIsTheirWeightedSum) {
  std::mt19937 rng(std::random_device{}());
  BeamAverager avg;
  for (int trial = 0; trial < 400; ++trial) {
    const int k = 1 << (rng() % 5), len = 1 + int(rng() % 70), beams = 1 + int(rng() % k);
    std::vector<std::vector<uint16_t>> in(beams, std::vector<uint16_t>(len));
    for (auto& b : in)
      for (auto& v : b) v = uint16_t(rng() % 65536);
    avg.begin(k, len);
    for (const auto& b : in) avg.add(b.data());
    ASSERT_EQ(avg.length(), (len + k - 1) / k);
    std::vector<double> expect(avg.length(), 0.0), wsum(avg.length(), 0.0);
    for (int A = 0; A < avg.length(); ++A)
      for (int t = 0; t < len; ++t) {
        const double w = avg.weight(A, t);
        if (t / k != A) {
          ASSERT_EQ(w, 0.0);
        }
        for (const auto& b : in) expect[A] += w * b[t], wsum[A] += w;
      }
    const uint16_t* out = avg.finish();
    for (int A = 0; A < avg.length(); ++A) {
      ASSERT_NEAR(wsum[A], 1.0, 1e-12) << "k " << k << " len " << len << " A " << A;
      ASSERT_LE(std::abs(out[A] - expect[A]), 0.5 + 1e-9);
    }
  }
}

TEST(BeamAverager, ConstantBeamsStayExactAndFactorOneIsTheIdentity) {
  BeamAverager avg;
  std::vector<uint16_t> c(37, 54321);
  avg.begin(8, 37);
  for (int i = 0; i < 8; ++i) avg.add(c.data());
  const uint16_t* out = avg.finish();
  for (int A = 0; A < avg.length(); ++A) EXPECT_EQ(out[A], 54321);
  std::vector<uint16_t> r(19);
  for (int t = 0; t < 19; ++t) r[t] = uint16_t(t * 3001);
  avg.begin(1, 19);
  avg.add(r.data());
  out = avg.finish();
  for (int t = 0; t < 19; ++t) EXPECT_EQ(out[t], r[t]);
  EXPECT_EQ(avg.averaged_beams(), 2u);
  EXPECT_EQ(avg.input_beams(), 9u);
  EXPECT_THROW(avg.begin(0, 4), std::invalid_argument);
  avg.begin(2, 4);
  EXPECT_THROW(avg.finish(), std::logic_error);
  avg.add(r.data()), avg.add(r.data());
  EXPECT_THROW(avg.add(r.data()), std::logic_error);
}

TEST(BeamAverager, CellCoordinatesPutCellCentresOnIntegers) {
  for (int k : {1, 2, 4, 8})
    for (int n : {5, 16, 33}) {
      const int cells = level_length(n, k);
      for (int A = 0; A < cells; ++A) {
        const double centre = A * k + 0.5 * (k - 1);
        if (centre > n - 1) continue;  // the last, partial cell
        EXPECT_NEAR(level_coordinate(centre, k, n), A, 1e-12);
      }
      EXPECT_GE(level_coordinate(0.0, k, n), 0.0);
      EXPECT_LE(level_coordinate(n - 1.0, k, n), cells - 1.0);
    }
}

TEST(BeamAverager, BusCarryCountsLikeATransfer) {
  FastBus a(64, 16), b(64, 16);
  SkewedBuffer buf(64, 128);
  std::vector<uint16_t> beam(40, 7);
  a.transfer(beam.data(), 40, 5, buf, 3, 9);
  b.carry(beam.data(), 40, 5, 3 + 9);
  EXPECT_EQ(a.beams(), b.beams());
  EXPECT_EQ(a.transfers(), b.transfers());
  EXPECT_EQ(a.time_slices(), b.time_slices());
}

TEST(BeamAverager, AveragedSliceSampledAtCellCoordinatesKeepsLinearData) {
  // The fan reads an averaged slice at level_coordinate(position): on data linear in
  // (a, b), box averages are the data at the cell centres, so the bi-linear read at the
  // sample's cell coordinates returns the data at the sample's own position (inside the
  // full cells; a half-cell offset would be off by k / 2 voxels of slope).
  std::mt19937 rng(std::random_device{}());
  BeamAverager avg;
  for (int k : {2, 4, 8}) {
    const int na = 3 * k + int(rng() % (4 * k)), nb = 3 * k + int(rng() % (4 * k));
    auto value = [](double a, double b) { return 1000.0 + 300.0 * a + 170.0 * b; };
    std::vector<std::vector<uint16_t>> beams(nb, std::vector<uint16_t>(na));
    for (int b = 0; b < nb; ++b)
      for (int a = 0; a < na; ++a) beams[b][a] = uint16_t(value(a, b));
    const int ca = na / k, cb = nb / k;  // full cells
    std::vector<std::vector<uint16_t>> cells(level_length(nb, k));
    for (int B = 0; B < level_length(nb, k); ++B) {
      avg.begin(k, na);
      for (int b = B * k; b < std::min(nb, B * k + k); ++b) avg.add(beams[b].data());
      const uint16_t* out = avg.finish();
      cells[B].assign(out, out + avg.length());
    }
    for (int trial = 0; trial < 500; ++trial) {
      const double lo = 0.5 * (k - 1);
      const double qa = std::uniform_real_distribution<double>(lo, (ca - 1) * k + lo)(rng);
      const double qb = std::uniform_real_distribution<double>(lo, (cb - 1) * k + lo)(rng);
      const double A = level_coordinate(qa, k, na), B = level_coordinate(qb, k, nb);
      const int A0 = std::min(int(A), ca - 2), B0 = std::min(int(B), cb - 2);
      const double fa = A - A0, fb = B - B0;
      const double v = (1 - fa) * (1 - fb) * cells[B0][A0] + fa * (1 - fb) * cells[B0][A0 + 1] +
                       (1 - fa) * fb * cells[B0 + 1][A0] + fa * fb * cells[B0 + 1][A0 + 1];
      ASSERT_NEAR(v, value(qa, qb), 1.0) << "k " << k << " at (" << qa << ", " << qb << ")";
    }
  }
}
