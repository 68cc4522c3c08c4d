// A mesh built point by point and cell by cell, for the mesh units' tests.
#pragma once

#include <cstdint>
#include <vector>

#include "cube3/mesh.hpp"

namespace cube3::mesh {

struct Built {
  std::vector<double> pts, sc;
  std::vector<uint8_t> types;
  std::vector<int64_t> offs{0}, conn;
  void point(double x, double y, double z) {
    pts.insert(pts.end(), {x, y, z});
    sc.push_back(x + 2 * y + 3 * z);
  }
  void cell(uint8_t t, std::vector<int64_t> ids) {
    types.push_back(t);
    conn.insert(conn.end(), ids.begin(), ids.end());
    offs.push_back(int64_t(conn.size()));
  }
  Mesh make() const {
    return Mesh({pts.data(), pts.size()}, {sc.data(), sc.size()}, {types.data(), types.size()},
                {offs.data(), offs.size()}, {conn.data(), conn.size()});
  }
};

}  // namespace cube3::mesh
