#include "core/mesh.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

namespace scanrig {

namespace {

double median_of(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

// Valid cells get consecutive vertex numbers; the rest -1.
std::vector<int> vertex_numbers(const Scan& scan, const std::vector<std::array<int, 3>>& tris,
                                int& count) {
  std::vector<int> index(static_cast<size_t>(scan.rows) * scan.cols, -1);
  for (const auto& t : tris)
    for (int v : t) index[v] = 0;
  count = 0;
  for (int& i : index)
    if (i == 0) i = count++;
  return index;
}

cv::Vec2f uv_of(const Scan& scan, int cell) {
  const int r = cell / scan.cols, c = cell % scan.cols;
  return {static_cast<float>((c + 0.5) / scan.cols), static_cast<float>((r + 0.5) / scan.rows)};
}

// Appends numbers to a text buffer quickly (OBJ files hold millions of them).
struct TextBuffer {
  std::string s;
  void num(double v) {
    char b[32];
    auto [p, ec] = std::to_chars(b, b + sizeof b, v, std::chars_format::general, 7);
    s.append(b, p);
  }
  void num(int v) {
    char b[16];
    auto [p, ec] = std::to_chars(b, b + sizeof b, v);
    s.append(b, p);
  }
  void lit(const char* t) { s.append(t); }
};

Result<void> write_all(const std::string& path, const void* data, size_t n) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  if (!f) return fail(ErrorCode::kIo, path + ": cannot open for writing");
  f.write(static_cast<const char*>(data), static_cast<std::streamsize>(n));
  f.close();
  if (!f) return fail(ErrorCode::kIo, path + ": write failed (disk full?)");
  return {};
}

template <class T>
void append_bytes(std::vector<uint8_t>& out, const T& v) {
  const auto* p = reinterpret_cast<const uint8_t*>(&v);
  out.insert(out.end(), p, p + sizeof(T));
}

void pad_to_4(std::vector<uint8_t>& out, uint8_t with) {
  while (out.size() % 4) out.push_back(with);
}

}  // namespace

double beam_spacing_rad(const Scan& scan) {
  std::vector<double> da, de;
  const int rs = std::max(1, scan.rows / 16), cs = std::max(1, scan.cols / 64);
  for (int r = 0; r < scan.rows; r += rs)
    for (int c = 0; c + 1 < scan.cols; c += cs)
      da.push_back(std::abs(
          std::remainder(double(scan.azimuth_rad(r, c + 1)) - scan.azimuth_rad(r, c), 2 * CV_PI)));
  for (int r = 0; r + 1 < scan.rows; r += std::max(1, rs / 4))
    for (int c = 0; c < scan.cols; c += cs * 4)
      de.push_back(std::abs(double(scan.elevation_rad(r + 1, c)) - scan.elevation_rad(r, c)));
  return std::max(median_of(da), median_of(de));
}

SurfaceTest::SurfaceTest(const Scan& scan, const SurfaceOptions& o) {
  const double step = scan.rows > 1 || scan.cols > 1 ? beam_spacing_rad(scan) : 0;
  relative_ = static_cast<float>(step * std::tan(o.max_incidence_deg * CV_PI / 180));
  absolute_ = static_cast<float>(o.noise_margin_m);
}

std::vector<std::array<int, 3>> triangulate_grid(const Scan& scan, const SurfaceOptions& o) {
  const SurfaceTest surface(scan, o);
  std::vector<std::array<int, 3>> tris;
  tris.reserve(static_cast<size_t>(scan.rows) * scan.cols * 2);
  auto ok = [&](int r0, int c0, int r1, int c1) {
    return surface.joined(scan.range_m(r0, c0), scan.range_m(r1, c1));
  };
  auto dist2 = [&](int r0, int c0, int r1, int c1) {
    const cv::Vec3f d = scan.xyz_m(r0, c0) - scan.xyz_m(r1, c1);
    return d.dot(d);
  };
  for (int r = 0; r + 1 < scan.rows; ++r)
    for (int c = 0; c + 1 < scan.cols; ++c) {
      const bool vtl = scan.valid(r, c), vtr = scan.valid(r, c + 1), vbl = scan.valid(r + 1, c),
                 vbr = scan.valid(r + 1, c + 1);
      const int tl = r * scan.cols + c, tr = tl + 1, bl = tl + scan.cols, br = bl + 1;
      // Counter-clockwise seen from the scanner: TL, BL, BR and TL, BR, TR
      // (the picture's y runs down).
      const bool main_diag = vtl && vbr && ok(r, c, r + 1, c + 1);
      const bool anti_diag = vtr && vbl && ok(r, c + 1, r + 1, c);
      const bool use_main =
          main_diag && (!anti_diag || dist2(r, c, r + 1, c + 1) <= dist2(r, c + 1, r + 1, c));
      if (use_main) {
        if (vbl && ok(r, c, r + 1, c) && ok(r + 1, c, r + 1, c + 1)) tris.push_back({tl, bl, br});
        if (vtr && ok(r, c, r, c + 1) && ok(r, c + 1, r + 1, c + 1)) tris.push_back({tl, br, tr});
      } else if (anti_diag) {
        if (vtl && ok(r, c, r + 1, c) && ok(r, c, r, c + 1)) tris.push_back({tl, bl, tr});
        if (vbr && ok(r + 1, c, r + 1, c + 1) && ok(r, c + 1, r + 1, c + 1))
          tris.push_back({bl, br, tr});
      }
    }
  return tris;
}

Result<MeshStats> write_obj(const std::string& path, const Scan& scan,
                            const std::vector<std::array<int, 3>>& tris,
                            const std::string& texture_file) {
  int n = 0;
  const std::vector<int> index = vertex_numbers(scan, tris, n);
  const std::filesystem::path p(path);
  const std::string mtl_name = p.stem().string() + ".mtl";
  const std::string mtl =
      "# scanrig texture\nnewmtl scan_texture\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\n"
      "illum 1\nmap_Kd " +
      texture_file + "\n";
  if (auto w = write_all((p.parent_path() / mtl_name).string(), mtl.data(), mtl.size()); !w)
    return std::unexpected(w.error());
  TextBuffer b;
  b.s.reserve(static_cast<size_t>(n) * 60 + tris.size() * 40);
  b.lit("# scanrig: textured scan mesh (laser frame, metres)\nmtllib ");
  b.lit(mtl_name.c_str());
  b.lit("\n");
  for (size_t cell = 0; cell < index.size(); ++cell) {
    if (index[cell] < 0) continue;
    const cv::Vec3f x = scan.xyz_m(static_cast<int>(cell / scan.cols), cell % scan.cols);
    b.lit("v ");
    b.num(double(x[0]));
    b.lit(" ");
    b.num(double(x[1]));
    b.lit(" ");
    b.num(double(x[2]));
    b.lit("\n");
  }
  for (size_t cell = 0; cell < index.size(); ++cell) {
    if (index[cell] < 0) continue;
    const cv::Vec2f uv = uv_of(scan, static_cast<int>(cell));
    b.lit("vt ");
    b.num(double(uv[0]));
    b.lit(" ");
    b.num(1.0 - uv[1]);  // OBJ's v runs up the image
    b.lit("\n");
  }
  b.lit("usemtl scan_texture\n");
  for (const auto& t : tris) {
    b.lit("f");
    for (int v : t) {
      const int k = index[v] + 1;
      b.lit(" ");
      b.num(k);
      b.lit("/");
      b.num(k);
    }
    b.lit("\n");
  }
  if (auto w = write_all(path, b.s.data(), b.s.size()); !w) return std::unexpected(w.error());
  return MeshStats{n, static_cast<int>(tris.size()), b.s.size()};
}

Result<MeshStats> write_ply(const std::string& path, const Scan& scan,
                            const std::vector<std::array<int, 3>>& tris,
                            const cv::Mat_<cv::Vec3b>& colours) {
  if (colours.rows != scan.rows || colours.cols != scan.cols)
    return fail(ErrorCode::kInvalidInput, path + ": vertex colours are not the scan's size");
  int n = 0;
  const std::vector<int> index = vertex_numbers(scan, tris, n);
  std::string header =
      "ply\nformat binary_little_endian 1.0\ncomment scanrig: scan mesh, laser frame, metres\n"
      "element vertex " +
      std::to_string(n) +
      "\nproperty float x\nproperty float y\nproperty float z\n"
      "property uchar red\nproperty uchar green\nproperty uchar blue\n"
      "element face " +
      std::to_string(tris.size()) + "\nproperty list uchar int vertex_indices\nend_header\n";
  std::vector<uint8_t> out(header.begin(), header.end());
  out.reserve(out.size() + static_cast<size_t>(n) * 15 + tris.size() * 13);
  for (size_t cell = 0; cell < index.size(); ++cell) {
    if (index[cell] < 0) continue;
    const int r = static_cast<int>(cell / scan.cols), c = static_cast<int>(cell % scan.cols);
    const cv::Vec3f x = scan.xyz_m(r, c);
    append_bytes(out, x[0]);
    append_bytes(out, x[1]);
    append_bytes(out, x[2]);
    const cv::Vec3b bgr = colours(r, c);
    out.push_back(bgr[2]);
    out.push_back(bgr[1]);
    out.push_back(bgr[0]);
  }
  for (const auto& t : tris) {
    out.push_back(3);
    for (int v : t) append_bytes(out, static_cast<int32_t>(index[v]));
  }
  if (auto w = write_all(path, out.data(), out.size()); !w) return std::unexpected(w.error());
  return MeshStats{n, static_cast<int>(tris.size()), out.size()};
}

Result<MeshStats> write_glb(const std::string& path, const Scan& scan,
                            const std::vector<std::array<int, 3>>& tris,
                            const cv::Mat& texture_bgr) {
  int n = 0;
  const std::vector<int> index = vertex_numbers(scan, tris, n);
  std::vector<uint8_t> png;
  if (texture_bgr.empty() || !cv::imencode(".png", texture_bgr, png))
    return fail(ErrorCode::kInvalidInput, path + ": cannot encode the texture as PNG");
  // One buffer: positions, texture coordinates, indices, image.
  std::vector<uint8_t> bin;
  bin.reserve(static_cast<size_t>(n) * 20 + tris.size() * 12 + png.size() + 16);
  float lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
  for (size_t cell = 0; cell < index.size(); ++cell) {
    if (index[cell] < 0) continue;
    const cv::Vec3f x = scan.xyz_m(static_cast<int>(cell / scan.cols), cell % scan.cols);
    const float g[3] = {x[0], x[2], -x[1]};
    for (int k = 0; k < 3; ++k) {
      append_bytes(bin, g[k]);
      lo[k] = std::min(lo[k], g[k]);
      hi[k] = std::max(hi[k], g[k]);
    }
  }
  const size_t uv_offset = bin.size();
  for (size_t cell = 0; cell < index.size(); ++cell) {
    if (index[cell] < 0) continue;
    const cv::Vec2f uv = uv_of(scan, static_cast<int>(cell));
    append_bytes(bin, uv[0]);
    append_bytes(bin, uv[1]);
  }
  const size_t index_offset = bin.size();
  for (const auto& t : tris)
    for (int v : t) append_bytes(bin, static_cast<uint32_t>(index[v]));
  const size_t image_offset = bin.size();
  bin.insert(bin.end(), png.begin(), png.end());
  pad_to_4(bin, 0);

  using nlohmann::json;
  json j;
  j["asset"] = {{"version", "2.0"}, {"generator", "scanrig"}};
  j["extensionsUsed"] = {"KHR_materials_unlit"};
  j["scene"] = 0;
  j["scenes"] = json::array({{{"nodes", {0}}}});
  j["nodes"] = json::array({{{"mesh", 0}, {"name", "scan"}}});
  j["meshes"] = json::array(
      {{{"name", "scan"},
        {"primitives", json::array({{{"attributes", {{"POSITION", 0}, {"TEXCOORD_0", 1}}},
                                     {"indices", 2},
                                     {"material", 0},
                                     {"mode", 4}}})}}});
  j["materials"] = json::array(
      {{{"name", "scan_texture"},
        {"doubleSided", true},
        {"pbrMetallicRoughness",
         {{"baseColorTexture", {{"index", 0}}}, {"metallicFactor", 0.0}, {"roughnessFactor", 1.0}}},
        {"extensions", {{"KHR_materials_unlit", json::object()}}}}});
  j["textures"] = json::array({{{"source", 0}, {"sampler", 0}}});
  j["samplers"] = json::array({{{"magFilter", 9729}, {"minFilter", 9987}}});
  j["images"] = json::array({{{"bufferView", 3}, {"mimeType", "image/png"}}});
  j["buffers"] = json::array({{{"byteLength", bin.size()}}});
  j["bufferViews"] = json::array({
      {{"buffer", 0}, {"byteOffset", 0}, {"byteLength", uv_offset}, {"target", 34962}},
      {{"buffer", 0},
       {"byteOffset", uv_offset},
       {"byteLength", index_offset - uv_offset},
       {"target", 34962}},
      {{"buffer", 0},
       {"byteOffset", index_offset},
       {"byteLength", image_offset - index_offset},
       {"target", 34963}},
      {{"buffer", 0}, {"byteOffset", image_offset}, {"byteLength", png.size()}},
  });
  j["accessors"] = json::array({
      {{"bufferView", 0},
       {"componentType", 5126},
       {"count", n},
       {"type", "VEC3"},
       {"min", {lo[0], lo[1], lo[2]}},
       {"max", {hi[0], hi[1], hi[2]}}},
      {{"bufferView", 1}, {"componentType", 5126}, {"count", n}, {"type", "VEC2"}},
      {{"bufferView", 2}, {"componentType", 5125}, {"count", tris.size() * 3}, {"type", "SCALAR"}},
  });
  if (n == 0) {
    // No surface: glTF has no empty mesh, so the file holds an empty scene.
    j = json{{"asset", j["asset"]},
             {"scene", 0},
             {"scenes", json::array({{{"nodes", {0}}}})},
             {"nodes", json::array({{{"name", "scan (no surface)"}}})}};
    bin.clear();
  }
  std::string js = j.dump();
  while (js.size() % 4) js.push_back(' ');
  std::vector<uint8_t> out;
  out.reserve(12 + 8 + js.size() + 8 + bin.size());
  append_bytes(out, uint32_t{0x46546C67});  // "glTF"
  append_bytes(out, uint32_t{2});
  append_bytes(out, static_cast<uint32_t>(12 + 8 + js.size() + (bin.empty() ? 0 : 8 + bin.size())));
  append_bytes(out, static_cast<uint32_t>(js.size()));
  append_bytes(out, uint32_t{0x4E4F534A});  // "JSON"
  out.insert(out.end(), js.begin(), js.end());
  if (!bin.empty()) {
    append_bytes(out, static_cast<uint32_t>(bin.size()));
    append_bytes(out, uint32_t{0x004E4942});  // "BIN\0"
    out.insert(out.end(), bin.begin(), bin.end());
  }
  if (auto w = write_all(path, out.data(), out.size()); !w) return std::unexpected(w.error());
  return MeshStats{n, static_cast<int>(tris.size()), out.size()};
}

}  // namespace scanrig
