// Buffers a mesh keeps between frames (the sort's SortScratch, the renderer's
// RenderScratch), so a steady frame allocates, and the kernel zeroes, nothing big: a
// frame takes the kept set from its slot (a new set when another frame holds it) and
// gives it back at the end. `fresh_env` names the variable whose value "fresh" makes
// every frame use a new set (the A/B of the reuse).
#pragma once

#include <cstdlib>
#include <memory>
#include <mutex>
#include <string_view>

namespace cube3::mesh::detail {

inline bool fresh_buffers(const char* fresh_env) {
  const char* e = std::getenv(fresh_env);
  return e != nullptr && std::string_view(e) == "fresh";
}

template <class T>
std::shared_ptr<T> take_kept(std::mutex& mu, std::shared_ptr<T>& slot, const char* fresh_env) {
  if (!fresh_buffers(fresh_env)) {
    const std::lock_guard<std::mutex> lock(mu);
    if (slot) return std::move(slot);
  }
  return std::make_shared<T>();
}

template <class T>
void give_back_kept(std::mutex& mu, std::shared_ptr<T>& slot, std::shared_ptr<T> s, const char* fresh_env) {
  if (fresh_buffers(fresh_env)) return;
  const std::lock_guard<std::mutex> lock(mu);
  if (!slot) slot = std::move(s);
}

}  // namespace cube3::mesh::detail
