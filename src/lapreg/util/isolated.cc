#include "lapreg/util/isolated.h"

#include <signal.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <fstream>

#include "lapreg/util/errors.h"

// Set by libFuzzer, called by a sanitizer's report: weak, so that builds without either link.
extern "C" void __sanitizer_set_death_callback(void (*callback)(void)) __attribute__((weak));

namespace lapreg {
namespace {

// The child's answer: one status byte, then the result or the message.
constexpr char kResult = 'R', kInputError = 'E', kOtherError = 'X';

// Messages on the socket: their length (8 bytes), then their bytes. MSG_NOSIGNAL: a child that
// died makes a send fail, not kill lapreg with SIGPIPE.
bool SendAll(int fd, const char* data, size_t n) {
  while (n > 0) {
    const ssize_t w = ::send(fd, data, n, MSG_NOSIGNAL);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return false;
    data += w;
    n -= size_t(w);
  }
  return true;
}

bool ReceiveAll(int fd, char* data, size_t n) {
  while (n > 0) {
    const ssize_t r = ::recv(fd, data, n, 0);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) return false;
    data += r;
    n -= size_t(r);
  }
  return true;
}

bool SendMessage(int fd, const std::string& m) {
  const uint64_t n = m.size();
  return SendAll(fd, reinterpret_cast<const char*>(&n), sizeof n) &&
         SendAll(fd, m.data(), m.size());
}

bool ReceiveMessage(int fd, std::string& m) {
  uint64_t n = 0;
  if (!ReceiveAll(fd, reinterpret_cast<char*>(&n), sizeof n)) return false;
  try {
    m.resize(n);
  } catch (const std::exception&) {
    return false;
  }
  return ReceiveAll(fd, m.data(), n);
}

size_t AddressSpaceInUse() {
  std::ifstream statm("/proc/self/statm");
  size_t pages = 0;
  statm >> pages;
  return pages * size_t(::sysconf(_SC_PAGESIZE));
}

[[noreturn]] void Serve(int fd, const IsolatedDecoder::Decode& decode,
                        const IsolationLimits& limits) {
  // A crash or the time limit ends the child, silently: the handlers it inherited (a
  // sanitizer's, libFuzzer's for SIGALRM) would report it as the parent's own.
  for (int sig : {SIGSEGV, SIGBUS, SIGABRT, SIGFPE, SIGILL, SIGALRM}) ::signal(sig, SIG_DFL);
  if (__sanitizer_set_death_callback) __sanitizer_set_death_callback(nullptr);
  // Bound the address space the decoder may add (a sanitizer's reserved shadow counts in the
  // parent's share), and each call's time.
  const rlim_t cap = rlim_t(AddressSpaceInUse() + limits.memory_bytes);
  const struct rlimit as = {cap, cap};
  ::setrlimit(RLIMIT_AS, &as);
  std::string request;
  while (ReceiveMessage(fd, request)) {  // until the parent closes its end
    ::alarm(unsigned(limits.seconds));
    std::string answer;
    try {
      answer = kResult + decode(request);
    } catch (const InputError& e) {
      answer = kInputError + std::string(e.what());
    } catch (const std::exception& e) {
      answer = kOtherError + std::string(e.what());
    } catch (...) {
      answer = std::string(1, kOtherError);
    }
    ::alarm(0);
    if (!SendMessage(fd, answer)) ::_exit(3);
  }
  ::_exit(0);
}

}  // namespace

IsolatedDecoder::IsolatedDecoder(Decode decode, IsolationLimits limits)
    : decode_(std::move(decode)), limits_(limits) {}

IsolatedDecoder::~IsolatedDecoder() { Stop(); }

void IsolatedDecoder::Start(const std::filesystem::path& file) {
  int fds[2];
  if (::socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, fds) != 0)
    FailInput(file, std::string("cannot read: socketpair: ") + std::strerror(errno));
  const pid_t pid = ::fork();
  if (pid < 0) {
    ::close(fds[0]);
    ::close(fds[1]);
    FailInput(file, std::string("cannot read: fork: ") + std::strerror(errno));
  }
  if (pid == 0) {
    ::close(fds[0]);
    Serve(fds[1], decode_, limits_);
  }
  ::close(fds[1]);
  pid_ = pid;
  socket_ = fds[0];
}

int IsolatedDecoder::Stop() {
  if (pid_ < 0) return 0;
  ::close(socket_);  // the child's loop ends
  int status = 0;
  while (::waitpid(pid_, &status, 0) < 0 && errno == EINTR) {
  }
#if defined(__clang__)
  // LLVM's OpenMP runtime (clang builds: scripts/fuzz) registers each process it runs in under
  // /dev/shm and unregisters at exit, which a child's _exit or crash skips.
  ::unlink(
      ("/dev/shm/__KMP_REGISTERED_LIB_" + std::to_string(pid_) + "_" + std::to_string(::getuid()))
          .c_str());
#endif
  pid_ = socket_ = -1;
  return status;
}

std::string IsolatedDecoder::Run(const std::filesystem::path& file, const std::string& request) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (pid_ < 0) Start(file);
  std::string answer;
  if (!SendMessage(socket_, request) || !ReceiveMessage(socket_, answer) || answer.empty()) {
    // The child ended during the call: how, says its status.
    const int status = Stop();
    if (WIFSIGNALED(status)) {
      const int sig = WTERMSIG(status);
      FailInput(file,
                sig == SIGALRM
                    ? "malformed: reading it took over " + std::to_string(limits_.seconds) + " s"
                    : "malformed: its reader crashed on it (signal " + std::to_string(sig) + ")");
    }
    FailInput(file, "malformed: its reader failed on it (out of memory or aborted)");
  }
  if (answer[0] == kResult) return answer.substr(1);
  // lapreg's own refusal leaves the decoder as it was; any other exception (a decoder's own, an
  // allocation beyond the limit) may not, and the next call starts from a fresh child.
  if (answer[0] == kInputError) throw InputError(answer.substr(1));
  Stop();
  FailInput(file, "malformed: " + (answer.size() > 1 ? answer.substr(1) : "unreadable"));
}

std::string RunIsolated(const std::filesystem::path& file,
                        const std::function<std::string()>& decode, const IsolationLimits& limits) {
  IsolatedDecoder child([&](const std::string&) { return decode(); }, limits);
  return child.Run(file, "");
}

}  // namespace lapreg
