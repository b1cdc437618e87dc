// Small helpers for the JSON files lapreg writes.
#pragma once

#include <cmath>
#include <nlohmann/json.hpp>

namespace lapreg {

/// JSON has no NaN or infinity: a number, or null where `x` is not finite.
inline nlohmann::json NumberOrNull(double x) {
  return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json();
}

}  // namespace lapreg
