// A listening TCP socket on 127.0.0.1 with a free port, for driver tests.
#pragma once

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>

#include "drivers/transport.hpp"

namespace scanrig::testing {

struct Loopback {
  UniqueFd fd;
  uint16_t port = 0;
  Loopback() {
    fd.reset(::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0));
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    EXPECT_EQ(::bind(fd.get(), reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    EXPECT_EQ(::listen(fd.get(), 4), 0);
    socklen_t len = sizeof a;
    ::getsockname(fd.get(), reinterpret_cast<sockaddr*>(&a), &len);
    port = ntohs(a.sin_port);
  }
  // Waits at most 5 s, so a failing test cannot hang in accept.
  UniqueFd accept() {
    pollfd p{fd.get(), POLLIN, 0};
    if (::poll(&p, 1, 5000) <= 0) return UniqueFd();
    return UniqueFd(::accept(fd.get(), nullptr, nullptr));
  }
};

}  // namespace scanrig::testing
