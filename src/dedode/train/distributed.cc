#include "dedode/train/distributed.h"

#include <ATen/ATen.h>

#include <torch/csrc/distributed/c10d/ProcessGroup.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#ifdef DEDODE_HAVE_GLOO
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#endif
#ifdef DEDODE_WITH_NCCL
#ifndef USE_C10D_NCCL
#define USE_C10D_NCCL
#endif
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include <chrono>
#include <cstdlib>
#include <map>
#include <stdexcept>

namespace dedode::train {

void DistributedOptions::Check() const {
  if (world_size < 1)
    throw std::invalid_argument("distributed: world_size must be >= 1, got " + std::to_string(world_size));
  if (rank < 0 || rank >= world_size)
    throw std::invalid_argument("distributed: rank must be in [0, " + std::to_string(world_size) + "), got " +
                                std::to_string(rank));
  if (master_port < 1 || master_port > 65535)
    throw std::invalid_argument("distributed: master_port must be in 1..65535, got " + std::to_string(master_port));
  if (backend != "auto" && backend != "gloo" && backend != "nccl")
    throw std::invalid_argument("distributed: backend must be auto, gloo or nccl, got '" + backend + "'");
  if (!(timeout_s > 0)) throw std::invalid_argument("distributed: timeout_s must be > 0");
}

// The concrete groups are kept by type: in libtorch 1.x they derive from c10d::ProcessGroup,
// in 2.x from c10d::Backend; both have allreduce / broadcast / barrier.
struct ProcessGroup::Impl {
  c10::intrusive_ptr<c10d::Store> store;
#ifdef DEDODE_HAVE_GLOO
  c10::intrusive_ptr<c10d::ProcessGroupGloo> gloo;
#endif
#ifdef DEDODE_WITH_NCCL
  c10::intrusive_ptr<c10d::ProcessGroupNCCL> nccl;
#endif
  bool host_staging = false;  // Gloo with CUDA tensors: reduce a host copy

  template <typename F>
  void Call(F&& f) {
#ifdef DEDODE_WITH_NCCL
    if (nccl) return f(*nccl);
#endif
#ifdef DEDODE_HAVE_GLOO
    if (gloo) return f(*gloo);
#endif
    throw std::logic_error("distributed: no process group");
  }
};

ProcessGroup::ProcessGroup(const DistributedOptions& o, const at::Device& device) : options_(o) {
  o.Check();
  if (o.world_size == 1) return;
  impl_ = std::make_unique<Impl>();
  const auto timeout = std::chrono::milliseconds(int64_t(o.timeout_s * 1000));
  c10d::TCPStoreOptions so;
  so.port = uint16_t(o.master_port);
  so.isServer = o.rank == 0;
  so.numWorkers = size_t(o.world_size);
  so.waitWorkers = true;
  so.timeout = timeout;
  impl_->store = c10::make_intrusive<c10d::TCPStore>(o.master_addr, so);
  std::string backend = o.backend;
  if (backend == "auto") {
#ifdef DEDODE_WITH_NCCL
    backend = device.is_cuda() ? "nccl" : "gloo";
#else
    backend = "gloo";
#endif
  }
  if (backend == "nccl") {
#ifdef DEDODE_WITH_NCCL
    if (!device.is_cuda()) throw std::invalid_argument("distributed: the NCCL backend needs --device cuda");
    auto opts = c10d::ProcessGroupNCCL::Options::create();
    opts->timeout = timeout;
    impl_->nccl = c10::make_intrusive<c10d::ProcessGroupNCCL>(impl_->store, o.rank, o.world_size, opts);
#else
    throw std::invalid_argument(
        "distributed: this build has no NCCL (configure with -DDEDODE_WITH_NCCL=ON "
        "against a CUDA libtorch), use --backend gloo");
#endif
  } else {
#ifndef DEDODE_HAVE_GLOO
    throw std::runtime_error("distributed: this build has no Gloo (install libgloo-dev and reconfigure)");
#else
    auto opts = c10d::ProcessGroupGloo::Options::create(timeout);
    // Interface: $GLOO_SOCKET_IFNAME if set (as torch.distributed), loopback for a local
    // master, else the address this machine's hostname resolves to.
    const char* ifname = std::getenv("GLOO_SOCKET_IFNAME");
    const bool local = o.master_addr == "127.0.0.1" || o.master_addr == "localhost";
    opts->devices.push_back(ifname && *ifname ? c10d::ProcessGroupGloo::createDeviceForInterface(ifname)
                            : local           ? c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1")
                                              : c10d::ProcessGroupGloo::createDefaultDevice());
    opts->threads = 2;
    impl_->gloo = c10::make_intrusive<c10d::ProcessGroupGloo>(impl_->store, o.rank, o.world_size, opts);
    impl_->host_staging = device.is_cuda();
#endif
  }
  backend_ = backend;
}

ProcessGroup::~ProcessGroup() = default;

void ProcessGroup::AllReduce(const std::vector<at::Tensor>& tensors, bool mean) {
  if (options_.world_size == 1 || tensors.empty()) return;
  // One flat buffer per dtype: few large messages instead of one per parameter.
  std::map<int, std::vector<at::Tensor>> by_type;
  for (const at::Tensor& t : tensors)
    if (t.defined()) by_type[int(t.scalar_type())].push_back(t);
  for (auto& [type, group] : by_type) {
    std::vector<at::Tensor> flat_parts;
    for (const at::Tensor& t : group) flat_parts.push_back(t.reshape({-1}));
    at::Tensor flat = at::cat(flat_parts);
    if (impl_->host_staging) flat = flat.cpu();
    std::vector<at::Tensor> v{flat};
    impl_->Call([&](auto& pg) { pg.allreduce(v)->wait(); });
    if (mean) flat.div_(options_.world_size);
    int64_t offset = 0;
    for (const at::Tensor& t : group) {
      const int64_t n = t.numel();
      t.copy_(flat.narrow(0, offset, n).view(t.sizes()));
      offset += n;
    }
  }
}

void ProcessGroup::AllReduceMean(const std::vector<at::Tensor>& tensors) { AllReduce(tensors, true); }
void ProcessGroup::AllReduceSum(const std::vector<at::Tensor>& tensors) { AllReduce(tensors, false); }

void ProcessGroup::Broadcast(const std::vector<at::Tensor>& tensors, int root) {
  if (options_.world_size == 1) return;
  c10d::BroadcastOptions bo;
  bo.rootRank = root;
  for (const at::Tensor& t : tensors) {
    if (!t.defined()) continue;
    at::Tensor buf = impl_->host_staging ? t.cpu() : t.contiguous();
    std::vector<at::Tensor> v{buf};
    impl_->Call([&](auto& pg) { pg.broadcast(v, bo)->wait(); });
    if (!buf.is_same(t)) t.copy_(buf);  // copy_ writes the shared storage
  }
}

void ProcessGroup::Barrier() {
  if (options_.world_size == 1) return;
  impl_->Call([&](auto& pg) { pg.barrier()->wait(); });
}

}  // namespace dedode::train
