// Leica PTX (ASCII) structured scans: reader and writer.
//
// The reader returns each scan as an upright panorama (row 0 at the top,
// columns clockwise seen from above about the scan's z axis), whatever order
// the writer used: it decides from the points' geometry whether file columns
// are vertical lines, which way they run, and which way the head turned.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "core/error.hpp"
#include "core/scan.hpp"

namespace scanrig {

struct PtxReadOptions {
  // A header asking for more points than this is rejected before any memory
  // is taken (the default holds a 40000 x 10000 scan).
  int64_t max_points = 400'000'000;
};

// `name` is used in error messages ("FILE:LINE: what").
Result<std::vector<Scan>> parse_ptx(std::string_view text, const std::string& name,
                                    const PtxReadOptions& options = {});
Result<std::vector<Scan>> read_ptx(const std::string& path, const PtxReadOptions& options = {});
// One scan of a file (index from 0); an error names the file and says how
// many scans it holds when there is no such index.
Result<Scan> read_ptx_scan(const std::string& path, int index = 0);

// How a file lays out its grid. The default is ours: each file column is one
// vertical line written bottom to top, columns in the head's clockwise order.
struct PtxLayout {
  bool rows_top_down = false;
  bool columns_counterclockwise = false;
  bool transposed = false;  // file "columns" are horizontal lines (some exporters)
  bool crlf = false;
  bool write_rgb = true;  // when the scan has rgb
};

std::string format_ptx(const std::vector<Scan>& scans, const PtxLayout& layout = {});
Result<void> write_ptx(const std::string& path, const std::vector<Scan>& scans,
                       const PtxLayout& layout = {});

}  // namespace scanrig
