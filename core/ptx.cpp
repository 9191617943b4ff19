#include "core/ptx.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <numbers>
#include <sstream>

namespace scanrig {

namespace {

class LineReader {
 public:
  LineReader(std::string_view text, const std::string& name) : text_(text), name_(name) {}

  // Next line without its terminator (LF or CRLF); false at end of input.
  bool next(std::string_view& line) {
    if (pos_ >= text_.size()) return false;
    const size_t end = text_.find('\n', pos_);
    const size_t stop = end == std::string_view::npos ? text_.size() : end;
    line = text_.substr(pos_, stop - pos_);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    pos_ = end == std::string_view::npos ? text_.size() : end + 1;
    ++line_no_;
    return true;
  }
  // Skips blank lines between scans; false at end of input.
  bool next_nonblank(std::string_view& line) {
    while (next(line))
      if (line.find_first_not_of(" \t") != std::string_view::npos) return true;
    return false;
  }
  int line_no() const { return line_no_; }
  size_t remaining_bytes() const { return text_.size() - pos_; }
  std::unexpected<Error> error(const std::string& what) const {
    return fail(ErrorCode::kInvalidInput, name_ + ":" + std::to_string(line_no_) + ": " + what);
  }

 private:
  std::string_view text_;
  const std::string& name_;
  size_t pos_ = 0;
  int line_no_ = 0;
};

// Splits on blanks; returns the number of fields found (up to max_fields,
// or max_fields + 1 when there are more).
int split(std::string_view line, std::string_view* fields, int max_fields) {
  int n = 0;
  size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
    if (i >= line.size()) break;
    const size_t start = i;
    while (i < line.size() && line[i] != ' ' && line[i] != '\t') ++i;
    if (n == max_fields) return n + 1;
    fields[n++] = line.substr(start, i - start);
  }
  return n;
}

template <class T>
bool parse_number(std::string_view s, T& out) {
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), out);
  if (ec != std::errc() || ptr != s.data() + s.size()) return false;
  if constexpr (std::is_floating_point_v<T>) return std::isfinite(out);
  return true;
}

Result<std::vector<double>> parse_doubles(LineReader& in, int count, const char* what) {
  std::string_view line;
  if (!in.next(line)) return in.error(std::string("file ends where the ") + what + " should be");
  std::string_view f[8];
  const int n = split(line, f, 7);
  if (n != count)
    return in.error(std::string("the ") + what + " needs " + std::to_string(count) +
                    " numbers, found " + std::to_string(n));
  std::vector<double> v(count);
  for (int i = 0; i < count; ++i)
    if (!parse_number(f[i], v[i]))
      return in.error(std::string("'") + std::string(f[i]) + "' in the " + what +
                      " is not a finite number");
  return v;
}

Result<int> parse_count(LineReader& in, std::string_view line, const char* what) {
  std::string_view f[2];
  int64_t v = 0;
  if (split(line, f, 1) != 1 || !parse_number(f[0], v))
    return in.error(std::string("expected the ") + what + " count (one whole number), found '" +
                    std::string(line.substr(0, 60)) + "'");
  if (v <= 0 || v > 10'000'000)
    return in.error(std::string("the ") + what + " count " + std::to_string(v) +
                    " is not a plausible size");
  return static_cast<int>(v);
}

double wrap(double a) { return std::remainder(a, 2 * std::numbers::pi); }

double median(std::vector<double>& v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

struct Orientation {
  bool transposed = false;  // file columns are horizontal lines
  bool flip_rows = false;   // after transposition: reverse vertical index
  bool flip_cols = false;   // reverse horizontal index
};

// Decides how the file grid maps onto the upright panorama from the beam
// angles of neighbouring valid cells. az/el are indexed [fc * nr + fr].
Orientation decide_orientation(const std::vector<float>& az, const std::vector<float>& el,
                               const std::vector<uint8_t>& ok, int nc, int nr) {
  auto idx = [nr](int fc, int fr) { return static_cast<size_t>(fc) * nr + fr; };
  // Steps along the fast (within file column) and slow (across columns) axes.
  std::vector<double> fast_del, fast_daz, slow_del, slow_daz;
  const int stride_c = std::max(1, nc / 200), stride_r = std::max(1, nr / 200);
  for (int fc = 0; fc < nc; fc += stride_c)
    for (int fr = 0; fr + 1 < nr; ++fr)
      if (ok[idx(fc, fr)] && ok[idx(fc, fr + 1)]) {
        fast_del.push_back(el[idx(fc, fr + 1)] - el[idx(fc, fr)]);
        fast_daz.push_back(wrap(az[idx(fc, fr + 1)] - az[idx(fc, fr)]));
      }
  for (int fr = 0; fr < nr; fr += stride_r)
    for (int fc = 0; fc + 1 < nc; ++fc)
      if (ok[idx(fc, fr)] && ok[idx(fc + 1, fr)]) {
        slow_del.push_back(el[idx(fc + 1, fr)] - el[idx(fc, fr)]);
        slow_daz.push_back(wrap(az[idx(fc + 1, fr)] - az[idx(fc, fr)]));
      }
  auto abs_median = [](std::vector<double> v) {
    for (double& x : v) x = std::abs(x);
    return median(v);
  };
  Orientation o;
  // A vertical line changes elevation and keeps azimuth: compare how much each
  // axis changes elevation relative to azimuth (per-axis, so sampling density
  // does not matter).
  const double fast_ratio = abs_median(fast_del) - abs_median(fast_daz);
  const double slow_ratio = abs_median(slow_del) - abs_median(slow_daz);
  if (!fast_del.empty() && !slow_del.empty())
    o.transposed = slow_ratio > fast_ratio;
  else if (nr == 1 && nc > 1)
    o.transposed = false;
  std::vector<double>& vert_del = o.transposed ? slow_del : fast_del;
  std::vector<double>& horiz_daz = o.transposed ? fast_daz : slow_daz;
  // Upright: vertical index grows downwards; horizontal index turns clockwise
  // (azimuth decreasing when z is up).
  o.flip_rows = !vert_del.empty() && median(vert_del) > 0;
  o.flip_cols = !horiz_daz.empty() && median(horiz_daz) > 0;
  return o;
}

Result<Scan> parse_one(LineReader& in, std::string_view first_line, const PtxReadOptions& options) {
  auto ncols = parse_count(in, first_line, "column");
  if (!ncols) return std::unexpected(ncols.error());
  std::string_view line;
  if (!in.next(line)) return in.error("file ends where the row count should be");
  auto nrows = parse_count(in, line, "row");
  if (!nrows) return std::unexpected(nrows.error());
  const int64_t n = int64_t{*ncols} * *nrows;
  // Each point line takes at least 8 bytes ("0 0 0 0\n"): refuse headers the
  // file cannot hold before allocating anything.
  if (n > options.max_points)
    return in.error("header declares " + std::to_string(*ncols) + " x " + std::to_string(*nrows) +
                    " points, more than the limit of " + std::to_string(options.max_points));
  if (n * 8 > static_cast<int64_t>(in.remaining_bytes()) + 8 * 10)
    return in.error("header declares " + std::to_string(*ncols) + " x " + std::to_string(*nrows) +
                    " = " + std::to_string(n) + " points but only " +
                    std::to_string(in.remaining_bytes()) +
                    " bytes follow (truncated file or wrong counts)");

  Scan head;
  auto pos = parse_doubles(in, 3, "scanner position");
  if (!pos) return std::unexpected(pos.error());
  head.scanner_position = {(*pos)[0], (*pos)[1], (*pos)[2]};
  for (int i = 0; i < 3; ++i) {
    auto ax = parse_doubles(in, 3, "scanner axis");
    if (!ax) return std::unexpected(ax.error());
    for (int j = 0; j < 3; ++j) head.scanner_axes(i, j) = (*ax)[j];
  }
  for (int i = 0; i < 4; ++i) {
    auto row = parse_doubles(in, 4, "transform row");
    if (!row) return std::unexpected(row.error());
    for (int j = 0; j < 4; ++j) head.transform(i, j) = (*row)[j];
  }

  const int nc = *ncols, nr = *nrows;
  std::vector<cv::Vec3f> pts(n);
  std::vector<float> inten(n);
  std::vector<cv::Vec3b> rgb;
  std::vector<uint8_t> ok(n);
  int fields_expected = 0;
  std::string_view f[8];
  for (int64_t i = 0; i < n; ++i) {
    if (!in.next(line))
      return in.error("file ends after " + std::to_string(i) + " of " + std::to_string(n) +
                      " points");
    const int k = split(line, f, 7);
    if (k != 4 && k != 7)
      return in.error("a point needs 4 (x y z intensity) or 7 (with r g b) fields, found " +
                      std::to_string(k));
    if (fields_expected == 0) {
      fields_expected = k;
      if (k == 7) rgb.resize(n);
    } else if (k != fields_expected) {
      return in.error("point has " + std::to_string(k) + " fields where the scan's first had " +
                      std::to_string(fields_expected));
    }
    float v[4];
    for (int j = 0; j < 4; ++j)
      if (!parse_number(f[j], v[j]))
        return in.error("'" + std::string(f[j]) + "' is not a finite number");
    if (v[3] < 0.f || v[3] > 1.f)
      return in.error("intensity " + std::string(f[3]) + " is outside 0..1");
    pts[i] = {v[0], v[1], v[2]};
    inten[i] = v[3];
    ok[i] = (v[0] != 0.f || v[1] != 0.f || v[2] != 0.f) ? 1 : 0;
    if (k == 7) {
      int c[3];
      for (int j = 0; j < 3; ++j)
        if (!parse_number(f[4 + j], c[j]) || c[j] < 0 || c[j] > 255)
          return in.error("colour '" + std::string(f[4 + j]) + "' is not a whole number 0..255");
      rgb[i] = {uint8_t(c[0]), uint8_t(c[1]), uint8_t(c[2])};
    }
  }

  std::vector<float> az(n), el(n);
  for (int64_t i = 0; i < n; ++i) {
    const cv::Vec3f& p = pts[i];
    az[i] = std::atan2(p[1], p[0]);
    el[i] = std::atan2(p[2], std::hypot(p[0], p[1]));
  }
  const Orientation o = decide_orientation(az, el, ok, nc, nr);
  const int rows = o.transposed ? nc : nr;
  const int cols = o.transposed ? nr : nc;
  Scan s = Scan::allocate(rows, cols);
  s.scanner_position = head.scanner_position;
  s.scanner_axes = head.scanner_axes;
  s.transform = head.transform;
  if (!rgb.empty()) s.rgb = cv::Mat_<cv::Vec3b>(rows, cols, cv::Vec3b(0, 0, 0));
  for (int fc = 0; fc < nc; ++fc)
    for (int fr = 0; fr < nr; ++fr) {
      const size_t i = static_cast<size_t>(fc) * nr + fr;
      int r = o.transposed ? fc : fr;
      int c = o.transposed ? fr : fc;
      if (o.flip_rows) r = rows - 1 - r;
      if (o.flip_cols) c = cols - 1 - c;
      s.azimuth_rad(r, c) = az[i];
      s.elevation_rad(r, c) = el[i];
      s.reflectance(r, c) = inten[i];
      if (!rgb.empty()) (*s.rgb)(r, c) = rgb[i];
      if (!ok[i]) continue;
      s.valid(r, c) = 1;
      const cv::Vec3f& p = pts[i];
      s.range_m(r, c) = std::sqrt(p.dot(p));
      s.xyz_m(r, c) = p;
    }
  s.fill_beam_angles();
  return s;
}

void append_float(std::string& out, float v) {
  char buf[32];
  const auto res = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, res.ptr);
}

void append_double(std::string& out, double v) {
  char buf[32];
  const auto res = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, res.ptr);
}

}  // namespace

Result<std::vector<Scan>> parse_ptx(std::string_view text, const std::string& name,
                                    const PtxReadOptions& options) {
  LineReader in(text, name);
  std::vector<Scan> scans;
  std::string_view line;
  while (in.next_nonblank(line)) {
    auto s = parse_one(in, line, options);
    if (!s) return std::unexpected(s.error());
    scans.push_back(std::move(*s));
  }
  if (scans.empty()) return fail(ErrorCode::kInvalidInput, name + ": no scan in the file");
  return scans;
}

Result<std::vector<Scan>> read_ptx(const std::string& path, const PtxReadOptions& options) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return fail(ErrorCode::kIo, path + ": cannot open for reading");
  std::string text;
  f.seekg(0, std::ios::end);
  const auto size = f.tellg();
  if (size < 0) return fail(ErrorCode::kIo, path + ": cannot read");
  text.resize(static_cast<size_t>(size));
  f.seekg(0);
  f.read(text.data(), size);
  if (!f) return fail(ErrorCode::kIo, path + ": read error");
  return parse_ptx(text, path, options);
}

Result<Scan> read_ptx_scan(const std::string& path, int index) {
  auto scans = read_ptx(path);
  if (!scans) return std::unexpected(scans.error());
  if (index < 0 || index >= static_cast<int>(scans->size()))
    return fail(ErrorCode::kInvalidInput, path + ": has " + std::to_string(scans->size()) +
                                              " scan(s), no index " + std::to_string(index));
  return std::move((*scans)[index]);
}

std::string format_ptx(const std::vector<Scan>& scans, const PtxLayout& layout) {
  std::string out;
  const char* eol = layout.crlf ? "\r\n" : "\n";
  for (const Scan& s : scans) {
    const bool with_rgb = layout.write_rgb && s.rgb.has_value();
    out.reserve(out.size() + size_t(s.rows) * s.cols * (with_rgb ? 48 : 36));
    const int nc = layout.transposed ? s.rows : s.cols;
    const int nr = layout.transposed ? s.cols : s.rows;
    out += std::to_string(nc) + eol + std::to_string(nr) + eol;
    auto line3 = [&](const double* v, int k) {
      for (int j = 0; j < k; ++j) {
        if (j) out += ' ';
        append_double(out, v[j]);
      }
      out += eol;
    };
    line3(s.scanner_position.val, 3);
    for (int i = 0; i < 3; ++i) line3(&s.scanner_axes.val[i * 3], 3);
    for (int i = 0; i < 4; ++i) line3(&s.transform.val[i * 4], 4);
    for (int fc = 0; fc < nc; ++fc)
      for (int fr = 0; fr < nr; ++fr) {
        // Map the file's (column, row) back to the upright grid.
        const int vert = layout.transposed ? fc : fr;
        const int horiz = layout.transposed ? fr : fc;
        const int r = layout.rows_top_down ? vert : s.rows - 1 - vert;
        const int c = layout.columns_counterclockwise ? s.cols - 1 - horiz : horiz;
        if (s.valid(r, c)) {
          const cv::Vec3f& p = s.xyz_m(r, c);
          append_float(out, p[0]);
          out += ' ';
          append_float(out, p[1]);
          out += ' ';
          append_float(out, p[2]);
          out += ' ';
          append_float(out, s.reflectance(r, c));
        } else {
          out += "0 0 0 0";
        }
        if (with_rgb) {
          const cv::Vec3b& v = (*s.rgb)(r, c);
          out +=
              ' ' + std::to_string(v[0]) + ' ' + std::to_string(v[1]) + ' ' + std::to_string(v[2]);
        }
        out += eol;
      }
  }
  return out;
}

Result<void> write_ptx(const std::string& path, const std::vector<Scan>& scans,
                       const PtxLayout& layout) {
  const std::string text = format_ptx(scans, layout);
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  if (!f) return fail(ErrorCode::kIo, path + ": cannot open for writing");
  f.write(text.data(), static_cast<std::streamsize>(text.size()));
  f.close();
  if (!f) return fail(ErrorCode::kIo, path + ": write failed");
  return {};
}

}  // namespace scanrig
