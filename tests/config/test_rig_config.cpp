#include <gtest/gtest.h>

#include "config/rig_config.hpp"

namespace scanrig {
namespace {

TEST(RigConfig, FormatThenParseGivesTheSameRig) {
  RigConfig c;
  c.scanner.rows = 222;
  c.camera.width = 1024;
  c.camera.height = 1536;
  c.camera.focal_px = 1388.5;
  c.mount.offset_m = {0.04, -0.01, 0.26};
  c.mount.roll_deg = 90;
  c.plan.pan_deg = spread_pan_positions(c.scanner, 5);
  auto back = parse_rig_config(format_rig_config(c), "rig.toml");
  ASSERT_TRUE(back) << back.error().message;
  EXPECT_EQ(back->scanner.rows, 222);
  EXPECT_EQ(back->camera.height, 1536);
  EXPECT_DOUBLE_EQ(back->camera.focal_px, 1388.5);
  EXPECT_TRUE(back->mount.offset_m.isApprox(c.mount.offset_m));
  EXPECT_DOUBLE_EQ(back->mount.roll_deg, 90);
  EXPECT_EQ(back->plan.pan_deg, c.plan.pan_deg);
}

TEST(RigConfig, TheDaemonsSectionsRoundTripAndStayOutOfAStationsRig) {
  RigConfig plain;
  EXPECT_EQ(format_rig_config(plain).find("[link]"), std::string::npos);
  RigConfig c;
  c.link.transport = "serial";
  c.link.device = "/dev/serial/by-id/usb-FTDI_\"quoted\"";
  c.link.baud = 57600;
  c.link.parity = "even";
  c.link.flow = "rtscts";
  c.camera_device.pixel_format = "yuyv";
  c.camera_device.exposure_us = 8000;
  c.camera_device.trigger = "gpio";
  c.camera_device.trigger_delay_us = 2500;
  c.gpio.trigger_line = "CAM_TRIGGER";
  c.gpio.led_line = "17";
  c.gpio.trigger_pulse_us = 250;
  c.gpio.led_scanning = "blink 200";
  c.storage.path = "/srv/scans";
  c.storage.fsync = "record";
  c.control.socket = "/tmp/scanrig.sock";
  c.control.threads = 2;
  c.processing.blend = "weighted";
  c.processing.margin_deg = 12.5;
  auto back = parse_rig_config(format_rig_config(c), "scanrig.toml");
  ASSERT_TRUE(back) << back.error().message << "\n" << format_rig_config(c);
  EXPECT_EQ(back->link, c.link);
  EXPECT_EQ(back->camera_device, c.camera_device);
  EXPECT_EQ(back->gpio, c.gpio);
  EXPECT_EQ(back->storage, c.storage);
  EXPECT_EQ(back->control, c.control);
  EXPECT_EQ(back->processing, c.processing);
}

TEST(RigConfig, TheShippedScanrigTomlLoads) {
  auto c = load_rig_config(std::string(SCANRIG_SOURCE_DIR) + "/config/scanrig.toml");
  ASSERT_TRUE(c) << c.error().message;
  EXPECT_EQ(c->plan.pan_deg.size(), 12u);
  EXPECT_EQ(c->link.transport, "tcp");
  EXPECT_EQ(c->storage.fsync, "interval");
  EXPECT_EQ(c->processing.blend, "multiband");
  EXPECT_EQ(c->processing.margin_deg, 2);
}

TEST(RigConfig, EmptyFileMeansDefaults) {
  auto c = parse_rig_config("", "rig.toml");
  ASSERT_TRUE(c);
  EXPECT_EQ(c->scanner.columns, 1850);
  EXPECT_EQ(c->camera.width, 1536);
}

void expect_error(const std::string& text, const std::string& where_what) {
  auto c = parse_rig_config(text, "rig.toml");
  ASSERT_FALSE(c) << "accepted:\n" << text;
  EXPECT_EQ(c.error().code, ErrorCode::kConfig);
  EXPECT_NE(c.error().message.find(where_what), std::string::npos) << c.error().message;
}

TEST(RigConfig, StrictFromTheFirstLine) {
  expect_error("[camera]\nwidht = 1536\n", "rig.toml:2: unknown key 'camera.widht'");
  expect_error("[scanner]\nrows = 444\n[cammera]\nwidth = 3\n",
               "rig.toml:3: unknown key 'cammera'");
  expect_error("\n[camera]\nwidth = \"wide\"\n",
               "rig.toml:3: key 'camera.width': must be a whole number");
  expect_error("[camera]\nfocal_px = true\n",
               "rig.toml:2: key 'camera.focal_px': must be a number");
  expect_error("[camera]\nfocal_px = -5\n", "rig.toml:2: key 'camera.focal_px': value");
  expect_error("[scanner]\nrows = 0\n", "key 'scanner.rows'");
  expect_error("[mount]\noffset_m = [0, 1]\n", "rig.toml:2: key 'mount.offset_m': must hold 3");
  expect_error("[mount]\noffset_m = [0, \"a\", 1]\n", "every element must be a number");
  expect_error("[plan]\npan_deg = []\n", "key 'plan.pan_deg'");
  expect_error("camera = 3\n", "rig.toml:1: key 'camera': must be a table");
  expect_error("[scanner]\nelevation_min_deg = 10\nelevation_max_deg = 5\n", "must exceed");
  expect_error("[camera]\nwidth = = 3\n", "rig.toml:2:");
  expect_error("[camera]\nwidth = 1536\nwidth = 1024\n", "rig.toml:3:");
  // The daemon's keys are checked for form, with their line.
  expect_error("[link]\ntransport = \"usb\"\n",
               "rig.toml:2: key 'link.transport': 'usb' is not one of tcp, serial");
  expect_error("[link]\naddress = \"scanner\"\n", "rig.toml:2: key 'link.address': 'scanner'");
  expect_error("[link]\nparity = \"mark\"\n", "key 'link.parity': parity 'mark'");
  expect_error("[link]\nbaud = 12\n", "key 'link.baud'");
  expect_error("[camera_device]\npixel_format = \"rgb\"\n", "key 'camera_device.pixel_format'");
  expect_error("[camera_device]\ntrigger_delay_us = -1\n",
               "rig.toml:2: key 'camera_device.trigger_delay_us'");
  expect_error("[gpio]\nled_error = \"fast\"\n", "rig.toml:2: key 'gpio.led_error'");
  expect_error("[gpio]\ntrigger_active_low = 1\n", "must be true or false");
  expect_error("[storage]\npath = \"scans\"\n", "key 'storage.path': must be an absolute path");
  expect_error("[storage]\nfsync = \"always\"\n", "key 'storage.fsync'");
  expect_error("[control]\nsocket = \"/" + std::string(120, 'x') + "\"\n", "Unix socket path");
  expect_error("[camera_device]\ntrigger = \"gpio\"\n", "'gpio.trigger_line' is empty");
  auto missing = load_rig_config("/nonexistent/rig.toml");
  ASSERT_FALSE(missing);
  EXPECT_EQ(missing.error().code, ErrorCode::kIo);
}

TEST(RigConfig, PanPositionsSpreadOverTheScan) {
  ScannerConfig s;
  s.azimuth_start_deg = 10;
  s.azimuth_span_deg = 300;
  const auto p = spread_pan_positions(s, 3);
  ASSERT_EQ(p.size(), 3u);
  EXPECT_DOUBLE_EQ(p[0], 60);
  EXPECT_DOUBLE_EQ(p[1], 160);
  EXPECT_DOUBLE_EQ(p[2], 260);
}

}  // namespace
}  // namespace scanrig
