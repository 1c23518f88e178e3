#!/usr/bin/env python3
"""Writes the legacy-format checkpoint fixtures of io/checkpoint_test.cc with Debian's
python3-torch: the same state_dicts saved with torch.save(..., _use_new_zipfile_serialization=False)
(the pre-1.6 layout torchvision's vgg19_bn-c79401a0.pth uses) and in the zip format, so the
test can compare the two loads tensor by tensor.

usage: make_legacy_checkpoint_fixture.py OUT_DIR   (default src/dedode/io/testdata/legacy)
"""
import os
import sys

import torch

out = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "..", "src/dedode/io/testdata/legacy")
os.makedirs(out, exist_ok=True)
torch.manual_seed(0)
# A module's state_dict (OrderedDict with _metadata, BatchNorm's int64 num_batches_tracked).
net = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3), torch.nn.BatchNorm2d(4), torch.nn.Conv2d(4, 2, 1))
net[1].running_mean.uniform_()
net[1].num_batches_tracked.fill_(7)
sd = net.state_dict()
# Tensors sharing one storage at different offsets, and other storage types.
base = torch.arange(12, dtype=torch.float32).reshape(4, 3)
sd["shared.a"] = base[0:2]
sd["shared.b"] = base[1:4, 1:]
sd["half"] = torch.randn(5).half()
sd["int8"] = torch.tensor([-3, 0, 7], dtype=torch.int8)
sd["flags"] = torch.tensor([True, False, True])
sd["scalar"] = torch.tensor(2.5, dtype=torch.float64)
sd["empty"] = torch.zeros(0, 3)
torch.save(sd, os.path.join(out, "state_dict_legacy.pth"), _use_new_zipfile_serialization=False)
torch.save(sd, os.path.join(out, "state_dict_zip.pth"))
torch.save({"model": sd, "epoch": 3}, os.path.join(out, "nested_legacy.pth"), _use_new_zipfile_serialization=False)
print("wrote", sorted(os.listdir(out)), "with torch", torch.__version__)
