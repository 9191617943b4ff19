#include "tools/texture.hpp"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "config/rig_config.hpp"
#include "core/camera_io.hpp"
#include "core/mesh.hpp"
#include "core/parallel.hpp"
#include "core/photo.hpp"
#include "core/ptx.hpp"
#include "tools/learned_rig.hpp"
#include "tools/register.hpp"

namespace scanrig {

namespace fs = std::filesystem;

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

Result<void> write_png(const std::string& path, const cv::Mat& img) {
  bool ok = false;
  try {
    ok = cv::imwrite(path, img);
  } catch (const cv::Exception& e) {
    return fail(ErrorCode::kIo, path + ": " + e.what());
  }
  if (!ok) return fail(ErrorCode::kIo, path + ": cannot write");
  return {};
}

std::string fixed(double v, int digits) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(digits) << v;
  return s.str();
}

// The command-line choices both commands share, checked.
Result<TextureOptions> texture_options(const std::string& blend, int zoom, int threads) {
  TextureOptions o;
  const auto mode = parse_blend_mode(blend);
  if (!mode)
    return fail(ErrorCode::kInvalidInput,
                "--blend '" + blend + "': expected average, rectangular, weighted or multiband");
  if (zoom < 1 || zoom > 8)
    return fail(ErrorCode::kInvalidInput, "--zoom " + std::to_string(zoom) + ": expected 1 to 8");
  o.blend = *mode;
  o.zoom = zoom;
  o.threads = threads;
  return o;
}

// A photo's name in reports: its file name without the extension.
std::string photo_name(const std::string& path) { return fs::path(path).stem().string(); }

}  // namespace

Result<TextureOutputs> write_texture_outputs(const Scan& scan, const TextureBuilder& builder,
                                             const TextureResult& result,
                                             const TextureOptions& options,
                                             const std::string& out_dir) {
  const auto t0 = Clock::now();
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (ec) return fail(ErrorCode::kIo, out_dir + ": cannot create: " + ec.message());
  TextureOutputs o;
  const int zoom = builder.grid().zoom;
  // texture.png is always the laser grid, like truth/texture.png.
  cv::Mat grid_texture = result.texture;
  if (zoom > 1) {
    cv::resize(result.texture, grid_texture, cv::Size(scan.cols, scan.rows), 0, 0, cv::INTER_AREA);
    if (auto w = write_png(out_dir + "/texture_x" + std::to_string(zoom) + ".png", result.texture);
        !w)
      return std::unexpected(w.error());
  }
  for (const auto& [name, img] : {std::pair<std::string, cv::Mat>{"texture.png", grid_texture},
                                  {"texture_borders.png", draw_photo_borders(result)},
                                  {"coverage.png", draw_coverage(result)}})
    if (auto w = write_png(out_dir + "/" + name, img); !w) return std::unexpected(w.error());

  const std::string tex_name =
      zoom > 1 ? "texture_x" + std::to_string(zoom) + ".png" : "texture.png";
  const auto& tris = builder.triangles();
  auto obj = write_obj(out_dir + "/model.obj", scan, tris, tex_name);
  if (!obj) return std::unexpected(obj.error());
  auto ply = write_ply(out_dir + "/model.ply", scan, tris, cv::Mat_<cv::Vec3b>(grid_texture));
  if (!ply) return std::unexpected(ply.error());
  auto glb = write_glb(out_dir + "/model.glb", scan, tris, result.texture);
  if (!glb) return std::unexpected(glb.error());
  o.vertices = obj->vertices;
  o.triangles = obj->triangles;

  int covered = 0;
  const int returns = scan.valid_count();
  for (int r = 0; r < result.covered.rows; ++r)
    for (int c = 0; c < result.covered.cols; ++c) covered += result.covered(r, c) != 0;
  o.covered_fraction = returns > 0 ? double(covered) / (double(returns) * zoom * zoom) : 0.0;

  nlohmann::ordered_json j;
  j["blend"] = blend_mode_name(options.blend);
  j["zoom"] = zoom;
  j["texture_size"] = {result.texture.cols, result.texture.rows};
  j["covered_fraction_of_returns"] = o.covered_fraction;
  j["photometric"] = {{"compensate_exposure", options.compensate_exposure},
                      {"compensate_vignetting", options.compensate_vignetting},
                      {"vignetting_a", result.photometric.a},
                      {"vignetting_b", result.photometric.b},
                      {"overlap_samples", result.photometric.samples}};
  nlohmann::json photos = nlohmann::json::array();
  for (const PhotoReport& p : result.photos)
    photos.push_back({{"name", p.name},
                      {"used", p.used},
                      {"note", p.note},
                      {"cells_seen", p.cells_seen},
                      {"cells_occluded", p.cells_occluded},
                      {"gain_bgr", {p.gain[0], p.gain[1], p.gain[2]}}});
  j["photos"] = photos;
  j["mesh"] = {{"vertices", o.vertices}, {"triangles", o.triangles}};
  j["times_s"] = {{"grid", result.times.grid_s},
                  {"zbuffer", result.times.zbuffer_s},
                  {"reprojection", result.times.reprojection_s},
                  {"compensation", result.times.compensation_s},
                  {"blending", result.times.blending_s},
                  {"writing", since(t0)}};
  std::ofstream f(out_dir + "/texture_report.json");
  f << j.dump(1) << "\n";
  if (!f) return fail(ErrorCode::kIo, out_dir + "/texture_report.json: cannot write");
  o.write_s = since(t0);
  return o;
}

int run_texture(const TextureArgs& a, std::ostream& out, std::ostream& err) {
  auto bad = [&](const std::string& m) {
    err << "scanrig texture: " << m << "\n";
    return 2;
  };
  auto options = texture_options(a.blend, a.zoom, a.threads);
  if (!options) return bad(options.error().message);
  const TextureOptions& opt = *options;
  if (a.photos.empty()) return bad("no photo given");
  if (a.cameras.size() != a.photos.size())
    return bad(std::to_string(a.photos.size()) + " photo(s) but " +
               std::to_string(a.cameras.size()) +
               " --camera file(s): give one camera.yml per photo, in the same order");
  auto loaded = read_ptx_scan(a.scan, a.scan_index);
  if (!loaded) return bad(loaded.error().message);
  const Scan& scan = *loaded;
  // Every camera is read before any work, so a bad file stops the run early.
  std::vector<CameraFile> cams;
  for (const std::string& c : a.cameras) {
    auto f = read_camera_yml(c);
    if (!f) return bad(f.error().message);
    cams.push_back(*f);
  }
  TextureBuilder builder(scan, opt);
  for (size_t i = 0; i < a.photos.size(); ++i) {
    const std::string name = photo_name(a.photos[i]);
    if (!cams[i].success) {
      builder.skip(name, a.cameras[i] + " is marked as a failed registration");
      err << "scanrig texture: warning: " << name << " left out: " << a.cameras[i]
          << " is marked as a failed registration\n";
      continue;
    }
    auto photo = read_photo(a.photos[i]);
    if (!photo) return bad(photo.error().message);
    if (auto r = builder.add_photo(name, photo->bgr, cams[i].camera); !r)
      return bad(a.photos[i] + ": " + r.error().message);
  }
  const TextureResult result = builder.finish();
  for (const PhotoReport& p : result.photos)
    if (!p.used && !p.note.empty() && p.note.find("failed registration") == std::string::npos)
      err << "scanrig texture: warning: " << p.name << ": " << p.note << "\n";
  auto w = write_texture_outputs(scan, builder, result, opt, a.out_dir);
  if (!w) return bad(w.error().message);
  const int used = static_cast<int>(result.layers.size());
  out << "textured " << used << " of " << a.photos.size() << " photo(s), "
      << fixed(100 * w->covered_fraction, 1) << "% of the returns coloured, "
      << blend_mode_name(opt.blend) << " blending; model " << w->triangles << " triangles in "
      << a.out_dir << "\n";
  return used > 0 ? 0 : 3;
}

int run_process(const ProcessArgs& a, std::ostream& out, std::ostream& err) {
  auto bad = [&](const std::string& m) {
    err << "scanrig process: " << m << "\n";
    return 2;
  };
  auto options = texture_options(a.blend, a.zoom, a.threads);
  if (!options) return bad(options.error().message);
  const TextureOptions& opt = *options;
  const fs::path dir(a.station);
  if (!fs::is_directory(dir)) return bad(a.station + ": not a station folder");
  const auto t_start = Clock::now();
  auto rig = load_rig_config((dir / "rig.toml").string());
  if (!rig) return bad(rig.error().message);
  auto loaded = read_ptx_scan((dir / "scan.ptx").string());
  if (!loaded) return bad(loaded.error().message);
  const Scan& scan = *loaded;
  std::vector<std::string> photos;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir / "photos", ec)) {
    const std::string ext = e.path().extension().string();
    if (e.is_regular_file() && (ext == ".png" || ext == ".jpg" || ext == ".jpeg"))
      photos.push_back(e.path().string());
  }
  if (ec) return bad((dir / "photos").string() + ": " + ec.message());
  if (photos.empty()) return bad((dir / "photos").string() + ": no photo");
  std::sort(photos.begin(), photos.end());
  // A rig measured before (a session's carried_rig.json, or --rig): it
  // places the photos unless the photos themselves agree on a rig, as in
  // the daemon (docs/daemon.md, "The rig carried from session to session").
  std::optional<LearnedRig> carried;
  const std::string rig_file = a.rig_file.empty() ? carried_rig_path(a.station) : a.rig_file;
  if (a.session && a.rig_file != "none" && (!a.rig_file.empty() || fs::exists(rig_file))) {
    std::string why;
    auto learned = load_learned_rig(rig_file, *rig, &why);
    if (!learned) return bad(learned.error().message);
    if (!*learned) return bad(why);
    carried = std::move(**learned);
  }

  // Registration, photo by photo, on a few workers.
  const int n = static_cast<int>(photos.size());
  std::vector<std::optional<RegistrationReport>> reps(n);
  std::vector<std::string> problems(n);
  std::vector<std::optional<double>> pans(n);
  std::mutex print;
  int done = 0;
  const bool tty = isatty(STDOUT_FILENO) != 0 && &out == &std::cout;
  out << "registering " << n << " photo(s) of " << a.station << "\n";
  // Registration already uses both cores inside OpenCV for part of its work;
  // two photos at a time keeps both busy for the rest.
  const int workers = a.threads > 0 ? a.threads : std::min(2, worker_count(0, n));
  parallel_for(n, workers, [&](int i) {
    const auto t0 = Clock::now();
    const std::string name = photo_name(photos[i]);
    auto photo = read_photo(photos[i]);
    if (!photo) {
      problems[i] = photo.error().message;
    } else {
      pans[i] = photo->pan_deg;
      RegisterInputs in;
      in.rig = *rig;
      auto r = register_with_rig(scan, *photo, in);
      if (r)
        reps[i] = std::move(*r);
      else
        problems[i] = r.error().message;
    }
    std::lock_guard lock(print);
    ++done;
    std::ostringstream line;
    line << "[" << std::setw(2) << done << "/" << n << "] " << name << "  ";
    if (!reps[i])
      line << "error: " << problems[i];
    else if (reps[i]->success)
      line << "registered, " << reps[i]->inliers << " inliers, edge "
           << fixed(reps[i]->median_edge_after_px, 1) << " px";
    else
      line << "FAILED: " << reps[i]->reason;
    line << "  (" << fixed(since(t0), 1) << " s)";
    if (tty)
      out << "\r\033[K" << line.str() << "\n" << std::flush;
    else
      out << line.str() << "\n";
  });

  // The session's rig (core/session_rig.hpp): one mount and lens fitted to
  // the photos that registered, then every photo with a pan angle placed by
  // it where it agrees with the photo; then each photo's outputs.
  std::optional<SessionRig> session;
  bool from_carried = false;
  std::vector<std::optional<Photo>> images(n);  // read for the refinement, kept for the pass
  if (a.session) {
    std::vector<const RegistrationReport*> ptrs;
    for (const auto& r : reps) ptrs.push_back(r ? &*r : nullptr);
    session = fit_session_rig(scan, pans, ptrs);
    if (carried && (!session || !replaces_measured_rig(*session))) {
      session = carried->rig;
      from_carried = true;
    }
    if (session) {  // then refined on every photo's edges at once
      std::vector<RigPhoto> rig_photos;
      for (int i = 0; i < n; ++i) {
        if (!pans[i]) continue;
        if (auto photo = read_photo(photos[i])) {
          images[i] = std::move(*photo);
          rig_photos.push_back({*pans[i], &images[i]->bgr});
        }
      }
      session = refine_rig_on_edges(scan, rig_photos, *session);
    }
  }
  int own_passed = 0, placed = 0, rescued = 0;
  for (const auto& r : reps) own_passed += r && r->success;
  std::vector<std::string> write_problems(n);
  parallel_for(n, workers, [&](int i) {
    if (!reps[i]) return;
    if (!images[i]) {
      auto read = read_photo(photos[i]);
      if (!read) {
        write_problems[i] = read.error().message;
        return;
      }
      images[i] = std::move(*read);
    }
    const Photo* photo = &*images[i];
    RegisterInputs in;
    in.rig = *rig;
    if (session) {
      const bool before = reps[i]->success;
      place_by_session(scan, *photo, in, *session, *reps[i]);
      std::lock_guard lock(print);
      placed += reps[i]->session.used;
      rescued += reps[i]->session.used && !before;
    }
    const std::string name = photo_name(photos[i]);
    if (auto w = write_registration(scan, *photo, in, *reps[i],
                                    (fs::path(a.out_dir) / "registration" / name).string());
        !w)
      write_problems[i] = w.error().message;
    images[i].reset();  // the texture reads its photos one at a time
  });
  for (int i = 0; i < n; ++i)
    if (!write_problems[i].empty()) return bad(write_problems[i]);
  if (!a.session)
    out << "session rig: off (--no-session)\n";
  else if (!session)
    out << "session rig: none ("
        << (own_passed == 0
                ? std::string("no photo registered alone")
                : std::to_string(own_passed) + " photos registered alone, too few of them agreeing")
        << ")\n";
  else if (from_carried)
    out << "session rig: carried from " << rig_file << " (measured in session " << carried->session
        << "; " << own_passed << " photo(s) registered alone)"
        << (session->edge_photos > 0
                ? ", refined on " + std::to_string(session->edge_photos) + " photos' edges"
                : std::string(", not refined on the edges"))
        << "; " << placed << " photo(s) placed by it (" << rescued << " that failed alone)\n";
  else
    out << "session rig: fitted to " << session->members.size() << " photo(s) (" << own_passed
        << " registered alone)"
        << (session->edge_photos > 0
                ? ", refined on " + std::to_string(session->edge_photos) + " photos' edges"
                : std::string(", not refined on the edges"))
        << "; " << placed << " photo(s) placed by it (" << rescued << " that failed alone)\n";

  // Texture from the photos that passed the gate, one photo in memory at a time.
  out << "texturing (" << blend_mode_name(opt.blend) << " blending)\n";
  TextureBuilder builder(scan, opt);
  for (int i = 0; i < n; ++i) {
    const std::string name = photo_name(photos[i]);
    if (!reps[i]) {
      builder.skip(name, problems[i]);
      continue;
    }
    if (!reps[i]->success || !reps[i]->exported) {
      builder.skip(name, "registration failed: " + reps[i]->reason);
      continue;
    }
    auto photo = read_photo(photos[i]);
    if (!photo) return bad(photo.error().message);
    if (auto r = builder.add_photo(name, photo->bgr, reps[i]->exported->camera); !r)
      builder.skip(name, r.error().message);
  }
  const TextureResult result = builder.finish();
  auto w = write_texture_outputs(scan, builder, result, opt, a.out_dir);
  if (!w) return bad(w.error().message);

  // The summary.
  int registered = 0;
  out << "\n photo    pan   result       inliers  edge px   rms px   cells seen  gain (R G B)      "
         "time s\n";
  for (int i = 0; i < n; ++i) {
    const std::string name = photo_name(photos[i]);
    const PhotoReport* pr = nullptr;
    for (const PhotoReport& p : result.photos)
      if (p.name == name) pr = &p;
    std::ostringstream row;
    row << " " << std::left << std::setw(6) << name << std::right << std::setw(6)
        << (pans[i] ? fixed(*pans[i], 1) : "-") << "   ";
    if (!reps[i]) {
      row << "error: " << problems[i];
    } else {
      const RegistrationReport& r = *reps[i];
      registered += r.success;
      row << std::left << std::setw(12)
          << (!r.success       ? "FAILED"
              : r.session.used ? "by the rig"
                               : "registered")
          << std::right << std::setw(8) << r.inliers << std::setw(10)
          << fixed(r.median_edge_after_px, 1) << std::setw(9) << fixed(r.rms_px, 2);
      if (pr && pr->used)
        row << std::setw(13) << pr->cells_seen << "  " << fixed(pr->gain[2], 2) << " "
            << fixed(pr->gain[1], 2) << " " << fixed(pr->gain[0], 2) << std::setw(14)
            << fixed(r.times.total_s, 1);
      else
        row << "            -  " << (pr ? pr->note : std::string("-"));
    }
    out << row.str() << "\n";
  }
  out << "\n"
      << registered << " of " << n << " photo(s) registered; "
      << fixed(100 * w->covered_fraction, 1) << "% of the returns coloured; " << w->triangles
      << " triangles; " << fixed(since(t_start), 1) << " s in all\n"
      << "outputs in " << a.out_dir
      << ": texture.png, texture_borders.png, coverage.png, model.glb, "
         "model.obj, model.ply, registration/NN/\n";
  return registered > 0 ? 0 : 3;
}

}  // namespace scanrig
