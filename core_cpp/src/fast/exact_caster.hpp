// The exact caster (fast/exact_caster.cpp): docs/conventions.md in double precision,
// sample for sample. The fast engine's correctness baseline and its path for 2D
// transfer functions.
#pragma once

#include "cube3/engine.hpp"
#include "cube3/thread_pool.hpp"

namespace cube3 {

void render_exact(ThreadPool& pool, const VolumeData& volume, const RenderRequest& request, float* rgba,
                  Counters& counters);

}  // namespace cube3
