#include <ATen/ATen.h>

#include <iomanip>
#include <iostream>
#include <memory>

#include "dedode/exe/commands.h"
#include "dedode/io/checkpoint.h"
#include "dedode/models/presets.h"
#include "dedode/models/state_dict.h"

namespace dedode::exe {

void RegisterInfo(CLI::App& app, Action* run) {
  auto file = std::make_shared<std::string>();
  auto* sub = app.add_subcommand("info", "Print the keys, dtypes and shapes of a checkpoint (.pth)");
  sub->add_option("checkpoint", *file, "torch.save file (state_dict)")->required();
  sub->callback([run, file] {
    *run = [file] {
      const io::StateDict sd = io::LoadStateDict(*file);
      std::cout << *file << ": " << sd.size() << " tensors, " << sd.NumParameters()
                << " floating-point values, kind: " << models::GuessCheckpointKind(sd) << "\n";
      for (const auto& [k, t] : sd.entries)
        std::cout << "  " << std::left << std::setw(56) << k << " " << std::setw(9) << at::toString(t.scalar_type())
                  << " " << models::ShapeString(t.sizes()) << "\n";
      return 0;
    };
  });
}

}  // namespace dedode::exe
