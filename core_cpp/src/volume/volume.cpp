// Double-buffered volume memory (cube3/volume.hpp).
#include "cube3/volume.hpp"

#include <algorithm>
#include <atomic>
#include <cstring>
#include <new>
#include <sstream>
#include <stdexcept>

#include <sys/mman.h>

namespace cube3 {
namespace {

// Voxel buffers of 2 MB and more start on a 2 MB boundary and are advised for transparent
// huge pages (Linux, THP "madvise" mode), before the first write touches them: the fast
// engine's gathers jump between z-slices (512 KB apart for 512^2 uint16), so with 4 KB pages
// nearly every sample's cell costs TLB misses, and a page walk under virtualisation is
// dear. The same memory, no copy; where THP is off the advice is ignored. Smaller ones are
// page-aligned: every state can be written with O_DIRECT (a recorder writes a device buffer).
constexpr size_t kHugePage = size_t(2) << 20;
constexpr size_t kPage = 4096;

std::shared_ptr<std::byte[]> allocate(size_t bytes) {
  const size_t align = bytes >= kHugePage ? kHugePage : kPage;
  void* p = ::operator new[](bytes ? bytes : 1, std::align_val_t(align));
#ifdef MADV_HUGEPAGE
  if (align == kHugePage) (void)madvise(p, bytes, MADV_HUGEPAGE);
#endif
  return std::shared_ptr<std::byte[]>(static_cast<std::byte*>(p),
                                      [align](std::byte* q) { ::operator delete[](q, std::align_val_t(align)); });
}

// Only the volume holds this state (no render's snapshot, no caller's buffer).
bool unshared(const std::shared_ptr<VolumeData>& d) { return d && d.use_count() == 1 && d->storage.use_count() == 1; }

// Copies box `b` from src to dst (both full volumes of desc).
void copy_box(const VolumeDesc& d, const std::byte* src, std::byte* dst, const Box& b) {
  const size_t es = dtype_size(d.dtype);
  const size_t row = size_t(b.x1 - b.x0) * es;
  for (int z = b.z0; z < b.z1; ++z)
    for (int y = b.y0; y < b.y1; ++y) {
      const size_t off = ((size_t(z) * d.ny + y) * d.nx + b.x0) * es;
      std::memcpy(dst + off, src + off, row);
    }
}

// The parts of box a outside box b, as at most six disjoint boxes.
void subtract_box(const Box& a, const Box& b, std::vector<Box>& out) {
  const Box i{std::max(a.x0, b.x0), std::max(a.y0, b.y0), std::max(a.z0, b.z0),
              std::min(a.x1, b.x1), std::min(a.y1, b.y1), std::min(a.z1, b.z1)};
  if (i.empty()) {
    out.push_back(a);
    return;
  }
  auto keep = [&out](const Box& q) {
    if (!q.empty()) out.push_back(q);
  };
  keep(Box{a.x0, a.y0, a.z0, a.x1, a.y1, i.z0});  // below the overlap in z
  keep(Box{a.x0, a.y0, i.z1, a.x1, a.y1, a.z1});  // above it
  keep(Box{a.x0, a.y0, i.z0, a.x1, i.y0, i.z1});  // in its z range: before it in y
  keep(Box{a.x0, i.y1, i.z0, a.x1, a.y1, i.z1});  // after it in y
  keep(Box{a.x0, i.y0, i.z0, i.x0, i.y1, i.z1});  // in its z and y range: before it in x
  keep(Box{i.x1, i.y0, i.z0, a.x1, i.y1, i.z1});  // after it in x
}

}  // namespace

void VolumeDesc::validate() const {
  if (nx <= 0 || ny <= 0 || nz <= 0) {
    std::ostringstream m;
    m << "volume dims (nz, ny, nx) = (" << nz << ", " << ny << ", " << nx << ") must all be positive";
    throw std::invalid_argument(m.str());
  }
  if (double(nx) * ny * nz * dtype_size(dtype) > double(kMaxVolumeBytes)) {
    std::ostringstream m;
    m << "volume of " << nz << " x " << ny << " x " << nx << " " << dtype_name(dtype) << " exceeds the device limit of "
      << (kMaxVolumeBytes >> 30) << " GiB";
    throw std::invalid_argument(m.str());
  }
  for (int i = 0; i < 3; ++i)
    if (!std::isfinite(spacing[i]) || spacing[i] <= 0.0)
      throw std::invalid_argument("volume spacing must be finite and positive");
  if (!finite(origin)) throw std::invalid_argument("volume origin must be finite");
}

double VolumeData::at(int x, int y, int z) const {
  const size_t i = (size_t(z) * desc.ny + y) * desc.nx + x;
  switch (desc.dtype) {
    case DType::U8: return as<uint8_t>()[i];
    case DType::U16: return as<uint16_t>()[i];
    case DType::F32: return as<float>()[i];
  }
  return 0.0;
}

namespace {
std::atomic<uint64_t> next_volume_id{1};
}

Volume::Volume(const VolumeDesc& desc) : desc_(desc), id_(next_volume_id++) {
  desc_.validate();
  init_front();
  std::memset(front_->storage.get(), 0, desc_.bytes());
}

Volume::Volume(const VolumeDesc& desc, const void* data, size_t bytes) : desc_(desc), id_(next_volume_id++) {
  desc_.validate();
  if (bytes != desc_.bytes()) {
    std::ostringstream m;
    m << "volume of " << desc_.nz << " x " << desc_.ny << " x " << desc_.nx << " " << dtype_name(desc_.dtype)
      << " needs " << desc_.bytes() << " bytes, got " << bytes;
    throw std::invalid_argument(m.str());
  }
  init_front();
  std::memcpy(front_->storage.get(), data, bytes);
}

void Volume::init_front() {
  front_ = std::make_shared<VolumeData>();
  front_->volume_id = id_;
  front_->desc = desc_;
  front_->version = 1;
  front_->storage = allocate(desc_.bytes());
  front_->dirty = {Box{0, 0, 0, desc_.nx, desc_.ny, desc_.nz}};
}

size_t Volume::bytes_held() const {
  std::lock_guard<std::mutex> lock(mu_);
  return (size_t(bool(front_)) + size_t(bool(back_)) + size_t(bool(spare_))) * desc_.bytes();
}

void Volume::prepare_back_locked(std::unique_lock<std::mutex>&) {
  if (back_) return;
  // Reuse the previous front once no render holds it; otherwise take fresh memory. Either
  // way the back buffer lags the front in `back_stale_`, which commit() fills from the front
  // except where this round's writes cover it: a write that replaces the whole volume (or
  // the slab a scanner sends) then costs one copy of its bytes, not two.
  if (unshared(spare_)) {
    back_ = std::move(spare_);
    back_stale_ = std::move(spare_stale_);
  } else {
    back_ = std::make_shared<VolumeData>();
    back_->desc = desc_;
    back_->storage = allocate(desc_.bytes());
    back_stale_ = {Box{0, 0, 0, desc_.nx, desc_.ny, desc_.nz}};
  }
  spare_.reset();
  spare_stale_.clear();
}

void Volume::write(const void* data, size_t bytes) {
  write_brick(Box{0, 0, 0, desc_.nx, desc_.ny, desc_.nz}, data, bytes);
}

void Volume::write_slab(int z0, int nz, const void* data, size_t bytes) {
  if (z0 < 0 || nz <= 0 || z0 + nz > desc_.nz) {
    std::ostringstream m;
    m << "slab z0 = " << z0 << ", nz = " << nz << " is outside the volume's " << desc_.nz << " cross-sections";
    throw std::invalid_argument(m.str());
  }
  write_brick(Box{0, 0, z0, desc_.nx, desc_.ny, z0 + nz}, data, bytes);
}

void Volume::write_brick(const Box& b, const void* data, size_t bytes) {
  if (b.x0 < 0 || b.y0 < 0 || b.z0 < 0 || b.x1 > desc_.nx || b.y1 > desc_.ny || b.z1 > desc_.nz || b.empty()) {
    std::ostringstream m;
    m << "brick [" << b.x0 << ":" << b.x1 << ", " << b.y0 << ":" << b.y1 << ", " << b.z0 << ":" << b.z1
      << "] is empty or outside the volume (" << desc_.nx << ", " << desc_.ny << ", " << desc_.nz << ")";
    throw std::invalid_argument(m.str());
  }
  const size_t es = dtype_size(desc_.dtype);
  const size_t bw = size_t(b.x1 - b.x0), bh = size_t(b.y1 - b.y0), bd = size_t(b.z1 - b.z0);
  if (bytes != bw * bh * bd * es) {
    std::ostringstream m;
    m << "brick of " << bd << " x " << bh << " x " << bw << " " << dtype_name(desc_.dtype) << " needs "
      << bw * bh * bd * es << " bytes, got " << bytes;
    throw std::invalid_argument(m.str());
  }
  std::unique_lock<std::mutex> lock(mu_);
  prepare_back_locked(lock);
  auto* dst = back_->storage.get();
  const auto* src = static_cast<const std::byte*>(data);
  for (size_t z = 0; z < bd; ++z)
    for (size_t y = 0; y < bh; ++y) {
      const size_t off = (((b.z0 + z) * desc_.ny + (b.y0 + y)) * desc_.nx + b.x0) * es;
      std::memcpy(dst + off, src + (z * bh + y) * bw * es, bw * es);
    }
  pending_.push_back(b);
}

void Volume::commit() {
  std::unique_lock<std::mutex> lock(mu_);
  if (!back_) return;
  // Bring what this round did not write up to the front's state.
  std::vector<Box> stale = std::move(back_stale_), rest;
  for (const Box& w : pending_) {
    rest.clear();
    for (const Box& q : stale) subtract_box(q, w, rest);
    stale.swap(rest);
  }
  for (const Box& q : stale) copy_box(desc_, front_->storage.get(), back_->storage.get(), q);
  back_stale_.clear();
  back_->desc = desc_;
  back_->volume_id = id_;
  back_->parent_version = front_->version;
  back_->version = front_->version + 1;
  back_->dirty = pending_;
  spare_ = std::move(front_);
  spare_stale_ = std::move(pending_);
  pending_.clear();
  front_ = std::move(back_);
  back_.reset();
}

std::shared_ptr<std::byte[]> Volume::take_buffer() {
  std::shared_ptr<VolumeData> old;  // released after the lock
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (unshared(spare_)) {
      old = std::move(spare_);
      spare_stale_.clear();
      return std::move(old->storage);
    }
  }
  return allocate(desc_.bytes());
}

void Volume::commit_buffer(std::shared_ptr<std::byte[]> buf) {
  if (!buf) throw std::invalid_argument("commit_buffer: no buffer");
  auto next = std::make_shared<VolumeData>();
  next->desc = desc_;
  next->volume_id = id_;
  next->storage = std::move(buf);
  const Box all{0, 0, 0, desc_.nx, desc_.ny, desc_.nz};
  next->dirty = {all};
  std::shared_ptr<VolumeData> dropped_back, dropped;  // released after the lock
  std::lock_guard<std::mutex> lock(mu_);
  next->parent_version = front_->version;
  next->version = front_->version + 1;
  dropped_back = std::move(back_);
  pending_.clear();
  back_stale_.clear();
  dropped = std::move(spare_);
  spare_ = std::move(front_);
  spare_stale_ = {all};
  front_ = std::move(next);
}

std::shared_ptr<const VolumeData> Volume::snapshot() const {
  std::lock_guard<std::mutex> lock(mu_);
  return front_;
}

bool Volume::has_pending_writes() const {
  std::lock_guard<std::mutex> lock(mu_);
  return !pending_.empty();
}

}  // namespace cube3
