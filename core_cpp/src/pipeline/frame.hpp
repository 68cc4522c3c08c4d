// Frame orchestration of the sim engine [Cube-3 §3, Figure 2]: for each ray set of the
// view (view_unit.hpp) and each of its PRPs in turn,
//   CFB beams --Fast Bus (shear)--> 2DSB buffer planes --> TRILIN (four rays of two
//   consecutive planes) --> ABC shader (above / below / current PRP sample buffers)
//   --> RPC cone (VCU operation of the mode) --> one value per lattice ray,
// and finally the 2D transformation of the lattice values onto the image.
// Everything the hardware would count is counted (Counters keys in frame.cpp).
#pragma once

#include "cube3/engine.hpp"
#include "cube3/thread_pool.hpp"
#include "volume/cfb.hpp"

namespace cube3::sim {

// Renders one frame from the CFB into rgba (height * width * 4, premultiplied, row 0
// at the top) and fills `counters`. With a pool, the PRPs of each ray set are split
// into contiguous spans rendered side by side; image and counters do not depend on
// the number of threads.
void render_frame(CFB& cfb, const VolumeDesc& desc, const RenderRequest& req, float* rgba, Counters& counters,
                  ThreadPool* pool = nullptr);

}  // namespace cube3::sim
