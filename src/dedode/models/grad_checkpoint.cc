#include "dedode/models/grad_checkpoint.h"

#include <ATen/autocast_mode.h>
#include <torch/csrc/autograd/custom_function.h>
#include <torch/csrc/autograd/engine.h>
#include <torch/csrc/autograd/autograd.h>

#include <utility>

#include "dedode/models/conv_refiner.h"
#include "dedode/models/cuda_autocast.h"
#include "dedode/models/vgg.h"

namespace dedode::models {
namespace {

// What the backward pass needs to rerun a segment.
struct Segment : torch::CustomClassHolder {
  std::function<at::Tensor(const at::Tensor&)> fn;
  std::vector<at::Tensor> buffers;
  bool autocast = false;
  at::ScalarType autocast_dtype = at::kFloat;
};

class CheckpointFunction : public torch::autograd::Function<CheckpointFunction> {
 public:
  // `anchor` requires grad, so that the backward pass runs (and the segment's parameters get
  // their gradients) even when `input` needs none, e.g. the images entering the encoder.
  static at::Tensor forward(torch::autograd::AutogradContext* ctx, const at::Tensor& input, const at::Tensor& anchor,
                            c10::intrusive_ptr<Segment> segment) {
    (void)anchor;
    ctx->save_for_backward({input});
    ctx->saved_data["input_requires_grad"] = input.requires_grad();
    at::Tensor out = segment->fn(input);  // grad mode is off here: nothing is kept
    ctx->saved_data["segment"] = c10::IValue::make_capsule(std::move(segment));
    return out;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grad_output) {
    // As torch.utils.checkpoint (re-entrant): the gradients go to the parameters' .grad
    // through a nested backward pass, so only a plain backward() reaches them.
    TORCH_CHECK(torch::autograd::Engine::get_default_engine().is_checkpoint_valid(),
                "gradient checkpointing works with backward() only, not with autograd::grad() or "
                "backward(inputs=...)");
    TORCH_CHECK(!at::GradMode::is_enabled(), "gradient checkpointing does not support create_graph (double backward)");
    const auto segment = c10::static_intrusive_pointer_cast<Segment>(ctx->saved_data["segment"].toCapsule());
    const bool input_grad = ctx->saved_data["input_requires_grad"].toBool();
    at::Tensor x = ctx->get_saved_variables()[0].detach();
    if (input_grad) x.requires_grad_(true);
    // The rerun updates the BatchNorm running statistics once more: they are put back when
    // this returns or throws, after the nested backward (BatchNorm's backward checks that
    // they were not modified since its forward).
    struct RestoreBuffers {
      std::vector<at::Tensor>& buffers;
      std::vector<at::Tensor> kept;
      ~RestoreBuffers() {
        at::NoGradGuard no_grad;
        for (size_t i = 0; i < kept.size(); ++i) buffers[i].copy_(kept[i]);
      }
    } restore{segment->buffers, {}};
    restore.kept.reserve(segment->buffers.size());
    for (const at::Tensor& b : segment->buffers) restore.kept.push_back(b.detach().clone());
    at::Tensor out;
    {
      at::AutoGradMode grad(true);
      struct AutocastScope {  // the forward pass's CUDA autocast, and the caller's back after
        bool was;
        at::ScalarType was_dtype;
        bool on;
        ~AutocastScope() {
          // Casts of the weights cached while rerunning would outlive the optimiser step.
          if (on) at::autocast::clear_cache();
          SetCudaAutocast(was, was_dtype);
        }
      } autocast{CudaAutocastEnabled(), CudaAutocastDtype(), segment->autocast};
      SetCudaAutocast(segment->autocast, segment->autocast_dtype);
      out = segment->fn(x);
    }
    // Nothing in the segment needs a gradient (frozen parameters, an input without one).
    if (out.requires_grad()) torch::autograd::backward({out}, {grad_output[0]});
    return {input_grad ? x.grad() : at::Tensor(), at::Tensor(), at::Tensor()};
  }
};

}  // namespace

at::Tensor CheckpointedForward(const std::function<at::Tensor(const at::Tensor&)>& fn, const at::Tensor& input,
                               std::vector<at::Tensor> buffers) {
  if (!at::GradMode::is_enabled()) return fn(input);
  auto segment = c10::make_intrusive<Segment>();
  segment->fn = fn;
  segment->buffers = std::move(buffers);
  segment->autocast = CudaAutocastEnabled();
  segment->autocast_dtype = CudaAutocastDtype();
  const at::Tensor anchor = at::empty({0}, input.options()).requires_grad_(true);
  return CheckpointFunction::apply(input, anchor, segment);
}

int SetGradientCheckpointing(torch::nn::Module& model, bool on) {
  int n = 0;
  for (const auto& m : model.modules(/*include_self=*/true)) {
    if (auto* v = dynamic_cast<VGG19Impl*>(m.get())) v->gradient_checkpointing = on, ++n;
    if (auto* r = dynamic_cast<ConvRefinerImpl*>(m.get())) r->gradient_checkpointing = on, ++n;
  }
  return n;
}

}  // namespace dedode::models
