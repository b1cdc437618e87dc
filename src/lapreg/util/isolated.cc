#include "lapreg/util/isolated.h"

#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>

#include "lapreg/util/errors.h"

// Set by libFuzzer, called by a sanitizer's report: weak, so that builds without either link.
extern "C" void __sanitizer_set_death_callback(void (*callback)(void)) __attribute__((weak));

namespace lapreg {
namespace {

// The child's answer: one status byte, then the result or the message.
constexpr char kResult = 'R', kInputError = 'E', kOtherError = 'X';

bool WriteAll(int fd, const char* data, size_t n) {
  while (n > 0) {
    const ssize_t w = ::write(fd, data, n);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return false;
    data += w;
    n -= size_t(w);
  }
  return true;
}

size_t AddressSpaceInUse() {
  std::ifstream statm("/proc/self/statm");
  size_t pages = 0;
  statm >> pages;
  return pages * size_t(::sysconf(_SC_PAGESIZE));
}

[[noreturn]] void RunChild(int fd, const std::function<std::string()>& decode,
                           const IsolationLimits& limits) {
  // A crash ends the child, silently: the handlers it inherited (a sanitizer's, a fuzzer's)
  // would report it as the parent's own.
  for (int sig : {SIGSEGV, SIGBUS, SIGABRT, SIGFPE, SIGILL}) ::signal(sig, SIG_DFL);
  if (__sanitizer_set_death_callback) __sanitizer_set_death_callback(nullptr);
  // Bound the address space the decoder may add (a sanitizer's reserved shadow counts in the
  // parent's share), and its time.
  const rlim_t cap = rlim_t(AddressSpaceInUse() + limits.memory_bytes);
  const struct rlimit as = {cap, cap};
  ::setrlimit(RLIMIT_AS, &as);
  ::alarm(unsigned(limits.seconds));
  std::string answer;
  try {
    answer = kResult + decode();
  } catch (const InputError& e) {
    answer = kInputError + std::string(e.what());
  } catch (const std::exception& e) {
    answer = kOtherError + std::string(e.what());
  } catch (...) {
    answer = std::string(1, kOtherError);
  }
  ::_exit(WriteAll(fd, answer.data(), answer.size()) ? 0 : 3);
}

}  // namespace

std::string RunIsolated(const std::filesystem::path& file,
                        const std::function<std::string()>& decode, const IsolationLimits& limits) {
  int fds[2];
  if (::pipe(fds) != 0) FailInput(file, std::string("cannot read: pipe: ") + std::strerror(errno));
  const pid_t pid = ::fork();
  if (pid < 0) {
    ::close(fds[0]);
    ::close(fds[1]);
    FailInput(file, std::string("cannot read: fork: ") + std::strerror(errno));
  }
  if (pid == 0) {
    ::close(fds[0]);
    RunChild(fds[1], decode, limits);
  }
  ::close(fds[1]);
  std::string answer;
  char buf[1 << 16];
  for (;;) {
    const ssize_t n = ::read(fds[0], buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    answer.append(buf, size_t(n));
  }
  ::close(fds[0]);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
#if defined(__clang__)
  // LLVM's OpenMP runtime (clang builds: scripts/fuzz) registers each process it runs in under
  // /dev/shm and unregisters at exit, which a child's _exit or crash skips.
  ::unlink(
      ("/dev/shm/__KMP_REGISTERED_LIB_" + std::to_string(pid) + "_" + std::to_string(::getuid()))
          .c_str());
#endif
  if (WIFSIGNALED(status)) {
    const int sig = WTERMSIG(status);
    FailInput(file,
              sig == SIGALRM
                  ? "malformed: reading it took over " + std::to_string(limits.seconds) + " s"
                  : "malformed: its reader crashed on it (signal " + std::to_string(sig) + ")");
  }
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0 || answer.empty())
    FailInput(file, "malformed: its reader failed on it (out of memory or aborted)");
  if (answer[0] == kInputError) throw InputError(answer.substr(1));
  if (answer[0] == kOtherError)
    FailInput(file, "malformed: " + (answer.size() > 1 ? answer.substr(1) : "unreadable"));
  return answer.substr(1);
}

}  // namespace lapreg
