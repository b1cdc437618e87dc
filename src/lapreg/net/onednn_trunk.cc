#include "lapreg/net/onednn_trunk.h"

#ifdef LAPREG_HAVE_ONEDNN

#include <array>
#include <map>
#include <mutex>
#include <oneapi/dnnl/dnnl.hpp>
#include <stdexcept>
#include <string>

namespace lapreg {

namespace {

using dnnl::memory;
using Dt = memory::data_type;
using Tag = memory::format_tag;

// What follows a convolution's bias: its ReLU, or a basic block's residual add and then its ReLU.
enum class Post { kRelu, kAddRelu };

torch::Tensor Nhwc(const torch::Tensor& x) {
  return x.to(torch::kBFloat16).contiguous(at::MemoryFormat::ChannelsLast);
}

// One convolution of the network with its post-ops. oneDNN chooses kernels and a weight layout
// per input shape, so a primitive and its reordered weights are kept per shape met (a batch size
// and a view size: a few per run).
class Conv {
 public:
  Conv(const dnnl::engine& engine, const torch::nn::Conv2d& conv, Post post)
      : engine_(engine),
        weight_(conv->weight.detach().to(torch::kCPU, torch::kBFloat16).contiguous()),
        bias_(conv->bias.detach().to(torch::kCPU, torch::kFloat).contiguous()),
        in_(weight_.size(1)),
        out_(weight_.size(0)),
        k_(weight_.size(2)),
        stride_(conv->options.stride()->at(0)),
        pad_(k_ / 2),  // as networks.cc's Conv pads
        post_(post) {}

  // `src` [B, in, H, W], bfloat16 channels-last. kRelu: a new output. kAddRelu: `dst` (the block's
  // input, of the output's shape) becomes relu(conv(src) + dst) in place, and is returned.
  torch::Tensor Run(const torch::Tensor& src, torch::Tensor dst = {}) {
    // oneDNN reads and writes the buffers as the shapes say: check them first.
    if (!src.device().is_cpu() || src.dim() != 4 || src.size(1) != in_ ||
        src.scalar_type() != torch::kBFloat16 || !src.is_contiguous(at::MemoryFormat::ChannelsLast))
      throw std::invalid_argument("OnednnTrunk: expected a bfloat16 nhwc CPU input of " +
                                  std::to_string(in_) + " channels");
    const Kernel& k = KernelFor(src.size(0), src.size(2), src.size(3));
    if (post_ == Post::kAddRelu &&
        (!dst.defined() || dst.sizes() != at::IntArrayRef{src.size(0), out_, k.oh, k.ow} ||
         dst.scalar_type() != torch::kBFloat16 ||
         !dst.is_contiguous(at::MemoryFormat::ChannelsLast)))
      throw std::invalid_argument("OnednnTrunk: the residual is not of the output's shape");
    if (post_ == Post::kRelu)
      dst =
          at::empty({src.size(0), out_, k.oh, k.ow}, src.options(), at::MemoryFormat::ChannelsLast);
    memory src_m(k.src_md, engine_, src.data_ptr()), dst_m(k.dst_md, engine_, dst.data_ptr());
    dnnl::stream stream(engine_);
    k.conv.execute(stream, {{DNNL_ARG_SRC, src_m},
                            {DNNL_ARG_WEIGHTS, k.weights},
                            {DNNL_ARG_BIAS, k.bias},
                            {DNNL_ARG_DST, dst_m}});
    stream.wait();
    return dst;
  }

 private:
  struct Kernel {
    dnnl::convolution_forward conv;
    memory weights, bias;
    memory::desc src_md, dst_md;
    int64_t oh, ow;
  };

  const Kernel& KernelFor(int64_t batch, int64_t h, int64_t w) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = kernels_.find({batch, h, w});
    if (it != kernels_.end()) return it->second;
    Kernel k;
    k.oh = (h + 2 * pad_ - k_) / stride_ + 1;
    k.ow = (w + 2 * pad_ - k_) / stride_ + 1;
    k.src_md = memory::desc({batch, in_, h, w}, Dt::bf16, Tag::nhwc);
    k.dst_md = memory::desc({batch, out_, k.oh, k.ow}, Dt::bf16, Tag::nhwc);
    const memory::desc bias_md({out_}, Dt::f32, Tag::a);
    const dnnl::convolution_forward::desc desc(
        dnnl::prop_kind::forward_inference, dnnl::algorithm::convolution_direct, k.src_md,
        memory::desc({out_, in_, k_, k_}, Dt::bf16, Tag::any), bias_md, k.dst_md,
        {stride_, stride_}, {pad_, pad_}, {pad_, pad_});
    dnnl::post_ops ops;
    if (post_ == Post::kAddRelu) ops.append_sum(1.0f);
    ops.append_eltwise(1.0f, dnnl::algorithm::eltwise_relu, 0.0f, 0.0f);
    dnnl::primitive_attr attr;
    attr.set_post_ops(ops);
    const dnnl::convolution_forward::primitive_desc pd(desc, attr, engine_);
    k.conv = dnnl::convolution_forward(pd);
    memory plain({{out_, in_, k_, k_}, Dt::bf16, Tag::oihw}, engine_, weight_.data_ptr());
    k.weights = memory(pd.weights_desc(), engine_);
    dnnl::stream stream(engine_);
    dnnl::reorder(plain, k.weights).execute(stream, plain, k.weights);
    stream.wait();
    k.bias = memory(bias_md, engine_, bias_.data_ptr());
    return kernels_.emplace(std::array<int64_t, 3>{batch, h, w}, std::move(k)).first->second;
  }

  dnnl::engine engine_;
  torch::Tensor weight_, bias_;  // [out, in, k, k] bfloat16 (oihw); [out] float32
  int64_t in_, out_, k_, stride_, pad_;
  Post post_;
  std::mutex mutex_;
  std::map<std::array<int64_t, 3>, Kernel> kernels_;
};

// relu(x + conv2(relu(conv1(x)))), BasicBlockImpl::forward; `x` is overwritten by the result.
struct Block {
  Block(const dnnl::engine& engine, const BasicBlock& b)
      : conv1(engine, b->conv1, Post::kRelu), conv2(engine, b->conv2, Post::kAddRelu) {}
  torch::Tensor Run(torch::Tensor x) { return conv2.Run(conv1.Run(x), x); }
  Conv conv1, conv2;
};

}  // namespace

// EncoderImpl and FusionImpl, layer for layer.
struct OnednnTrunk::Impl {
  Impl(const Encoder& e, const Fusion& f)
      : stem(engine, e->stem, Post::kRelu),
        down(engine, e->down, Post::kRelu),
        block1(engine, e->block1),
        block2(engine, e->block2),
        fusion_block1(engine, f->block1),
        fusion_block2(engine, f->block2),
        fusion_down(engine, f->down, Post::kRelu),
        fusion_block3(engine, f->block3),
        fusion_block4(engine, f->block4) {}
  dnnl::engine engine{dnnl::engine::kind::cpu, 0};
  Conv stem, down;
  Block block1, block2;
  Block fusion_block1, fusion_block2;
  Conv fusion_down;
  Block fusion_block3, fusion_block4;
};

std::shared_ptr<OnednnTrunk> OnednnTrunk::Make(const NetConfig& config, const Encoder& encoder,
                                               const Fusion& fusion) {
  if (!encoder->stem->weight.device().is_cpu()) return nullptr;
  try {
    std::shared_ptr<OnednnTrunk> trunk(new OnednnTrunk(std::make_unique<Impl>(encoder, fusion)));
    // Every convolution once, so that one oneDNN cannot compute fails here and not later.
    const torch::Tensor enc =
        trunk->Encode(torch::zeros({1, 6, config.input_size, config.input_size}));
    trunk->Fuse(enc, enc);
    return trunk;
  } catch (const dnnl::error&) {
    return nullptr;
  }
}

torch::Tensor OnednnTrunk::Encode(const torch::Tensor& obs) {
  Impl& n = *impl_;
  return n.block2.Run(n.block1.Run(n.down.Run(n.stem.Run(Nhwc(obs)))));
}

torch::Tensor OnednnTrunk::Fuse(const torch::Tensor& current, const torch::Tensor& target) {
  Impl& n = *impl_;
  torch::Tensor x = Nhwc(torch::cat({Nhwc(current), Nhwc(target)}, 1));
  x = n.fusion_down.Run(n.fusion_block2.Run(n.fusion_block1.Run(x)));
  return n.fusion_block4.Run(n.fusion_block3.Run(x)).mean({2, 3});
}

OnednnTrunk::OnednnTrunk(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
OnednnTrunk::~OnednnTrunk() = default;

}  // namespace lapreg

#else  // !LAPREG_HAVE_ONEDNN: the LibTorch path computes everything.

namespace lapreg {
struct OnednnTrunk::Impl {};
std::shared_ptr<OnednnTrunk> OnednnTrunk::Make(const NetConfig&, const Encoder&, const Fusion&) {
  return nullptr;
}
OnednnTrunk::OnednnTrunk(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
OnednnTrunk::~OnednnTrunk() = default;
torch::Tensor OnednnTrunk::Encode(const torch::Tensor&) { return {}; }
torch::Tensor OnednnTrunk::Fuse(const torch::Tensor&, const torch::Tensor&) { return {}; }
}  // namespace lapreg

#endif
