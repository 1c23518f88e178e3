// Locating weight files: an explicit path, else $DEDODE_WEIGHTS_DIR/<name>, else
// ~/.cache/dedode/<name>. Official file names map to their download URLs
// (see docs and shared/WEIGHTS.md) so a missing file gets an actionable message.
#pragma once

#include <string>
#include <vector>

namespace dedode::util {

struct OfficialWeights {
  const char* file;  // official file name
  const char* what;  // short description
  const char* url;   // download URL
};

const std::vector<OfficialWeights>& OfficialWeightsList();

// Resolves `name_or_path`. An existing path is returned as is; a bare file name is looked
// up in $DEDODE_WEIGHTS_DIR then ~/.cache/dedode. Throws std::runtime_error listing the
// places searched and, for official names, the URL to download from.
std::string ResolveWeights(const std::string& name_or_path);

}  // namespace dedode::util
