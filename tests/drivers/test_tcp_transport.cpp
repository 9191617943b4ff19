// The TCP transport over a real loopback socket: data both ways, reads that
// time out without hanging, a hang-up reported as such, refusals that name
// the address, and reconnecting.
#include <gtest/gtest.h>
#include <unistd.h>

#include <thread>

#include "drivers/transport.hpp"
#include "tests/drivers/loopback.hpp"

namespace scanrig {
namespace {

using namespace std::chrono_literals;

using Listener = testing::Loopback;

std::unique_ptr<Transport> client(uint16_t port) {
  TcpOptions o;
  o.port = port;
  o.connect_timeout = 1000ms;
  return make_tcp_transport(o);
}

TEST(TcpTransport, CarriesBytesBothWaysOverLoopback) {
  Listener l;
  std::jthread server([&] {
    UniqueFd c = l.accept();
    if (!c) return;
    char buf[64];
    const ssize_t n = ::read(c.get(), buf, sizeof buf);
    std::string reply =
        "*" + std::string(buf, static_cast<size_t>(std::max<ssize_t>(0, n - 1))) + "\r\n";
    ASSERT_EQ(::write(c.get(), reply.data(), reply.size()), ssize_t(reply.size()));
  });
  auto t = client(l.port);
  ASSERT_TRUE(t->open());
  const std::string cmd = "ID\r";
  ASSERT_TRUE(t->write(std::span(reinterpret_cast<const uint8_t*>(cmd.data()), cmd.size()), 500ms));
  std::string got;
  uint8_t buf[64];
  for (int i = 0; i < 20 && got.size() < 5; ++i) {
    auto n = t->read(buf, 200ms);
    ASSERT_TRUE(n) << n.error().message;
    got.append(reinterpret_cast<char*>(buf), *n);
  }
  EXPECT_EQ(got, "*ID\r\n");
}

TEST(TcpTransport, ReadTimesOutWithoutHangingAndHangUpIsAnError) {
  Listener l;
  UniqueFd peer;
  std::jthread server([&] { peer = l.accept(); });
  auto t = client(l.port);
  ASSERT_TRUE(t->open());
  server.join();
  uint8_t buf[16];
  const auto t0 = std::chrono::steady_clock::now();
  auto n = t->read(buf, 150ms);
  const auto waited = std::chrono::steady_clock::now() - t0;
  ASSERT_TRUE(n);
  EXPECT_EQ(*n, 0u);
  EXPECT_GE(waited, 140ms);
  EXPECT_LT(waited, 2s) << "a read must not hang past its timeout";
  peer.reset();  // the far end hangs up
  auto h = t->read(buf, 1000ms);
  ASSERT_FALSE(h);
  EXPECT_NE(h.error().message.find("closed the connection"), std::string::npos)
      << h.error().message;
  EXPECT_FALSE(t->is_open());
  // And it reconnects when the far end is back.
  std::jthread again([&] { peer = l.accept(); });
  EXPECT_TRUE(t->open());
}

TEST(TcpTransport, RefusedConnectionNamesTheAddress) {
  uint16_t port;
  {
    Listener l;
    port = l.port;
  }  // closed again: nothing listens there now
  auto t = client(port);
  auto r = t->open();
  ASSERT_FALSE(r);
  EXPECT_NE(r.error().message.find("tcp 127.0.0.1:" + std::to_string(port)), std::string::npos)
      << r.error().message;
  EXPECT_NE(r.error().message.find("refused"), std::string::npos) << r.error().message;
  uint8_t buf[4];
  EXPECT_FALSE(t->read(buf, 10ms));
}

TEST(TcpTransport, AddressesParseStrictly) {
  auto a = parse_tcp_address("127.0.0.1:4001");
  ASSERT_TRUE(a);
  EXPECT_EQ(a->host, "127.0.0.1");
  EXPECT_EQ(a->port, 4001);
  EXPECT_EQ(parse_tcp_address("[::1]:80")->host, "::1");
  for (const char* bad : {"", "host", ":80", "host:", "host:0", "host:65536", "host:8o"})
    EXPECT_FALSE(parse_tcp_address(bad)) << bad;
}

}  // namespace
}  // namespace scanrig
