#include "lapreg/net/precision.h"

#include <ATen/autocast_mode.h>
#include <torch/version.h>

namespace lapreg {
namespace {

// LibTorch 2.4 replaced the per-device functions by ones taking the device type.
#if TORCH_VERSION_MAJOR > 2 || (TORCH_VERSION_MAJOR == 2 && TORCH_VERSION_MINOR >= 4)
bool IsEnabled(c10::DeviceType t) { return at::autocast::is_autocast_enabled(t); }
void SetEnabled(c10::DeviceType t, bool on) { at::autocast::set_autocast_enabled(t, on); }
at::ScalarType GetDtype(c10::DeviceType t) { return at::autocast::get_autocast_dtype(t); }
void SetDtype(c10::DeviceType t, at::ScalarType d) { at::autocast::set_autocast_dtype(t, d); }
#else
bool IsEnabled(c10::DeviceType t) {
  return t == c10::kCPU ? at::autocast::is_cpu_enabled() : at::autocast::is_enabled();
}
void SetEnabled(c10::DeviceType t, bool on) {
  t == c10::kCPU ? at::autocast::set_cpu_enabled(on) : at::autocast::set_enabled(on);
}
at::ScalarType GetDtype(c10::DeviceType t) {
  return t == c10::kCPU ? at::autocast::get_autocast_cpu_dtype()
                        : at::autocast::get_autocast_gpu_dtype();
}
void SetDtype(c10::DeviceType t, at::ScalarType d) {
  t == c10::kCPU ? at::autocast::set_autocast_cpu_dtype(d)
                 : at::autocast::set_autocast_gpu_dtype(d);
}
#endif

}  // namespace

Bf16Scope::Bf16Scope(bool enabled, const torch::Device& device)
    : enabled_(enabled), type_(device.type()) {
  if (!enabled_) return;
  was_enabled_ = IsEnabled(type_);
  was_dtype_ = GetDtype(type_);
  SetEnabled(type_, true);
  SetDtype(type_, at::kBFloat16);
  at::autocast::increment_nesting();
}

Bf16Scope::~Bf16Scope() {
  if (!enabled_) return;
  if (at::autocast::decrement_nesting() == 0) at::autocast::clear_cache();
  SetEnabled(type_, was_enabled_);
  SetDtype(type_, was_dtype_);
}

}  // namespace lapreg
