// A file replaced whole: a reader sees the old one or the new one, never
// half of one (manifests, the session's rig, preview pictures).
#pragma once

#include <string>

#include "core/error.hpp"

namespace scanrig {

// Writes `text` to `path`: a temporary beside it, synced, then renamed over it.
Result<void> replace_file(const std::string& path, const std::string& text);

}  // namespace scanrig
