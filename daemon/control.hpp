// The daemon's control socket: a Unix stream socket speaking one JSON object
// per line each way. Requests are {"cmd": "...", ...}; every request gets one
// reply, {"ok": true, ...} or {"ok": false, "error": "..."}. The server runs
// in the caller's thread, one poll() at a time, and no client can hold it up:
// a line longer than the limit, or a client that does not read its replies,
// is answered (if it can be) and dropped, never waited for.
#pragma once

#include <chrono>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "core/error.hpp"
#include "drivers/transport.hpp"

namespace scanrig {

struct ControlOptions {
  size_t max_request_bytes = 64 * 1024;
  size_t max_pending_reply_bytes = 1 << 20;  // a client that reads no more is dropped
  int max_clients = 32;
  unsigned mode = 0660;  // the socket's permissions
  std::string group;     // its group, if not empty (must exist)
};

// Answers one well-formed request (an object with a string "cmd").
using ControlHandler = std::function<nlohmann::json(const nlohmann::json& request)>;

class ControlServer {
 public:
  static Result<ControlServer> listen(const std::string& path, const ControlOptions& options);
  ControlServer(ControlServer&&) noexcept = default;
  ControlServer& operator=(ControlServer&&) noexcept = default;
  ~ControlServer();
  // Accepts, reads, answers and writes for up to `wait`.
  void serve(std::chrono::milliseconds wait, const ControlHandler& handler);
  int clients() const { return int(clients_.size()); }
  uint64_t dropped() const { return dropped_; }

 private:
  ControlServer() = default;
  struct Client {
    UniqueFd fd;
    std::string in, out;
    bool closing = false;  // answered an error: close once written
  };
  void answer(Client& c, const ControlHandler& handler);
  std::string path_;
  ControlOptions o_;
  UniqueFd listen_;
  std::map<int, Client> clients_;
  uint64_t dropped_ = 0;
};

// A client for scanrigctl and tests: one request, one reply, with a timeout.
Result<nlohmann::json> control_request(const std::string& path, const nlohmann::json& request,
                                       std::chrono::milliseconds timeout);

}  // namespace scanrig
