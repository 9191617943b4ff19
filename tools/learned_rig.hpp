// The rig a finished session measured (core/session_rig.hpp: the camera's
// transform from the head and its lens), kept under the storage path
// (STORAGE/rig.json) so that the next session starts with it: one camera on
// one mount scans station after station, and with the rig known its photos
// are placed from their pan angles as they come, instead of waiting for
// three of them to register alone (docs/daemon.md, "The rig carried from
// session to session").
//
// The file records the configuration it was measured under (the camera's
// size and focal length, the nominal mount): when scanrig.toml says
// otherwise (another camera, a remounted one), the rig is not carried.
#pragma once

#include <optional>
#include <string>

#include "config/rig_config.hpp"
#include "core/error.hpp"
#include "core/session_rig.hpp"

namespace scanrig {

struct LearnedRig {
  SessionRig rig;
  std::string session;  // the session it was measured in
  int photos = 0;       // photos registered in it
};

// Whether a rig fitted to this session's photos replaces the one measured
// before: photos that agree on it do, one photo's camera (a lone trusted
// shot) does not — against a rig fitted to a whole session and refined on
// its edges. The daemon's and `scanrig process`'s rule alike.
inline bool replaces_measured_rig(const SessionRig& fitted) { return !fitted.lone_shot; }

// Where a storage path keeps it, and where a session (a station dataset)
// keeps the one it started from: `scanrig process` places the photos by it
// too.
std::string learned_rig_path(const std::string& storage);
std::string carried_rig_path(const std::string& session_dir);

// nullopt when there is no file or it was measured under another
// configuration (*why says which); an error when the file is not one.
Result<std::optional<LearnedRig>> load_learned_rig(const std::string& path, const RigConfig& config,
                                                   std::string* why = nullptr);

// Replaces the file atomically (written, synced, renamed).
Result<void> save_learned_rig(const std::string& path, const LearnedRig& learned,
                              const RigConfig& config);

}  // namespace scanrig
