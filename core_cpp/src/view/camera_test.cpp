#include "cube3/camera.hpp"

#include <gtest/gtest.h>

using namespace cube3;

TEST(CameraRays, ParallelPixelCentresFallOnVoxelCentres) {
  // 8 x 4 image of a volume whose x runs 0..7 and y 0..3, looking down -z.
  Camera c;
  c.position = {3.5, 1.5, 10};
  c.focal_point = {3.5, 1.5, 0};
  c.view_up = {0, 1, 0};
  c.parallel_projection = true;
  c.parallel_scale = 2.0;
  CameraRays rays(c, 8, 4);
  Ray r = rays.ray(0, 0);  // top-left pixel: x = 0, y = 3 (row 0 is the top)
  EXPECT_NEAR(r.origin.x, 0.0, 1e-12);
  EXPECT_NEAR(r.origin.y, 3.0, 1e-12);
  EXPECT_NEAR(r.dir.z, -1.0, 1e-12);
  r = rays.ray(3, 7);
  EXPECT_NEAR(r.origin.x, 7.0, 1e-12);
  EXPECT_NEAR(r.origin.y, 0.0, 1e-12);
}

TEST(CameraRays, PerspectiveCentreRayIsTheViewDirection) {
  Camera c;
  c.position = {0, 0, 5};
  c.view_angle = 30;
  CameraRays rays(c, 3, 3);
  Ray r = rays.ray(1, 1);
  EXPECT_NEAR(r.dir.z, -1.0, 1e-12);
  // Top edge of the image is at tan(15 deg) above the axis.
  Ray top = rays.ray(-0.5, 1);
  EXPECT_NEAR(top.dir.y / -top.dir.z, std::tan(15 * M_PI / 180), 1e-12);
}

TEST(Camera, ValidateNamesTheBadField) {
  Camera c;
  c.view_up = {0, 0, 1};  // parallel to the view direction
  try {
    c.validate();
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("view_up"), std::string::npos);
  }
  c = Camera();
  c.position.x = NAN;
  EXPECT_THROW(c.validate(), std::invalid_argument);
}

TEST(Box, ClosedBoxIntersection) {
  double t0, t1;
  EXPECT_TRUE(intersect_box({{0, 0, 5}, {0, 0, -1}}, {0, 0, 0}, {1, 1, 1}, t0, t1));  // along an edge
  EXPECT_DOUBLE_EQ(t0, 4.0);
  EXPECT_DOUBLE_EQ(t1, 5.0);
  EXPECT_FALSE(intersect_box({{2, 0, 5}, {0, 0, -1}}, {0, 0, 0}, {1, 1, 1}, t0, t1));
}
