#include "lapreg/net/checkpoint.h"

#include <sstream>

#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/isolated.h"

namespace fs = std::filesystem;

namespace lapreg {
namespace {
constexpr int kFormatVersion = 1;

torch::serialize::InputArchive OpenArchive(const fs::path& path) {
  ReadFileOrFail(path);  // existence and readability, with our message
  // LibTorch's loader crashed on damaged files (its TorchScript type parser recursing without
  // end): a child process loads the file first (util/isolated.h; one child for the process, as
  // a resumed run or the fuzzer opens many), and the parent's loading of the same bytes then
  // repeats one that ended well.
  static IsolatedDecoder probe([](const std::string& file) {
    at::set_num_threads(1);  // the child has none of the parent's OpenMP workers
    try {
      torch::serialize::InputArchive archive;
      archive.load_from(file);
    } catch (const std::exception&) {
      FailInput(file, "not a lapreg checkpoint (unreadable or corrupt)");
    }
    return std::string();
  });
  probe.Run(path, path.string());
  torch::serialize::InputArchive archive;
  try {
    archive.load_from(path.string());
  } catch (const std::exception&) {
    FailInput(path, "not a lapreg checkpoint (unreadable or corrupt)");
  }
  return archive;
}

// A damaged archive throws c10::Error from its zip reader, and TorchScript's own errors from
// its type parser: both become the file's InputError.
template <typename F>
auto Reading(const fs::path& path, const std::string& problem, F&& read) {
  try {
    return read();
  } catch (const InputError&) {
    throw;
  } catch (const std::exception& e) {
    std::string what = e.what();
    FailInput(path, problem + ": " + what.substr(0, what.find('\n')));
  }
}
}  // namespace

void SaveCheckpoint(const fs::path& path, const CheckpointMeta& meta, torch::nn::Module& model,
                    torch::optim::Optimizer* optimizer, const TensorMap& tensors) {
  WriteFileAtomic(path, SerializeCheckpoint(meta, model, optimizer, tensors));
}

std::string SerializeCheckpoint(const CheckpointMeta& meta, torch::nn::Module& model,
                                torch::optim::Optimizer* optimizer, const TensorMap& tensors) {
  torch::serialize::OutputArchive archive;
  const nlohmann::json header = {
      {"format", "lapreg-checkpoint"},  {"version", kFormatVersion}, {"kind", meta.kind},
      {"config", meta.config.ToJson()}, {"step", meta.step},         {"extra", meta.extra}};
  archive.write("lapreg_meta", c10::IValue(header.dump()));
  torch::serialize::OutputArchive weights;
  model.save(weights);
  archive.write("model", weights);
  if (optimizer) {
    torch::serialize::OutputArchive state;
    optimizer->save(state);
    archive.write("optimizer", state);
  }
  if (!tensors.empty()) {
    torch::serialize::OutputArchive extra;
    std::vector<std::string> names;
    for (const auto& [name, t] : tensors) {
      extra.write(name, t, /*is_buffer=*/true);
      names.push_back(name);
    }
    extra.write("names", c10::IValue(nlohmann::json(names).dump()));
    archive.write("tensors", extra);
  }
  std::ostringstream bytes;
  archive.save_to(bytes);
  return bytes.str();
}

CheckpointReader::CheckpointReader(const fs::path& path, const std::string& kind)
    : path_(path), archive_(OpenArchive(path)) {
  c10::IValue value;
  if (!Reading(path, "not a lapreg checkpoint (corrupt)",
               [&] { return archive_.try_read("lapreg_meta", value); }) ||
      !value.isString())
    FailInput(path, "not a lapreg checkpoint (no header)");
  const auto j = nlohmann::json::parse(value.toStringRef(), nullptr, false);
  if (j.is_discarded() || j.value("format", "") != "lapreg-checkpoint")
    FailInput(path, "not a lapreg checkpoint (bad header)");
  if (j.value("version", 0) != kFormatVersion)
    FailInput(path, "checkpoint format version " + std::to_string(j.value("version", 0)) +
                        ", this lapreg reads " + std::to_string(kFormatVersion));
  try {
    meta_.kind = j.value("kind", "");
    if (!kind.empty() && meta_.kind != kind)
      FailInput(path, "is a '" + meta_.kind + "' checkpoint, expected '" + kind + "'");
    meta_.config = NetConfig::FromJson(j.at("config"), path.string());
    meta_.step = j.value("step", int64_t{0});
    meta_.extra = j.value("extra", nlohmann::json::object());
  } catch (const nlohmann::json::exception&) {
    // A field of the wrong type, or a missing config.
    FailInput(path, "not a lapreg checkpoint (bad header)");
  }
  // A damaged header could ask for gigabytes of network, built before its weights are read: the
  // file must hold the trunk's weights, at two bytes each (bfloat16) at least.
  const int64_t parameters = TrunkParameters(meta_.config);
  const auto bytes = int64_t(fs::file_size(path));
  if (2 * parameters > bytes)
    FailInput(path, "header asks for a network of " + std::to_string(parameters) +
                        " parameters, more than the file's " + std::to_string(bytes) +
                        " bytes hold");
}

CheckpointMeta ReadCheckpointMeta(const fs::path& path, const std::string& kind) {
  return CheckpointReader(path, kind).meta();
}

void CheckpointReader::Load(torch::nn::Module& model, torch::optim::Optimizer* optimizer) {
  // Module::load adopts whatever shapes the file holds; compare them with the network's.
  std::vector<std::pair<std::string, std::vector<int64_t>>> expected;
  for (const auto& p : model.named_parameters())
    expected.emplace_back(p.key(), p.value().sizes().vec());
  Reading(path_, "weights do not fit the network", [&] {
    torch::serialize::InputArchive weights;
    archive_.read("model", weights);
    model.load(weights);
    const auto loaded = model.named_parameters();
    for (const auto& [name, sizes] : expected)
      if (loaded[name].sizes().vec() != sizes)
        FailInput(path_, "weights do not fit the network: '" + name + "' has shape " +
                             c10::str(loaded[name].sizes()) + ", expected " + c10::str(sizes));
    if (optimizer) {
      torch::serialize::InputArchive state;
      archive_.read("optimizer", state);
      optimizer->load(state);
    }
  });
}

TensorMap CheckpointReader::Tensors() {
  return Reading(path_, "checkpoint tensors unreadable", [&] {
    torch::serialize::InputArchive extra;
    TensorMap out;
    if (!archive_.try_read("tensors", extra)) return out;
    c10::IValue names;
    if (!extra.try_read("names", names) || !names.isString())
      FailInput(path_, "checkpoint tensors have no index");
    const auto index = nlohmann::json::parse(names.toStringRef(), nullptr, false);
    if (!index.is_array()) FailInput(path_, "checkpoint tensors have a bad index");
    for (const auto& entry : index) {
      if (!entry.is_string()) FailInput(path_, "checkpoint tensors have a bad index");
      const std::string name = entry;
      torch::Tensor t;
      if (!extra.try_read(name, t, /*is_buffer=*/true))
        FailInput(path_, "checkpoint lacks tensor '" + name + "'");
      out[name] = t;
    }
    return out;
  });
}

Policy LoadPolicy(const std::filesystem::path& checkpoint, const torch::Device& device) {
  CheckpointReader file(checkpoint, "");
  return LoadPolicy(file, device);
}

Policy LoadPolicy(CheckpointReader& file, const torch::Device& device) {
  const CheckpointMeta& meta = file.meta();
  Policy policy(meta.config);
  if (meta.kind == "pose_regressor") {
    PoseRegressor regressor(meta.config);
    file.Load(*regressor, nullptr);
    policy->WarmStart(regressor);
  } else if (meta.kind == "policy") {
    file.Load(*policy, nullptr);
  } else {
    FailInput(file.path(), "is a '" + meta.kind + "' checkpoint, expected a policy or an encoder");
  }
  policy->to(device);
  policy->eval();
  return policy;
}

void MoveTraining(torch::nn::Module& model, torch::optim::Adam& optimizer,
                  const torch::Device& device) {
  model.to(device);
  for (auto& [key, state] : optimizer.state()) {
    auto& adam = static_cast<torch::optim::AdamParamState&>(*state);
    adam.exp_avg(adam.exp_avg().to(device));
    adam.exp_avg_sq(adam.exp_avg_sq().to(device));
  }
}

}  // namespace lapreg
