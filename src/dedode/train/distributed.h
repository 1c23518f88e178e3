// Data-parallel training across processes/machines with libtorch's c10d process groups:
// Gloo (CPU tensors; also used for CUDA tensors, staged through host memory) or NCCL when
// built with -DDEDODE_WITH_NCCL=ON against a CUDA libtorch. Rendezvous through a TCPStore
// on master_addr:master_port served by rank 0 (like torch.distributed's env:// init).
// With world_size 1 every collective is a no-op and no socket is opened.
#pragma once

#include <ATen/core/Tensor.h>

#include <memory>
#include <string>
#include <vector>

namespace dedode::train {

struct DistributedOptions {
  int rank = 0;                           // this process, 0 .. world_size - 1
  int world_size = 1;                     // number of processes
  std::string master_addr = "127.0.0.1";  // address of rank 0's rendezvous store
  int master_port = 29500;                // its TCP port
  std::string backend = "auto";           // auto (NCCL for CUDA if built with it, else Gloo), gloo, nccl
  double timeout_s = 600;                 // collective / rendezvous timeout

  void Check() const;
};

class ProcessGroup {
 public:
  // Joins the group (blocks until all ranks arrived). `device` is where tensors live.
  ProcessGroup(const DistributedOptions& options, const at::Device& device);
  ~ProcessGroup();
  ProcessGroup(const ProcessGroup&) = delete;
  ProcessGroup& operator=(const ProcessGroup&) = delete;

  int rank() const { return options_.rank; }
  int world_size() const { return options_.world_size; }
  const std::string& backend() const { return backend_; }
  // Averages the tensors over ranks in place (one flattened buffer per dtype).
  void AllReduceMean(const std::vector<at::Tensor>& tensors);
  // Sums in place.
  void AllReduceSum(const std::vector<at::Tensor>& tensors);
  // Copies rank `root`'s tensors to every rank, in place.
  void Broadcast(const std::vector<at::Tensor>& tensors, int root = 0);
  void Barrier();

 private:
  struct Impl;
  void AllReduce(const std::vector<at::Tensor>& tensors, bool mean);
  DistributedOptions options_;
  std::string backend_ = "none";
  std::unique_ptr<Impl> impl_;
};

}  // namespace dedode::train
