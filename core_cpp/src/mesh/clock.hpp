// Stage timing of the mesh sort and renderer (milliseconds of wall clock).
#pragma once

#include <chrono>

namespace cube3::mesh::detail {

using Clock = std::chrono::steady_clock;
inline double ms_since(Clock::time_point t) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t).count();
}

}  // namespace cube3::mesh::detail
