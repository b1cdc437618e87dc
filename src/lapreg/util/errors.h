// Errors in what a user gave lapreg (a file, a flag, a value). The CLI reports one as a single
// line "lapreg: <what>: <problem>" on stderr and exits with code 2; library callers catch it.
#pragma once

#include <filesystem>
#include <stdexcept>
#include <string>

namespace lapreg {

class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Throws InputError("<what>: <problem>"); `what` names the file or flag at fault.
[[noreturn]] inline void FailInput(const std::string& what, const std::string& problem) {
  throw InputError(what + ": " + problem);
}
[[noreturn]] inline void FailInput(const char* what, const std::string& problem) {
  throw InputError(std::string(what) + ": " + problem);
}
[[noreturn]] inline void FailInput(const std::filesystem::path& file, const std::string& problem) {
  throw InputError(file.string() + ": " + problem);
}

}  // namespace lapreg
